"""
The simulated vehicle's telemetry: PX4 SITL's onboard stream set, encoded from its state.

The onboard (offboard API) link of PX4 SITL streams these messages at these rates
(PX4-Autopilot src/modules/mavlink/mavlink_main.cpp, the "Onboard" mode of configure_streams),
the ground station link at those of its "Normal" mode (GCS_RATES). SET_MESSAGE_INTERVAL
changes a stream's rate on the link it came on (-1 stops it, 0 restores the default) and
MAV_CMD_REQUEST_MESSAGE sends one message now, as PX4's mavlink_receiver.cpp does.
Positions are reported with the GPS noise of the vehicle, NED on the wire. No rclpy.

The global position (GLOBAL_POSITION_INT, HOME_POSITION) is the exact WGS84 position of the
vehicle's local ENU position, the local origin being `home_geo` (the scenario's origin when it
has one): risouav_planner.geo.EnuFrame, the frame the scenario's map is in, so a fix and the
map agree. A real PX4 instead derives it through its spherical map projection
(px4.MapProjection, 2-4 m per km off the ellipsoid): the sim's local frame is the scenario's
ENU frame, not PX4's projection of it. Altitudes: MAVLink's fields are AMSL; the sim takes the
geoid separation as 0, so its `alt` fields carry the WGS84 ellipsoidal height (the origin's alt
is ellipsoidal): a client adding that separation (0) gets the ellipsoidal height back.
"""

import math

from pymavlink.dialects.v20 import common as mavlink2

from risouav_planner.geo import EnuFrame, GeoOrigin

from risouav_bridge.mavlink import px4

# PX4 SITL onboard-link stream rates (Hz).
TELEMETRY_RATES = {'HEARTBEAT': 1.0, 'LOCAL_POSITION_NED': 30.0, 'ATTITUDE': 100.0,
                   'GLOBAL_POSITION_INT': 50.0, 'SYS_STATUS': 5.0, 'EXTENDED_SYS_STATE': 5.0,
                   'HOME_POSITION': 0.5, 'BATTERY_STATUS': 0.5, 'TIMESYNC': 10.0}
# PX4's "Normal" (ground station) mode rates of the same messages (0: not streamed).
GCS_RATES = {'HEARTBEAT': 1.0, 'LOCAL_POSITION_NED': 1.0, 'ATTITUDE': 15.0,
             'GLOBAL_POSITION_INT': 5.0, 'SYS_STATUS': 1.0, 'EXTENDED_SYS_STATE': 1.0,
             'HOME_POSITION': 0.5, 'BATTERY_STATUS': 0.5, 'TIMESYNC': 0.0}
MAV_STATE_CRITICAL = 5
MAV_MODE_FLAG_AUTO_ENABLED = 4
MAV_MODE_FLAG_GUIDED_ENABLED = 8
MAV_MODE_FLAG_STABILIZE_ENABLED = 16


class TelemetryStreams:
    """The telemetry of one vehicle (a sim.commander.Commander) sent on its MAVLink link."""

    def __init__(self, vehicle, link, rates=None):
        self.vehicle = vehicle
        self.link = link
        self.default_rates = dict(rates or TELEMETRY_RATES)
        self.rates = dict(self.default_rates)
        self._next = {name: 0.0 for name in self.rates}
        self.estimate_fault = None   # (kind 'nan' | 'frozen', until sim time), see fail_estimate
        self._last_estimate = {}     # stream -> the last good message's fields (for 'frozen')
        self._frame = None           # EnuFrame at home_geo, built at the first global message

    def fail_estimate(self, kind, t, duration):
        """
        Fail the estimator from sim time t for duration s.

        'nan': position and attitude NaN; 'frozen': their last good message repeated unchanged,
        time_boot_ms included (a stalled estimator).
        """
        if kind not in ('nan', 'frozen'):
            raise ValueError(f"estimate fault: 'nan' or 'frozen', got {kind!r}")
        self.estimate_fault = (kind, t + float(duration))

    def _estimate(self, name, t, fields):
        """Return an estimate message's fields as the (possibly failed) estimator gives them."""
        fault = self.estimate_fault
        if fault is not None and t >= fault[1]:
            fault = self.estimate_fault = None
        if fault is None:
            self._last_estimate[name] = fields
            return fields
        if fault[0] == 'frozen' and name in self._last_estimate:
            return self._last_estimate[name]
        return (fields[0],) + (math.nan,) * (len(fields) - 1)

    @staticmethod
    def stream_name(msgid):
        """Return the name of the stream the sim sends for a MAVLink message id, or None."""
        cls = mavlink2.mavlink_map.get(int(msgid))
        name = cls.msgname if cls is not None else None
        return name if name in TELEMETRY_RATES else None

    def set_interval(self, msgid, interval_us, t):
        """
        SET_MESSAGE_INTERVAL (mavlink_receiver.cpp set_message_interval): False if unknown.

        interval_us -1 stops the stream, 0 restores its default rate, > 0 sets it.
        """
        name = self.stream_name(msgid)
        if name is None or not math.isfinite(interval_us):
            return False
        if interval_us < 0:
            self.rates[name] = 0.0
        elif interval_us == 0:
            self.rates[name] = self.default_rates[name]
        else:
            self.rates[name] = 1e6 / interval_us
        self._next[name] = t
        return True

    def interval_us(self, msgid):
        """Return MESSAGE_INTERVAL's interval_us of a stream: -1 off, 0 unknown."""
        name = self.stream_name(msgid)
        if name is None:
            return 0
        rate = self.rates[name]
        return int(round(1e6 / rate)) if rate > 0 else -1

    def request(self, msgid, t):
        """MAV_CMD_REQUEST_MESSAGE of a stream message: send it now; False if unknown."""
        name = self.stream_name(msgid)
        if name is None:
            return False
        self.link.send(getattr(self, '_msg_' + name.lower())(t))
        return True

    def send_due(self, t):
        """Send every stream that is due at sim time t."""
        for name, rate in self.rates.items():
            if rate > 0 and t + 1e-9 >= self._next[name]:
                self._next[name] = max(self._next[name] + 1.0 / rate, t)
                self.link.send(getattr(self, '_msg_' + name.lower())(t))

    def _reported(self):
        dyn = self.vehicle.dyn
        p = dyn.p + self.vehicle.gps.value
        return px4.enu_to_ned(p), px4.enu_to_ned(dyn.velocity)

    def _msg_heartbeat(self, t):
        veh = self.vehicle
        main, sub = px4.split_custom_mode(veh.mode)
        base = px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MAV_MODE_FLAG_STABILIZE_ENABLED
        if main in (px4.MAIN_POSCTL, px4.MAIN_AUTO, px4.MAIN_OFFBOARD):
            base |= MAV_MODE_FLAG_GUIDED_ENABLED
        if main == px4.MAIN_AUTO:
            base |= MAV_MODE_FLAG_AUTO_ENABLED
        if veh.armed:
            base |= px4.MAV_MODE_FLAG_SAFETY_ARMED
        state = px4.MAV_STATE_ACTIVE if veh.armed else px4.MAV_STATE_STANDBY
        if veh.failsafe_active and veh.armed:
            state = MAV_STATE_CRITICAL
        return self.link.mav.heartbeat_encode(px4.MAV_TYPE_QUADROTOR, px4.MAV_AUTOPILOT_PX4,
                                              base, veh.mode, state, 3)

    def _msg_local_position_ned(self, t):
        pos, vel = self._reported()
        fields = (int(t * 1000),) + tuple(map(float, pos)) + tuple(map(float, vel))
        return self.link.mav.local_position_ned_encode(
            *self._estimate('LOCAL_POSITION_NED', t, fields))

    def _msg_attitude(self, t):
        dyn = self.vehicle.dyn
        fields = (int(t * 1000), 0.0, 0.0, float(px4.yaw_enu_to_ned(dyn.theta)), 0.0, 0.0,
                  float(-dyn.omega))
        return self.link.mav.attitude_encode(*self._estimate('ATTITUDE', t, fields))

    def _global(self, ned):
        """WGS84 (lat, lon deg, ellipsoidal height m) of a local NED position (see above)."""
        if self._frame is None or self._frame.origin != GeoOrigin(*self.vehicle.home_geo):
            self._frame = EnuFrame(GeoOrigin(*self.vehicle.home_geo))
        return (float(v) for v in self._frame.to_geodetic(px4.ned_to_enu(ned)))

    def _msg_global_position_int(self, t):
        veh = self.vehicle
        pos, vel = self._reported()
        lat, lon, alt = self._global(pos)
        rel = -pos[2] + veh.home_local[2]
        hdg = int(round(math.degrees(px4.yaw_enu_to_ned(veh.dyn.theta)) * 100)) % 36000
        return self.link.mav.global_position_int_encode(
            int(t * 1000), int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
            int(round(rel * 1000)), *[int(round(v * 100)) for v in vel], hdg)

    def _msg_sys_status(self, t):
        s = px4.SENSORS_NOMINAL
        bat = self.vehicle.battery
        return self.link.mav.sys_status_encode(
            s, s, s, 100, int(bat.voltage * 1000), int(bat.current * 100),
            int(bat.remaining * 100), 0, 0, 0, 0, 0, 0, 0, 0, 0)

    def _msg_extended_sys_state(self, t):
        return self.link.mav.extended_sys_state_encode(0, self.vehicle.landed_state)

    def _msg_home_position(self, t):
        veh = self.vehicle
        h = px4.enu_to_ned(veh.home_local)
        lat, lon, alt = self._global(h)
        return self.link.mav.home_position_encode(
            int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
            *map(float, h), [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(t * 1e6))

    def _msg_battery_status(self, t):
        bat = self.vehicle.battery
        cell = int(bat.voltage / bat.cells * 1000)
        return self.link.mav.battery_status_encode(
            0, 1, 3, 2500, [cell] * bat.cells + [65535] * (10 - bat.cells),
            int(bat.current * 100), int(bat.consumed_ah * 1000), int(bat.consumed_j / 100),
            int(bat.remaining * 100), 0, 1, [0, 0, 0, 0], 0, 0)

    def _msg_timesync(self, t):
        return self.link.mav.timesync_encode(0, int(t * 1e9))
