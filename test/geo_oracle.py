"""
WGS84 <-> local ENU for tests, independent of risouav_planner.geo (shared by all test dirs).

PROJ's geocentric CRS (EPSG:4979 -> EPSG:4978) and the ECEF -> ENU rotation written out here,
where the code under test uses PROJ's topocentric pipeline: two constructions of one frame.
origin: (lat deg, lon deg, ellipsoidal height m).
"""

import math

import numpy as np
from pyproj import Transformer

_ECEF = Transformer.from_crs('EPSG:4979', 'EPSG:4978', always_xy=True)


def _rotation(origin):
    phi, lam = math.radians(origin[0]), math.radians(origin[1])
    return np.array([[-math.sin(lam), math.cos(lam), 0.0],
                     [-math.sin(phi) * math.cos(lam), -math.sin(phi) * math.sin(lam),
                      math.cos(phi)],
                     [math.cos(phi) * math.cos(lam), math.cos(phi) * math.sin(lam),
                      math.sin(phi)]])


def to_enu(lat, lon, h, origin):
    """ENU (..., 3) metres of WGS84 points (lat, lon deg, ellipsoidal h m)."""
    x, y, z = _ECEF.transform(np.asarray(lon, float), np.asarray(lat, float),
                              np.asarray(h, float) + np.zeros(np.shape(lat)))
    x0, y0, z0 = _ECEF.transform(origin[1], origin[0], origin[2])
    d = np.stack([np.asarray(x) - x0, np.asarray(y) - y0, np.asarray(z) - z0], axis=-1)
    return d @ _rotation(origin).T


def to_geodetic(enu, origin):
    """WGS84 (lat, lon, h) (..., 3) of ENU points: the inverse rotation, then ECEF's inverse."""
    x0, y0, z0 = _ECEF.transform(origin[1], origin[0], origin[2])
    d = np.asarray(enu, float) @ _rotation(origin) + [x0, y0, z0]
    lon, lat, h = _ECEF.transform(d[..., 0], d[..., 1], d[..., 2], direction='INVERSE')
    return np.stack([lat, lon, h], axis=-1)
