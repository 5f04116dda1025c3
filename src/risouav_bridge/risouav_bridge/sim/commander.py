"""
The simulated vehicle's autopilot rules: PX4's commander and navigator (no rclpy).

On the wire it behaves as PX4 does to an offboard client (PX4-Autopilot
src/modules/commander, src/modules/navigator, src/modules/land_detector): COMMAND_ACK for every
COMMAND_LONG/COMMAND_INT addressed to it with PX4's results, OFFBOARD available while the last
setpoint is younger than COM_OF_LOSS_T and names a control type (offboardCheck.cpp), the
offboard-loss failsafe of COM_OBL_RC_ACT (failsafe/failsafe.cpp), and the landed state and
auto-disarm of the land detector. Each rule cites its PX4 source file in a comment; the
table is docs/PX4_RULES.md. Parameters (sim.params) are PX4's and take effect when set.
"""

import math

import numpy as np
from risouav_planner.energy import propulsion_power

from risouav_bridge.mavlink import px4
from risouav_bridge.sim import params as P
from risouav_bridge.sim.airframe import (
    Battery, Dynamics, GaussMarkov, MulticopterController, MulticopterDynamics,
    MulticopterLimits, PositionController, Target)
from risouav_bridge.sim.config import SimConfig, sim_limits
from risouav_bridge.sim.services import MissionProtocol

MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520
STREAM_COMMANDS = (510, 511, 512, MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES)  # see SimVehicle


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
        self.links = [link]      # every link: STATUSTEXT goes to all, answers to the asker
        self._rx_link = link
        self.log = log
        self.system_id = cfg.system_id
        self.params = P.Params(P.defaults(cfg), on_change=self._param_changed)
        self.param_protocol = P.ParamProtocol(self.params, self.system_id, log=self._log)
        self.mission_protocol = MissionProtocol(self.system_id, log=self._statustext)
        self.limits = cfg.limits
        if cfg.airframe == 'multicopter':
            self.dyn = MulticopterDynamics(self._mc_limits(), cfg.start, cfg.start_yaw)
            self.ctrl = MulticopterController()
        else:
            self.dyn = Dynamics(self.limits, cfg.start, cfg.start_yaw)
            self.ctrl = PositionController()
        self.home_geo = tuple(float(h) for h in cfg.home)
        self.home_local = self.dyn.p.copy()
        self.rng = np.random.default_rng(cfg.seed)
        self.wind_mean = np.asarray(cfg.wind, dtype=float)
        self.gust = GaussMarkov(self.rng, cfg.gust, 5.0)
        self.gps = GaussMarkov(self.rng, [cfg.gps_noise, cfg.gps_noise, 1.5 * cfg.gps_noise],
                               2.0)
        self.dt = 1.0 / cfg.rate
        self.battery = Battery(cfg.battery_wh, power_fn or propulsion_power)
        self.mode = px4.AUTO_LOITER
        self.armed = False
        self.landed_state = px4.MAV_LANDED_STATE_ON_GROUND
        self.hold_target = Target(self.dyn.p.copy(), yaw=self.dyn.theta)
        self.offboard_target = None
        self.last_setpoint = None
        self.setpoint_controls = None   # (position, velocity) the last setpoint named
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
        self.companion_answered = None  # sim time of the newest TIMESYNC request answered
        self.counters = {'setpoints': 0, 'setpoints_rejected': 0, 'commands': 0,
                         'commands_ignored': 0, 'gcs_heartbeats': 0}

    # PX4 parameters as the sim reads them (set through PARAM_SET, take effect at once).
    @property
    def loss_timeout(self):
        """COM_OF_LOSS_T, s."""
        return self.params['COM_OF_LOSS_T']

    @property
    def takeoff_altitude(self):
        """MIS_TAKEOFF_ALT, m."""
        return self.params['MIS_TAKEOFF_ALT']

    @property
    def rtl_altitude(self):
        """RTL_RETURN_ALT, m."""
        return self.params['RTL_RETURN_ALT']

    def _mc_limits(self):
        q = self.params
        return MulticopterLimits(
            q['MPC_XY_VEL_MAX'], q['MPC_Z_VEL_MAX_UP'], q['MPC_Z_VEL_MAX_DN'],
            q['MPC_ACC_HOR_MAX'], q['MPC_ACC_UP_MAX'], q['MPC_ACC_DOWN_MAX'], q['MPC_JERK_MAX'],
            math.radians(q['MPC_YAWRAUTO_MAX']), self.config.limits.w_dot_max)

    def _param_changed(self, name):
        """Apply a PARAM_SET that took effect: the airframe flies the new limits from now on."""
        q = self.params
        lim = self.config.limits
        self.limits = sim_limits(q['MPC_XY_VEL_MAX'], q['MPC_Z_VEL_MAX_UP'],
                                 math.radians(q['MPC_YAWRAUTO_MAX']), q['MPC_ACC_HOR_MAX'],
                                 q['MPC_ACC_UP_MAX'], lim.w_dot_max)
        self.dyn.limits = self._mc_limits() if isinstance(self.dyn, MulticopterDynamics) \
            else self.limits
        self._log(f'param {name} = {q[name]:g}')

    def _log(self, text):
        self.log(f'[{self.t:8.2f}] {text}')

    def _send_all(self, msg):
        for link in self.links:
            link.send(msg)

    def _statustext(self, text, severity=6):
        self._send_all(self.link.mav.statustext_encode(severity, text.encode()[:50], 0, 0))
        self._log(text)

    def _set_mode(self, word, reason=''):
        if reason != 'failsafe':  # a mode chosen by the user ends the failsafe's claim
            self.failsafe_active = False
        if word == self.mode:
            return
        self.mode = word
        self.ctrl.reset()
        if word == px4.AUTO_LOITER:
            self.hold_target = Target(self.dyn.p.copy(), yaw=self.dyn.theta)
        elif word == px4.AUTO_TAKEOFF:
            base = max(self.dyn.p[2], self.dyn.ground_z)
            if self.takeoff_z is None or self.takeoff_z <= base:
                self.takeoff_z = self.dyn.ground_z + self.takeoff_altitude
            # navigator/takeoff.cpp: climb at MPC_TKO_SPEED to MIS_TAKEOFF_ALT (or param7)
            self.hold_target = Target(np.array([self.dyn.p[0], self.dyn.p[1], self.takeoff_z]),
                                      yaw=self.dyn.theta,
                                      climb_limit=(self.params['MPC_Z_VEL_MAX_DN'],
                                                   self.params['MPC_TKO_SPEED']))
        elif word == px4.AUTO_RTL:
            self.rtl_phase = 'climb'
        elif word == px4.AUTO_LAND:
            self.land_xy = self.dyn.p[:2].copy()
            self.land_yaw = self.dyn.theta
        self._statustext(f'{px4.mode_name(word)}{": " + reason if reason else ""}')

    def local_position_valid(self, t):
        """Tell whether the estimator's local position is valid (SimVehicle: no NaN fault)."""
        return True

    def _offboard_available(self, t):
        """
        PX4's offboard check (commander HealthAndArmingChecks/checks/offboardCheck.cpp).

        Available while the last offboard setpoint is younger than COM_OF_LOSS_T and names a
        control type (position or velocity here), and the local position (velocity) estimate
        that control needs is valid. No minimum stream duration: one setpoint is enough.
        """
        if self.last_setpoint is None or not t < self.last_setpoint + self.loss_timeout:
            return False
        position, velocity = self.setpoint_controls
        # no control type named, or local_position_invalid / local_velocity_invalid
        return (position or velocity) and self.local_position_valid(t)

    def _arm_check(self, t):
        """PX4's arming checks the sim can fail (commander HealthAndArmingChecks)."""
        # the mode's requirements must be met (HealthAndArmingChecks/checks/modeCheck.cpp)
        if self.mode == px4.OFFBOARD and not self._offboard_available(t):
            return 'Arming denied: offboard signal lost'
        if self.mode in (px4.AUTO_LAND, px4.AUTO_RTL, px4.AUTO_MISSION):
            return f'Arming denied: not possible in {px4.mode_name(self.mode)}'
        if self.battery.remaining < 0.1:  # checks/batteryCheck.cpp (critical level)
            return 'Arming denied: battery critically low'
        return None

    def _mode_check(self, word, t):
        """None if the mode can be entered now, else the reason PX4 would give."""
        # commander/Commander.cpp handle_command DO_SET_MODE -> UserModeIntention::change,
        # which refuses a mode whose requirements (ModeUtil/mode_requirements.cpp) fail:
        main, sub = px4.split_custom_mode(word)
        if main in (px4.MAIN_MANUAL, px4.MAIN_ALTCTL, px4.MAIN_POSCTL, px4.MAIN_ACRO,
                    px4.MAIN_STABILIZED):  # manual modes need manual control (no RC here)
            return 'Switching to mode rejected: no manual control input'
        if word == px4.OFFBOARD and not self._offboard_available(t):
            return 'Switching to Offboard is currently not available'
        if word == px4.AUTO_MISSION:  # mode_req_mission: the sim stores no mission
            return 'Switching to Mission is currently not available: no mission'
        return None

    def _ack(self, msg, result):
        self._rx_link.send(self.link.mav.command_ack_encode(
            msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))

    def stream_command(self, msg, t):
        """Answer a stream/message request command (SimVehicle has the streams); a result."""
        return px4.MAV_RESULT_UNSUPPORTED

    def _command(self, msg, t):
        # mavlink_receiver.cpp: commands for another system/component are not ours; every
        # command for us gets a COMMAND_ACK (unknown ones: UNSUPPORTED, commander.cpp)
        if msg.target_system not in (0, self.system_id) or msg.target_component not in (0, 1):
            self.counters['commands_ignored'] += 1
            return
        self.counters['commands'] += 1
        cmd = msg.command
        result = px4.MAV_RESULT_UNSUPPORTED
        if cmd in STREAM_COMMANDS:
            result = self.stream_command(msg, t)
        elif cmd == px4.MAV_CMD_COMPONENT_ARM_DISARM:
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
        elif cmd == px4.MAV_CMD_DO_FLIGHTTERMINATION:  # commander.cpp: param1 > 0.5 terminates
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
            # Commander.cpp arm(): the checks run for external commands, forced or not
            reason = self._arm_check(t)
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
        # Commander.cpp disarm(): only landed, unless forced (21196)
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
        # mavlink_receiver.cpp handle_message_set_position_target_local_ned: LOCAL_NED and
        # BODY_NED frames, the type mask names what offboard_control_mode controls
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
        self.last_setpoint = t
        self.setpoint_controls = (pos is not None, vel is not None)
        self.offboard_target = Target(pos, vel, yaw, rate)
        self.counters['setpoints'] += 1

    def _timesync(self, msg, t):
        if msg.tc1 == 0:  # a request: answer with our time
            self.link.send(self.link.mav.timesync_encode(int(t * 1e9), msg.ts1))
        elif self._rx_link is self.link and msg.ts1 > 0:
            # the companion's answer to our request of sim time ts1 (ns): the newest answered
            self.companion_answered = max(self.companion_answered or 0.0, msg.ts1 * 1e-9)
            self.counters['timesync_replies'] = self.counters.get('timesync_replies', 0) + 1

    def handle(self, msg, t, link=None):
        """React to one received (valid) MAVLink message at sim time t (from link)."""
        self._rx_link = link or self.link
        mtype = msg.get_type()
        if mtype == 'COMMAND_LONG':
            self._command(msg, t)
        elif mtype == 'COMMAND_INT':  # mavlink_receiver.cpp handle_message_command_both
            self._command(_CommandInt(msg), t)
        elif self.param_protocol.handle(msg, self._rx_link):
            pass
        elif self.mission_protocol.handle(msg, self._rx_link):
            pass
        elif mtype == 'SET_POSITION_TARGET_LOCAL_NED':
            self._setpoint(msg, t)
        elif mtype == 'TIMESYNC':
            self._timesync(msg, t)
        elif mtype == 'HEARTBEAT':
            self.counters['gcs_heartbeats'] += 1

    # ---- navigator + physics -------------------------------------------------------------

    def _offboard_loss_action(self):
        """
        Return the mode COM_OBL_RC_ACT falls back to (commander/failsafe/failsafe.cpp).

        fromOffboardLossActParam: 0 Position, 1 Altitude, 2 Stabilized, 3 Return, 4 Land,
        5 Hold, 6 Terminate, 7 Disarm. The manual modes need RC, which the sim has not, so
        getSelectedAction (failsafe/framework.cpp) falls through them to Hold.
        """
        act = self.params['COM_OBL_RC_ACT']
        if act == P.OBL_RETURN:
            return px4.AUTO_RTL, 'Return'
        if act == P.OBL_LAND:
            return px4.AUTO_LAND, 'Land'
        if act in (P.OBL_TERMINATE, P.OBL_DISARM):
            return None, 'Terminate' if act == P.OBL_TERMINATE else 'Disarm'
        return px4.AUTO_LOITER, 'Hold'

    def _active_target(self, t):
        if self.mode == px4.OFFBOARD:
            # offboardCheck.cpp: offboard_control_signal_lost = !offboard_available; the
            # mode fallback (failsafe.cpp checkModeFallback) acts at once, no COM_FAIL_ACT_T
            # delay (it is added with UserTakeoverAllowed::Always, framework.cpp)
            if not self._offboard_available(t):
                self.failsafe_active = True
                word, name = self._offboard_loss_action()
                self._statustext(f'Failsafe: offboard signal lost, activating {name}', 4)
                if word is None:  # terminate / disarm: motors off
                    self._set_mode(px4.AUTO_LOITER, 'failsafe')
                    self._disarm(f'failsafe ({name.lower()})')
                else:
                    self._set_mode(word, 'failsafe')
            else:
                return self.offboard_target
        elif self.failsafe_active and self.config.resume_offboard and self.armed and \
                self._offboard_available(t):
            # the fallback clears with its condition (ClearCondition::WhenConditionClears,
            # framework.cpp) and the user's intended mode, still OFFBOARD, runs again (off by
            # default: SimConfig.resume_offboard)
            self._statustext('Offboard signal regained, back to Offboard', 5)
            self._set_mode(px4.OFFBOARD, 'offboard regained')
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
        # navigator/land.cpp + mc_pos_control: descend at MPC_Z_VEL_MAX_DN above
        # MPC_LAND_ALT1, at MPC_LAND_SPEED below it, over the point where LAND began
        height = self.dyn.p[2] - self.dyn.ground_z
        q = self.params
        down = q['MPC_Z_VEL_MAX_DN'] if height > q['MPC_LAND_ALT1'] else q['MPC_LAND_SPEED']
        x, y = self.land_xy
        return Target(np.array([x, y, self.dyn.ground_z - 1.0]), yaw=self.land_yaw,
                      climb_limit=(down, 0.0))

    def _rtl_target(self):
        # navigator/rtl.cpp (RTL_TYPE 0): climb to RTL_RETURN_ALT (or stay higher), return
        # to home at that altitude, then land there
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
        # land_detector/MulticopterLandDetector.cpp: on the ground, not climbing; auto-disarm
        # after COM_DISARM_LAND landed, or COM_DISARM_PRFLT armed without take-off
        # (commander/Commander.cpp checkForAutoDisarm / auto_disarm_hysteresis)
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
            q = self.params
            if self.has_flown and q['COM_DISARM_LAND'] > 0 and \
                    t - self.landed_since > q['COM_DISARM_LAND']:
                self._disarm('auto disarm on land')
            elif not self.has_flown and q['COM_DISARM_PRFLT'] > 0 and \
                    t - self.armed_at > q['COM_DISARM_PRFLT']:
                self._disarm('auto preflight disarming')

    def step(self, t):
        """Advance physics and logic by one step ending at sim time t."""
        dt = self.dt
        self.t = t
        target = self._active_target(t)
        if self.armed and target is not None:
            v_cmd, u_cmd, w_cmd = self.ctrl.command(self.dyn, target, dt)
            if self.dyn.on_ground:
                v_cmd = v_cmd * 0.0  # no horizontal motion on the ground (scalar or (2,))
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


class _CommandInt:
    """A COMMAND_INT read as the COMMAND_LONG it carries (x, y, z are params 5-7)."""

    def __init__(self, msg):
        self._msg = msg
        self.param5, self.param6, self.param7 = float(msg.x), float(msg.y), float(msg.z)

    def __getattr__(self, name):
        return getattr(self._msg, name)
