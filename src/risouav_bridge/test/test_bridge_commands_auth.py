"""
The bridge takes commands only from whom it should (issue 14), with the real bridge and sim.

- /setpoint from a second node is refused (diagnostic naming it), the vehicle keeps holding;
- a safety timeout cannot be changed by a parameter call while flying;
- /ground/command runs only when signed with the bridge's command key (an unsigned, a wrongly
  signed and a replayed one are refused).
"""

import os
import sys
import time

from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from risouav_msgs.msg import GroundCommand, Setpoint
from risouav_planner import auth

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from test_bridge_helpers import procs, RosProbe, start_pair  # noqa: E402, F401, I100


def _errors(probe, text):
    return [st.message for arr in probe.diagnostics for st in arr.status
            if st.level == st.ERROR and text in st.message]


def _set_double(probe, name, value):
    client = probe.node.create_client(SetParameters, '/mavlink_bridge/set_parameters')
    probe.wait(client.service_is_ready, 10, 'set_parameters')
    req = SetParameters.Request(parameters=[Parameter(name=name, value=ParameterValue(
        type=ParameterType.PARAMETER_DOUBLE, double_value=float(value)))])
    future = client.call_async(req)
    probe.wait(future.done, 10, 'set_parameters reply')
    return future.result().results[0]


def test_intruder_setpoints_params_and_ground_commands(procs, tmp_path):  # noqa: F811
    key_file = tmp_path / 'command.key'
    key = auth.new_key_file(str(key_file))
    sim, bridge, _ = start_pair(procs, [], ['auto_start:=true', 'takeoff_altitude:=4.0',
                                            f'command_key_file:={key_file}'])
    probe = RosProbe(int(procs.env['ROS_DOMAIN_ID']))
    try:
        probe.wait(lambda: probe.step == 'FOLLOWING', 60, 'FOLLOWING')
        for _ in range(10):
            probe.publish(2.0, 1.0, 4.0)
            probe.spin(0.1)

        # a parameter that weakens safety is refused in flight; a harmless one is not
        res = _set_double(probe, 'setpoint_timeout', 60.0)
        assert not res.successful and 'while flying' in res.reason, res
        assert _set_double(probe, 'takeoff_tolerance', 0.6).successful

        # a second /setpoint publisher: refused with a diagnostic naming it
        intruder = probe.rclpy.create_node('intruder', context=probe.context)
        pub = intruder.create_publisher(Setpoint, 'setpoint', 10)
        probe.executor.add_node(intruder)
        probe.wait(lambda: _errors(probe, 'refusing /setpoint from /intruder'), 20,
                   'the intruder diagnostic')
        far = Setpoint()
        far.position.x, far.position.y, far.position.z = 40.0, 40.0, 20.0
        for _ in range(20):
            pub.publish(far)
            probe.publish(2.0, 1.0, 4.0)   # refused as well while the topic is not clean
            probe.spin(0.1)
        state = probe.states[-1]
        assert abs(state.position.x - 40.0) > 30 and state.position.z < 10, state.position
        probe.spin(1.5)   # the bridge's 1 Hz diagnostics carry the guard's counters
        assert int(probe.bridge_counters()['setpoints_refused']) > 0
        probe.executor.remove_node(intruder)
        intruder.destroy_node()

        # ground commands: unsigned, wrong key, replay refused; a signed hold runs
        cmd_pub = probe.node.create_publisher(GroundCommand, '/ground/command', 10)
        probe.spin(1.0)
        cmd_pub.publish(GroundCommand(command=GroundCommand.HOLD))
        probe.wait(lambda: _errors(probe, 'ground command refused'), 10, 'unsigned refused')
        other = auth.Signer(os.urandom(32))
        cmd_pub.publish(auth.sign_message(other, GroundCommand(command=GroundCommand.LAND),
                                          time.time_ns()))
        probe.spin(1.0)
        assert probe.step != 'LANDING'
        signer = auth.Signer(key)
        hold = auth.sign_message(signer, GroundCommand(command=GroundCommand.HOLD),
                                 time.time_ns())
        cmd_pub.publish(hold)
        probe.wait(lambda: probe.step == 'HOLDING', 10, 'HOLDING after the signed hold')
        n_refused = len(_errors(probe, 'ground command refused'))
        cmd_pub.publish(hold)   # the same signed message again: a replay, refused
        probe.wait(lambda: len(_errors(probe, 'ground command refused')) > n_refused, 10,
                   'replay refused')
        assert 'replay' in _errors(probe, 'ground command refused')[-1]
        assert probe.step == 'HOLDING'
    finally:
        probe.close()
