"""
What the autopilot's telemetry says, as a pure observer (no rclpy, no sockets).

`TelemetryObserver.observe` takes one decoded MAVLink message of the autopilot, updates the
`offboard.Vehicle` the sequence reads (and the velocity, boot time and battery the bridge
publishes), and returns what the caller must act on: log lines, a reboot, a COMMAND_ACK, a
TIMESYNC request. It is the bridge node's receive path without the node, so it can be fed
messages in a unit test.
"""

import math

from risouav_bridge.mavlink import px4
from risouav_bridge.mavlink.offboard import Vehicle

# Kinds of the (kind, value) events `observe` returns.
INFO = 'info'            # value: a line to log
WARN = 'warn'            # value: a line to log as a warning
POSITION = 'position'    # value: None; a new position: publish the state now
REBOOT = 'reboot'        # value: None; the vehicle's boot time went back
ACK = 'ack'              # value: (command, result) of a COMMAND_ACK
TIMESYNC = 'timesync'    # value: ts1 of a TIMESYNC request to answer
UNSET = 65535            # what MAVLink puts in an unknown voltage field


class TelemetryObserver:
    """The vehicle as its telemetry shows it: one autopilot (system, component), ENU."""

    def __init__(self, target_system, target_component, vehicle=None):
        self.target_system = target_system
        self.target_component = target_component
        self.vehicle = vehicle or Vehicle()
        self.velocity = (0.0, 0.0, 0.0)
        self.time_boot = None  # s, the autopilot's clock of the last LOCAL_POSITION_NED
        self.rx_time = -math.inf  # last message of any kind from the vehicle
        self.battery = (math.nan, math.nan)  # (V, remaining fraction)
        self.energy = math.nan  # J consumed
        self.counters = {'other_system': 0, 'reboots': 0}
        self._handlers = {
            'HEARTBEAT': self._heartbeat, 'LOCAL_POSITION_NED': self._local_position,
            'ATTITUDE': self._attitude, 'EXTENDED_SYS_STATE': self._extended_sys_state,
            'BATTERY_STATUS': self._battery_status, 'SYS_STATUS': self._sys_status,
            'COMMAND_ACK': self._command_ack, 'STATUSTEXT': self._statustext,
            'TIMESYNC': self._timesync}

    def observe(self, msg, now):
        """Take one message received at monotonic time now; return [(kind, value)] events."""
        if msg.get_srcSystem() != self.target_system:
            self.counters['other_system'] += 1
            return []
        self.rx_time = now
        handler = self._handlers.get(msg.get_type())
        return handler(msg, now) if handler is not None else []

    def _heartbeat(self, msg, now):
        v = self.vehicle
        if msg.get_srcComponent() != self.target_component or msg.autopilot == 8:
            return []  # another component, or MAV_AUTOPILOT_INVALID (not a flight controller)
        events = []
        armed = bool(msg.base_mode & px4.MAV_MODE_FLAG_SAFETY_ARMED)
        if msg.custom_mode != v.custom_mode or armed != v.armed:
            events.append((INFO, f'vehicle {px4.mode_name(msg.custom_mode)} '
                                 f'{"armed" if armed else "disarmed"}'))
        if not v.connected:
            events.append((INFO, 'vehicle HEARTBEAT: link up'))
            v.link_up_time = now
        v.connected = True
        v.armed = armed
        v.custom_mode = msg.custom_mode
        v.heartbeat_time = now
        return events

    def _local_position(self, msg, now):
        v = self.vehicle
        rebooted = self.time_boot is not None and msg.time_boot_ms / 1000.0 < self.time_boot - 1
        self.time_boot = msg.time_boot_ms / 1000.0
        v.position = px4.ned_to_enu([msg.x, msg.y, msg.z])
        v.position_time = now
        self.velocity = px4.ned_to_enu([msg.vx, msg.vy, msg.vz])
        events = [(POSITION, None)]
        if rebooted:
            v.landed_state = px4.MAV_LANDED_STATE_UNDEFINED  # the old boot's, until told
            self.counters['reboots'] += 1
            events += [(WARN, 'vehicle time went backwards: it rebooted'), (REBOOT, None)]
        return events

    def _attitude(self, msg, now):
        self.vehicle.yaw = px4.yaw_ned_to_enu(msg.yaw)
        return []

    def _extended_sys_state(self, msg, now):
        self.vehicle.landed_state = msg.landed_state
        return []

    def _battery_status(self, msg, now):
        cells = [c for c in msg.voltages if c != UNSET]
        volts = sum(cells) / 1000.0 if cells else math.nan
        rem = msg.battery_remaining / 100.0 if msg.battery_remaining >= 0 else math.nan
        self.battery = (volts, rem)
        if msg.energy_consumed >= 0:
            self.energy = msg.energy_consumed * 100.0  # hJ
        return []

    def _sys_status(self, msg, now):
        if math.isnan(self.battery[0]) and msg.voltage_battery != UNSET:
            self.battery = (msg.voltage_battery / 1000.0,
                            msg.battery_remaining / 100.0
                            if msg.battery_remaining >= 0 else math.nan)
        return []

    def _command_ack(self, msg, now):
        return [(INFO, f'COMMAND_ACK {msg.command} '
                       f'{px4.RESULT_NAMES.get(msg.result, msg.result)}'),
                (ACK, (msg.command, msg.result))]

    def _statustext(self, msg, now):
        return [(INFO, f'vehicle: {msg.text}')]

    def _timesync(self, msg, now):
        return [(TIMESYNC, msg.ts1)] if msg.tc1 == 0 else []
