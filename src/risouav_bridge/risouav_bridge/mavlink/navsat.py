"""
The UAV's and the ambulance's WGS84 fixes (sensor_msgs/NavSatFix fields), pure Python.

- UAV: from GLOBAL_POSITION_INT, the autopilot's fused global position (lat, lon in 1e-7 deg,
  alt in mm AMSL). NavSatFix altitude is above the WGS84 ellipsoid, so altitude = AMSL + the
  geoid separation N (bridge parameter `geoid_separation`; 0 for risouav_sim, whose alt is
  the ellipsoidal height, see sim.telemetry). GLOBAL_POSITION_INT carries no accuracy, so the
  covariance is unknown (type UNKNOWN, zeros); status FIX with service GPS (PX4 sends the
  message only with a valid global position), as mavros does without GPS_RAW_INT.
- Ambulance: its ENU antenna position through the scenario origin (risouav_planner.geo
  EnuFrame, exact), status FIX, service 0 (not a GNSS receiver's fix), covariance unknown.

Nothing is published where the scenario has no origin: an ENU map not anchored on the globe.
The constants are NavSatStatus's and NavSatFix's (test_navsat.py checks them). No rclpy.
"""

from dataclasses import dataclass
import math

import numpy as np

UAV_TOPIC = 'uav/fix'
AMBULANCE_TOPIC = 'ambulance/fix'
UAV_FRAME = 'uav'
AMBULANCE_FRAME = 'ambulance'

STATUS_NO_FIX = -1
STATUS_FIX = 0
SERVICE_NONE = 0
SERVICE_GPS = 1
COVARIANCE_TYPE_UNKNOWN = 0


@dataclass(frozen=True)
class Fix:
    """The fields of one NavSatFix (deg, deg, m above the WGS84 ellipsoid)."""

    latitude: float
    longitude: float
    altitude: float
    status: int = STATUS_FIX
    service: int = SERVICE_GPS
    position_covariance: tuple = (0.0,) * 9
    position_covariance_type: int = COVARIANCE_TYPE_UNKNOWN


def fix_from_global_position_int(lat_e7, lon_e7, alt_mm, geoid_separation=0.0):
    """
    Fix of a GLOBAL_POSITION_INT's lat, lon (1e-7 deg) and alt (mm AMSL), or None if invalid.

    Invalid: off the globe, or exactly (0, 0) (what an autopilot without a position sends).
    """
    lat, lon = lat_e7 * 1e-7, lon_e7 * 1e-7
    if not (abs(lat) <= 90.0 and abs(lon) <= 180.0) or (lat_e7 == 0 and lon_e7 == 0):
        return None
    alt = alt_mm / 1000.0 + float(geoid_separation)
    if not math.isfinite(alt):
        return None
    return Fix(lat, lon, alt)


def fix_from_enu(frame, position):
    """Fix of an ENU position (3,) in the scenario's frame (risouav_planner.geo.EnuFrame)."""
    p = np.asarray(position, dtype=float)
    if p.shape != (3,) or not np.isfinite(p).all():
        return None
    lat, lon, alt = (float(v) for v in frame.to_geodetic(p))
    return Fix(lat, lon, alt, service=SERVICE_NONE)
