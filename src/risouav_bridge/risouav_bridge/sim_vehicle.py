"""
risouav_sim: a simulated PX4-style multicopter behind a MAVLink 2 endpoint (no rclpy).

The airframe follows the paper's model, eq. (1): x' = v cos(theta), y' = v sin(theta),
z' = u, theta' = omega with 0 <= v <= V_max, |u| <= U_max, |omega| <= W_max, and the
acceleration limits of eq. (14) applied to v, u and omega. Horizontal motion is along the
heading (the RIS keeps roll and pitch fixed), so the position controller turns the vehicle
towards where it must go and slows down while its heading is off; a yaw setpoint is only
followed while hovering (when the model has no horizontal speed to give a direction). This
is a departure from a real multicopter, which can fly sideways, and it is on purpose: the
planner's inputs (eq. (13)) assume this model.

On the wire it behaves as PX4 does to an offboard client (REFERENCE.md): HEARTBEAT 1 Hz with
PX4 mode words, COMMAND_ACK for every COMMAND_LONG addressed to it with PX4's results,
OFFBOARD only after >1 s of setpoints, offboard loss after COM_OF_LOSS_T, and the onboard
telemetry set at PX4 SITL rates. Garbage is counted and dropped.
"""

import argparse
import math
import signal
import sys
import time

import numpy as np
from risouav_planner.energy import propulsion_power

from risouav_bridge import px4
from risouav_bridge.mavlink_link import load_signing_key, MavlinkLink

# PX4 parameters the sim reproduces (names as in PX4).
MPC_TKO_SPEED = 1.5      # m/s, climb speed in AUTO.TAKEOFF
MPC_LAND_SPEED = 0.7     # m/s, final descent speed
MPC_LAND_ALT1 = 10.0     # m, above it descents run at MPC_Z_VEL_MAX_DN
MPC_Z_VEL_MAX_DN = 1.5   # m/s
COM_DISARM_LAND = 2.0    # s on the ground after landing before auto-disarm
COM_DISARM_PRFLT = 10.0  # s armed on the ground without taking off before auto-disarm
OFFBOARD_MIN_STREAM = 1.0  # s of setpoints before OFFBOARD is accepted
OFFBOARD_MIN_RATE_GAP = 0.5  # s: a larger gap (slower than 2 Hz) restarts the stream

# PX4 SITL onboard-link stream rates (Hz).
TELEMETRY_RATES = {'HEARTBEAT': 1.0, 'LOCAL_POSITION_NED': 30.0, 'ATTITUDE': 100.0,
                   'GLOBAL_POSITION_INT': 50.0, 'SYS_STATUS': 5.0, 'EXTENDED_SYS_STATE': 5.0,
                   'HOME_POSITION': 0.5, 'BATTERY_STATUS': 0.5, 'TIMESYNC': 10.0}


class Limits:
    """Speed limits of eq. (1) and acceleration limits of eq. (14). m/s, rad/s, m/s^2, rad/s^2."""

    def __init__(self, v_max=8.0, u_max=3.0, w_max=1.5, v_dot_max=3.0, u_dot_max=2.0,
                 w_dot_max=3.0):
        self.v_max = float(v_max)
        self.u_max = float(u_max)
        self.w_max = float(w_max)
        self.v_dot_max = float(v_dot_max)
        self.u_dot_max = float(u_dot_max)
        self.w_dot_max = float(w_dot_max)
        for name, value in vars(self).items():
            if not value > 0:
                raise ValueError(f'limit {name} must be > 0, got {value}')


def _approach(current, target, max_step):
    return current + float(np.clip(target - current, -max_step, max_step))


class Dynamics:
    """
    The state of eq. (1): position p (ENU, m), heading theta (rad), inputs v, u, omega.

    `step` applies commanded inputs through the acceleration limits of eq. (14), clips them
    to the speed limits of eq. (1), and integrates with forward Euler; wind (ENU, m/s) adds
    to the ground velocity. The ground (z = ground_z) cannot be passed downwards.
    """

    def __init__(self, limits, position, yaw=0.0, ground_z=None):
        self.limits = limits
        self.p = np.array(position, dtype=float)
        self.theta = float(px4.wrap_pi(yaw))
        self.v = 0.0
        self.u = 0.0
        self.omega = 0.0
        self.ground_z = float(self.p[2] if ground_z is None else ground_z)

    @property
    def velocity(self):
        """Return the ground speed vector (ENU, m/s) of the model inputs, wind excluded."""
        return np.array([self.v * math.cos(self.theta), self.v * math.sin(self.theta), self.u])

    @property
    def on_ground(self):
        """Tell whether the vehicle rests on the ground (within 2 cm)."""
        return self.p[2] - self.ground_z < 0.02

    def step(self, dt, v_cmd, u_cmd, w_cmd, wind=None, free_fall=False):
        """Advance by dt seconds with commanded (v, u, omega)."""
        lim = self.limits
        if free_fall:  # disarmed in the air: no thrust
            self.v = _approach(self.v, 0.0, lim.v_dot_max * dt)
            self.u = max(self.u - 9.81 * dt, -20.0)
            self.omega = 0.0
        else:
            self.v = _approach(self.v, float(np.clip(v_cmd, 0.0, lim.v_max)), lim.v_dot_max * dt)
            self.u = _approach(self.u, float(np.clip(u_cmd, -lim.u_max, lim.u_max)),
                               lim.u_dot_max * dt)
            self.omega = _approach(self.omega, float(np.clip(w_cmd, -lim.w_max, lim.w_max)),
                                   lim.w_dot_max * dt)
        vel = self.velocity
        if wind is not None and not self.on_ground:
            vel = vel + wind
        self.p = self.p + vel * dt
        self.theta = float(px4.wrap_pi(self.theta + self.omega * dt))
        if self.p[2] <= self.ground_z:
            self.p[2] = self.ground_z
            if self.u < 0.0:
                self.u = 0.0
            if free_fall:
                self.v = 0.0


class Target:
    """An ENU position/velocity/yaw/yaw-rate target; None fields are not controlled."""

    def __init__(self, position=None, velocity=None, yaw=None, yaw_rate=None, climb_limit=None):
        self.position = None if position is None else np.asarray(position, dtype=float)
        self.velocity = None if velocity is None else np.asarray(velocity, dtype=float)
        self.yaw = yaw
        self.yaw_rate = yaw_rate
        self.climb_limit = climb_limit  # (max down speed, max up speed) m/s, or None


class PositionController:
    """
    Cascaded position controller producing the model inputs (v, u, omega) of eq. (1).

    Proportional position loop with a braking-distance profile (sqrt(2 a d)) and a small
    integrator against wind, heading loop with the same profile. It lags the setpoint the way
    a real position controller does: the acceleration limits of eq. (14) are respected.
    """

    def __init__(self, kp_xy=1.5, ki_xy=0.25, kp_z=1.2, kp_yaw=2.0, hover_speed=0.25):
        self.kp_xy = kp_xy
        self.ki_xy = ki_xy
        self.kp_z = kp_z
        self.kp_yaw = kp_yaw
        self.hover_speed = hover_speed
        self._integral = np.zeros(2)
        self._translating = False

    def reset(self):
        """Forget the integrator (on mode changes)."""
        self._integral[:] = 0.0
        self._translating = False

    def command(self, dyn, target, dt):
        """Compute the inputs (v, u, omega) that move dyn towards target."""
        lim = dyn.limits
        vd = np.zeros(2)
        if target.position is not None:
            err = target.position[:2] - dyn.p[:2]
            dist = float(np.hypot(*err))
            if dist > 1e-6:
                speed = min(lim.v_max, self.kp_xy * dist,
                            math.sqrt(2.0 * 0.8 * lim.v_dot_max * dist))
                vd = err / dist * speed
            if dist < 1.0:  # integrate near the target only (no wind-up while catching up)
                self._integral = np.clip(self._integral + err * dt, -4.0, 4.0)
            else:
                self._integral *= max(0.0, 1.0 - dt)
            vd = vd + self.ki_xy * self._integral
        if target.velocity is not None:
            vd = vd + target.velocity[:2]
        speed = float(np.hypot(*vd))
        if speed > 2.0 * self.hover_speed:
            self._translating = True
        elif speed < 0.5 * self.hover_speed:
            self._translating = False
        if self._translating and speed > 1e-6:
            heading = math.atan2(vd[1], vd[0])
            err_h = float(px4.wrap_pi(heading - dyn.theta))
            v_cmd = min(speed, lim.v_max) * max(0.0, math.cos(err_h)) ** 2
            w_cmd = self._heading_rate(err_h, lim)
        else:
            v_cmd = 0.0
            if target.yaw is not None:
                w_cmd = self._heading_rate(float(px4.wrap_pi(target.yaw - dyn.theta)), lim)
            elif target.yaw_rate is not None:
                w_cmd = float(target.yaw_rate)
            else:
                w_cmd = 0.0
        u_cmd = 0.0
        if target.position is not None:
            ez = float(target.position[2] - dyn.p[2])
            u_cmd = math.copysign(min(self.kp_z * abs(ez),
                                      math.sqrt(2.0 * 0.8 * lim.u_dot_max * abs(ez))), ez)
        if target.velocity is not None:
            u_cmd += float(target.velocity[2])
        if target.climb_limit is not None:
            u_cmd = float(np.clip(u_cmd, -target.climb_limit[0], target.climb_limit[1]))
        return v_cmd, u_cmd, w_cmd

    def _heading_rate(self, err, lim):
        mag = min(lim.w_max, self.kp_yaw * abs(err),
                  math.sqrt(2.0 * 0.8 * lim.w_dot_max * abs(err)))
        return math.copysign(mag, err)


class GaussMarkov:
    """First-order Gauss-Markov noise (stationary std sigma, correlation time tau), seeded."""

    def __init__(self, rng, sigma, tau, dim=3):
        self.rng = rng
        self.sigma = np.broadcast_to(np.asarray(sigma, dtype=float), (dim,)).copy()
        self.tau = tau
        self.value = self.sigma * rng.standard_normal(dim) if np.any(self.sigma > 0) else \
            np.zeros(dim)

    def step(self, dt):
        """Advance and return the new value."""
        if not np.any(self.sigma > 0):
            return self.value
        a = math.exp(-dt / self.tau)
        self.value = a * self.value + math.sqrt(1 - a * a) * self.sigma * \
            self.rng.standard_normal(self.value.shape)
        return self.value


class Battery:
    """
    Battery drained by the propulsion power model of the physics core.

    Power in the air is `propulsion_power(v_h, u)` (risouav_planner.energy, Zeng et al. 2019
    rotary-wing model plus climb term); armed on the ground it idles at 10 % of hover power.
    Voltage follows a linear 4S curve from 16.8 V (full) to 14.0 V (empty).
    """

    def __init__(self, capacity_wh, power_fn, cells=4):
        self.capacity_j = float(capacity_wh) * 3600.0
        self.power_fn = power_fn
        self.cells = cells
        self.consumed_j = 0.0
        self.consumed_ah = 0.0
        self.power = 0.0

    @property
    def remaining(self):
        """Return the remaining fraction 0..1."""
        return max(0.0, 1.0 - self.consumed_j / self.capacity_j)

    @property
    def voltage(self):
        """Return the pack potential in V."""
        return self.cells * (3.5 + 0.7 * self.remaining)

    @property
    def current(self):
        """Return the current draw (A)."""
        return self.power / self.voltage

    def step(self, dt, v_h, u, armed, in_air):
        """Integrate the drain over dt seconds."""
        if not armed:
            self.power = 0.0
        elif in_air:
            self.power = float(self.power_fn(v_h, u))
        else:
            self.power = 0.1 * float(self.power_fn(0.0, 0.0))
        self.consumed_j += self.power * dt
        self.consumed_ah += self.current * dt / 3600.0


class SimVehicle:
    """
    The vehicle: dynamics, PX4-like commander/navigator logic and the MAVLink endpoint.

    Drive it with `tick(t)` (sim time, s) at the physics rate and feed received messages
    to `handle(msg, t)`; `run()` does both in real time (times speed_factor).
    """

    def __init__(self, link, limits=None, start=(0.0, 0.0, 0.0), start_yaw=0.0,
                 home=(47.397742, 8.545594, 488.0), loss_timeout=1.0, failsafe='hold',
                 wind=(0.0, 0.0, 0.0), gust=0.0, gps_noise=0.0, seed=0, rate=100.0,
                 speed_factor=1.0, takeoff_altitude=2.5, rtl_altitude=30.0,
                 battery_wh=100.0, power_fn=None, system_id=1, log=print):
        if failsafe not in ('hold', 'land'):
            raise ValueError(f"failsafe must be 'hold' or 'land', got {failsafe!r}")
        if not rate >= 100.0:
            raise ValueError(f'physics rate must be >= 100 Hz, got {rate}')
        if not speed_factor > 0:
            raise ValueError(f'speed factor must be > 0, got {speed_factor}')
        self.link = link
        self.log = log
        self.system_id = system_id
        self.limits = limits or Limits()
        self.dyn = Dynamics(self.limits, start, start_yaw)
        self.ctrl = PositionController()
        self.home_geo = tuple(float(h) for h in home)
        self.home_local = self.dyn.p.copy()
        self.loss_timeout = float(loss_timeout)
        self.failsafe = failsafe
        self.rng = np.random.default_rng(seed)
        self.wind_mean = np.asarray(wind, dtype=float)
        self.gust = GaussMarkov(self.rng, gust, 5.0)
        self.gps = GaussMarkov(self.rng, [gps_noise, gps_noise, 1.5 * gps_noise], 2.0)
        self.dt = 1.0 / rate
        self.speed_factor = float(speed_factor)
        self.takeoff_altitude = float(takeoff_altitude)
        self.rtl_altitude = float(rtl_altitude)
        self.battery = Battery(battery_wh, power_fn or propulsion_power)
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
        self._next = {name: 0.0 for name in TELEMETRY_RATES}

    # ---- commander -----------------------------------------------------------------------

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

    # ---- telemetry -----------------------------------------------------------------------

    def telemetry(self, t):
        """Send every stream that is due at sim time t."""
        for name, rate in TELEMETRY_RATES.items():
            if t + 1e-9 >= self._next[name]:
                self._next[name] = max(self._next[name] + 1.0 / rate, t)
                self.link.send(getattr(self, '_msg_' + name.lower())(t))

    def _reported(self):
        p = self.dyn.p + self.gps.value
        return px4.enu_to_ned(p), px4.enu_to_ned(self.dyn.velocity)

    def _msg_heartbeat(self, t):
        main, sub = px4.split_custom_mode(self.mode)
        base = px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | 16  # STABILIZE_ENABLED
        if main in (px4.MAIN_POSCTL, px4.MAIN_AUTO, px4.MAIN_OFFBOARD):
            base |= 8  # GUIDED_ENABLED
        if main == px4.MAIN_AUTO:
            base |= 4  # AUTO_ENABLED
        if self.armed:
            base |= px4.MAV_MODE_FLAG_SAFETY_ARMED
        state = px4.MAV_STATE_ACTIVE if self.armed else px4.MAV_STATE_STANDBY
        if self.failsafe_active and self.armed:
            state = 5  # MAV_STATE_CRITICAL
        return self.link.mav.heartbeat_encode(px4.MAV_TYPE_QUADROTOR, px4.MAV_AUTOPILOT_PX4,
                                              base, self.mode, state, 3)

    def _msg_local_position_ned(self, t):
        pos, vel = self._reported()
        return self.link.mav.local_position_ned_encode(
            int(t * 1000), *map(float, pos), *map(float, vel))

    def _msg_attitude(self, t):
        return self.link.mav.attitude_encode(
            int(t * 1000), 0.0, 0.0, px4.yaw_enu_to_ned(self.dyn.theta), 0.0, 0.0,
            -self.dyn.omega)

    def _msg_global_position_int(self, t):
        pos, vel = self._reported()
        lat, lon, alt = px4.local_to_global(pos[0], pos[1], pos[2], *self.home_geo)
        rel = -pos[2] + self.home_local[2]
        hdg = int(round(math.degrees(px4.yaw_enu_to_ned(self.dyn.theta)) * 100)) % 36000
        return self.link.mav.global_position_int_encode(
            int(t * 1000), int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
            int(round(rel * 1000)), *[int(round(v * 100)) for v in vel], hdg)

    def _msg_sys_status(self, t):
        s = px4.SENSORS_NOMINAL
        bat = self.battery
        return self.link.mav.sys_status_encode(
            s, s, s, 100, int(bat.voltage * 1000), int(bat.current * 100),
            int(bat.remaining * 100), 0, 0, 0, 0, 0, 0, 0, 0, 0)

    def _msg_extended_sys_state(self, t):
        return self.link.mav.extended_sys_state_encode(0, self.landed_state)

    def _msg_home_position(self, t):
        h = px4.enu_to_ned(self.home_local)
        lat, lon, alt = px4.local_to_global(h[0], h[1], h[2], *self.home_geo)
        return self.link.mav.home_position_encode(
            int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
            *map(float, h), [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(t * 1e6))

    def _msg_battery_status(self, t):
        bat = self.battery
        cell = int(bat.voltage / bat.cells * 1000)
        return self.link.mav.battery_status_encode(
            0, 1, 3, 2500, [cell] * bat.cells + [65535] * (10 - bat.cells),
            int(bat.current * 100), int(bat.consumed_ah * 1000), int(bat.consumed_j / 100),
            int(bat.remaining * 100), 0, 1, [0, 0, 0, 0], 0, 0)

    def _msg_timesync(self, t):
        return self.link.mav.timesync_encode(0, int(t * 1e9))

    # ---- real-time loop ------------------------------------------------------------------

    def run(self, should_stop=lambda: False, duration=None):
        """Run physics, telemetry and reception in (scaled) real time until told to stop."""
        wall_dt = self.dt / self.speed_factor
        k = 0
        base = time.monotonic()
        while not should_stop():
            t = k * self.dt
            if duration is not None and t > duration:
                break
            self.step(t)
            self.telemetry(t)
            k += 1
            deadline = base + k * wall_dt
            now = time.monotonic()
            if now - deadline > 0.5:  # far behind (machine stalled): drop the backlog
                base = now - k * wall_dt
                deadline = now
            while True:
                remaining = deadline - time.monotonic()
                for msg in self.link.recv(max(0.0, remaining)):
                    self.handle(msg, self.t)
                if remaining <= 0:
                    break


def build_parser():
    """Command line of risouav_sim."""
    p = argparse.ArgumentParser(prog='risouav_sim', description=__doc__.split('\n\n')[1])
    p.add_argument('--connection', default='udpout:127.0.0.1:14540',
                   help='MAVLink endpoint (pymavlink URL); PX4 SITL sends to 14540')
    p.add_argument('--system-id', type=int, default=1)
    p.add_argument('--home-lat', type=float, default=47.397742, help='deg, local origin')
    p.add_argument('--home-lon', type=float, default=8.545594, help='deg, local origin')
    p.add_argument('--home-alt', type=float, default=488.0, help='m AMSL, local origin')
    p.add_argument('--start', type=float, nargs=3, default=[0.0, 0.0, 0.0],
                   metavar=('X', 'Y', 'Z'), help='start position on the ground, ENU m')
    p.add_argument('--start-yaw', type=float, default=0.0, help='rad from east (ENU)')
    p.add_argument('--offboard-loss-timeout', type=float, default=1.0, help='COM_OF_LOSS_T, s')
    p.add_argument('--failsafe', choices=['hold', 'land'], default='hold',
                   help='COM_OBL_RC_ACT: action on offboard loss')
    p.add_argument('--wind', type=float, nargs=3, default=[0.0, 0.0, 0.0],
                   metavar=('E', 'N', 'U'), help='mean wind, m/s ENU')
    p.add_argument('--gust', type=float, default=0.0, help='gust std, m/s (tau 5 s)')
    p.add_argument('--gps-noise', type=float, default=0.0,
                   help='reported-position noise std, m (Gauss-Markov, tau 2 s)')
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--v-max', type=float, default=8.0, help='V_max, m/s')
    p.add_argument('--u-max', type=float, default=3.0, help='U_max, m/s')
    p.add_argument('--w-max', type=float, default=1.5, help='W_max, rad/s')
    p.add_argument('--v-dot-max', type=float, default=3.0, help='m/s^2')
    p.add_argument('--u-dot-max', type=float, default=2.0, help='m/s^2')
    p.add_argument('--w-dot-max', type=float, default=3.0, help='rad/s^2')
    p.add_argument('--rate', type=float, default=100.0, help='physics rate, Hz (>= 100)')
    p.add_argument('--speed-factor', type=float, default=1.0,
                   help='sim time runs this many times faster than wall time')
    p.add_argument('--takeoff-altitude', type=float, default=2.5, help='MIS_TAKEOFF_ALT, m')
    p.add_argument('--rtl-altitude', type=float, default=30.0, help='RTL_RETURN_ALT, m')
    p.add_argument('--battery-wh', type=float, default=100.0, help='battery capacity, Wh')
    p.add_argument('--signing-key-file', default='',
                   help='MAVLink 2 signing key (32 raw bytes or 64 hex chars); empty: off')
    p.add_argument('--duration', type=float, default=None, help='stop after this sim time, s')
    p.add_argument('--scenario', default='',
                   help='scenario directory: start on the ground under its UAV start pose, with '
                        'its limits of (1) and (14) (explicit options still win)')
    return p


def _scenario_defaults(path):
    """Option defaults taken from a scenario: the start pose's ground point and the limits."""
    from risouav_planner.scenario import load_scenario
    sc = load_scenario(path)
    lim = sc.limits
    x, y, _ = sc.uav_start
    return {'start': [float(x), float(y), 0.0], 'start_yaw': float(sc.uav_start_yaw),
            'v_max': lim.v_max, 'u_max': lim.u_max, 'w_max': lim.w_max,
            'v_dot_max': lim.v_dot_max, 'u_dot_max': lim.u_dot_max,
            'w_dot_max': lim.w_dot_max}


def main(argv=None):
    """Entry point of the risouav_sim executable."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.scenario:
        from risouav_planner.errors import RisouavError
        try:
            parser.set_defaults(**_scenario_defaults(args.scenario))
        except RisouavError as exc:
            print(f'risouav_sim: {exc}', file=sys.stderr, flush=True)
            return 2
        args = parser.parse_args(argv)
    stop = []

    def on_signal(signum, frame):
        stop.append(signum)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        key = load_signing_key(args.signing_key_file) if args.signing_key_file else None
        link = MavlinkLink(args.connection, args.system_id, 1, signing_key=key)
        limits = Limits(args.v_max, args.u_max, args.w_max, args.v_dot_max, args.u_dot_max,
                        args.w_dot_max)
        sim = SimVehicle(
            link, limits, args.start, args.start_yaw,
            (args.home_lat, args.home_lon, args.home_alt), args.offboard_loss_timeout,
            args.failsafe, args.wind, args.gust, args.gps_noise, args.seed, args.rate,
            args.speed_factor, args.takeoff_altitude, args.rtl_altitude, args.battery_wh,
            system_id=args.system_id, log=lambda s: print(s, flush=True))
    except (ValueError, OSError, ImportError) as exc:
        print(f'risouav_sim: {exc}', file=sys.stderr, flush=True)
        return 2
    print(f'risouav_sim ready: {args.connection} local_port={link.local_port} '
          f'signing={"on" if key else "off"} speed_factor={args.speed_factor}', flush=True)
    try:
        sim.run(should_stop=lambda: bool(stop), duration=args.duration)
    finally:
        c = dict(sim.counters, **link.counters())
        print('risouav_sim stopped: ' + ' '.join(f'{k}={v}' for k, v in c.items()), flush=True)
        link.close()
    return 0


if __name__ == '__main__':
    sys.exit(main())
