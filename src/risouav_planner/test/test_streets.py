"""
Street routing and route resampling (risouav_planner.streets).

Routing is checked against Floyd-Warshall written here over all pairs of a small random
graph with one-way streets; resampling against the constraints computed independently
(chord lengths, chord speeds, the path's distance to the route polyline by shapely).
"""


import numpy as np
import pytest
from shapely.geometry import LineString, Point

from risouav_planner import streets
from risouav_planner.errors import RisouavError


def grid_graph(seed=1, n=5, spacing=60.0):
    """Build an n x n street grid, random class/maxspeed per edge, a quarter one-way."""
    rng = np.random.default_rng(seed)
    nodes = {i * n + j + 1: (j * spacing, i * spacing) for i in range(n) for j in range(n)}
    edges = []
    for i in range(n):
        for j in range(n):
            k = i * n + j + 1
            for di, dj in ((0, 1), (1, 0)):
                if i + di < n and j + dj < n:
                    m = (i + di) * n + j + dj + 1
                    speed = [None, 30.0, 50.0, 20.0][rng.integers(4)]
                    hw = ['residential', 'primary', 'service'][rng.integers(3)]
                    ow = bool(rng.random() < 0.25)
                    u, v = (k, m) if rng.random() < 0.5 else (m, k)
                    edges.append((u, v, spacing, speed, hw, ow))
    return streets.StreetGraph(nodes, edges)


def floyd_warshall(graph, cap):
    """All-pairs fastest times (s) by Floyd-Warshall, speeds as the module documents."""
    ids = sorted(graph.nodes)
    index = {k: i for i, k in enumerate(ids)}
    d = np.full((len(ids), len(ids)), np.inf)
    np.fill_diagonal(d, 0.0)
    for u, v, length, tag, hw, ow in graph.edges:
        kmh = tag if tag is not None else streets.DEFAULT_SPEED_KMH[hw]
        t = length / min(kmh / 3.6, cap)
        d[index[u], index[v]] = min(d[index[u], index[v]], t)
        if not ow:
            d[index[v], index[u]] = min(d[index[v], index[u]], t)
    for k in range(len(ids)):
        d = np.minimum(d, d[:, k:k + 1] + d[k:k + 1, :])
    return ids, d


def test_routing_matches_floyd_warshall():
    g = grid_graph()
    cap = 9.0
    ids, dist = floyd_warshall(g, cap)
    allowed = {(u, v) for u, v, *_r, ow in g.edges} | \
        {(v, u) for u, v, *_r, ow in g.edges if not ow}
    checked = unreachable = 0
    for a in ids:
        for b in ids:
            if a == b:
                continue
            ia, ib = ids.index(a), ids.index(b)
            if not np.isfinite(dist[ia, ib]):
                with pytest.raises(RisouavError, match='no drivable path'):
                    streets.shortest_path(g, g.nodes[a], g.nodes[b], speed_cap=cap)
                unreachable += 1
                continue
            p = streets.shortest_path(g, g.nodes[a], g.nodes[b], speed_cap=cap)
            assert p.duration == pytest.approx(dist[ia, ib], rel=1e-12)
            assert p.nodes[0] == a and p.nodes[-1] == b
            assert all((u, v) in allowed for u, v in zip(p.nodes[:-1], p.nodes[1:]))
            checked += 1
    assert checked > 10 and unreachable > 0   # seed 1: a corner cut off by one-way streets


def test_one_speed_and_snapping():
    g = grid_graph()
    p = streets.shortest_path(g, (0.0, 0.0), (240.0, 240.0), speed=5.0)
    # with one speed the fastest path is a shortest one; one-way streets may lengthen it
    assert p.duration == pytest.approx(p.length / 5.0)
    assert p.length >= 480.0 - 1e-9
    with pytest.raises(RisouavError, match='snap distance'):
        streets.shortest_path(g, (-60.0, -60.0), (240.0, 240.0))
    with pytest.raises(RisouavError, match='same street node'):
        streets.shortest_path(g, (1.0, 1.0), (-1.0, 2.0))


def l_path(speed=8.0):
    """200 m east then 150 m north, one speed."""
    xy = np.array([[0.0, 0.0], [100.0, 0.0], [200.0, 0.0], [200.0, 150.0]])
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    return streets.StreetPath(xy, s / speed, [1, 2, 3, 4])


@pytest.mark.parametrize('radius,v_max', [(15.0, 12.0), (10.0, 12.0), (20.0, 9.0)])
def test_resample_constraints(radius, v_max):
    path = l_path(speed=0.75 * v_max)
    pts, times, tol = streets.resample(path, radius, v_max)
    assert np.allclose(pts[0], [0, 0]) and np.allclose(pts[-1], [200, 150])
    chords = np.hypot(*np.diff(pts, axis=0).T)
    assert (chords >= 2 * radius - 1e-9).all()
    assert (chords / times <= 0.75 * v_max + 1e-9).all()
    assert np.sum(times) == pytest.approx(path.duration)
    # the corner is kept (within the tolerance) and the street stays near the legs
    route = LineString(pts)
    assert Point(200, 0).distance(route) <= tol + 1e-9
    for s in np.linspace(0, path.length, 200):
        assert LineString(path.xy).interpolate(s).distance(route) <= tol + 1e-9
    assert streets.spheres_disjoint(pts, radius)


def test_resample_avoids_forbidden_points_and_short_routes():
    path = l_path()
    pts, _t, _tol = streets.resample(path, 15.0, 12.0,
                                     allowed=lambda xy: ~((xy[:, 0] > 40) & (xy[:, 0] < 90)))
    assert not ((pts[:, 0] > 40) & (pts[:, 0] < 90)).any()
    short = streets.StreetPath(np.array([[0.0, 0.0], [20.0, 0.0]]), np.array([0.0, 3.0]),
                               [1, 2])
    with pytest.raises(RisouavError, match='at least 2 r'):
        streets.resample(short, 15.0, 12.0)


def test_street_route_speed_checks():
    g = grid_graph()
    with pytest.raises(RisouavError, match='above what the UAV can follow'):
        streets.street_route(g, (0, 0), (240, 240), 15.0, 12.0, speed=10.0)
    pts, times, path, _ = streets.street_route(g, (0, 0), (240, 240), 15.0, 12.0)
    assert max(np.hypot(*np.diff(pts, axis=0).T) / times) <= 9.0 + 1e-9
    assert np.sum(times) == pytest.approx(path.duration)


def test_replace_block_keeps_the_rest():
    text = ('# head\nname: x\n\nroute:\n  # old\n  points: [[0, 0], [1, 1]]\n'
            '  segment_times: [1]\n\n# about the uav\nuav:\n  start: [0, 0, 1]  # here\n')
    out = streets.replace_block(text, 'route', 'route:\n  points: [[5, 5]]\n')
    assert out == ('# head\nname: x\n\nroute:\n  points: [[5, 5]]\n\n# about the uav\n'
                   'uav:\n  start: [0, 0, 1]  # here\n')
    out = streets.replace_block(out, 'uav', 'uav:\n  start: [1, 2, 3]\n')
    assert out.endswith('# about the uav\nuav:\n  start: [1, 2, 3]\n')
    assert streets.replace_block('a: 1\n', 'route', 'route: {}\n') == 'a: 1\n\nroute: {}\n'
