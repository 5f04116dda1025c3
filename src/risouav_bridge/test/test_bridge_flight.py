"""
A whole offboard flight over UDP loopback: mavlink_bridge + risouav_sim, real processes.

Start -> OFFBOARD -> arm -> take off -> a 10 m square of setpoints -> land -> disarm.
Stated tracking error (setpoints walking the square at 2.5 m/s, instant 90 degree turns):
every vehicle position lies within 2.0 m of the square's edges and 0.8 m on average; the
eq. (1) vehicle flies along its heading, so it overshoots each corner while it turns (about
1.5 m at W_max = 1.5 rad/s) and converges back within the next edge. The final position is
within 0.5 m of the last corner, and the altitude stays within 1 m.
"""

import math
import os
import sys

import numpy as np
from risouav_msgs.msg import VehicleState

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from test_bridge_helpers import procs, RosProbe, start_pair  # noqa: E402, F401, I100

SIDE = 10.0
ALT = 5.0
SPEED = 2.5
CROSS_TRACK_LIMIT = 2.0
MEAN_LIMIT = 0.8
FINAL_LIMIT = 0.5


def square_setpoints(rate=10.0):
    """Setpoints walking the square (0,0)->(S,0)->(S,S)->(0,S)->(0,0) at SPEED, with yaw."""
    corners = np.array([[0, 0], [SIDE, 0], [SIDE, SIDE], [0, SIDE], [0, 0]], dtype=float)
    out = []
    for a, b in zip(corners[:-1], corners[1:]):
        d = b - a
        n = int(round(np.hypot(*d) / SPEED * rate))
        yaw = math.atan2(d[1], d[0])
        vel = d / np.hypot(*d) * SPEED
        for i in range(n):
            p = a + d * (i + 1) / n
            out.append((p[0], p[1], ALT, vel[0], vel[1], yaw))
    return corners, out


def distance_to_polyline(p, corners):
    """Horizontal distance from p (2,) to the polyline through corners (N,2)."""
    best = math.inf
    for a, b in zip(corners[:-1], corners[1:]):
        d = b - a
        t = np.clip(np.dot(p - a, d) / np.dot(d, d), 0.0, 1.0)
        best = min(best, float(np.hypot(*(a + t * d - p))))
    return best


def test_offboard_square_land_disarm(procs):  # noqa: F811
    sim, bridge, _ = start_pair(procs, ['--seed', '3'],
                                ['takeoff_altitude:=5.0', 'setpoint_timeout:=1.0'])
    probe = RosProbe(int(procs.env['ROS_DOMAIN_ID']))
    try:
        probe.wait(lambda: probe.states and probe.states[-1].link_alive, 20, 'link alive')
        reply = probe.call('/mavlink_bridge/start_mission')
        assert reply.success, reply.message
        probe.wait(lambda: probe.step == 'FOLLOWING', 30, 'FOLLOWING')
        steps = [s.state_name for s in probe.status]
        for expected in ('STREAMING', 'SET_OFFBOARD', 'ARMING', 'TAKEOFF', 'FOLLOWING'):
            assert expected in steps, steps
        state = probe.states[-1]
        assert state.armed and state.mode == 'OFFBOARD', state
        assert abs(state.position.z - ALT) < 0.6, state.position
        assert 'param2 = 6' in ''.join(s.message for s in probe.status)

        corners, setpoints = square_setpoints()
        first = len(probe.states)
        for x, y, z, vx, vy, yaw in setpoints:
            probe.publish(x, y, z, vx, vy, 0.0, yaw)
            probe.spin(0.1)
        for _ in range(40):  # keep the last corner alive while the vehicle catches up
            probe.publish(0.0, 0.0, ALT, 0.0, 0.0, 0.0, -math.pi / 2)
            probe.spin(0.1)
        flown = np.array([[s.position.x, s.position.y, s.position.z]
                          for s in probe.states[first:]])
        errors = [distance_to_polyline(p[:2], corners) for p in flown]
        cross, mean = max(errors), float(np.mean(errors))
        print(f'cross-track error: max {cross:.2f} m, mean {mean:.2f} m')
        assert cross < CROSS_TRACK_LIMIT, f'cross-track error {cross:.2f} m'
        assert mean < MEAN_LIMIT, f'mean cross-track error {mean:.2f} m'
        assert np.all(np.abs(flown[:, 2] - ALT) < 1.0)
        final = float(np.hypot(*flown[-1, :2]))
        assert final < FINAL_LIMIT, f'final error {final:.2f} m'
        # the vehicle really went round: it came near every corner
        for c in corners[1:4]:
            assert np.min(np.hypot(*(flown[:, :2] - c).T)) < 1.5, c

        reply = probe.call('/mavlink_bridge/land')
        assert reply.success, reply.message
        probe.wait(lambda: probe.step == 'LANDED', 40, 'LANDED')
        state = probe.states[-1]
        on_ground = state.landed_state == VehicleState.LANDED_STATE_ON_GROUND
        assert not state.armed and on_ground and state.position.z < 0.1, state
        assert state.mode == 'AUTO.LAND'
        assert math.isfinite(state.battery_voltage) and state.energy_consumed > 0
    finally:
        probe.close()
    assert bridge.stop() == 0, bridge.output
    assert sim.stop() == 0, sim.output
    assert 'Traceback' not in bridge.output + sim.output
