"""
Collision world of a city map: LoS of eq. (4), UAV clearance and swept-sphere checks.

Buildings are closed solids (a point on a wall, edge or corner is *inside*): a segment that
touches a building anywhere, even only grazing a corner or ending on a wall, is blocked.

Open buildings (meshes that are not watertight, e.g. split per material and open at the
bottom, from ``map.mesh_parts``; see load_mesh_parts) have no inside of their own. The rule:
LoS from their triangles (a segment touching a triangle, closed, is blocked); inside and
clearance from the footprint prism up to the roof: footprint = the union of the xy
projections of the building's non-vertical triangles, extruded from z = 0 (or the lowest
vertex, if below 0) up to the highest vertex. The space under a sloped roof is inside
(conservative for the UAV), and a segment with an endpoint in that prism is blocked, so a
segment wholly inside the building is not clear. The prism is never used for LoS. A segment
in a triangle's plane is decided, as for closed meshes, by the neighbouring faces it crosses
(a wall's edge, the roof's eave) and the prism rule for its endpoints.

Two representations are built once from the same geometry:

- convex pieces in half-space form (n . x <= c per face). Every extruded footprint is split
  into convex prisms (a convex footprint is one piece; a non-convex one or one with holes is
  split by shapely's constrained Delaunay triangulation), and a convex mesh becomes one piece
  from its face planes. Non-convex meshes are kept as triangles (LoS, in the grid) with
  trimesh's containment test.
- a python-fcl BVHModel of every building surface, for the clearance (sphere) and
  swept-sphere (capsule) queries.

LoS segments (``segments_clear``) and containment (``inside``) use a uniform xy grid over
the pieces with compiled kernels (world_index, world_kernels): a segment visits the cells it
crosses, skips those it passes above, and stops at its first hit; each candidate piece gets the
exact closed slab test against its AABB (final for box pieces), then exact Cyrus-Beck clipping
against its planes (closed half-spaces). The comparison uses den = n.b - n.a (not n.(b - a))
so that a segment ending exactly on an axis-aligned wall gives t = 1 exactly.
Measured (bench/bench_physics.py): per-segment python-fcl collide calls with a thin capsule ran
at 8,000-17,000 segments/s on dense_urban (and fcl sees only surfaces, so a segment wholly
inside a building would pass), trimesh's ray queries (rtree, no embree) at 1,500-3,400 rays/s,
the earlier vectorised numpy prefilter at about 480,000/s on dense_urban and 48,000/s on a
10,000-building grid city; the grid kernels' figures are in bench/results.json. The
triangles of open buildings are a second item kind in the same grid (world_index).
"""

import json
import pathlib

import fcl
import numpy as np
import shapely
from shapely.geometry import shape as shapely_shape
from shapely.geometry.polygon import orient

from risouav_planner.errors import RisouavError
from risouav_planner.world_index import (PieceGrid, points_inside, points_near,
                                         segments_blocked)

_MAX_FACES = 10      # convex footprints with more side faces than this are triangulated


def _polygon_pieces(poly, height, base=0.0):
    """Convex prisms [(normals (F,3), offsets (F,), aabb lo (3,), hi (3,))] of a footprint."""
    poly = orient(poly, sign=1.0)
    ring = np.asarray(poly.exterior.coords, dtype=float)[:-1]
    convex = (len(poly.interiors) == 0 and len(ring) <= _MAX_FACES
              and poly.convex_hull.area <= poly.area * (1 + 1e-12))
    if convex:
        rings = [ring]
    else:
        tris = shapely.constrained_delaunay_triangles(poly)
        rings = [np.asarray(orient(t, 1.0).exterior.coords, float)[:-1] for t in tris.geoms]
    pieces = []
    for r in rings:
        nxt = np.roll(r, -1, axis=0)
        edge = nxt - r
        keep = np.abs(edge).sum(axis=1) > 0
        r, edge = r[keep], edge[keep]
        # outward normal of a CCW edge, not normalised: exact for integer coordinates
        n = np.column_stack([edge[:, 1], -edge[:, 0], np.zeros(len(r))])
        c = n[:, 0] * r[:, 0] + n[:, 1] * r[:, 1]
        n = np.vstack([n, [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
        c = np.concatenate([c, [height, 0.0 - base]])   # (+0.0 for base 0)
        pieces.append((n, c, np.array([r[:, 0].min(), r[:, 1].min(), base]),
                       np.array([r[:, 0].max(), r[:, 1].max(), height])))
    return pieces


def _prism_mesh(poly, height, base=0.0):
    """Watertight triangle mesh (vertices (V,3), faces (F,3)) of an extruded footprint."""
    poly = orient(poly, sign=1.0)
    tris = shapely.constrained_delaunay_triangles(poly)
    verts, faces = [], []

    def add(p):
        verts.append(p)
        return len(verts) - 1

    for t in tris.geoms:
        c = np.asarray(orient(t, 1.0).exterior.coords, float)[:-1]
        top = [add([x, y, height]) for x, y in c]
        bot = [add([x, y, base]) for x, y in c]
        faces.append(top)
        faces.append(bot[::-1])
    for ring in [poly.exterior, *poly.interiors]:
        c = np.asarray(ring.coords, float)
        for (x0, y0), (x1, y1) in zip(c[:-1], c[1:]):
            i = [add([x0, y0, base]), add([x1, y1, base]), add([x1, y1, height]),
                 add([x0, y0, height])]
            faces.append([i[0], i[1], i[2]])
            faces.append([i[0], i[2], i[3]])
    return np.asarray(verts, float), np.asarray(faces, np.int64)


class World:
    """
    Buildings of one map as closed solids, with batched LoS and clearance queries.

    Construct with ``World.from_files`` (GeoJSON footprints, mesh files and/or a folder of
    mesh parts), ``World.from_boxes`` or ``World.from_polygons`` (tests and code-built maps).
    vertices, faces: every building's surface as the clearance queries see it (an open
    building's footprint prism); open_triangles (T, 3, 3): the open buildings' own triangles,
    which LoS is decided against (the clearance BVH has them too).
    """

    def __init__(self, prisms=(), meshes=(), bounds_xy=None, source='world', boxes=None,
                 open_meshes=()):
        """
        Build the world once from prisms, meshes, open meshes and boxes.

        prisms: iterable of (shapely Polygon footprint, height in m) extruded from z = 0.
        meshes: iterable of trimesh.Trimesh (watertight for containment to be meaningful).
        open_meshes: iterable of open buildings, one each: a trimesh.Trimesh or a (T, 3, 3)
            array of triangles (LoS from the triangles, inside from the footprint prism; see
            the module docstring).
        boxes: (B, 5) array of axis-aligned boxes on the ground (xmin, ymin, xmax, ymax, h),
            built vectorised (a grid city of 100,000 in a few seconds).
        bounds_xy: ((xmin, ymin), (xmax, ymax)) of the map; default: the geometry's extent.
        """
        self.source = source
        normals, offsets, plo, phi = [], [], [], []
        mesh_v, mesh_f = [], []
        self._soups = []          # non-convex meshes: (trimesh, triangles (T,3,3), lo, hi)
        los = []                  # per piece: used for LoS (not an open building's prism)
        count = 0
        for poly, height in prisms:
            for n, c, lo, hi in _polygon_pieces(poly, float(height)):
                normals.append(n)
                offsets.append(c)
                plo.append(lo)
                phi.append(hi)
                los.append(True)
            v, f = _prism_mesh(poly, float(height))
            mesh_v.append(v)
            mesh_f.append(f)
            count += 1
        for mesh in meshes:
            if mesh.is_convex:
                n = np.asarray(mesh.face_normals, float)
                c = np.einsum('ij,ij->i', n, mesh.triangles[:, 0, :])
                normals.append(n)
                offsets.append(c)
                plo.append(np.asarray(mesh.bounds[0], float))
                phi.append(np.asarray(mesh.bounds[1], float))
                los.append(True)
            else:
                tri = np.asarray(mesh.triangles, float)
                self._soups.append((mesh, tri, tri.min(axis=(0, 1)), tri.max(axis=(0, 1))))
            mesh_v.append(np.asarray(mesh.vertices, float))
            mesh_f.append(np.asarray(mesh.faces, np.int64))
            count += 1
        open_tri = []
        for i, mesh in enumerate(open_meshes):
            tri = np.asarray(getattr(mesh, 'triangles', mesh), float).reshape(-1, 3, 3)
            where = (getattr(mesh, 'metadata', None) or {}).get('where')
            footprint, base, height = open_footprint(tri, where or f'{source}: open building {i}')
            for poly in footprint:
                for n, c, lo, hi in _polygon_pieces(poly, height, base):
                    normals.append(n)
                    offsets.append(c)
                    plo.append(lo)
                    phi.append(hi)
                    los.append(False)
                # the prism's surface: what the clearance queries (fcl) and drawings see
                v, f = _prism_mesh(poly, height, base)
                mesh_v.append(v)
                mesh_f.append(f)
            open_tri.append(tri)
            count += 1
        boxes = np.zeros((0, 5)) if boxes is None else np.asarray(boxes, float).reshape(-1, 5)
        if count + len(boxes) == 0:
            raise RisouavError('the map has no buildings (expected at least one)', source)
        self.num_buildings = count + len(boxes)
        fmax = max([len(c) for c in offsets] + [6 if len(boxes) else 1])
        p = len(offsets)
        self._n = np.zeros((p + len(boxes), fmax, 3))
        self._c = np.ones((p + len(boxes), fmax))       # padding planes 0 . x <= 1 never cut
        for i, (n, c) in enumerate(zip(normals, offsets)):
            self._n[i, :len(c)] = n
            self._c[i, :len(c)] = c
        # AABBs from the exact input vertices, so the prefilter is conservative
        self._lo = np.array(plo).reshape(-1, 3)
        self._hi = np.array(phi).reshape(-1, 3)
        # a piece whose planes are exactly its AABB's six faces is decided by the slab test
        self._is_box = np.array([_is_aabb(n, c, lo, hi) for n, c, lo, hi
                                 in zip(normals, offsets, self._lo, self._hi)], bool)
        if len(boxes):
            blo, bhi, bn, bc, bv, bf = _box_arrays(boxes)
            self._n[p:, :6], self._c[p:, :6] = bn, bc
            self._lo, self._hi = np.vstack([self._lo, blo]), np.vstack([self._hi, bhi])
            self._is_box = np.concatenate([self._is_box, np.ones(len(boxes), bool)])
            mesh_v.append(bv)
            mesh_f.append(bf)
        self._los = np.concatenate([np.array(los, bool), np.ones(len(boxes), bool)])
        # the open buildings' and the non-convex meshes' triangles: grid items after the
        # pieces, with exact AABBs (one compiled Moller-Trumbore for both)
        self.open_triangles = np.vstack(open_tri) if open_tri else np.zeros((0, 3, 3))
        t = np.vstack([self.open_triangles] + [tri for _m, tri, _lo, _hi in self._soups])
        self._tri = tuple(np.ascontiguousarray(x) for x in (t[:, 0], t[:, 1] - t[:, 0],
                                                            t[:, 2] - t[:, 0]))
        self._grid = PieceGrid(np.vstack([self._lo, t.min(axis=1)]),
                               np.vstack([self._hi, t.max(axis=1)]))
        sizes = [len(v) for v in mesh_v]
        self.vertices = np.vstack(mesh_v)
        self.faces = np.vstack([f + base for f, base in zip(mesh_f, np.cumsum([0] + sizes[:-1]))])
        self._bvh = None          # the surfaces' fcl BVH, built on the first clearance query
        glo, ghi = self.vertices.min(axis=0), self.vertices.max(axis=0)
        if bounds_xy is None:
            bounds_xy = (glo[:2], ghi[:2])
        blo, bhi = np.asarray(bounds_xy[0], float), np.asarray(bounds_xy[1], float)
        self._bounds = (np.array([blo[0], blo[1], 0.0]),
                        np.array([bhi[0], bhi[1], max(ghi[2], 0.0)]))

    # ---------------------------------------------------------------- construction helpers
    @classmethod
    def from_boxes(cls, boxes, bounds_xy=None, source='boxes'):
        """World of axis-aligned boxes standing on the ground: [(xmin, ymin, xmax, ymax, h)]."""
        if not isinstance(boxes, np.ndarray):
            boxes = [[float(v) for v in b] for b in boxes]
        arr = np.asarray(boxes, float).reshape(-1, 5)
        bad = ~((arr[:, 2] > arr[:, 0]) & (arr[:, 3] > arr[:, 1]) & (arr[:, 4] > 0))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise RisouavError(f'box {i} must have xmax > xmin, ymax > ymin, h > 0, got '
                               f'{arr[i].tolist()}', source)
        return cls(boxes=arr, bounds_xy=bounds_xy, source=source)

    @classmethod
    def from_polygons(cls, polygons, heights, bounds_xy=None, source='polygons'):
        """World of extruded footprints: polygons as lists of [x, y] (or shapely), heights in m."""
        prisms = []
        for i, (p, h) in enumerate(zip(polygons, heights)):
            poly = p if hasattr(p, 'exterior') else shapely.Polygon(p)
            if not poly.is_valid or poly.area <= 0 or not float(h) > 0:
                raise RisouavError(f'polygon {i} must be a valid footprint with height > 0',
                                   source)
            prisms.append((poly, float(h)))
        return cls(prisms, bounds_xy=bounds_xy, source=source)

    @classmethod
    def from_files(cls, geojson=None, meshes=(), bounds_xy=None, where=None, mesh_parts=None):
        """
        Load a GeoJSON FeatureCollection of footprints and/or mesh files into one world.

        Each GeoJSON feature is a Polygon or MultiPolygon with a ``height`` property in metres
        (extruded from z = 0). Mesh files are anything trimesh loads (OBJ, STL, GLB, PLY),
        already in the map's ENU frame, each a watertight building. mesh_parts: a folder of
        PLY/OBJ/STL parts grouped per building (load_mesh_parts); a merged building that is
        watertight is a closed mesh, any other an open building (see the module docstring).
        """
        prisms = []
        if geojson is not None:
            prisms = load_geojson(geojson)
        loaded = [load_mesh(m) for m in meshes]
        opened = []
        if mesh_parts is not None:
            for _name, _paths, mesh in load_mesh_parts(mesh_parts):
                if mesh.is_watertight:
                    mesh.fix_normals()      # parts may disagree on winding: make it outward
                    loaded.append(mesh)
                else:
                    opened.append(mesh)
        return cls(prisms, loaded, bounds_xy=bounds_xy, source=where or str(geojson),
                   open_meshes=opened)

    # ---------------------------------------------------------------------------- queries
    @property
    def _fcl(self):
        """Return the python-fcl BVH of every building surface (clearance, sweeps)."""
        # lazily: 7-8 s for the 1.2M triangles of 100,000 buildings, which LoS does not need
        if self._bvh is None:
            # plus the open buildings' own triangles: a wall outside the footprint (no roof
            # above it) still keeps its clearance
            t = self.open_triangles
            v = np.vstack([self.vertices, t.reshape(-1, 3)])
            f = np.vstack([self.faces, len(self.vertices) + np.arange(3 * len(t)).reshape(-1, 3)])
            bvh = fcl.BVHModel()
            bvh.beginModel(len(v), len(f))
            bvh.addSubModel(v, f)
            bvh.endModel()
            self._bvh = fcl.CollisionObject(bvh, fcl.Transform())
        return self._bvh

    @property
    def bounds(self):
        """(lo (3,), hi (3,)) of the map: xy from the scenario bounds, z from 0 to the top."""
        return self._bounds[0].copy(), self._bounds[1].copy()

    def contains_xy(self, p):
        """Return True where p (..., 2 or 3) lies inside the map's xy bounds (closed)."""
        p = np.asarray(p, float)
        lo, hi = self._bounds
        return ((p[..., 0] >= lo[0]) & (p[..., 0] <= hi[0])
                & (p[..., 1] >= lo[1]) & (p[..., 1] <= hi[1]))

    def inside(self, p):
        """Return True where p (N,3) is inside or on the boundary of a building."""
        p = _as_points(p, 'World.inside')
        hit = points_inside(self._grid, p, self._n, self._c)
        for mesh, _tri, lo, hi in self._soups:
            cand = ~hit & (p >= lo).all(axis=1) & (p <= hi).all(axis=1)
            if cand.any():
                idx = np.flatnonzero(cand)
                hit[idx] = _soup_inside(mesh, p[idx])
        return hit

    def segments_clear(self, a, b):
        """
        Check the LoS of eq. (4) for N segments a -> b: True if the closed segment is free.

        Exact closed slab and Cyrus-Beck tests against the convex pieces of the grid cells the
        segment crosses (world_index); open buildings by a closed Moller-Trumbore test against
        their triangles in the same grid plus the containment of a and b in their prisms;
        non-convex closed meshes by the same test against their triangles in the grid plus the
        containment of a.
        """
        a = _as_points(a, 'World.segments_clear (a)')
        b = _as_points(b, 'World.segments_clear (b)')
        if a.shape != b.shape:
            raise RisouavError(f'a and b must have the same shape, got {a.shape}, {b.shape}',
                               'World.segments_clear')
        blocked = segments_blocked(self._grid, a, b, self._n, self._c, self._is_box, self._los,
                                   self._tri)
        if len(self.open_triangles):
            # an endpoint in an open building's prism (or any piece: then blocked anyway)
            rest = np.flatnonzero(~blocked)
            ends = np.concatenate([a[rest], b[rest]])
            hit = points_inside(self._grid, ends, self._n, self._c)
            blocked[rest] = hit[:len(rest)] | hit[len(rest):]
        # a segment that crosses no triangle of a closed mesh is inside it or outside it as
        # a whole: the containment of a decides
        for mesh, _tri, mlo, mhi in self._soups:
            idx = np.flatnonzero(~blocked & (a >= mlo).all(axis=1) & (a <= mhi).all(axis=1))
            if idx.size:
                blocked[idx[_soup_inside(mesh, a[idx])]] = True
        return ~blocked

    def points_clear(self, p, clearance):
        """
        Return True where p (N,3) is outside all buildings and farther than clearance.

        A sphere touching a wall is not clear. Box pieces are decided exactly on the grid (the
        distance to a box is the distance to its AABB); a point within the clearance of any
        other piece's or triangle's AABB goes to a python-fcl sphere-vs-BVH collision. Inside
        by the exact half-space test (fcl only sees surfaces).
        """
        p = _as_points(p, 'World.points_clear')
        ok = ~self.inside(p)
        r = float(clearance)
        if r > 0:
            idx = np.flatnonzero(ok)
            near = points_near(self._grid, p[idx], r, self._is_box)
            ok[idx[near == 1]] = False
            req = fcl.CollisionRequest()
            for i in idx[near == 2]:
                obj = fcl.CollisionObject(fcl.Sphere(r), fcl.Transform(p[i]))
                if fcl.collide(obj, self._fcl, req, fcl.CollisionResult()):
                    ok[i] = False
        return ok

    def distance(self, p):
        """Distance (N,) from each point to the nearest building surface (0 inside)."""
        p = _as_points(p, 'World.distance')
        out = np.zeros(len(p))
        inside = self.inside(p)
        req = fcl.DistanceRequest()
        for i in np.flatnonzero(~inside):
            obj = fcl.CollisionObject(fcl.Sphere(1e-9), fcl.Transform(p[i]))
            out[i] = max(0.0, fcl.distance(obj, self._fcl, req, fcl.DistanceResult()) + 1e-9)
        return out

    def sweeps_clear(self, a, b, radius):
        """
        Return True where a sphere of radius swept a -> b (an fcl Capsule) is free.

        The capsule-vs-BVH collision sees building surfaces; a capsule that touches no surface
        is entirely inside or outside every building, so the containment of a decides.
        """
        a = _as_points(a, 'World.sweeps_clear (a)')
        b = _as_points(b, 'World.sweeps_clear (b)')
        r = float(radius)
        ok = ~self.inside(a) & ~self.inside(b)
        if r <= 0:
            return ok & self.segments_clear(a, b)
        req = fcl.CollisionRequest()
        for i in np.flatnonzero(ok):
            d = b[i] - a[i]
            length = float(np.linalg.norm(d))
            if length == 0.0:
                geom, tf = fcl.Sphere(r), fcl.Transform(a[i])
            else:
                geom = fcl.Capsule(r, length)
                tf = fcl.Transform(_rotation_z_to(d / length), 0.5 * (a[i] + b[i]))
            obj = fcl.CollisionObject(geom, tf)
            if fcl.collide(obj, self._fcl, req, fcl.CollisionResult()):
                ok[i] = False
        return ok


def _box_arrays(boxes):
    """Pieces and surface mesh of (B, 5) ground boxes: lo, hi, normals, offsets, verts, faces."""
    x0, y0, x1, y1, h = boxes.T
    z = np.zeros(len(boxes))
    lo = np.column_stack([x0, y0, z])
    hi = np.column_stack([x1, y1, h])
    # unit axis normals with the bounds as offsets: the planes are the AABB's faces exactly
    axes = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    normals = np.broadcast_to(axes, (len(boxes), 6, 3))
    offsets = np.column_stack([x1, -x0, y1, -y0, h, -z])
    corner = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                       [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], bool)
    verts = np.where(corner[None], hi[:, None, :], lo[:, None, :]).reshape(-1, 3)
    # 12 outward triangles per box (counter-clockwise seen from outside)
    quad = np.array([[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
                     [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]])
    faces = (quad[None] + 8 * np.arange(len(boxes))[:, None, None]).reshape(-1, 3)
    return lo, hi, normals, offsets, verts, faces


def _as_points(p, where):
    p = np.asarray(p, dtype=float)
    if p.ndim == 1:
        p = p[None]
    if p.ndim != 2 or p.shape[1] != 3:
        raise RisouavError(f'expected points of shape (N, 3), got {p.shape}', where)
    if not np.isfinite(p).all():
        raise RisouavError('points must be finite (found NaN or inf)', where)
    return p


def _is_aabb(n, c, lo, hi):
    """Tell whether the half-spaces (n, c) are exactly the box [lo, hi] (axis-aligned)."""
    if len(c) != 6:
        return False
    planes = set()
    for ni, ci in zip(n, c):
        nz = np.flatnonzero(ni)
        if len(nz) != 1:
            return False
        k = int(nz[0])
        bound = ci / ni[k]
        if ni[k] > 0 and bound == hi[k]:
            planes.add((k, 1))
        elif ni[k] < 0 and bound == lo[k]:
            planes.add((k, 0))
        else:
            return False
    return len(planes) == 6


def _soup_inside(mesh, p):
    """Return True where p is inside or on the surface of a (non-convex) watertight mesh."""
    return np.asarray(mesh.contains(p), bool) | _on_surface(mesh, p)


def _on_surface(mesh, p):
    """Return True where p lies on the mesh surface (closest-point distance ~ 0)."""
    import trimesh
    _, dist, _ = trimesh.proximity.closest_point(mesh, p)
    return dist <= 1e-9 * (1.0 + np.abs(p).max())


def _rotation_z_to(u):
    """Rotation matrix taking +z to the unit vector u (fcl capsules lie along z)."""
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(z, u)
    c = float(np.dot(z, u))
    if np.linalg.norm(v) < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx * (1.0 / (1.0 + c))


MAX_BUILDING_HEIGHT = 2000.0   # m; the tallest building is 828 m
MAX_COORD = 1.0e6              # m from the local ENU origin


def load_geojson(path):
    """Footprints [(shapely Polygon, height)] of a GeoJSON FeatureCollection; validated."""
    path = pathlib.Path(path)
    where = str(path)
    try:
        data = json.loads(path.read_bytes().decode('utf-8'))
    except (OSError, ValueError) as exc:   # UnicodeDecodeError and JSONDecodeError included
        raise RisouavError(f'cannot read the buildings GeoJSON ({exc})', where)
    if not isinstance(data, dict) or data.get('type') != 'FeatureCollection':
        raise RisouavError('expected a GeoJSON FeatureCollection', where)
    feats = data.get('features')
    if not isinstance(feats, list) or not feats:
        raise RisouavError('features: expected a non-empty list of building footprints', where)
    out = []
    for i, f in enumerate(feats):
        fw = f'{where}: features[{i}]'
        if not isinstance(f, dict) or not isinstance(f.get('properties') or {}, dict):
            raise RisouavError('expected a GeoJSON Feature with properties', fw)
        try:
            geom = shapely_shape(f['geometry'])
        except Exception as exc:  # shapely raises several types for bad geometry
            raise RisouavError(f'geometry: expected a GeoJSON Polygon ({exc})', fw)
        h = (f.get('properties') or {}).get('height')
        if not isinstance(h, (int, float)) or isinstance(h, bool) or not np.isfinite(h) \
                or h <= 0 or h > MAX_BUILDING_HEIGHT:
            raise RisouavError(f'properties.height: expected a positive finite number of '
                               f'metres up to {MAX_BUILDING_HEIGHT:g}, got {h!r}', fw)
        polys = list(geom.geoms) if geom.geom_type == 'MultiPolygon' else [geom]
        for poly in polys:
            if poly.geom_type != 'Polygon' or not poly.is_valid or poly.area <= 0:
                raise RisouavError('geometry: expected a valid Polygon or MultiPolygon with '
                                   'positive area', fw)
            xy = np.asarray(poly.exterior.coords)
            if not np.isfinite(xy).all() or np.abs(xy).max() > MAX_COORD:
                raise RisouavError(f'geometry: coordinates must be finite and within '
                                   f'{MAX_COORD:g} m of the origin', fw)
            out.append((poly, float(h)))
    return out


def load_mesh(path):
    """Load a building mesh that trimesh reads (OBJ, STL, GLB, PLY) as one Trimesh."""
    import trimesh
    path = pathlib.Path(path)
    try:
        mesh = trimesh.load(str(path), force='mesh')
    except Exception as exc:  # trimesh raises many types on bad files
        raise RisouavError(f'cannot load the mesh ({exc})', str(path))
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise RisouavError('expected a mesh with at least one triangle', str(path))
    if not np.isfinite(mesh.vertices).all():
        raise RisouavError('mesh vertices must be finite', str(path))
    if not mesh.is_watertight:
        raise RisouavError('expected a watertight (closed) mesh so that inside is defined',
                           str(path))
    return mesh


# --------------------------------------------------------------------------- open meshes
MESH_PART_SUFFIXES = ('.ply', '.obj', '.stl')
_MIN_HOLE = 1e-6      # m^2: smaller holes of an open building's footprint (rounding) are filled


def part_building(name):
    """
    Name the building a mesh part file belongs to: its stem up to the first '-'.

    The Blender-OSM / Sionna RT export convention: ``building_12-itu_concrete.ply`` and
    ``building_12-itu_glass.ply`` are parts of ``building_12``; a stem without '-' (or
    starting with one) is a building of its own.
    """
    stem = pathlib.Path(name).stem
    return stem.split('-', 1)[0] or stem


def open_footprint(tri, where='open building'):
    """
    Return (footprint polygons, base z, top z) of an open building's triangles (T, 3, 3).

    The footprint is the union of the xy projections of the non-vertical triangles (shapely);
    the prism stands from base = min(0, lowest vertex) up to the highest vertex.
    """
    tri = np.asarray(tri, float)
    if tri.ndim != 3 or tri.shape[1:] != (3, 3) or len(tri) == 0:
        raise RisouavError(f'expected triangles of shape (T, 3, 3), got {tri.shape}', where)
    if not np.isfinite(tri).all():
        raise RisouavError('vertices must be finite (found NaN or inf)', where)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    # non-vertical and non-degenerate (walls have no shadow; tilt beyond rounding)
    keep = np.abs(n[:, 2]) > 1e-9 * np.linalg.norm(n, axis=1)
    if not keep.any():
        raise RisouavError('an open building needs at least one non-vertical triangle (a roof) '
                           'for its footprint', where)
    union = shapely.union_all(shapely.polygons(tri[keep][:, :, :2]))
    if not union.is_valid:
        union = shapely.make_valid(union)
    polys = []
    for g in getattr(union, 'geoms', [union]):
        if g.geom_type != 'Polygon' or not g.area > 0:
            continue
        holes = [h for h in g.interiors if shapely.Polygon(h).area > _MIN_HOLE]
        # tolerance 0 drops only exactly collinear vertices (where triangles met)
        g = shapely.Polygon(g.exterior, holes).simplify(0.0)
        if g.geom_type == 'Polygon' and g.area > 0 and g.is_valid:
            polys.append(g)
    base, top = min(0.0, float(tri[..., 2].min())), float(tri[..., 2].max())
    if not polys or not top > 0.0:
        raise RisouavError('an open building needs a footprint of positive area and a top '
                           'above the ground (z > 0)', where)
    return polys, base, top


def _load_part(path):
    import trimesh
    try:
        mesh = trimesh.load(str(path), force='mesh', process=False)
    except Exception as exc:  # trimesh raises many types on bad files
        # (trimesh asks an optional module to guess the encoding of non-UTF-8 text)
        why = ('neither UTF-8 text nor binary data of that format'
               if isinstance(exc, ImportError) else f'{type(exc).__name__}: {exc}')
        raise RisouavError(f'cannot load the mesh part as {path.suffix[1:].upper()} ({why})',
                           str(path))
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise RisouavError('expected a mesh part with at least one triangle', str(path))
    v = np.asarray(mesh.vertices, float)
    if not np.isfinite(v).all():
        raise RisouavError('mesh vertices must be finite (found NaN or inf)', str(path))
    if np.abs(v).max() > MAX_COORD:
        raise RisouavError(f'mesh vertices must lie within {MAX_COORD:g} m of the origin',
                           str(path))
    return mesh


def load_mesh_parts(directory):
    """
    Load a folder of PLY/OBJ/STL mesh parts as buildings [(name, [part paths], Trimesh)].

    Every *.ply, *.obj and *.stl file directly in the folder (any case; other files such as
    OBJ .mtl are ignored) is a part, in the map's ENU frame; parts are grouped per building
    by part_building (the stem up to the first '-'), concatenated and their vertices merged.
    Buildings come sorted by name. A building's trimesh has metadata['where'] naming its
    files, for error messages.
    """
    import trimesh
    d = pathlib.Path(directory)
    if not d.is_dir():
        raise RisouavError('expected a folder of PLY/OBJ/STL mesh parts', str(d))
    files = sorted(p for p in d.iterdir()
                   if p.is_file() and p.suffix.lower() in MESH_PART_SUFFIXES)
    if not files:
        raise RisouavError('the folder holds no mesh parts (*.ply, *.obj, *.stl)', str(d))
    groups = {}
    for f in files:
        groups.setdefault(part_building(f.name), []).append(f)
    out = []
    for name in sorted(groups):
        paths = groups[name]
        parts = [_load_part(p) for p in paths]
        mesh = trimesh.util.concatenate(parts) if len(parts) > 1 else parts[0]
        mesh.merge_vertices()
        mesh.metadata['where'] = f'{d}: building {name} ({", ".join(p.name for p in paths)})'
        out.append((name, paths, mesh))
    return out
