"""LoS world: exact closed-set segment tests against an analytic (rational) box reference."""

from fractions import Fraction

from hypothesis import example, given, HealthCheck, settings, strategies as st
import numpy as np
import pytest
import shapely
import trimesh

from risouav_planner.errors import RisouavError
from risouav_planner.scenario import load_scenario
from risouav_planner.world import _prism_mesh, World


def seg_meets_box(a, b, lo, hi):
    """Exact reference: does the closed segment a-b meet the closed box [lo, hi]? (rationals)."""
    t0, t1 = Fraction(0), Fraction(1)
    for k in range(3):
        ak, bk = Fraction(a[k]), Fraction(b[k])
        lk, hk = Fraction(lo[k]), Fraction(hi[k])
        d = bk - ak
        if d == 0:
            if ak < lk or ak > hk:
                return False
            continue
        ta, tb = (lk - ak) / d, (hk - ak) / d
        t0, t1 = max(t0, min(ta, tb)), min(t1, max(ta, tb))
        if t0 > t1:
            return False
    return True


def seg_meets_prism(a, b, ring, z0, z1, grow=0):
    """
    Exact reference: does the closed segment a-b meet the closed convex prism? (rationals).

    ring: the footprint's corners counter-clockwise, taken exactly as the floats they are;
    grow moves every face out (grow > 0) or in (grow < 0) by at least |grow|. Cyrus-Beck
    clipping against the faces' closed half-spaces n . x <= c.
    """
    pa, pb = [Fraction(x) for x in a], [Fraction(x) for x in b]
    corners = [(Fraction(x), Fraction(y)) for x, y in ring]
    faces = [((Fraction(0), Fraction(0), Fraction(-1)), -Fraction(z0)),
             ((Fraction(0), Fraction(0), Fraction(1)), Fraction(z1))]
    for (px, py), (qx, qy) in zip(corners, corners[1:] + corners[:1]):
        n = (qy - py, px - qx, Fraction(0))        # outward for a counter-clockwise ring
        faces.append((n, n[0] * px + n[1] * py))
    t0, t1 = Fraction(0), Fraction(1)
    for n, c in faces:
        c += Fraction(grow) * (abs(n[0]) + abs(n[1]) + abs(n[2]))   # >= |grow| |n|
        num = c - sum(nk * ak for nk, ak in zip(n, pa))
        den = sum(nk * (bk - ak) for nk, ak, bk in zip(n, pa, pb))
        if den == 0:
            if num < 0:
                return False
        elif den > 0:
            t1 = min(t1, num / den)
        else:
            t0 = max(t0, num / den)
        if t0 > t1:
            return False
    return True


GRAZING = 1e-9      # m, the band around a rotated footprint where rounding may decide
coord = st.integers(-12, 12)
point = st.tuples(coord, coord, st.integers(0, 12))


@st.composite
def box(draw):
    x0, y0 = draw(st.integers(-8, 6)), draw(st.integers(-8, 6))
    return (x0, y0, x0 + draw(st.integers(1, 6)), y0 + draw(st.integers(1, 6)),
            draw(st.integers(1, 10)))


def _ref(a, b, boxes):
    return np.array([not any(seg_meets_box(p, q, bx[:2] + (0,), bx[2:4] + (bx[4],))
                             for bx in boxes) for p, q in zip(a, b)])


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(box(), min_size=1, max_size=4),
       st.lists(st.tuples(point, point), min_size=1, max_size=40))
def test_segments_match_exact_box_reference(boxes, segs):
    # integer coordinates make grazing (corners, edges, faces, endpoints on walls) common
    w = World.from_boxes(boxes)
    a = np.array([s[0] for s in segs], float)
    b = np.array([s[1] for s in segs], float)
    ref = _ref([s[0] for s in segs], [s[1] for s in segs], boxes)
    np.testing.assert_array_equal(w.segments_clear(a, b), ref)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(point, point), min_size=1, max_size=40))
def test_non_convex_footprint_and_mesh_match_reference(segs):
    # L-shape = union of two boxes; as a footprint (triangulated convex pieces) and as a
    # non-convex watertight mesh (triangle soup + containment)
    boxes = [(-4, -4, 4, -1, 7), (-4, -1, -1, 5, 7)]
    ring = [(-4, -4), (4, -4), (4, -1), (-1, -1), (-1, 5), (-4, 5)]
    v, f = _prism_mesh(shapely.Polygon(ring), 7.0)
    mesh = trimesh.Trimesh(v, f, process=True)
    assert mesh.is_watertight and not mesh.is_convex
    a = np.array([s[0] for s in segs], float)
    b = np.array([s[1] for s in segs], float)
    ref = _ref([s[0] for s in segs], [s[1] for s in segs], boxes)
    poly_world = World.from_polygons([ring], [7.0])
    np.testing.assert_array_equal(poly_world.segments_clear(a, b), ref)
    mesh_world = World(meshes=[mesh])
    np.testing.assert_array_equal(mesh_world.segments_clear(a, b), ref)


@settings(max_examples=60, deadline=None)
@given(st.floats(0, 2 * np.pi), st.lists(st.tuples(point, point), min_size=1, max_size=30))
@example(0.0, [((9, 12, 0), (-9, -3, 0))])      # through the corner (-3, 2, 0): blocked
def test_rotated_box_footprint_matches_rotated_reference(angle, segs):
    # the reference clips against the very float corners the world is built from, exactly;
    # a rotated footprint's face planes are rounded in the world, so a segment within
    # GRAZING of the closed solid (touching, or just missing it) may go either way there,
    # while integer corners (angle 0) leave the world exact and every case is decided
    c, s = np.cos(angle), np.sin(angle)
    corners = np.array([[-3, -2], [3, -2], [3, 2], [-3, 2]], float) @ np.array([[c, s], [-s, c]])
    w = World.from_polygons([corners], [6.0])
    a = np.array([x[0] for x in segs], float)
    b = np.array([x[1] for x in segs], float)
    got = w.segments_clear(a, b)
    exact = bool(np.all(corners == np.round(corners)))
    ring = corners.tolist()
    for i, (p, q) in enumerate(segs):
        meets = seg_meets_prism(p, q, ring, 0, 6)
        if exact or meets == seg_meets_prism(p, q, ring, 0, 6, GRAZING) \
                == seg_meets_prism(p, q, ring, 0, 6, -GRAZING):
            assert got[i] == (not meets), (angle, p, q)


def _seg_box_distance(a, b, lo, hi, n=2001):
    t = np.linspace(0, 1, n)[:, None]
    p = a + t * (b - a)
    return float(np.linalg.norm(p - np.clip(p, lo, hi), axis=1).min())


def test_grazing_cases_touching_counts_as_blocked():
    w = World.from_boxes([(0, 0, 10, 10, 20), (30, 0, 30.001, 10, 20)])
    cases = [
        ((-5, -5, 5), (5, 5, 5), False),         # ends inside
        ((-5, 5, 5), (5, -5, 5), False),         # passes through the corner edge (x=0, y=0)
        ((-5, 5, 5), (5, -5.5, 5), True),        # misses the corner by a hair
        ((-5, 0, 25), (5, 0, 15), False),        # grazes the top edge at (0, 0, 20)
        ((-5, 0, 20), (15, 0, 20), False),       # slides along the top edge
        ((-5, 5, 20.0000001), (15, 5, 20.0000001), True),   # just above the roof
        ((-5, 5, 5), (0, 5, 5), False),          # ends exactly on the wall x = 0
        ((-5, 5, 5), (-1e-9, 5, 5), True),       # ends just before the wall
        ((25, 5, 5), (35, 5, 5), False),         # through the 1 mm thin building
        ((2, 2, 2), (8, 8, 8), False),           # wholly inside
        ((10, 10, 20), (10, 10, 20), False),     # a point on the corner
        ((-1, -1, 30), (12, 12, 30), True),      # above everything
    ]
    a = np.array([c[0] for c in cases], float)
    b = np.array([c[1] for c in cases], float)
    np.testing.assert_array_equal(w.segments_clear(a, b), [c[2] for c in cases])
    np.testing.assert_array_equal(w.segments_clear(b, a), [c[2] for c in cases])


@settings(max_examples=60, deadline=None)
@given(st.lists(box(), min_size=1, max_size=3),
       st.lists(st.tuples(st.floats(-12, 12), st.floats(-12, 12), st.floats(0, 12)),
                min_size=1, max_size=20), st.floats(0.1, 3))
def test_points_clear_matches_box_distance(boxes, pts, r):
    w = World.from_boxes(boxes)
    p = np.array(pts, float)
    d = np.min([np.linalg.norm(p - np.clip(p, bx[:2] + (0,), bx[2:4] + (bx[4],)), axis=1)
                for bx in boxes], axis=0)
    got = w.points_clear(p, r)
    decided = np.abs(d - r) > 1e-6
    np.testing.assert_array_equal(got[decided], (d > r)[decided])
    np.testing.assert_allclose(w.distance(p), d, atol=1e-6)


def test_points_clear_on_boxes_and_polygons_matches_prism_distance():
    # box pieces are decided on the grid, the rotated and L-shaped footprints through fcl: both
    # against the distance to the prisms from shapely (xy) and the roof height (z)
    rng = np.random.default_rng(11)
    rings = [[(0, 0), (12, 0), (12, 8), (0, 8)],                        # a box
             [(30, 0), (38, 6), (32, 14), (24, 8)],                     # rotated
             [(0, 30), (16, 30), (16, 36), (6, 36), (6, 46), (0, 46)],  # L-shaped
             [(40, 30), (52, 30), (52, 44), (40, 44)]]                  # a box
    heights = [20.0, 15.0, 25.0, 9.0]
    w = World.from_polygons(rings, heights)
    polys = [shapely.Polygon(r) for r in rings]
    p = rng.uniform([-10, -10, 0], [62, 56, 35], (3000, 3))
    for r in (0.5, 3.0, 7.5):
        d = np.min([np.hypot([poly.distance(shapely.Point(x, y)) for x, y in p[:, :2]],
                             np.maximum(p[:, 2] - h, 0.0))
                    for poly, h in zip(polys, heights)], axis=0)
        decided = np.abs(d - r) > 1e-6
        got = w.points_clear(p, r)
        np.testing.assert_array_equal(got[decided], (d > r)[decided])
        assert 0.2 < got.mean() < 0.95


@settings(max_examples=40, deadline=None)
@given(st.lists(box(), min_size=1, max_size=3),
       st.lists(st.tuples(point, point), min_size=1, max_size=15), st.floats(0.2, 2.5))
def test_sweeps_clear_matches_sampled_capsule_distance(boxes, segs, r):
    w = World.from_boxes(boxes)
    a = np.array([s[0] for s in segs], float)
    b = np.array([s[1] for s in segs], float)
    got = w.sweeps_clear(a, b, r)
    for i in range(len(a)):
        d = min(_seg_box_distance(a[i], b[i], np.array(bx[:2] + (0,), float),
                                  np.array(bx[2:4] + (bx[4],), float)) for bx in boxes)
        step = np.linalg.norm(b[i] - a[i]) / 2000
        if d > r + step + 1e-6:           # sampled distance overestimates by <= step
            assert got[i]
        elif d < r - 1e-6:
            assert not got[i]


def test_sweep_is_a_capsule_not_a_line():
    w = World.from_boxes([(0, 0, 10, 10, 20)])
    a, b = np.array([[-5.0, 11.0, 5.0]]), np.array([[15.0, 11.0, 5.0]])   # 1 m from the wall
    assert w.segments_clear(a, b)[0]
    assert w.sweeps_clear(a, b, 0.9)[0]
    assert not w.sweeps_clear(a, b, 1.1)[0]
    # diagonal past the corner (10, 10): distance 1 m at the closest point
    c = 10 + np.sqrt(0.5)
    a2, b2 = np.array([[c - 5, c + 5, 5.0]]), np.array([[c + 5, c - 5, 5.0]])
    assert w.sweeps_clear(a2, b2, 0.99)[0] and not w.sweeps_clear(a2, b2, 1.01)[0]
    # a capsule wholly inside a building is not free
    assert not w.sweeps_clear(np.array([[2.0, 2, 2]]), np.array([[3.0, 3, 3]]), 0.5)[0]


def test_dense_urban_world_bounds_and_queries(maps_dir):
    s = load_scenario(maps_dir / 'dense_urban')
    lo, hi = s.world.bounds
    assert lo[0] == -140 and hi[1] == 210 and 80 <= hi[2] <= 90
    assert s.world.contains_xy(np.array([[0.0, 0.0], [400.0, 0.0]])).tolist() == [True, False]
    # street canyon: along the y = 0 street at 5 m is free, across a block is not
    a = np.array([[-100.0, 0, 5], [0, -100, 5]])
    b = np.array([[300.0, 0, 5], [35, 100, 5]])
    assert s.world.segments_clear(a, b).tolist() == [True, False]


def test_bad_input_raises():
    w = World.from_boxes([(0, 0, 1, 1, 1)])
    with pytest.raises(RisouavError, match='finite'):
        w.segments_clear(np.array([[np.nan, 0, 0]]), np.array([[1.0, 1, 1]]))
    with pytest.raises(RisouavError, match=r'\(N, 3\)'):
        w.points_clear(np.zeros((3, 2)), 1.0)
    with pytest.raises(RisouavError, match='box 0'):
        World.from_boxes([(0, 0, 0, 1, 1)])
    with pytest.raises(RisouavError, match='no buildings'):
        World([])


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2 ** 32 - 1), st.sampled_from([0.5, 1.0, 4.0]))
def test_grid_index_over_many_buildings_matches_brute_force(seed, cell_scale):
    # a city of 150 boxes (integer corners on a grid whose cell side is an integer or a half:
    # segments run along cell borders, through cell corners, vertically, above roofs) against
    # the rational reference over every box: the grid's candidates must never miss one
    import risouav_planner.world_index as wi
    rng = np.random.default_rng(seed)
    x0 = rng.integers(-60, 60, 150)
    y0 = rng.integers(-60, 60, 150)
    boxes = [(int(x), int(y), int(x + rng.integers(1, 9)), int(y + rng.integers(1, 9)),
              int(rng.integers(1, 30))) for x, y in zip(x0, y0)]
    w = World.from_boxes(boxes)
    w._grid = wi.PieceGrid(w._lo, w._hi, cell=cell_scale * 8.0)
    n = 300
    a = rng.integers(-70, 70, (n, 3)).astype(float)
    b = rng.integers(-70, 70, (n, 3)).astype(float)
    a[:, 2] = np.abs(a[:, 2]) % 35
    b[:, 2] = np.abs(b[:, 2]) % 35
    b[:40, :2] = a[:40, :2]            # vertical segments
    b[40:80, 1] = a[40:80, 1]          # along y = const (often a cell border)
    b[80:100] = a[80:100]              # points
    ref = _ref(a.astype(int).tolist(), b.astype(int).tolist(), boxes)
    np.testing.assert_array_equal(w.segments_clear(a, b), ref)
    inside = [any(all(bx[k] <= p[k] <= bx[k + 2] for k in range(2)) and 0 <= p[2] <= bx[4]
                  for bx in boxes) for p in a.tolist()]
    np.testing.assert_array_equal(w.inside(a), inside)


def test_grid_city_of_boxes_matches_polygon_build():
    # the vectorised box build and the footprint build are two constructions of one city
    rng = np.random.default_rng(3)
    boxes = [(x * 20.0, y * 20.0, x * 20.0 + 12.5, y * 20.0 + 7.25, float(rng.integers(5, 40)))
             for x in range(8) for y in range(8)]
    fast = World.from_boxes(np.array(boxes))
    slow = World.from_polygons([shapely.box(*bx[:4]) for bx in boxes], [bx[4] for bx in boxes])
    a = rng.uniform([-10, -10, 0], [170, 170, 50], (4000, 3))
    b = rng.uniform([-10, -10, 0], [170, 170, 50], (4000, 3))
    np.testing.assert_array_equal(fast.segments_clear(a, b), slow.segments_clear(a, b))
    np.testing.assert_array_equal(fast.inside(a), slow.inside(a))
    assert fast.num_buildings == slow.num_buildings == 64
    assert len(fast.faces) == 12 * 64
    np.testing.assert_allclose(fast.distance(a[:50]), slow.distance(a[:50]), atol=1e-6)
