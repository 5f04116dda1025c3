"""
Open meshes: a per-material split city, open at the bottom, against exact references.

The city is made here (integer coordinates, gabled and flat roofs, 2-3 part files per
building, no bottom faces) into tmp_path. LoS is checked against a rational segment-triangle
intersection over every triangle (coplanar overlaps included) plus the prism rule for the
endpoints; inside against the prism rule on the footprints the generator knows.
"""

from fractions import Fraction
import math
import pathlib
import time

import numpy as np
import pytest
import shapely
import trimesh
import yaml

from risouav_planner.errors import RisouavError
from risouav_planner.scenario import load_scenario
from risouav_planner.world import load_mesh, load_mesh_parts, part_building, World

MAPS = pathlib.Path(__file__).resolve().parents[3] / 'maps'
PITCH = 40          # lot pitch (m): street centre lines at x, y = 40 k


# ------------------------------------------------------------------------------ the city
def _grid_quad(p0, p1, p3, nu, nv):
    """Triangles of the parallelogram p0, p1, p0 + p3 - p0 ... split into nu x nv quads."""
    p0, p1, p3 = (np.asarray(p, float) for p in (p0, p1, p3))
    du, dv = (p1 - p0) / nu, (p3 - p0) / nv
    out = []
    for i in range(nu):
        for j in range(nv):
            a = p0 + i * du + j * dv
            b, c, d = a + du, a + du + dv, a + dv
            out += [(a, b, c), (a, c, d)]
    return out


def _walls(rect, h, nu=2, nz=2):
    """Vertical walls of an axis-aligned rectangle from z = 0 to h (no bottom, no top)."""
    x0, y0, x1, y1 = rect
    corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
    out = []
    for (ax, ay), (bx, by) in zip(corners, corners[1:] + corners[:1]):
        out += _grid_quad((ax, ay, 0), (bx, by, 0), (ax, ay, h), nu, nz)
    return out


def _flat(rect, h):
    x0, y0, x1, y1 = rect
    return _grid_quad((x0, y0, h), (x1, y0, h), (x0, y1, h), 2, 1)


def gabled(rect, eave, ridge, n=2):
    """Parts {material: triangles} of a gabled house, ridge along x at the middle of y."""
    x0, y0, x1, y1 = rect
    ym = (y0 + y1) // 2
    long_walls = (_grid_quad((x0, y0, 0), (x1, y0, 0), (x0, y0, eave), 2 * n, n)
                  + _grid_quad((x1, y1, 0), (x0, y1, 0), (x1, y1, eave), 2 * n, n))
    gables = []
    for x, ya, yb in ((x0, y1, y0), (x1, y0, y1)):
        gables += _grid_quad((x, ya, 0), (x, yb, 0), (x, ya, eave), 2, n)
        gables.append(((x, ya, eave), (x, yb, eave), (x, ym, ridge)))
    roof = (_grid_quad((x0, y0, eave), (x1, y0, eave), (x0, ym, ridge), 2 * n, 1)
            + _grid_quad((x1, y1, eave), (x0, y1, eave), (x1, ym, ridge), 2 * n, 1))
    return {'itu_brick': long_walls, 'itu_concrete': gables, 'itu_metal': roof}


def make_city():
    """
    Make the buildings [(stem, {material: triangles}, footprint rectangles, top)] of 6 x 5 lots.

    Lot (i, j) is [40 i, 40 i + 40] x [40 j, 40 j + 40]; buildings keep 8 m from its edge, so
    streets 16 m wide run along x, y = 40 k. Mostly gabled houses; a few flat blocks with a
    glass ground floor, an L-shaped block, and one stem with two separate blocks.
    """
    rng = np.random.default_rng(16)
    city = []
    for i in range(6):
        for j in range(5):
            x0 = PITCH * i + 8 + int(rng.integers(0, 3))
            y0 = PITCH * j + 8 + int(rng.integers(0, 3))
            w = 2 * int(rng.integers(6, 11))            # even: the ridge is on the grid
            d = 2 * int(rng.integers(5, 8))
            rect = (x0, y0, x0 + w, y0 + d)
            stem = f'building_{len(city):02d}'
            kind = (i * 5 + j) % 7
            if kind == 3:           # flat block: glass ground floor, concrete above
                h = int(rng.integers(14, 34))
                parts = {'itu_glass': _walls(rect, 4), 'itu_concrete':
                         [tuple((x, y, z + 4) for x, y, z in t) for t in _walls(rect, h - 4)],
                         'itu_metal': _flat(rect, h)}
                city.append((stem, parts, [rect], h))
            elif kind == 5 and j % 2 == 0:     # L-shaped, flat roof (non-convex footprint)
                h = int(rng.integers(10, 26))
                xa, ya, xb, yb = rect
                xm, ymid = xa + 8, ya + 6
                ring = [(xa, ya), (xb, ya), (xb, ymid), (xm, ymid), (xm, yb), (xa, yb)]
                walls = []
                for (ax, ay), (bx, by) in zip(ring, ring[1:] + ring[:1]):
                    walls += _grid_quad((ax, ay, 0), (bx, by, 0), (ax, ay, h), 1, 2)
                roof = (_grid_quad((xa, ya, h), (xb, ya, h), (xa, ymid, h), 2, 1)
                        + _grid_quad((xa, ymid, h), (xm, ymid, h), (xa, yb, h), 1, 1))
                city.append((stem, {'itu_concrete': walls, 'itu_metal': roof},
                             [(xa, ya, xb, ymid), (xa, ymid, xm, yb)], h))
            elif kind == 6:         # two separate gabled blocks under one stem
                a = (x0, y0, x0 + 8, y0 + 10)
                b = (x0 + 12, y0, x0 + 20, y0 + 10)
                e, r = int(rng.integers(6, 12)), 4
                pa, pb = gabled(a, e, e + r, 1), gabled(b, e, e + r, 1)
                city.append((stem, {k: pa[k] + pb[k] for k in pa}, [a, b], e + r))
            else:
                eave = int(rng.integers(6, 30))
                ridge = eave + int(rng.integers(3, 9))
                city.append((stem, gabled(rect, eave, ridge), [rect], ridge))
    # a stem without '-' is a building of its own: an open kiosk in one file
    rect = (PITCH * 6 + 8, 8, PITCH * 6 + 14, 14)
    city.append(('kiosk', {None: _walls(rect, 3, 1, 1) + _flat(rect, 3)}, [rect], 3))
    return city


FORMATS = ['ply', 'obj', 'stl']


def write_city(city, folder):
    """Write every part as its own file (PLY, OBJ and STL mixed) into folder."""
    folder.mkdir(parents=True, exist_ok=True)
    for b, (stem, parts, _rects, _top) in enumerate(city):
        for m, (material, tris) in enumerate(sorted(parts.items(), key=lambda kv: str(kv[0]))):
            v = np.asarray(tris, float).reshape(-1, 3)
            mesh = trimesh.Trimesh(v, np.arange(len(v)).reshape(-1, 3), process=True)
            name = stem if material is None else f'{stem}-{material}'
            mesh.export(str(folder / f'{name}.{FORMATS[(b + m) % 3]}'))
    (folder / 'README.txt').write_text('not a mesh part\n')
    return folder


def city_triangles(city):
    return [tuple(tuple(Fraction(int(c)) for c in p) for p in t)
            for _s, parts, _r, _h in city for tris in parts.values() for t in tris]


# ----------------------------------------------------------------- the exact references
def _sub(p, q):
    return (p[0] - q[0], p[1] - q[1], p[2] - q[2])


def _cross(p, q):
    return (p[1] * q[2] - p[2] * q[1], p[2] * q[0] - p[0] * q[2], p[0] * q[1] - p[1] * q[0])


def _dot(p, q):
    return p[0] * q[0] + p[1] * q[1] + p[2] * q[2]


def _orient2(a, b, c):
    return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])


def _in_tri2(p, a, b, c):
    s = (_orient2(a, b, p), _orient2(b, c, p), _orient2(c, a, p))
    return all(x >= 0 for x in s) or all(x <= 0 for x in s)


def _on_seg2(p, a, b):
    return (_orient2(a, b, p) == 0 and min(a[0], b[0]) <= p[0] <= max(a[0], b[0])
            and min(a[1], b[1]) <= p[1] <= max(a[1], b[1]))


def _segs_meet2(a, b, c, d):
    o1, o2 = _orient2(a, b, c), _orient2(a, b, d)
    o3, o4 = _orient2(c, d, a), _orient2(c, d, b)
    if ((o1 > 0 and o2 < 0) or (o1 < 0 and o2 > 0)) and \
            ((o3 > 0 and o4 < 0) or (o3 < 0 and o4 > 0)):
        return True
    return (_on_seg2(c, a, b) or _on_seg2(d, a, b) or _on_seg2(a, c, d)
            or _on_seg2(b, c, d))


def seg_meets_triangle(a, b, tri):
    """Exact: does the closed segment a-b meet the closed triangle? (rationals)."""
    v0, v1, v2 = tri
    n = _cross(_sub(v1, v0), _sub(v2, v0))
    if n == (0, 0, 0):
        return False                     # the generator makes none
    da, db = _dot(n, _sub(a, v0)), _dot(n, _sub(b, v0))
    if (da > 0 and db > 0) or (da < 0 and db < 0):
        return False
    k = max(range(3), key=lambda i: abs(n[i]))     # drop the dominant axis of the normal
    keep = [i for i in range(3) if i != k]

    def pr(p):
        return (p[keep[0]], p[keep[1]])

    t2 = [pr(v) for v in tri]
    if da == 0 and db == 0:              # coplanar: a 2-D segment-triangle test
        if _in_tri2(pr(a), *t2) or _in_tri2(pr(b), *t2):
            return True
        return any(_segs_meet2(pr(a), pr(b), t2[i], t2[(i + 1) % 3]) for i in range(3))
    t = da / (da - db)
    p = tuple(a[i] + t * (b[i] - a[i]) for i in range(3))
    return _in_tri2(pr(p), *t2)


def in_prism(p, rects, top):
    """Exact prism rule: p in the closed union of the footprint rectangles, 0 <= z <= top."""
    return 0 <= p[2] <= top and any(r[0] <= p[0] <= r[2] and r[1] <= p[1] <= r[3]
                                    for r in rects)


class Oracle:
    """The exact LoS of a city: the rational triangle test and the endpoint prism rule."""

    def __init__(self, city):
        self.city = city
        self.tris = city_triangles(city)
        arr = np.array([[[float(c) for c in p] for p in t] for t in self.tris])
        self.lo, self.hi = arr.min(axis=1), arr.max(axis=1)

    def clear(self, a, b):
        fa, fb = np.asarray(a, float), np.asarray(b, float)
        if any(in_prism(p, r, h) for p in (a, b) for _s, _p, r, h in self.city):
            return False
        slo, shi = np.minimum(fa, fb), np.maximum(fa, fb)
        cand = np.flatnonzero((self.lo <= shi).all(axis=1) & (self.hi >= slo).all(axis=1))
        qa, qb = tuple(Fraction(x) for x in a), tuple(Fraction(x) for x in b)
        return not any(seg_meets_triangle(qa, qb, self.tris[i]) for i in cand)


@pytest.fixture(scope='module')
def city():
    return make_city()


@pytest.fixture(scope='module')
def city_dir(city, tmp_path_factory):
    return write_city(city, tmp_path_factory.mktemp('open_city') / 'parts')


@pytest.fixture(scope='module')
def world(city_dir):
    return World.from_files(mesh_parts=city_dir, where='open city')


# ---------------------------------------------------------------------------------- tests
def test_parts_group_per_building_and_none_is_watertight(city, city_dir):
    assert part_building('building_12-itu_concrete.ply') == 'building_12'
    assert part_building('building_12-itu-glass.ply') == 'building_12'
    assert part_building('kiosk.stl') == 'kiosk'
    files = sorted(p.suffix for p in city_dir.iterdir())
    assert {'.ply', '.obj', '.stl'} <= set(files)
    buildings = load_mesh_parts(city_dir)
    assert [b[0] for b in buildings] == sorted(stem for stem, *_ in city)
    for name, paths, mesh in buildings:
        assert len(paths) >= (1 if name == 'kiosk' else 2)
        assert not mesh.is_watertight, name
    # the single-mesh path keeps refusing an open mesh
    with pytest.raises(RisouavError, match='watertight'):
        load_mesh(buildings[0][1][0])


def _grazing_segments(city, rng):
    """Segments along edges, through vertices, ending on walls, over roofs, inside (ints)."""
    segs = []
    for _stem, parts, rects, top in city:
        x0, y0, x1, y1 = rects[0]
        ym = (y0 + y1) // 2
        tris = [t for tr in parts.values() for t in tr]
        verts = sorted({tuple(int(c) for c in p) for t in tris for p in t})
        for _ in range(3):      # through a vertex, from outside to beyond
            v = verts[int(rng.integers(len(verts)))]
            a = (v[0] + int(rng.integers(-15, 16)), v[1] + int(rng.integers(-15, 16)),
                 int(rng.integers(0, 45)))
            segs.append((a, tuple(2 * v[k] - a[k] for k in range(3))))
            segs.append((a, v))                                 # ending on the vertex
        segs += [
            ((x0 - 5, ym, top), (x1 + 5, ym, top)),             # along the ridge / roof
            ((x0 - 5, ym, top + 1), (x1 + 5, ym, top + 1)),     # just above it
            ((x0 - 5, y0, 3), (x1 + 5, y0, 3)),                 # along a wall face
            ((x0 - 5, y0 - 1, 3), (x1 + 5, y0 - 1, 3)),         # 1 m in front of it
            ((x0, y0 - 6, 0), (x0, y1 + 6, 0)),                 # along the bottom edge
            ((x0 - 6, y0 - 6, 2), (x0, y0, 2)),                 # ending on a corner edge
            ((x0 - 6, ym, 2), (x0, ym, 2)),                     # ending on a wall
            ((x0 - 6, ym, 2), (x0 - 1, ym, 2)),                 # ending 1 m before it
            ((x0 + 1, y0 + 1, 1), (x1 - 1, y1 - 1, 1)),         # wholly inside
            ((x0 + 1, y0 + 1, 1), (x1 + 9, y1 + 9, 60)),        # leaving through the roof
            ((x0 + 2, y0 + 2, 80), (x0 + 2, y0 + 2, 0)),        # vertical through the roof
            ((x0, y0, top + 7), (x1, y1, top + 7)),             # above everything
        ]
    return segs


def _wedge_segments(city):
    """Along a gabled roof, above its slope but below the ridge: clear though in the prism."""
    segs = []
    for _stem, parts, rects, top in city:
        if 'itu_brick' not in parts or len(rects) != 1:
            continue
        x0, y0, x1, y1 = rects[0]
        ym = (y0 + y1) // 2
        eave = min(p[2] for t in parts['itu_metal'] for p in t)
        # the slope at y0 + 1 is eave + (top - eave) / (ym - y0) < eave + top - eave = top
        z = eave + math.ceil((top - eave) / (ym - y0)) + 1
        if z < top:
            segs.append(((x0 - 4, y0 + 1, z), (x1 + 4, y0 + 1, z)))
    return segs


def test_segments_clear_matches_the_exact_reference(city, world):
    rng = np.random.default_rng(7)
    oracle = Oracle(city)
    segs = _grazing_segments(city, rng)
    wedge = _wedge_segments(city)
    assert len(wedge) >= 5
    n = 150                               # random segments over the city
    a = rng.integers([-10, -10, 0], [260, 220, 45], (n, 3))
    b = a + rng.integers(-60, 61, (n, 3))
    b[:, 2] = np.clip(b[:, 2], 0, 60)
    segs += wedge + [(tuple(p), tuple(q)) for p, q in zip(a.tolist(), b.tolist())]
    pa = np.array([s[0] for s in segs], float)
    pb = np.array([s[1] for s in segs], float)
    ref = np.array([oracle.clear(p, q) for p, q in segs])
    got = world.segments_clear(pa, pb)
    bad = np.flatnonzero(got != ref)
    assert bad.size == 0, [(segs[i], bool(ref[i])) for i in bad[:10]]
    np.testing.assert_array_equal(world.segments_clear(pb, pa), ref)
    # every kind occurs: blocked and clear, and the wedges are clear (LoS not from the prism)
    assert 0.2 < ref.mean() < 0.8 and len(segs) >= 400
    assert world.segments_clear(np.array([w[0] for w in wedge], float),
                                np.array([w[1] for w in wedge], float)).all()


def numpy_moller_trumbore(a, b, tri):
    """Test a -> b against triangles in numpy: the kernel's float operations, in its order."""
    def dot(x, y):
        return (x[..., 0] * y[..., 0] + x[..., 1] * y[..., 1]) + x[..., 2] * y[..., 2]
    v0 = tri[None, :, 0]
    e1, e2 = tri[None, :, 1] - v0, tri[None, :, 2] - v0
    out = np.zeros(len(a), bool)
    for s in range(0, len(a), 200):
        sa = a[s:s + 200]
        d = (b[s:s + 200] - sa)[:, None]
        pvec = np.cross(d, e2)
        det = dot(pvec, e1)
        tvec = sa[:, None] - v0
        qvec = np.cross(tvec, e1)
        sgn = np.sign(det)
        det = det * sgn
        u, v, t = dot(tvec, pvec) * sgn, dot(d, qvec) * sgn, dot(qvec, e2) * sgn
        hit = (det > 0) & (u >= 0) & (v >= 0) & (u + v <= det) & (t >= 0) & (t <= det)
        out[s:s + len(sa)] = hit.any(axis=1)
    return out


def test_kernel_is_the_numpy_moller_trumbore_on_floats(city, world):
    # non-integer segments near the triangles: the compiled test and the numpy one must decide
    # alike (the same float operations), whatever rounding does
    rng = np.random.default_rng(3)
    tri = world.open_triangles
    pick = tri[rng.integers(len(tri), size=3000)]
    w = rng.dirichlet([1, 1, 1], 3000)
    target = np.einsum('nk,nkj->nj', w, pick)             # points on triangles
    a = target + rng.normal(0, 8, (3000, 3))
    b = a + (target - a) * rng.choice([1.0, 1.0 + 1e-12, 1.0 - 1e-12, 2.0], (3000, 1))
    a[:, 2], b[:, 2] = np.abs(a[:, 2]), np.abs(b[:, 2])
    hit = numpy_moller_trumbore(a, b, tri)
    ends = world.inside(a) | world.inside(b)
    np.testing.assert_array_equal(world.segments_clear(a, b), ~(hit | ends))


def test_inside_matches_the_prism_rule(city, world):
    rng = np.random.default_rng(5)
    pts = np.vstack([rng.integers([-10, -10, 0], [260, 220, 45], (1500, 3)),
                     rng.uniform([-10, -10, 0], [260, 220, 45], (1500, 3))])
    # points on footprint edges and roofs: from the generator's rectangles
    for _s, _p, rects, top in city:
        x0, y0, x1, y1 = rects[0]
        pts = np.vstack([pts, [[x0, y0, top], [x1, (y0 + y1) / 2, 0], [x0 - 1e-9, y0, 1],
                               [x0, y0, top + 1e-9], [(x0 + x1) / 2, (y0 + y1) / 2, top]]])
    feet = [(shapely.union_all([shapely.box(*r) for r in rects]), top)
            for _s, _p, rects, top in city]
    ref = [any(0 <= z <= top and f.covers(shapely.Point(x, y)) for f, top in feet)
           for x, y, z in pts.tolist()]
    np.testing.assert_array_equal(world.inside(pts), ref)
    assert 0.05 < np.mean(ref) < 0.6
    assert world.num_buildings == len(city)


def _prism_distance(p, city):
    q = shapely.Point(p[0], p[1])
    best = math.inf
    for _s, _p, rects, top in city:
        dxy = min(shapely.box(*r).distance(q) for r in rects)
        dz = max(0.0, p[2] - top)
        best = min(best, math.hypot(dxy, dz) if dxy > 0 or dz > 0 else 0.0)
    return best


def _scenario(tmp_path, city_dir):
    doc = yaml.safe_load((MAPS / 'dense_urban' / 'scenario.yaml').read_text())
    doc['name'] = 'open_city'
    doc['map'] = {'mesh_parts': 'parts', 'bounds': [[-40.0, -40.0], [300.0, 240.0]]}
    doc['base_stations'] = [{'id': 'bs0', 'position': [-30.0, -30.0, 60.0],
                             'tx_power_dbm': 30.0}]
    doc['route'] = {'id': 'open', 'mt_height': 1.5,
                    'points': [[0, 0], [40, 0], [80, 0], [80, 40], [80, 80], [120, 80],
                               [160, 80], [160, 120]],
                    'segment_times': [6.5, 6.5, 6.5, 6.5, 6.5, 6.5, 6.5]}
    doc['uav']['start'] = [0.0, -8.0, 50.0]
    root = tmp_path / 'open_city'
    root.mkdir()
    (root / 'parts').symlink_to(city_dir, target_is_directory=True)
    (root / 'scenario.yaml').write_text(yaml.safe_dump(doc))
    return root


def test_open_city_scenario_loads_and_plans(city, city_dir, tmp_path):
    from risouav_planner.stage1.planner import plan_tube
    sc = load_scenario(_scenario(tmp_path, city_dir))
    assert sc.world.num_buildings == len(city)
    tube = plan_tube(sc, rng=np.random.default_rng(sc.planner.seed), retries=2)
    oracle = Oracle(city)
    c = sc.limits.clearance
    for k, centre in enumerate(tube.centres):
        assert not any(in_prism(tuple(Fraction(x) for x in centre), r, h)
                       for _s, _p, r, h in city), k
        assert _prism_distance(centre, city) > c, k
    # the links of eq. (11) at every route point after the start, by the exact reference
    mt = sc.route_points_3d
    bs = {b.id: b.position for b in sc.base_stations}
    for k in range(1, len(tube.centres)):
        q = tuple(float(x) for x in tube.centres[k])
        assert oracle.clear(tuple(bs[tube.bs_ids[k]].tolist()), q), k
        assert oracle.clear(q, tuple(float(x) for x in mt[k])), k


def test_a_watertight_merged_building_is_a_closed_solid(tmp_path):
    # a box split into walls + roof and a bottom: merged, it is closed and goes the closed
    # way (a convex piece); beside it an open house. The same exact reference holds for both.
    rect = (0, 0, 6, 4)
    roof = _grid_quad((0, 0, 5), (6, 0, 5), (0, 4, 5), 1, 1)
    box = {'itu_concrete': _walls(rect, 5, 1, 1) + roof,
           'itu_ground': [tuple((x, y, 0) for x, y, _z in t[::-1]) for t in roof]}
    house = gabled((12, 0, 20, 6), 4, 7, 1)
    city = [('box', box, [rect], 5), ('house', house, [(12, 0, 20, 6)], 7)]
    world = World.from_files(mesh_parts=write_city(city, tmp_path / 'parts'))
    closed = [m.is_watertight for _n, _p, m in load_mesh_parts(tmp_path / 'parts')]
    assert closed == [True, False]
    assert world.num_buildings == 2 and len(world._soups) == 0
    assert len(world.open_triangles) == sum(len(t) for t in house.values())
    rng = np.random.default_rng(2)
    a = rng.integers([-3, -3, 0], [24, 10, 10], (300, 3))
    b = rng.integers([-3, -3, 0], [24, 10, 10], (300, 3))
    oracle = Oracle(city)
    ref = [oracle.clear(tuple(p), tuple(q)) for p, q in zip(a.tolist(), b.tolist())]
    np.testing.assert_array_equal(world.segments_clear(a.astype(float), b.astype(float)), ref)
    ref_in = [any(in_prism(p, r, h) for _s, _q, r, h in city) for p in a.tolist()]
    np.testing.assert_array_equal(world.inside(a.astype(float)), ref_in)


def test_bad_mesh_part_folders_raise_naming_the_file(tmp_path, city_dir):
    empty = tmp_path / 'empty'
    empty.mkdir()
    (empty / 'notes.txt').write_text('no meshes here')
    with pytest.raises(RisouavError, match='no mesh parts'):
        World.from_files(mesh_parts=empty)
    with pytest.raises(RisouavError, match='folder'):
        World.from_files(mesh_parts=tmp_path / 'missing')
    junk = tmp_path / 'junk'
    junk.mkdir()
    rng = np.random.default_rng(0)
    for ext in FORMATS:
        (junk / f'building_1-x.{ext}').write_bytes(rng.bytes(300))
        with pytest.raises(RisouavError, match=rf'building_1-x\.{ext}'):
            World.from_files(mesh_parts=junk)
        (junk / f'building_1-x.{ext}').unlink()
    nan = tmp_path / 'nan'
    nan.mkdir()
    (nan / 'building_2-roof.ply').write_text(
        'ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n'
        'property float z\nelement face 1\nproperty list uchar int vertex_indices\n'
        'end_header\n0 0 5\n1 0 nan\n0 1 5\n3 0 1 2\n')
    with pytest.raises(RisouavError, match=r'building_2-roof\.ply.*finite'):
        World.from_files(mesh_parts=nan)
    walls = tmp_path / 'walls'       # an open building without a roof has no footprint
    walls.mkdir()
    v = np.asarray(_walls((0, 0, 4, 4), 3), float).reshape(-1, 3)
    trimesh.Trimesh(v, np.arange(len(v)).reshape(-1, 3)).export(str(walls / 'shed-wall.ply'))
    with pytest.raises(RisouavError, match=r'shed-wall\.ply.*non-vertical'):
        World.from_files(mesh_parts=walls)
    # through the scenario loader: the field and the file
    root = _scenario(tmp_path, city_dir)
    doc = yaml.safe_load((root / 'scenario.yaml').read_text())
    doc['map']['mesh_parts'] = 'nowhere'
    (root / 'scenario.yaml').write_text(yaml.safe_dump(doc))
    with pytest.raises(RisouavError, match='nowhere'):
        load_scenario(root)
    doc['map']['mesh_parts'] = 5
    (root / 'scenario.yaml').write_text(yaml.safe_dump(doc))
    with pytest.raises(RisouavError, match='map.mesh_parts'):
        load_scenario(root)


def test_segments_clear_rate_on_the_open_city(world, capsys):
    rng = np.random.default_rng(1)
    a = rng.uniform([-10, -10, 0], [260, 220, 45], (50_000, 3))
    b = a + rng.uniform(-150, 150, (50_000, 3))
    b[:, 2] = np.clip(b[:, 2], 0, 60)
    world.segments_clear(a[:10], b[:10])             # compile / load the kernels
    t0 = time.perf_counter()
    clear = world.segments_clear(a, b)
    dt = time.perf_counter() - t0
    with capsys.disabled():
        print(f'\nopen city ({world.num_buildings} buildings, {len(world.open_triangles)} '
              f'triangles): {len(a) / dt:,.0f} segments/s, {clear.mean():.2f} clear')
    assert 0.05 < clear.mean() < 0.95
