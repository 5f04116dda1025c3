"""
Faults over real processes: the real bridge flying the real simulated vehicle.

Between them sits the project's UDP FaultProxy (in this process), which cuts the link for a
glitch and, to emulate an estimator failure, replaces the vehicle's LOCAL_POSITION_NED by NaN
ones from the vehicle's own address (the bridge pins its peer: a second sender would be
dropped). What reached the wire is read back from the bridge's mavlink/raw topic and decoded
with pymavlink.

1. A 1.5 s glitch (longer than COM_OF_LOSS_T, shorter than link_timeout): the vehicle holds
   (AUTO.LOITER), the bridge sees the telemetry silence, resumes: FOLLOWING in OFFBOARD.
2. NaN estimates: none reaches the wire, the bridge stops streaming, the vehicle holds, and
   the mission resumes when finite estimates are back.
3. A setpoint inside a building (dense_urban) goes out as the nearest clear point.
"""

import math
import os
import sys
import threading
import time

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2
from risouav_msgs.msg import MavlinkPacket, MissionStatus
from risouav_planner.ros import LATCHED_QOS
from risouav_planner.scenario import load_scenario

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from test_bridge_helpers import PROBE_NAME, procs, RosProbe  # noqa: E402, F401, I100

from risouav_bridge.run.fault_proxy import FaultProxy  # noqa: E402
from risouav_bridge.run.launcher import free_udp_port  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(
    os.path.abspath(__file__)))))
DENSE_URBAN = os.path.join(ROOT, 'maps', 'dense_urban')
LOCAL_POSITION_NED = 32
SET_POSITION_TARGET_LOCAL_NED = 84


class _Sink:
    def write(self, buf):
        pass


class EstimatorFaultProxy(FaultProxy):
    """A FaultProxy that, while `nan` is set, turns the vehicle's positions into NaN ones."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.nan = threading.Event()
        self.replaced = 0
        self._parser = mavlink2.MAVLink(_Sink(), 255, 0)
        self._encoder = mavlink2.MAVLink(_Sink(), 1, 1)

    def _schedule(self, direction, sock, data, addr):
        if direction == 'up' and self.nan.is_set() and len(data) > 10 and data[0] == 0xFD and \
                int.from_bytes(data[7:10], 'little') == LOCAL_POSITION_NED:
            msg = self._parser.decode(bytearray(data))
            data = mavlink2.MAVLink_local_position_ned_message(
                msg.time_boot_ms, math.nan, math.nan, math.nan, math.nan, 0.0, 0.0).pack(
                    self._encoder)
            self.replaced += 1
        super()._schedule(direction, sock, data, addr)


class Rig:
    """mavlink_bridge <-> EstimatorFaultProxy <-> risouav_sim, and a probe with raw TX."""

    def __init__(self, starter, sim_args=(), bridge_params=()):
        port = free_udp_port()
        self.bridge = starter.start(['mavlink_bridge', '--ros-args', '-p',
                                     f'connection:=udpin:127.0.0.1:{port}', '-p',
                                     f'expected_setpoint_publisher:={PROBE_NAME}']
                                    + [a for kv in bridge_params for a in ('-p', kv)])
        self.bridge.wait_for('ready', 30)
        self.proxy = EstimatorFaultProxy(('127.0.0.1', 0), ('127.0.0.1', port))
        self._thread = threading.Thread(target=self.proxy.run, daemon=True)
        self._thread.start()
        self.sim = starter.start(['risouav_sim', '--connection',
                                  f'udpout:127.0.0.1:{self.proxy.address[1]}'] + list(sim_args))
        self.sim.wait_for('ready', 20)
        self.probe = RosProbe(int(starter.env['ROS_DOMAIN_ID']))
        self.tx = []   # (probe time, decoded SET_POSITION_TARGET_LOCAL_NED)
        self._parser = mavlink2.MAVLink(_Sink(), 255, 0)
        self.probe.node.create_subscription(MavlinkPacket, 'mavlink/raw', self._on_raw, 1000)
        self.statuses = []   # (probe time, MissionStatus)
        self.probe.node.create_subscription(
            MissionStatus, 'mission_status',
            lambda s: self.statuses.append((time.monotonic(), s)), LATCHED_QOS)

    def _on_raw(self, pkt):
        if pkt.direction == MavlinkPacket.TX and pkt.msgid == SET_POSITION_TARGET_LOCAL_NED:
            self.tx.append((time.monotonic(), self._parser.decode(bytearray(pkt.data))))

    def fly(self, point, seconds=None, until=None, timeout=60.0, what=''):
        """Publish point at 10 Hz for seconds, or until until() (AssertionError on timeout)."""
        end = time.monotonic() + (seconds if seconds is not None else timeout)
        while time.monotonic() < end:
            if until is not None and until():
                return
            self.probe.publish(*point)
            self.probe.spin(0.1)
        if until is not None:
            raise AssertionError(f'timed out waiting for {what}')

    def saw(self, predicate, since):
        """Say whether a mission_status since `since` (probe time) satisfies predicate."""
        return any(predicate(s) for t, s in self.statuses if t >= since)

    def close(self):
        self.probe.close()
        self.proxy.stop()
        self._thread.join(2.0)


def _ned_to_enu(m):
    return np.array([m.y, m.x, -m.z])


def _here(rig):
    p = rig.probe.states[-1].position
    return np.array([p.x, p.y, p.z])


def _mode(rig):
    return rig.probe.states[-1].mode if rig.probe.states else None


def _all_finite(tx):
    return all(all(math.isfinite(f) for f in (m.x, m.y, m.z, m.vx, m.vy, m.vz, m.yaw))
               for _, m in tx)


def test_a_short_link_glitch_resumes_the_mission(procs):  # noqa: F811
    rig = Rig(procs, ['--offboard-loss-timeout', '1.0'],
              ['auto_start:=true', 'takeoff_altitude:=4.0'])
    point = (2.0, 1.0, 4.0)
    try:
        rig.fly(point, until=lambda: rig.probe.step == 'FOLLOWING', what='FOLLOWING')
        rig.fly(point, 3.0)
        t_cut = time.monotonic()
        rig.proxy.cut.set()
        rig.fly(point, 1.5)               # > COM_OF_LOSS_T (1 s), < link_timeout (3 s)
        rig.proxy.cut.clear()
        rig.fly(point, until=lambda: _mode(rig) == 'AUTO.LOITER', timeout=10,
                what='the vehicle holding after the glitch')
        rig.fly(point, until=lambda: rig.saw(lambda s: s.state_name == 'FAILSAFE', t_cut),
                timeout=10, what='FAILSAFE')
        failsafe = [s for t, s in rig.statuses if t >= t_cut and s.state_name == 'FAILSAFE']
        assert 'telemetry silence' in failsafe[0].message, failsafe[0].message
        assert 'resuming' in failsafe[0].message
        rig.fly(point, until=lambda: rig.probe.step == 'FOLLOWING' and _mode(rig) == 'OFFBOARD',
                timeout=30, what='FOLLOWING in OFFBOARD again')
        rig.fly(point, until=lambda: np.linalg.norm(_here(rig) - point) < 0.5, timeout=15,
                what='the vehicle at the setpoint again')
        assert rig.probe.states[-1].armed
    finally:
        rig.close()
    assert rig.bridge.stop() == 0 and rig.sim.stop() == 0
    assert 'Traceback' not in rig.bridge.output + rig.sim.output


def test_nan_estimates_never_reach_the_wire_and_the_mission_resumes(procs):  # noqa: F811
    rig = Rig(procs, ['--offboard-loss-timeout', '1.0'],
              ['auto_start:=true', 'takeoff_altitude:=4.0', 'setpoint_timeout:=0.5'])
    point = (1.0, -1.0, 4.0)
    try:
        rig.fly(point, until=lambda: rig.probe.step == 'FOLLOWING', what='FOLLOWING')
        rig.fly(point, 3.0)
        t_nan = time.monotonic()
        rig.proxy.nan.set()               # the estimator fails while the planner streams ...
        rig.fly(point, 1.0)
        rig.probe.spin(2.0)               # ... and then the planner falls silent: a hold is due
        rig.proxy.nan.clear()
        t_back = time.monotonic()
        assert rig.proxy.replaced > 50
        # no setpoint went out from 0.5 s (no fresh position) into the NaN window to its end
        during = [t for t, _ in rig.tx if t_nan + 1.0 < t < t_back]
        assert not during, f'{len(during)} setpoints streamed without a position'
        rig.fly(point, until=lambda: rig.probe.step == 'FOLLOWING' and _mode(rig) == 'OFFBOARD'
                and rig.saw(lambda s: s.state_name == 'FAILSAFE', t_nan), timeout=30,
                what='the mission resumed after the estimator came back')
        failsafe = [s for t, s in rig.statuses if t >= t_nan and s.state_name == 'FAILSAFE']
        assert 'stream gap' in failsafe[0].message and 'resuming' in failsafe[0].message
        rig.fly(point, 2.0)
        counters = rig.probe.bridge_counters()
        assert int(counters['estimates_invalid']) > 50, counters
    finally:
        rig.close()
    assert len(rig.tx) > 100 and _all_finite(rig.tx)
    assert 'Failsafe: offboard signal lost' in rig.sim.output
    assert rig.bridge.stop() == 0 and rig.sim.stop() == 0
    assert 'Traceback' not in rig.bridge.output + rig.sim.output


def test_a_setpoint_inside_a_building_goes_out_as_the_nearest_clear_point(procs):  # noqa: F811
    sc = load_scenario(DENSE_URBAN)
    clearance = sc.limits.clearance
    rig = Rig(procs, ['--scenario', DENSE_URBAN],
              ['auto_start:=true', 'takeoff_altitude:=20.0', f'scenario:={DENSE_URBAN}'])
    hover = (0.0, -8.0, 20.0)             # the start, 10 m west of a 48 m block [10, 33] x ...
    inside = (11.0, -20.0, 20.0)          # ... [-33, -10]: 1 m inside its west wall
    try:
        rig.fly(hover, until=lambda: rig.probe.step == 'FOLLOWING', timeout=90,
                what='FOLLOWING')
        t_in = time.monotonic()
        rig.fly(inside, 12.0)
        sent = np.array([_ned_to_enu(m) for t, m in rig.tx if t > t_in + 0.5])
        here = _here(rig)
        counters = rig.probe.bridge_counters()
    finally:
        rig.close()
    assert len(sent) > 50 and _all_finite(rig.tx)
    # the nearest clear point by the closed form: out of the west wall x = 10 by the clearance
    expect = np.array([10.0 - clearance, inside[1], inside[2]])
    assert np.all(np.abs(sent - expect) < [0.1, 1e-6, 1e-6]), sent[:3]
    assert np.all(sent[:, 0] < expect[0])
    assert sc.world.points_clear(sent, clearance).all()
    assert not sc.world.points_clear(np.array([inside]), clearance)[0]
    assert np.linalg.norm(here - expect) < 1.0, here
    assert int(counters['setpoints_filtered']) > 50, counters
    assert rig.bridge.stop() == 0 and rig.sim.stop() == 0
