"""
Setpoint silence over real processes: the bridge holds, and a dead stream makes PX4 hold.

1. The planner falls silent: the bridge never replays its last (stale) target; it streams
   the last safe position, so the vehicle stays in OFFBOARD and stops where it was.
2. The bridge's MAVLink stream stops (process frozen with SIGSTOP): after COM_OF_LOSS_T the
   vehicle leaves OFFBOARD for AUTO.LOITER (position hold) and stays where it was (with
   resume_after_failsafe off; test_resume.py has the bridge resuming after such a failsafe).
"""

import os
import signal
import sys

import numpy as np
from risouav_msgs.msg import VehicleState

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from test_bridge_helpers import procs, RosProbe, start_pair  # noqa: E402, F401, I100


def _position(state):
    return np.array([state.position.x, state.position.y, state.position.z])


def _stamp(msg):
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def test_setpoint_silence_holds_and_stream_loss_leaves_offboard(procs):  # noqa: F811
    sim, bridge, _ = start_pair(procs, ['--offboard-loss-timeout', '1.0'],
                                ['auto_start:=true', 'takeoff_altitude:=4.0',
                                 'setpoint_timeout:=0.5', 'resume_after_failsafe:=false'])
    probe = RosProbe(int(procs.env['ROS_DOMAIN_ID']))
    try:
        probe.wait(lambda: probe.step == 'FOLLOWING', 40, 'FOLLOWING after auto_start')
        # planner flies the vehicle east at 3 m/s, then falls silent mid-way
        seen = len(probe.status)
        for i in range(25):
            probe.publish(0.3 * i, 0.0, 4.0, 3.0, 0.0, 0.0)
            probe.spin(0.1)
        probe.spin(1.0)  # past setpoint_timeout
        assert 'stale' in probe.status[-1].message, probe.status[-1]
        # where the vehicle was when the hold began: the last state the bridge had received by
        # its stale status (both stamped on the bridge's clock; what the probe happens to hold
        # now is later on a loaded machine)
        t_hold = _stamp(next(s for s in probe.status[seen:] if 'stale' in s.message))
        held = _position([s for s in probe.states if _stamp(s) <= t_hold][-1])
        probe.spin(5.0)  # brake, turn round (eq. (1)), come back
        state = probe.states[-1]
        assert state.mode == 'OFFBOARD' and state.armed, state
        # the stale target (x = 7.2 m, moving at 3 m/s) is never replayed: the vehicle brakes
        # and stops at the position it had when the planner fell silent
        assert np.linalg.norm(_position(state) - held) < 1.0, (_position(state), held)
        assert abs(_position(state)[0] - 7.2) > 0.5, _position(state)
        assert np.hypot(state.velocity.x, state.velocity.y) < 0.3, state.velocity
        held = _position(state)

        # now freeze the bridge: its setpoint stream stops
        os.kill(bridge.proc.pid, signal.SIGSTOP)
        try:
            probe.spin(2.0)  # > COM_OF_LOSS_T (1 s), < link_timeout (3 s)
        finally:
            os.kill(bridge.proc.pid, signal.SIGCONT)
        probe.wait(lambda: probe.states and probe.states[-1].mode == 'AUTO.LOITER', 10,
                   'AUTO.LOITER after the stream stopped')
        probe.wait(lambda: probe.step == 'FAILSAFE', 5, 'bridge FAILSAFE')
        assert 'left OFFBOARD' in probe.status[-1].message
        before = _position(probe.states[-1])
        probe.spin(2.0)
        state = probe.states[-1]
        assert state.armed and state.mode == 'AUTO.LOITER'
        assert np.linalg.norm(_position(state) - before) < 0.3
        assert np.linalg.norm(_position(state) - held) < 1.0
        assert not state.landed_state == VehicleState.LANDED_STATE_ON_GROUND
    finally:
        probe.close()
    assert 'Failsafe: offboard signal lost' in sim.output
    assert bridge.stop() == 0 and sim.stop() == 0
    assert 'Traceback' not in bridge.output + sim.output
