"""
What the autopilot's telemetry says, as a pure observer (no rclpy, no sockets).

`TelemetryObserver.observe` takes one decoded MAVLink message of the autopilot, updates the
`offboard.Vehicle` the sequence reads (and the velocity, boot time and battery the bridge
publishes), and returns what the caller must act on: log lines, a reboot, a COMMAND_ACK, a
TIMESYNC request. It is the bridge node's receive path without the node, so it can be fed
messages in a unit test.

Only a finite, advancing estimate is a position: a LOCAL_POSITION_NED or ATTITUDE with a
non-finite field is rejected (counted, warned once per run of them), and a frozen estimate
(time_boot_ms not advancing, which includes a repeated identical message, or a position that
stays bit-identical for FROZEN_AFTER while the estimate's own velocity says it moves) updates
nothing, so `position_time` ages and the sequence treats the position as stale.
"""

import math

import numpy as np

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
FROZEN_AFTER = 0.5       # s of a bit-identical position while reported moving: frozen
MOVING = 0.5             # m/s of reported speed that must move the position


class TelemetryObserver:
    """The vehicle as its telemetry shows it: one autopilot (system, component), ENU."""

    def __init__(self, target_system, target_component, vehicle=None):
        self.target_system = target_system
        self.target_component = target_component
        self.vehicle = vehicle or Vehicle()
        self.velocity = (0.0, 0.0, 0.0)
        self.time_boot = None  # s, the autopilot's clock of the last LOCAL_POSITION_NED
        self._identical_since = None  # time_boot when the position last changed
        self._bad = set()  # the kinds of estimate in a run of rejected ones (warned once)
        self.battery = (math.nan, math.nan)  # (V, remaining fraction)
        self.energy = math.nan  # J consumed
        self.counters = {'other_system': 0, 'reboots': 0, 'estimates_invalid': 0,
                         'estimates_frozen': 0, 'attitude_invalid': 0}
        self._handlers = {
            'HEARTBEAT': self._heartbeat, 'LOCAL_POSITION_NED': self._local_position,
            'ATTITUDE': self._attitude, 'EXTENDED_SYS_STATE': self._extended_sys_state,
            'BATTERY_STATUS': self._battery_status, 'SYS_STATUS': self._sys_status,
            'COMMAND_ACK': self._command_ack, 'STATUSTEXT': self._statustext,
            'TIMESYNC': self._timesync}

    @property
    def rx_time(self):
        """Monotonic time of the last message of any kind from the vehicle."""
        return self.vehicle.rx_time

    def link_alive(self, now, timeout):
        """
        Say whether the link is alive: HEARTBEATs within timeout, or any message within 1 s.

        A lossy link that drops a few HEARTBEATs is not lost while the rest gets through.
        """
        return now - self.vehicle.heartbeat_time < timeout or \
            now - self.vehicle.rx_time < min(1.0, timeout)

    def observe(self, msg, now):
        """Take one message received at monotonic time now; return [(kind, value)] events."""
        if msg.get_srcSystem() != self.target_system:
            self.counters['other_system'] += 1
            return []
        self.vehicle.rx_time = now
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

    def _reject(self, kind, counter, text):
        self.counters[counter] += 1
        if kind in self._bad:
            return []
        self._bad.add(kind)
        return [(WARN, text)]

    def _local_position(self, msg, now):
        v = self.vehicle
        fields = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
        if not all(math.isfinite(f) for f in fields):
            return self._reject('invalid', 'estimates_invalid',
                                'vehicle position estimate not finite: ignored')
        t = msg.time_boot_ms / 1000.0
        rebooted = self.time_boot is not None and t < self.time_boot - 1
        if self.time_boot is not None and not rebooted and t <= self.time_boot:
            return self._reject('frozen', 'estimates_frozen',
                                'vehicle position estimate frozen (time_boot_ms not '
                                'advancing): ignored')
        position = px4.ned_to_enu([msg.x, msg.y, msg.z])
        velocity = px4.ned_to_enu([msg.vx, msg.vy, msg.vz])
        same = v.position is not None and not rebooted and \
            bool(np.array_equal(position, v.position))
        if not same or math.hypot(*velocity) < MOVING:
            self._identical_since = t
        elif t - self._identical_since > FROZEN_AFTER:
            self.time_boot = t
            return self._reject('frozen', 'estimates_frozen',
                                'vehicle position estimate frozen (not moving at '
                                f'{math.hypot(*velocity):.1f} m/s): ignored')
        self._bad -= {'invalid', 'frozen'}
        self.time_boot = t
        v.position = position
        v.position_time = now
        self.velocity = velocity
        events = [(POSITION, None)]
        if rebooted:
            v.landed_state = px4.MAV_LANDED_STATE_UNDEFINED  # the old boot's, until told
            self.counters['reboots'] += 1
            events += [(WARN, 'vehicle time went backwards: it rebooted'), (REBOOT, None)]
        return events

    def _attitude(self, msg, now):
        fields = (msg.roll, msg.pitch, msg.yaw, msg.rollspeed, msg.pitchspeed, msg.yawspeed)
        if not all(math.isfinite(f) for f in fields):
            return self._reject('attitude', 'attitude_invalid',
                                'vehicle attitude not finite: ignored')
        self._bad.discard('attitude')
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
