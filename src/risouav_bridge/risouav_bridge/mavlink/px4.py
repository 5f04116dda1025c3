"""
PX4 facts at the MAVLink boundary: mode words, type masks, command results, ENU <-> NED.

Pure Python/numpy (no rclpy). The ids follow the MAVLink common message set
(mavlink/mavlink message_definitions/v1.0/common.xml) and the mode words PX4's
(PX4-Autopilot src/modules/commander/px4_custom_mode.h): custom_mode holds the main mode in
bits 16-23 and the sub mode in bits 24-31; DO_SET_MODE takes the main mode as param2 and the
sub mode as param3, one byte each. ROS uses ENU (REP-103), PX4 uses NED:
(x, y, z)_ENU = (y, x, -z)_NED and yaw_NED = pi/2 - yaw_ENU.
"""

import math

import numpy as np

# MAVLink ids used by the project.
MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_DO_FLIGHTTERMINATION = 185
MAV_CMD_COMPONENT_ARM_DISARM = 400
ARM_FORCE_MAGIC = 21196

MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_RESULT_FAILED = 4
MAV_RESULT_IN_PROGRESS = 5
RESULT_NAMES = {0: 'ACCEPTED', 1: 'TEMPORARILY_REJECTED', 2: 'DENIED', 3: 'UNSUPPORTED',
                4: 'FAILED', 5: 'IN_PROGRESS', 6: 'CANCELLED'}

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_AUTOPILOT_PX4 = 12
MAV_TYPE_QUADROTOR = 2
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_STATE_STANDBY = 3
MAV_STATE_ACTIVE = 4

MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_BODY_NED = 8

MAV_LANDED_STATE_UNDEFINED = 0
MAV_LANDED_STATE_ON_GROUND = 1
MAV_LANDED_STATE_IN_AIR = 2
MAV_LANDED_STATE_TAKEOFF = 3
MAV_LANDED_STATE_LANDING = 4

# PX4 main modes (custom_mode bits 16-23) and AUTO sub modes (bits 24-31).
MAIN_MANUAL = 1
MAIN_ALTCTL = 2
MAIN_POSCTL = 3
MAIN_AUTO = 4
MAIN_ACRO = 5
MAIN_OFFBOARD = 6
MAIN_STABILIZED = 7
SUB_READY = 1
SUB_TAKEOFF = 2
SUB_LOITER = 3
SUB_MISSION = 4
SUB_RTL = 5
SUB_LAND = 6

MAIN_NAMES = {MAIN_MANUAL: 'MANUAL', MAIN_ALTCTL: 'ALTCTL', MAIN_POSCTL: 'POSCTL',
              MAIN_AUTO: 'AUTO', MAIN_ACRO: 'ACRO', MAIN_OFFBOARD: 'OFFBOARD',
              MAIN_STABILIZED: 'STABILIZED'}
AUTO_SUB_NAMES = {SUB_READY: 'READY', SUB_TAKEOFF: 'TAKEOFF', SUB_LOITER: 'LOITER',
                  SUB_MISSION: 'MISSION', SUB_RTL: 'RTL', SUB_LAND: 'LAND'}

# SET_POSITION_TARGET_LOCAL_NED type_mask bits (a set bit means "ignore this field").
IGNORE_PX = 1
IGNORE_PY = 2
IGNORE_PZ = 4
IGNORE_VX = 8
IGNORE_VY = 16
IGNORE_VZ = 32
IGNORE_AX = 64
IGNORE_AY = 128
IGNORE_AZ = 256
FORCE_SET = 512
IGNORE_YAW = 1024
IGNORE_YAW_RATE = 2048
POSITION_BITS = IGNORE_PX | IGNORE_PY | IGNORE_PZ
VELOCITY_BITS = IGNORE_VX | IGNORE_VY | IGNORE_VZ
ACCEL_BITS = IGNORE_AX | IGNORE_AY | IGNORE_AZ
MASK_POSITION_YAW = 0x09F8
MASK_POSITION_VELOCITY_YAW = 0x09C0
MASK_POSITION = MASK_POSITION_YAW | IGNORE_YAW
MASK_POSITION_VELOCITY = MASK_POSITION_VELOCITY_YAW | IGNORE_YAW

# SYS_STATUS sensor bits the sim reports and the bridge reads.
SENSOR_GYRO = 1
SENSOR_ACCEL = 2
SENSOR_MAG = 4
SENSOR_BARO = 8
SENSOR_GPS = 32
SENSOR_MOTORS = 32768
SENSOR_AHRS = 2097152
SENSOR_BATTERY = 33554432
SENSOR_PREARM_CHECK = 268435456
SENSORS_NOMINAL = (SENSOR_GYRO | SENSOR_ACCEL | SENSOR_MAG | SENSOR_BARO | SENSOR_GPS
                   | SENSOR_MOTORS | SENSOR_AHRS | SENSOR_BATTERY | SENSOR_PREARM_CHECK)


def custom_mode(main, sub=0):
    """Pack a PX4 main/sub mode pair into the HEARTBEAT custom_mode word."""
    return ((int(main) & 0xFF) << 16) | ((int(sub) & 0xFF) << 24)


def split_custom_mode(word):
    """Unpack a HEARTBEAT custom_mode word into (main, sub)."""
    word = int(word)
    return (word >> 16) & 0xFF, (word >> 24) & 0xFF


def mode_name(word):
    """PX4 flight mode name of a custom_mode word, e.g. 'OFFBOARD', 'AUTO.LOITER'."""
    main, sub = split_custom_mode(word)
    name = MAIN_NAMES.get(main, f'UNKNOWN({main})')
    if main == MAIN_AUTO:
        name += '.' + AUTO_SUB_NAMES.get(sub, f'UNKNOWN({sub})')
    return name


OFFBOARD = custom_mode(MAIN_OFFBOARD)
POSCTL = custom_mode(MAIN_POSCTL)
AUTO_TAKEOFF = custom_mode(MAIN_AUTO, SUB_TAKEOFF)
AUTO_LOITER = custom_mode(MAIN_AUTO, SUB_LOITER)
AUTO_MISSION = custom_mode(MAIN_AUTO, SUB_MISSION)
AUTO_RTL = custom_mode(MAIN_AUTO, SUB_RTL)
AUTO_LAND = custom_mode(MAIN_AUTO, SUB_LAND)


def set_mode_params(word):
    """
    DO_SET_MODE params 1-3 for a custom_mode word: (1, main, sub).

    param2 is the main mode number (OFFBOARD = 6), never the packed word: PX4 casts each
    param to one byte, so 0x00060000 would become 0 and be ACKed as a silent no-op.
    """
    main, sub = split_custom_mode(word)
    return float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub)


def wrap_pi(angle):
    """Wrap an angle (rad, scalar or array) to [-pi, pi)."""
    return (np.asarray(angle) + math.pi) % (2.0 * math.pi) - math.pi


def enu_to_ned(v):
    """Position or velocity (..., 3) from ENU (x east, y north, z up) to NED."""
    v = np.asarray(v, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def ned_to_enu(v):
    """Position or velocity (..., 3) from NED to ENU (the map is its own inverse)."""
    return enu_to_ned(v)


def yaw_enu_to_ned(yaw):
    """Heading from the x (east) axis, counter-clockwise (ENU) to PX4's from north, clockwise."""
    return float(wrap_pi(math.pi / 2.0 - yaw))


def yaw_ned_to_enu(yaw):
    """PX4 heading (from north, clockwise) to ENU heading from the east axis (inverse map)."""
    return yaw_enu_to_ned(yaw)


def position_target_mask(has_velocity, has_yaw):
    """type_mask for a position setpoint with optional velocity feed-forward and yaw."""
    mask = MASK_POSITION_VELOCITY_YAW if has_velocity else MASK_POSITION_YAW
    return mask if has_yaw else mask | IGNORE_YAW


def decode_type_mask(mask):
    """
    Which fields of SET_POSITION_TARGET_LOCAL_NED a type_mask uses, or None if unsupported.

    Returns a dict with booleans position, velocity, yaw, yaw_rate. Supported here (what PX4
    multicopter offboard handles and the project needs): position, velocity or both, each as a
    full x/y/z group; yaw or yaw rate or neither. Acceleration/force setpoints, partial axis
    groups and yaw together with yaw rate are rejected (PX4 ignores such messages).
    """
    mask = int(mask)
    pos = mask & POSITION_BITS
    vel = mask & VELOCITY_BITS
    if mask & FORCE_SET or (mask & ACCEL_BITS) != ACCEL_BITS:
        return None
    if pos not in (0, POSITION_BITS) or vel not in (0, VELOCITY_BITS):
        return None
    use_yaw = not mask & IGNORE_YAW
    use_rate = not mask & IGNORE_YAW_RATE
    if use_yaw and use_rate:
        return None
    if pos and vel:
        return None
    return {'position': not pos, 'velocity': not vel, 'yaw': use_yaw, 'yaw_rate': use_rate}


def clamp_to_geofence(position, box_min, box_max):
    """
    Clamp an ENU position (3,) into the geofence box [box_min, box_max] (altitude band in z).

    Returns (clamped position, True if it had to move).
    """
    p = np.asarray(position, dtype=float)
    c = np.minimum(np.maximum(p, box_min), box_max)
    return c, bool(np.any(c != p))


# PX4's mean earth radius (PX4-Autopilot src/lib/geo/geo.h, CONSTANTS_RADIUS_OF_EARTH).
EARTH_RADIUS = 6371000.0


class MapProjection:
    """
    PX4's local <-> global map projection (PX4-Autopilot src/lib/geo/geo.cpp, MapProjection).

    Azimuthal equidistant on a sphere of radius EARTH_RADIUS about the reference (the EKF
    origin): x north, y east, metres; lat, lon in degrees. It is PX4's model, not geodesy: on
    the WGS84 ellipsoid its distances are off by (R_ellipsoid / EARTH_RADIUS - 1), e.g. at
    60 deg N +2.0 m north and +3.7 m east per km from the reference (test_navsat.py measures
    it against the exact ENU frame of risouav_planner.geo).
    """

    def __init__(self, lat0, lon0):
        """Take the reference point (deg), as MapProjection::initReference does."""
        self.lat0, self.lon0 = float(lat0), float(lon0)
        self._lat = math.radians(self.lat0)
        self._lon = math.radians(self.lon0)
        self._sin, self._cos = math.sin(self._lat), math.cos(self._lat)

    def project(self, lat, lon):
        """Return (x north, y east) in m of a point (deg): MapProjection::project."""
        la, lo = math.radians(lat), math.radians(lon)
        sin_la, cos_la, cos_d = math.sin(la), math.cos(la), math.cos(lo - self._lon)
        c = math.acos(min(1.0, max(-1.0, self._sin * sin_la + self._cos * cos_la * cos_d)))
        k = c / math.sin(c) if c != 0.0 else 1.0
        return (k * (self._cos * sin_la - self._sin * cos_la * cos_d) * EARTH_RADIUS,
                k * cos_la * math.sin(lo - self._lon) * EARTH_RADIUS)

    def reproject(self, x, y):
        """Return (lat, lon) in deg of a local (x north, y east) in m: ::reproject."""
        xr, yr = x / EARTH_RADIUS, y / EARTH_RADIUS
        c = math.hypot(xr, yr)
        if c == 0.0:
            return self.lat0, self.lon0
        sin_c, cos_c = math.sin(c), math.cos(c)
        lat = math.asin(cos_c * self._sin + xr * sin_c * self._cos / c)
        lon = self._lon + math.atan2(yr * sin_c, c * self._cos * cos_c - xr * self._sin * sin_c)
        return math.degrees(lat), math.degrees(lon)


def local_to_global(north, east, down, lat0, lon0, alt0):
    """
    Global position of a local NED offset (m) from the reference (deg, deg, m), as PX4 has it.

    lat/lon: MapProjection.reproject; altitude: alt0 - down (PX4 adds the local height to the
    reference altitude, in whatever datum alt0 is: AMSL in PX4).
    """
    lat, lon = MapProjection(lat0, lon0).reproject(float(north), float(east))
    return lat, lon, alt0 - down
