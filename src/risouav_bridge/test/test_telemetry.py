"""The bridge's telemetry observer on decoded MAVLink messages, without rclpy or sockets."""

import math

from pymavlink.dialects.v20 import common as mavlink2
from risouav_bridge.mavlink import px4, telemetry
from risouav_bridge.mavlink.telemetry import TelemetryObserver


class _Sink:
    def write(self, buf):
        pass


def _decoded(msg, system=1, component=1):
    """Return msg as the bridge receives it: packed by (system, component), then parsed."""
    mav = mavlink2.MAVLink(_Sink(), system, component)
    return mavlink2.MAVLink(_Sink(), 255, 0).decode(bytearray(msg.pack(mav)))


def test_heartbeat_brings_the_link_up_with_mode_and_arming():
    obs = TelemetryObserver(1, 1)
    hb = mavlink2.MAVLink_heartbeat_message(
        px4.MAV_TYPE_QUADROTOR, px4.MAV_AUTOPILOT_PX4, px4.MAV_MODE_FLAG_SAFETY_ARMED | 1,
        px4.OFFBOARD, px4.MAV_STATE_ACTIVE, 3)
    events = obs.observe(_decoded(hb), 5.0)
    v = obs.vehicle
    assert v.connected and v.armed and v.custom_mode == px4.OFFBOARD
    assert v.heartbeat_time == 5.0 and v.link_up_time == 5.0 and obs.rx_time == 5.0
    assert (telemetry.INFO, 'vehicle OFFBOARD armed') in events
    assert (telemetry.INFO, 'vehicle HEARTBEAT: link up') in events
    assert obs.observe(_decoded(hb), 6.0) == []  # nothing new to say


def test_other_systems_and_components_do_not_count():
    obs = TelemetryObserver(1, 1)
    hb = mavlink2.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)
    assert obs.observe(_decoded(hb, system=7), 1.0) == []
    assert obs.counters['other_system'] == 1 and obs.rx_time == -math.inf
    obs.observe(_decoded(hb, component=191), 1.0)
    assert not obs.vehicle.connected and obs.rx_time == 1.0  # heard, but not the autopilot


def test_position_is_enu_and_a_boot_time_going_back_is_a_reboot():
    obs = TelemetryObserver(1, 1)
    pos = mavlink2.MAVLink_local_position_ned_message(20000, 1.0, 2.0, -3.0, 0.5, 0.0, -1.0)
    assert obs.observe(_decoded(pos), 1.0) == [(telemetry.POSITION, None)]
    assert list(obs.vehicle.position) == [2.0, 1.0, 3.0] and obs.vehicle.position_time == 1.0
    assert list(obs.velocity) == [0.0, 0.5, 1.0] and obs.time_boot == 20.0
    obs.vehicle.landed_state = px4.MAV_LANDED_STATE_IN_AIR
    pos.time_boot_ms = 500
    kinds = [kind for kind, _ in obs.observe(_decoded(pos), 2.0)]
    assert kinds == [telemetry.POSITION, telemetry.WARN, telemetry.REBOOT]
    assert obs.vehicle.landed_state == px4.MAV_LANDED_STATE_UNDEFINED
    assert obs.counters['reboots'] == 1


def test_ack_battery_and_timesync():
    obs = TelemetryObserver(1, 1)
    ack = mavlink2.MAVLink_command_ack_message(px4.MAV_CMD_DO_SET_MODE, px4.MAV_RESULT_DENIED)
    assert (telemetry.ACK, (px4.MAV_CMD_DO_SET_MODE, px4.MAV_RESULT_DENIED)) in \
        obs.observe(_decoded(ack), 1.0)
    bat = mavlink2.MAVLink_battery_status_message(
        0, 1, 3, 2500, [4000] * 4 + [telemetry.UNSET] * 6, 100, 50, 12, 80)
    obs.observe(_decoded(bat), 1.0)
    assert obs.battery == (16.0, 0.8) and obs.energy == 1200.0
    sync = mavlink2.MAVLink_timesync_message(0, 42)
    assert obs.observe(_decoded(sync), 1.0) == [(telemetry.TIMESYNC, 42)]
