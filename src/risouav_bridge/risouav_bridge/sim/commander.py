"""
The simulated vehicle's autopilot rules: PX4's commander and navigator (no rclpy).

On the wire it behaves as PX4 does to an offboard client (PX4-Autopilot
src/modules/commander, the offboard checks in HealthAndArmingChecks/checks/offboardCheck.cpp,
and src/modules/navigator): COMMAND_ACK for every COMMAND_LONG addressed to it with PX4's
results, OFFBOARD only after >1 s of setpoints (stricter than PX4's offboardCheck.cpp, which
asks for a recent setpoint only), offboard loss after COM_OF_LOSS_T, and the landed state and
auto-disarm of the land detector.
"""

import math

import numpy as np
from risouav_planner.energy import propulsion_power

from risouav_bridge.mavlink import px4
from risouav_bridge.sim.airframe import Battery, Dynamics, GaussMarkov, PositionController, Target
from risouav_bridge.sim.config import SimConfig

# PX4 parameters the sim reproduces (names as in PX4).
MPC_TKO_SPEED = 1.5      # m/s, climb speed in AUTO.TAKEOFF
MPC_LAND_SPEED = 0.7     # m/s, final descent speed
MPC_LAND_ALT1 = 10.0     # m, above it descents run at MPC_Z_VEL_MAX_DN
MPC_Z_VEL_MAX_DN = 1.5   # m/s
COM_DISARM_LAND = 2.0    # s on the ground after landing before auto-disarm
COM_DISARM_PRFLT = 10.0  # s armed on the ground without taking off before auto-disarm
OFFBOARD_MIN_STREAM = 1.0  # s of setpoints before OFFBOARD is accepted
OFFBOARD_MIN_RATE_GAP = 0.5  # s: a larger gap (slower than 2 Hz) restarts the stream


class Commander:
    """
    PX4's commander and navigator as an offboard client meets them, over the airframe.

    Commands (COMMAND_LONG) are checked and answered with PX4's results, setpoints
    (SET_POSITION_TARGET_LOCAL_NED) are accepted with PX4's type masks and frames, modes run
    their targets (offboard, hold, take-off, land, RTL) with PX4's failsafe on offboard loss,
    and the landed state and auto-disarm follow PX4's land detector. Feed received messages
    to `handle(msg, t)` and advance with `step(t)` at the physics rate (sim time, s).
    """

    def __init__(self, link, config=None, power_fn=None, log=print):
        cfg = config or SimConfig()
        self.config = cfg
        self.link = link
        self.log = log
        self.system_id = cfg.system_id
        self.limits = cfg.limits
        self.dyn = Dynamics(self.limits, cfg.start, cfg.start_yaw)
        self.ctrl = PositionController()
        self.home_geo = tuple(float(h) for h in cfg.home)
        self.home_local = self.dyn.p.copy()
        self.loss_timeout = float(cfg.loss_timeout)
        self.failsafe = cfg.failsafe
        self.rng = np.random.default_rng(cfg.seed)
        self.wind_mean = np.asarray(cfg.wind, dtype=float)
        self.gust = GaussMarkov(self.rng, cfg.gust, 5.0)
        self.gps = GaussMarkov(self.rng, [cfg.gps_noise, cfg.gps_noise, 1.5 * cfg.gps_noise],
                               2.0)
        self.dt = 1.0 / cfg.rate
        self.takeoff_altitude = float(cfg.takeoff_altitude)
        self.rtl_altitude = float(cfg.rtl_altitude)
        self.battery = Battery(cfg.battery_wh, power_fn or propulsion_power)
        self.mode = px4.AUTO_LOITER
        self.armed = False
        self.landed_state = px4.MAV_LANDED_STATE_ON_GROUND
        self.hold_target = Target(self.dyn.p.copy(), yaw=self.dyn.theta)
        self.offboard_target = None
        self.stream_start = None
        self.last_setpoint = None
        self.takeoff_z = None
        self.rtl_phase = None
        self._rtl_z = None
        self.land_xy = self.dyn.p[:2].copy()
        self.land_yaw = self.dyn.theta
        self.armed_at = None
        self.landed_since = None
        self.has_flown = False
        self.failsafe_active = False
        self.t = 0.0
        self.counters = {'setpoints': 0, 'setpoints_rejected': 0, 'commands': 0,
                         'commands_ignored': 0, 'gcs_heartbeats': 0}

    def _statustext(self, text, severity=6):
        self.link.send(self.link.mav.statustext_encode(severity, text.encode()[:50], 0, 0))
        self.log(f'[{self.t:8.2f}] {text}')

    def _set_mode(self, word, reason=''):
        if word == self.mode:
            return
        self.mode = word
        self.ctrl.reset()
        if reason != 'failsafe':
            self.failsafe_active = False
        if word == px4.AUTO_LOITER:
            self.hold_target = Target(self.dyn.p.copy(), yaw=self.dyn.theta)
        elif word == px4.AUTO_TAKEOFF:
            base = max(self.dyn.p[2], self.dyn.ground_z)
            if self.takeoff_z is None or self.takeoff_z <= base:
                self.takeoff_z = self.dyn.ground_z + self.takeoff_altitude
            self.hold_target = Target(np.array([self.dyn.p[0], self.dyn.p[1], self.takeoff_z]),
                                      yaw=self.dyn.theta, climb_limit=(MPC_Z_VEL_MAX_DN,
                                                                       MPC_TKO_SPEED))
        elif word == px4.AUTO_RTL:
            self.rtl_phase = 'climb'
        elif word == px4.AUTO_LAND:
            self.land_xy = self.dyn.p[:2].copy()
            self.land_yaw = self.dyn.theta
        self._statustext(f'{px4.mode_name(word)}{": " + reason if reason else ""}')

    def _stream_ok(self, t):
        return (self.last_setpoint is not None and self.stream_start is not None
                and t - self.last_setpoint <= OFFBOARD_MIN_RATE_GAP
                and t - self.stream_start > OFFBOARD_MIN_STREAM)

    def _arm_check(self, t):
        if self.mode == px4.OFFBOARD and not self._stream_ok(t):
            return 'Arming denied: offboard signal lost'
        if self.mode in (px4.AUTO_LAND, px4.AUTO_RTL, px4.AUTO_MISSION):
            return f'Arming denied: not possible in {px4.mode_name(self.mode)}'
        if self.battery.remaining < 0.1:
            return 'Arming denied: battery critically low'
        return None

    def _mode_check(self, word, t):
        """None if the mode can be entered now, else the reason PX4 would give."""
        main, sub = px4.split_custom_mode(word)
        if main in (px4.MAIN_MANUAL, px4.MAIN_ALTCTL, px4.MAIN_POSCTL, px4.MAIN_ACRO,
                    px4.MAIN_STABILIZED):
            return 'Switching to mode rejected: no manual control input'
        if word == px4.OFFBOARD and not self._stream_ok(t):
            return 'Switching to Offboard is currently not available'
        if word == px4.AUTO_MISSION:
            return 'Switching to Mission is currently not available: no mission'
        return None

    def _ack(self, msg, result):
        self.link.send(self.link.mav.command_ack_encode(
            msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))

    def _command(self, msg, t):
        if msg.target_system not in (0, self.system_id) or msg.target_component not in (0, 1):
            self.counters['commands_ignored'] += 1
            return
        self.counters['commands'] += 1
        cmd = msg.command
        result = px4.MAV_RESULT_UNSUPPORTED
        if cmd == px4.MAV_CMD_COMPONENT_ARM_DISARM:
            result = self._arm_disarm(msg, t)
        elif cmd == px4.MAV_CMD_DO_SET_MODE:
            result = self._do_set_mode(msg, t)
        elif cmd in (px4.MAV_CMD_NAV_TAKEOFF, px4.MAV_CMD_NAV_LAND,
                     px4.MAV_CMD_NAV_RETURN_TO_LAUNCH):
            word = {px4.MAV_CMD_NAV_TAKEOFF: px4.AUTO_TAKEOFF, px4.MAV_CMD_NAV_LAND: px4.AUTO_LAND,
                    px4.MAV_CMD_NAV_RETURN_TO_LAUNCH: px4.AUTO_RTL}[cmd]
            if cmd == px4.MAV_CMD_NAV_TAKEOFF:
                alt = msg.param7
                self.takeoff_z = (alt - self.home_geo[2] + self.home_local[2]
                                  if math.isfinite(alt) else None)
            reason = self._mode_check(word, t)
            if reason:
                self._statustext(reason, 2)
                result = px4.MAV_RESULT_TEMPORARILY_REJECTED
            else:
                self._set_mode(word, 'commanded')
                result = px4.MAV_RESULT_ACCEPTED
        elif cmd == px4.MAV_CMD_DO_FLIGHTTERMINATION:
            result = px4.MAV_RESULT_DENIED
            if msg.param1 > 0.5 and self.armed:
                self._disarm('flight termination')
                result = px4.MAV_RESULT_ACCEPTED
        self._ack(msg, result)

    def _arm_disarm(self, msg, t):
        action = round(msg.param1) if math.isfinite(msg.param1) else -1
        if action not in (0, 1):
            self._statustext(f'Unsupported ARM_DISARM param: {msg.param1:.3f}', 3)
            return px4.MAV_RESULT_UNSUPPORTED
        forced = math.isfinite(msg.param2) and round(msg.param2) == px4.ARM_FORCE_MAGIC
        if action == 1:
            if self.armed:
                return px4.MAV_RESULT_ACCEPTED
            reason = self._arm_check(t)  # PX4 runs the checks for external commands, forced
            if reason:
                self._statustext(reason, 2)
                return px4.MAV_RESULT_TEMPORARILY_REJECTED
            self.armed = True
            self.armed_at = t
            self.has_flown = False
            self.home_local = self.dyn.p.copy()
            self._statustext('Armed by external command')
            return px4.MAV_RESULT_ACCEPTED
        if not self.armed:
            return px4.MAV_RESULT_ACCEPTED
        if not forced and self.landed_state != px4.MAV_LANDED_STATE_ON_GROUND:
            self._statustext('Disarming denied: not landed', 2)
            return px4.MAV_RESULT_TEMPORARILY_REJECTED
        self._disarm('external command')
        return px4.MAV_RESULT_ACCEPTED

    def _disarm(self, reason):
        self.armed = False
        self.armed_at = None
        self._statustext(f'Disarmed by {reason}')

    def _do_set_mode(self, msg, t):
        flags = int(msg.param1) if math.isfinite(msg.param1) else 0
        if not flags & px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return px4.MAV_RESULT_ACCEPTED  # base-mode-only requests: nothing this sim does
        main = int(msg.param2) & 0xFF if math.isfinite(msg.param2) else 0
        sub = int(msg.param3) & 0xFF if math.isfinite(msg.param3) else 0
        if main == px4.MAIN_AUTO:
            if sub == 0:
                sub = px4.SUB_MISSION
            if sub not in (px4.SUB_TAKEOFF, px4.SUB_LOITER, px4.SUB_MISSION, px4.SUB_RTL,
                           px4.SUB_LAND):
                self._statustext('Unsupported auto mode', 3)
                return px4.MAV_RESULT_TEMPORARILY_REJECTED
        elif main not in px4.MAIN_NAMES:
            return px4.MAV_RESULT_ACCEPTED  # PX4: unknown main mode is a silent no-op
        else:
            sub = 0
        word = px4.custom_mode(main, sub)
        reason = self._mode_check(word, t)
        if reason:
            self._statustext(reason, 2)
            return px4.MAV_RESULT_TEMPORARILY_REJECTED
        self._set_mode(word, 'commanded')
        return px4.MAV_RESULT_ACCEPTED

    def _setpoint(self, msg, t):
        if msg.target_system not in (0, self.system_id):
            return
        fields = px4.decode_type_mask(msg.type_mask)
        frame = msg.coordinate_frame
        if fields is None or frame not in (px4.MAV_FRAME_LOCAL_NED, px4.MAV_FRAME_BODY_NED):
            self.counters['setpoints_rejected'] += 1
            return
        values = [msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz]
        used = (fields['position'] and values[:3]) or []
        used += (fields['velocity'] and values[3:]) or []
        if not all(math.isfinite(v) for v in used):
            self.counters['setpoints_rejected'] += 1
            return
        pos = vel = yaw = rate = None
        if frame == px4.MAV_FRAME_LOCAL_NED:
            if fields['position']:
                pos = px4.ned_to_enu([msg.x, msg.y, msg.z])
            if fields['velocity']:
                vel = px4.ned_to_enu([msg.vx, msg.vy, msg.vz])
        else:  # BODY_NED: forward, right, down relative to the vehicle's pose
            c, s = math.cos(self.dyn.theta), math.sin(self.dyn.theta)

            def body(fwd, right, down):
                return np.array([fwd * c + right * s, fwd * s - right * c, -down])
            if fields['position']:
                pos = self.dyn.p + body(msg.x, msg.y, msg.z)
            if fields['velocity']:
                vel = body(msg.vx, msg.vy, msg.vz)
        if fields['yaw'] and math.isfinite(msg.yaw):
            yaw = px4.yaw_ned_to_enu(msg.yaw)
        if fields['yaw_rate'] and math.isfinite(msg.yaw_rate):
            rate = -float(msg.yaw_rate)
        if self.last_setpoint is None or t - self.last_setpoint > OFFBOARD_MIN_RATE_GAP:
            self.stream_start = t
        self.last_setpoint = t
        self.offboard_target = Target(pos, vel, yaw, rate)
        self.counters['setpoints'] += 1

    def _timesync(self, msg, t):
        if msg.tc1 == 0:  # a request: answer with our time
            self.link.send(self.link.mav.timesync_encode(int(t * 1e9), msg.ts1))

    def handle(self, msg, t):
        """React to one received (valid) MAVLink message at sim time t."""
        mtype = msg.get_type()
        if mtype == 'COMMAND_LONG':
            self._command(msg, t)
        elif mtype == 'SET_POSITION_TARGET_LOCAL_NED':
            self._setpoint(msg, t)
        elif mtype == 'TIMESYNC':
            self._timesync(msg, t)
        elif mtype == 'HEARTBEAT':
            self.counters['gcs_heartbeats'] += 1
        elif mtype == 'COMMAND_INT':
            self.link.send(self.link.mav.command_ack_encode(
                msg.command, px4.MAV_RESULT_UNSUPPORTED, 0, 0, msg.get_srcSystem(),
                msg.get_srcComponent()))

    # ---- navigator + physics -------------------------------------------------------------

    def _active_target(self, t):
        if self.mode == px4.OFFBOARD:
            if self.last_setpoint is None or t - self.last_setpoint > self.loss_timeout:
                self.failsafe_active = True
                word = px4.AUTO_LAND if self.failsafe == 'land' else px4.AUTO_LOITER
                self._statustext('Failsafe: offboard signal lost, activating '
                                 + ('Land' if self.failsafe == 'land' else 'Hold'), 4)
                self._set_mode(word, 'failsafe')
            else:
                return self.offboard_target
        if self.mode in (px4.AUTO_LOITER, px4.AUTO_TAKEOFF):
            if self.mode == px4.AUTO_TAKEOFF and self.armed and \
                    abs(self.dyn.p[2] - self.hold_target.position[2]) < 0.3:
                self._set_mode(px4.AUTO_LOITER, 'takeoff complete')
            return self.hold_target
        if self.mode == px4.AUTO_LAND:
            return self._land_target()
        if self.mode == px4.AUTO_RTL:
            return self._rtl_target()
        return self.hold_target

    def _land_target(self):
        height = self.dyn.p[2] - self.dyn.ground_z
        down = MPC_Z_VEL_MAX_DN if height > MPC_LAND_ALT1 else MPC_LAND_SPEED
        x, y = self.land_xy
        return Target(np.array([x, y, self.dyn.ground_z - 1.0]), yaw=self.land_yaw,
                      climb_limit=(down, 0.0))

    def _rtl_target(self):
        home = self.home_local
        z_rtl = max(self.dyn.ground_z + self.rtl_altitude, self.dyn.p[2])
        if self.rtl_phase == 'climb':
            self._rtl_z = z_rtl
            self.rtl_phase = 'climbing'
        if self.rtl_phase == 'climbing':
            if abs(self.dyn.p[2] - self._rtl_z) < 0.3:
                self.rtl_phase = 'return'
            return Target(np.array([self.dyn.p[0], self.dyn.p[1], self._rtl_z]))
        if self.rtl_phase == 'return':
            if np.hypot(*(self.dyn.p[:2] - home[:2])) < 0.5:
                self.rtl_phase = 'land'
                self.land_xy = home[:2].copy()
                self.land_yaw = self.dyn.theta
            return Target(np.array([home[0], home[1], self._rtl_z]))
        return self._land_target()

    def _update_landed(self, t, u_cmd):
        dyn = self.dyn
        if dyn.on_ground and u_cmd <= 0.05:
            if self.landed_state != px4.MAV_LANDED_STATE_ON_GROUND:
                self.landed_state = px4.MAV_LANDED_STATE_ON_GROUND
                self.landed_since = t
                if self.has_flown:
                    self._statustext('Landing detected')
        elif not dyn.on_ground:
            self.has_flown = True
            if self.mode == px4.AUTO_TAKEOFF or (dyn.u > 0.2 and dyn.p[2] - dyn.ground_z < 1.0):
                self.landed_state = px4.MAV_LANDED_STATE_TAKEOFF
            elif self.mode == px4.AUTO_LAND or (self.mode == px4.AUTO_RTL
                                                and self.rtl_phase == 'land'):
                self.landed_state = px4.MAV_LANDED_STATE_LANDING
            else:
                self.landed_state = px4.MAV_LANDED_STATE_IN_AIR
        if self.armed and self.landed_state == px4.MAV_LANDED_STATE_ON_GROUND:
            if self.has_flown and t - self.landed_since > COM_DISARM_LAND:
                self._disarm('auto disarm on land')
            elif not self.has_flown and t - self.armed_at > COM_DISARM_PRFLT:
                self._disarm('auto preflight disarming')

    def step(self, t):
        """Advance physics and logic by one step ending at sim time t."""
        dt = self.dt
        self.t = t
        target = self._active_target(t)
        if self.armed and target is not None:
            v_cmd, u_cmd, w_cmd = self.ctrl.command(self.dyn, target, dt)
            if self.dyn.on_ground:
                v_cmd = 0.0
                if u_cmd < 0.2:
                    u_cmd = min(u_cmd, 0.0)
        else:
            v_cmd = u_cmd = w_cmd = 0.0
        wind = self.wind_mean + self.gust.step(dt)
        self.dyn.step(dt, v_cmd, u_cmd, w_cmd, wind if self.armed else None,
                      free_fall=not self.armed and not self.dyn.on_ground)
        self.gps.step(dt)
        self.battery.step(dt, self.dyn.v, self.dyn.u, self.armed, not self.dyn.on_ground)
        self._update_landed(t, u_cmd)
