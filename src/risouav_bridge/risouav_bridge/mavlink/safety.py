"""
The setpoint safety filter: no target within a building's clearance or outside the fence.

Every position the bridge streams (a planner setpoint, its own hold and take-off targets)
goes through `SafetyFilter.apply`. A safe point (inside the geofence box and altitude band,
and `World.points_clear` at the clearance) passes unchanged; any other is moved to the
nearest safe point, or refused when none is found.

How "nearest" is found. Every building is covered by vertical columns, one per surface
triangle: the triangle's xy shadow buffered by the clearance, from the ground up to the
triangle's top plus the clearance. Their union contains the building inflated by the
clearance (a point inside a closed solid lies below some surface triangle, and a point
within c of the solid lies within c of such a column), so a point outside every column is
clear. Because columns stand on the ground, the nearest point outside them at a height
level where the set of columns is the same is at the lowest such level: the candidates are
the target's own height (clipped into the band) and each column top above it, and at each
candidate level the nearest free point of the xy plane (fence box minus the buffered
shadows) is exact in shapely. For extruded footprints (boxes, prisms) this is the exact
nearest clear point up to the square roof edges of the columns (the true inflated solid
is rounded there) and MARGIN; for meshes it is the nearest point outside their shadow's
column, safe but possibly farther than needed under an overhang. The result is checked
with `points_clear`; if that ever fails, a search over growing spheres of directions
around the target takes the nearest clear point found.
"""

import math

import numpy as np
import shapely
from shapely.ops import nearest_points

from risouav_bridge.mavlink import px4

MARGIN = 0.05      # m a moved target keeps beyond the clearance (fcl and float tolerance)
QUAD_SEGS = 8      # segments per quarter circle of the buffered shadows
LEVEL_STEP = 0.5   # m: column tops are rounded up to this (fewer levels, never lower)
SEARCH_STEP = 0.25  # m between the spheres of the fallback search
SEARCH_RADIUS = 60.0  # m: the fallback search gives up beyond this

FENCE = 'fence'          # moved into the geofence box / altitude band only
BUILDING = 'building'    # moved out of a building's clearance


def _fibonacci_sphere(n):
    """Return n unit directions spread evenly over the sphere (golden-angle spiral)."""
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    r = np.sqrt(1.0 - z * z)
    phi = math.pi * (3.0 - math.sqrt(5.0)) * k
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


class SafetyFilter:
    """
    Moves targets into the safe set: the fence box, outside every building's clearance.

    box_min, box_max: (3,) ENU corners of the geofence box (z: the altitude band).
    world: a risouav_planner.world.World, or None for the fence box only.
    """

    def __init__(self, box_min, box_max, world=None, clearance=0.0):
        self.box_min = np.asarray(box_min, dtype=float)
        self.box_max = np.asarray(box_max, dtype=float)
        if self.box_min.shape != (3,) or self.box_max.shape != (3,) or \
                np.any(self.box_min > self.box_max):
            raise ValueError(f'geofence: need box_min <= box_max (3 values each), got '
                             f'{list(self.box_min)} and {list(self.box_max)}')
        self.world = world
        self.clearance = float(clearance)
        self._tops = np.zeros(0)    # ascending column tops (m), rounded up
        self._free = []             # _free[k]: fence xy minus the columns with top >= _tops[k]
        self._fence_xy = shapely.box(self.box_min[0], self.box_min[1],
                                     self.box_max[0], self.box_max[1])
        if world is not None:
            self._build_columns()
        self._dirs = np.vstack([np.eye(3), -np.eye(3), _fibonacci_sphere(250)])

    def _build_columns(self):
        tri = np.asarray(self.world.vertices, float)[np.asarray(self.world.faces)]
        xy = tri[:, :, :2]
        area = np.abs((xy[:, 1, 0] - xy[:, 0, 0]) * (xy[:, 2, 1] - xy[:, 0, 1])
                      - (xy[:, 2, 0] - xy[:, 0, 0]) * (xy[:, 1, 1] - xy[:, 0, 1]))
        keep = area > 1e-9                     # walls have no shadow of their own
        tops = np.ceil(tri[keep, :, 2].max(axis=1) / LEVEL_STEP) * LEVEL_STEP
        # a polygon with QUAD_SEGS per quarter circle inscribes the circle: scaling the
        # radius by 1 / cos(pi / (4 QUAD_SEGS)) makes it circumscribe it (never closer than c)
        radius = (self.clearance + MARGIN) / math.cos(math.pi / (4 * QUAD_SEGS))
        shadows = [shapely.Polygon(t).buffer(radius, quad_segs=QUAD_SEGS) for t in xy[keep]]
        self._tops = np.unique(tops)
        free, blocked = [], shapely.Polygon()
        for level in self._tops[::-1]:         # from the highest top down, adding columns
            blocked = shapely.union_all([blocked] + [s for s, t in zip(shadows, tops)
                                                     if t == level])
            free.append(self._fence_xy.difference(blocked))
        self._free = free[::-1] + [self._fence_xy]   # _free[len(tops)]: nothing blocks

    # ---- queries ---------------------------------------------------------------------------

    def is_safe(self, position):
        """Say whether position (3,) is in the fence box and clear of every building."""
        p = np.asarray(position, dtype=float)
        if not np.all(np.isfinite(p)) or np.any(p < self.box_min) or np.any(p > self.box_max):
            return False
        return self.world is None or bool(self.world.points_clear(p[None], self.clearance)[0])

    def apply(self, position):
        """
        Return (safe position (3,) or None, why): why is None (unchanged), FENCE or BUILDING.

        None means no safe point was found near the target (never sent).
        """
        p = np.asarray(position, dtype=float)
        if self.is_safe(p):
            return p, None
        fenced = px4.clamp_to_geofence(p, self.box_min, self.box_max)[0]
        if self.is_safe(fenced):
            return fenced, FENCE
        q = self._nearest_outside_columns(p)
        if q is None or not self.is_safe(q):
            q = self._search(p)
        return q, BUILDING

    def _nearest_outside_columns(self, p):
        """Nearest point to p outside every column, in the fence box (see the module)."""
        z0 = min(max(p[2], self.box_min[2]), self.box_max[2])
        rise = self._tops + self.clearance + MARGIN   # a column ends below this height
        levels = [z0] + [z for z in rise if z0 < z <= self.box_max[2]]
        here = shapely.Point(p[0], p[1])
        best, best_d = None, math.inf
        for zeta in levels:
            dz = abs(zeta - p[2])
            if dz >= best_d:
                break                          # levels ascend: the rest are farther
            free = self._free[int(np.searchsorted(rise, zeta, side='right'))]
            if free.is_empty:
                continue
            q = here if free.covers(here) else nearest_points(free, here)[0]
            d = math.hypot(math.hypot(q.x - p[0], q.y - p[1]), dz)
            if d < best_d:
                best, best_d = np.array([q.x, q.y, zeta]), d
        return best

    def _search(self, p):
        """Fallback: the nearest safe point on spheres of growing radius around p."""
        centre = px4.clamp_to_geofence(p, self.box_min, self.box_max)[0]
        for r in np.arange(SEARCH_STEP, SEARCH_RADIUS, SEARCH_STEP):
            cand = centre + r * self._dirs
            inside = np.all((cand >= self.box_min) & (cand <= self.box_max), axis=1)
            cand = cand[inside]
            if len(cand) == 0:
                continue
            ok = self.world.points_clear(cand, self.clearance)
            if ok.any():
                cand = cand[ok]
                return cand[np.argmin(np.linalg.norm(cand - p, axis=1))]
        return None


def finite_target(position, velocity=None, yaw=None):
    """Say whether every field of a SET_POSITION_TARGET_LOCAL_NED to send is finite."""
    fields = [np.asarray(position, dtype=float).ravel()]
    if velocity is not None:
        fields.append(np.asarray(velocity, dtype=float).ravel())
    if yaw is not None:
        fields.append(np.array([yaw], dtype=float))
    return all(f.size and np.all(np.isfinite(f)) for f in fields)
