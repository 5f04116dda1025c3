"""
The online loop of Stage 2 (Table II): re-solve the horizon each slot, turn it into setpoints.

It follows the ambulance's reported progress (route time on the schedule), not the clock: a
late ambulance advances route time slowly and the plan slows with it, a stopped one holds it.
Before the ambulance leaves R[0] the setpoint is the tube's start pose (where the UAV takes off
to); after R[K] it is the last slot's position. No rclpy.
"""

from dataclasses import dataclass

import numpy as np

from risouav_planner.stage2 import prepare_slots, solve_horizon


@dataclass
class Command:
    """One setpoint: position (3,), velocity feed-forward (3,), yaw, k, slot, route time."""

    position: np.ndarray
    velocity: np.ndarray
    yaw: float
    segment: int
    slot: int
    route_time: float
    bs_id: str
    eta: float          # seconds (wall) until the setpoint's route time, at the current rate


class RecedingHorizon:
    """Holds the tube in force and re-solves Stage 2 when the ambulance enters a new slot."""

    def __init__(self, scenario, tube, route, rng, horizon_slots=None):
        self.scenario = scenario
        self.tube = tube
        self.route = route
        self.rng = rng
        self.horizon_slots = horizon_slots
        self.horizon = None
        self.solves = 0
        self.solve_times = []
        self._first_slot = None
        self._last = None
        # Sample every slot of the tube once, ahead of the flight: the per-slot solve then only
        # runs the DP, and the extra samples keep consecutive slots reachable.
        self.prepare_s = prepare_slots(scenario, tube, route, rng)

    def _start_command(self):
        return Command(np.array(self.tube.centres[0], float), np.zeros(3),
                       float(self.tube.yaws[0]), 0, 0, 0.0, self.tube.bs_ids[0], 0.0)

    def update(self, uav_position, uav_yaw, route_time, rate, started=True):
        """
        Return the Command for the current state, re-solving the horizon when needed.

        route_time: the ambulance's progress (s on the schedule); rate: d(route time)/dt as
        observed (1 on schedule, < 1 late, 0 stopped); started: whether it has left R[0].
        """
        if not started:
            self._last = self._start_command()
            return self._last
        uav_position = np.asarray(uav_position, float)
        if self._needs_solve(route_time):
            self.horizon = solve_horizon(self.scenario, self.tube, self.route, uav_position,
                                         route_time, self.rng, self.horizon_slots,
                                         uav_yaw=uav_yaw)
            self.solves += 1
            self.solve_times.append(self.horizon.runtime_s)
            self._first_slot = (int(self.horizon.slot_index[0]) if not self.horizon.done
                                else None)
        h = self.horizon
        if h is None or h.done:
            if self._last is None:
                self._last = self._start_command()
            self._last = Command(self._last.position, np.zeros(3), self._last.yaw,
                                 self._last.segment, self._last.slot, route_time,
                                 self._last.bs_id, 0.0)
            return self._last
        # Aim at the horizon's first slot; feed forward the velocity that gets there on time,
        # scaled by the ambulance's actual progress rate.
        dt_route = max(float(h.t[0]) - route_time, 1e-3)
        velocity = (h.positions[0] - uav_position) / dt_route * float(np.clip(rate, 0.0, 2.0))
        lim = self.scenario.limits
        vh = np.hypot(velocity[0], velocity[1])
        if vh > lim.v_max:
            velocity[:2] *= lim.v_max / vh
        velocity[2] = np.clip(velocity[2], -lim.u_max, lim.u_max)
        eta = dt_route / rate if rate > 1e-3 else float('inf')
        self._last = Command(np.array(h.positions[0]), velocity, float(h.yaws[0]),
                             int(h.k[0]), int(h.eps[0]), float(h.t[0]), h.bs_ids[0], eta)
        return self._last

    def _needs_solve(self, route_time):
        if self.horizon is None:
            return True
        if self.horizon.done:
            return False
        # the first slot must stay at least half a slot ahead (solve_horizon's rule)
        t0 = float(self.horizon.t[0])
        dur = self._slot_duration(int(self.horizon.k[0]))
        return t0 - route_time < 0.5 * dur

    def _slot_duration(self, k):
        e = self.scenario.planner.slots_per_segment
        return float(self.tube.times[k] - self.tube.times[k - 1]) / e


class ProgressRate:
    """Estimate d(route time)/dt from the ambulance's reports over a short window."""

    def __init__(self, window=1.0):
        self.window = window
        self._samples = []

    def add(self, now, route_time):
        """Record a report at monotonic time now; return the current rate estimate."""
        self._samples.append((now, route_time))
        while len(self._samples) > 2 and now - self._samples[0][0] > self.window:
            self._samples.pop(0)
        return self.rate

    @property
    def rate(self):
        """Observed progress: 1.0 until two reports are in."""
        if len(self._samples) < 2:
            return 1.0
        (t0, r0), (t1, r1) = self._samples[0], self._samples[-1]
        return max(0.0, (r1 - r0) / (t1 - t0)) if t1 > t0 else 1.0
