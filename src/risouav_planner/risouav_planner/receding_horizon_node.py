"""
receding_horizon: Stage 2 online, once per ambulance report, from the vehicle's state.

Each setpoint is a function of its inputs only: the report (its stamp is the loop's clock,
its route time the progress), the vehicle state of VehicleHistory (stamped 0.1 s before the
report, moved on to the report's stamp), the tube and the seed. Replaying a flight's inputs
therefore gives the flight's setpoints again, bit for bit (`risouav log reproduce`), as PX4's
replay does for its estimator. A report handled more than STALE_AMBULANCE_S after its stamp
(a busy core) still advances the plan but gives no setpoint, so that the plan's state is that
of every report whether or not it was late here. A new tube's slots are sampled on a worker
thread (seconds, for some seeds); the tube in force keeps being followed meanwhile.
"""

import threading

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.duration import Duration
from rclpy.time import Time
from risouav_msgs.msg import AmbulanceState, MissionStatus, Setpoint, TubePath, VehicleState
from risouav_msgs.msg import MapRoute as MapRouteMsg
from nav_msgs.msg import Path

from risouav_planner.errors import RisouavError
from risouav_planner.receding import ProgressRate, RecedingHorizon, VehicleHistory
from risouav_planner.ros import (Diagnostics, LATCHED_QOS, LatestJobWorker, ManagedNode,
                                 nav_path, point, PublisherGuard, route_from_msg, run_managed,
                                 scenario_parameters, tube_plan_from_msg)


# Ambulance reports older than this are not planned from (it reports at 10 Hz).
STALE_AMBULANCE_S = 0.5


def _seconds(stamp):
    return stamp.sec + stamp.nanosec * 1e-9


class RecedingHorizonNode(ManagedNode):
    """Publishes a setpoint per ambulance report; re-solves the horizon as slots begin."""

    def __init__(self):
        super().__init__('receding_horizon')

    def configure(self):
        """Parameters and the scenario, the setpoint publishers, the slot-sampling thread."""
        d = ParameterDescriptor
        self._scenario, self._seed = scenario_parameters(self, 'random seed of Stage 2')
        self.declare_parameter('horizon_slots', 0, d(
            description='slots per horizon (0: E, one segment)', read_only=True))
        self._horizon_slots = int(self.get_parameter('horizon_slots').value) or None
        self._diag = Diagnostics(self)
        self._sp_pub = self.create_lifecycle_publisher(Setpoint, 'setpoint', 10)
        self._path_pub = self.create_lifecycle_publisher(Path, 'horizon', 10)
        self._status_pub = self.create_lifecycle_publisher(MissionStatus,
                                                           'receding_horizon/status', 10)
        self._routes = {}
        self._tubes = {}
        self._rh = None            # (RecedingHorizon, stamp key, TubePath) in force
        self._ready = None         # the same, prepared by the worker, not yet in force
        self._lock = threading.Lock()
        self._vehicles = VehicleHistory()
        self._mt = None
        self._last = None          # (Command, started) of the last report planned from
        self._rate = ProgressRate()
        self._steps = 0
        self._worker = LatestJobWorker(self._prepare, on_error=self._on_prepare_error)

    def activate(self):
        """Take routes and tubes (from the planner's own nodes only), vehicle and ambulance."""
        # issue 14: the planner-internal topics only from the planner's own nodes
        self._route_guard = PublisherGuard.from_parameter(
            self, 'expected_route_publisher', 'route_listener', MapRouteMsg, 'route',
            self._on_route, LATCHED_QOS)
        self._tube_guard = PublisherGuard.from_parameter(
            self, 'expected_tube_publisher', 'tube_planner', TubePath, 'tube_path',
            self._on_tube, LATCHED_QOS)
        self.create_subscription(VehicleState, 'vehicle_state', self._on_vehicle, 10)
        self.create_subscription(AmbulanceState, 'ambulance/state', self._on_mt, 10)
        self.create_timer(1.0, self._report)

    def cleanup(self):
        """Stop the slot-sampling thread."""
        self._worker.stop()

    # ------------------------------------------------------------------ tubes

    def _on_route(self, msg):
        try:
            self._routes[msg.route_id] = route_from_msg(msg)
        except RisouavError as exc:  # the route listener only forwards good routes
            self.get_logger().error(f'route ignored: {exc}')
            return
        self._choose_tube()

    def _on_tube(self, msg):
        self._tubes[msg.route_id] = msg
        self._choose_tube()

    def _choose_tube(self):
        """Follow the newest tube of the route the ambulance reports it is driving."""
        want = self._mt.route_id if self._mt is not None and self._mt.route_id else None
        if want is None and self._tubes:
            want = next(reversed(self._tubes))
        msg = self._tubes.get(want)
        if msg is None or msg.route_id not in self._routes:
            return
        key = (msg.route_id, msg.header.stamp.sec, msg.header.stamp.nanosec)
        with self._lock:
            known = [x[1] for x in (self._rh, self._ready) if x is not None]
        known += [job[0] for job in self._worker.jobs() if job is not None]
        if key in known:
            return
        route = self._routes[msg.route_id]
        if len(msg.spheres) != len(route.route_points):
            self.get_logger().error(f'tube for {msg.route_id!r} has {len(msg.spheres)} spheres '
                                    f'for {len(route.route_points)} route points; ignored')
            self._diag.report('error', f'tube for {msg.route_id!r} does not fit its route')
            return
        self._worker.submit((key, msg, route))

    def _on_prepare_error(self, job, exc):
        """Report a tube that cannot be followed; keep following the one in force."""
        msg = job[1]
        self.get_logger().error(f'tube of {msg.route_id!r} not followed: {exc!r}')
        self._diag.report('error', f'tube of {msg.route_id!r} not followed: '
                          f'{type(exc).__name__}: {exc}')

    def _prepare(self, job):
        """Sample a tube's slots (on the worker); it comes into force at the next report."""
        key, msg, route = job
        rh = RecedingHorizon(self._scenario, tube_plan_from_msg(msg, route), route,
                             np.random.default_rng(self._seed), self._horizon_slots)
        if self._worker.jobs()[0] is not None:
            return                 # a newer tube is waiting: this one would not be followed
        with self._lock:
            self._ready = (rh, key, msg)
        self.get_logger().info(f'slots of route {msg.route_id!r} sampled in '
                               f'{rh.prepare_s:.2f} s')

    def _take_ready(self):
        """Put a prepared tube in force (on the callback thread, between two reports)."""
        with self._lock:
            ready, self._ready = self._ready, None
        if ready is not None:
            self._rh = ready
            self.get_logger().info(f'following tube of route {ready[2].route_id!r}')

    # ------------------------------------------------------------------ inputs

    def _on_vehicle(self, msg):
        p, v = msg.position, msg.velocity
        self._vehicles.add(_seconds(msg.header.stamp), [p.x, p.y, p.z], [v.x, v.y, v.z],
                           msg.yaw)

    def _on_mt(self, msg):
        if not np.isfinite([msg.position.x, msg.position.y, msg.route_time]).all():
            self.get_logger().warn('ambulance report with non-finite values ignored',
                                   throttle_duration_sec=5.0)
            return
        changed = self._mt is None or self._mt.route_id != msg.route_id
        self._mt = msg
        self._rate.add(_seconds(msg.header.stamp), msg.route_time)
        if changed:
            self._choose_tube()
        self._take_ready()
        self._step(msg)

    # ------------------------------------------------------------------ Stage 2

    @staticmethod
    def _age(mt, now):
        """Seconds from an ambulance report's stamp to now (the node's clock)."""
        return (now - Time.from_msg(mt.header.stamp)).nanoseconds * 1e-9

    def _step(self, mt):
        """Plan from one ambulance report and publish its setpoint."""
        if self._rh is None or not self._vehicles:
            return
        now = self.get_clock().now()
        age = self._age(mt, now)
        t = _seconds(mt.header.stamp)
        started = mt.route_time > 0.0 or mt.speed > 0.0
        rh = self._rh[0]
        if not started and self._last is not None and self._last[1]:
            # the ambulance is back at R[0] (reset for the next mission): the route is planned
            # afresh from the same tube and seed; the start pose is held meanwhile
            _, key, msg = self._rh
            self._worker.submit((key, msg, self._routes[msg.route_id]))
            self.get_logger().info(f'ambulance back at R[0]: re-planning route '
                                   f'{msg.route_id!r} for the next mission')
        uav, uav_yaw = self._vehicles.at(t)
        try:
            cmd = rh.update(uav, uav_yaw, mt.route_time, self._rate.rate, started, now=t,
                            uav_velocity=self._vehicles.velocity_at(t))
        except RisouavError as exc:
            self.get_logger().error(f'Stage 2 failed: {exc}')
            self._diag.report('error', f'Stage 2 failed: {exc}')
            return
        if age > STALE_AMBULANCE_S:
            # a setpoint from a report that waited in a queue would send the UAV to where the
            # ambulance was; the plan still advances on it, so that the state (and a replay
            # of the flight, where it may not be late) stays that of every report
            self.get_logger().warn(f'ambulance report {age:.1f} s old: no setpoint from it',
                                   throttle_duration_sec=2.0)
            self._diag.report('warn', f'ambulance report {age:.1f} s old: no setpoint from it')
            return
        sp = Setpoint(position=point(cmd.position), yaw=cmd.yaw, segment=cmd.segment,
                      slot=cmd.slot, route_time=cmd.route_time, bs_id=cmd.bs_id,
                      source_stamp=mt.header.stamp)
        sp.velocity.x, sp.velocity.y, sp.velocity.z = (float(c) for c in cmd.velocity)
        sp.header.frame_id = 'map'
        eta = cmd.eta if np.isfinite(cmd.eta) else 0.0
        sp.header.stamp = (Time.from_msg(mt.header.stamp) + Duration(seconds=eta)).to_msg()
        self._sp_pub.publish(sp)
        self._last = (cmd, started)
        self._steps += 1
        h = rh.horizon
        if h is not None and not h.done and self._steps % 2 == 0:
            self._path_pub.publish(nav_path(h.positions, h.yaws, now.to_msg()))

    def _report(self):
        """Status and diagnostics at 1 Hz, also while waiting for inputs."""
        missing = [n for n, v in (('tube', self._rh), ('vehicle', self._vehicles or None),
                                  ('ambulance', self._mt)) if v is None]
        preparing = any(job is not None for job in self._worker.jobs())
        if missing or self._last is None:
            what = ', '.join(missing) or 'a fresh ambulance report'
            self._diag.report('ok', f'waiting for {what}' +
                              (' (sampling slots)' if preparing else ''))
            return
        now = self.get_clock().now()
        age = self._age(self._mt, now)
        if age > STALE_AMBULANCE_S:
            self._diag.report('warn', f'no ambulance report for {age:.1f} s: no setpoints')
            return
        rh, _, tube_msg = self._rh
        cmd, started = self._last
        times = rh.solve_times[-50:]
        p99 = 1000 * float(np.percentile(times, 99)) if times else 0.0
        state = MissionStatus.FOLLOWING if started else MissionStatus.READY
        status = MissionStatus(state=state, state_name='FOLLOWING' if started else 'READY',
                               node=self.get_name(), route_id=tube_msg.route_id,
                               segment=cmd.segment, slot=cmd.slot,
                               route_time=self._mt.route_time,
                               message=f'{rh.solves} horizons solved')
        status.header.stamp = now.to_msg()
        self._status_pub.publish(status)
        self._diag.report('ok', 'following' if started else 'holding the start pose',
                          solves=rh.solves, solve_p99_ms=f'{p99:.2f}', segment=cmd.segment,
                          slot=cmd.slot, preparing=preparing, worker_errors=self._worker.errors)


def main(args=None):
    """Entry point of the receding_horizon executable."""
    return run_managed(RecedingHorizonNode, args)
