"""
The street graph of an imported city (streets.json) and ambulance routes on it.

streets.json (written by osm.py's import): ``{"format": "risouav-streets", "version": 1,
"origin": {lat, lon, alt}, "bounds": [[xmin, ymin], [xmax, ymax]], "nodes": [[osm id, x, y],
...], "edges": [[u, v, length m, maxspeed km/h or null, highway, oneway, way id], ...]}`` in
the scenario's ENU metres; an edge with oneway true is driven u -> v only.

Routing (networkx, Dijkstra on travel time): from and to snap to the nearest graph node
within SNAP_DISTANCE (50 m). Each edge's speed is its maxspeed, or for an untagged edge
DEFAULT_SPEED_KMH of its highway class (30 km/h residential, 50 primary, ...), or one speed
for all (--speed); never more than the UAV can follow: at most SPEED_MARGIN (0.75) x V_max.

Resampling into route points R[k] the planner takes (resample): a dynamic programme over
points every 1 m along the path (and its vertices) choosing the fewest legs such that each leg
is a chord of at least 2 r (the paper's spheres of radius r must not overlap), at most
max_leg (default 6 r), and the path between its ends stays within TOLERANCE (3 m) of it, so
the straight legs the ambulance of route.py drives stay on the street and the corners are
kept; the tolerance doubles until a solution exists. T[k] is the path's travel time between
the ends, so each leg's speed |R[k] - R[k-1]| / T[k] <= path speed <= SPEED_MARGIN x V_max.

No rclpy.
"""

from dataclasses import dataclass
import json
import math
import pathlib

import numpy as np

from risouav_planner.errors import RisouavError

SNAP_DISTANCE = 50.0      # m, from/to farther from every graph node are refused
SPEED_MARGIN = 0.75       # ambulance speed <= SPEED_MARGIN x V_max (the UAV also turns)
TOLERANCE = 3.0           # m, path to chord deviation of a leg
SAMPLE_STEP = 1.0         # m, candidate route points along the path
# km/h for an edge without a usable maxspeed tag (urban defaults; Finland's general limit in
# built-up areas is 50 km/h, residential streets are mostly signed 30)
DEFAULT_SPEED_KMH = {'motorway': 100.0, 'motorway_link': 60.0, 'trunk': 70.0,
                     'trunk_link': 50.0, 'primary': 50.0, 'primary_link': 40.0,
                     'secondary': 50.0, 'secondary_link': 40.0, 'tertiary': 40.0,
                     'tertiary_link': 30.0, 'unclassified': 30.0, 'residential': 30.0,
                     'living_street': 20.0, 'road': 30.0, 'service': 20.0}
FALLBACK_SPEED_KMH = 30.0


# ------------------------------------------------------------------------------ file
def streets_document(city):
    """streets.json content of an osm.CityMap."""
    o = city.origin
    return {'format': 'risouav-streets', 'version': 1,
            'origin': {'lat': o.lat, 'lon': o.lon, 'alt': o.alt},
            'bounds': [list(city.bounds[0]), list(city.bounds[1])],
            'default_speed_kmh': DEFAULT_SPEED_KMH,
            'nodes': [[int(k), round(x, 3), round(y, 3)] for k, (x, y) in
                      sorted(city.nodes.items())],
            'edges': [[int(u), int(v), round(length, 3), s, hw, bool(ow), int(way)]
                      for u, v, length, s, hw, ow, way in city.edges]}


@dataclass
class StreetGraph:
    """Drivable directed graph: node id -> (x, y), edges with length, speed tag and class."""

    nodes: dict
    edges: list   # (u, v, length, maxspeed km/h | None, highway, oneway)

    @classmethod
    def load(cls, path):
        """Read streets.json; RisouavError naming the file on any problem."""
        path = pathlib.Path(path)
        try:
            doc = json.loads(path.read_bytes().decode('utf-8'))
        except (OSError, ValueError) as exc:
            raise RisouavError(f'cannot read the street graph ({exc}); make it with '
                               '`risouav map import`', str(path))
        if not isinstance(doc, dict) or doc.get('format') != 'risouav-streets':
            raise RisouavError("expected a street graph (format 'risouav-streets')",
                               str(path))
        try:
            nodes = {int(k): (float(x), float(y)) for k, x, y in doc['nodes']}
            edges = [(int(u), int(v), float(ln), None if s is None else float(s), str(hw),
                      bool(ow)) for u, v, ln, s, hw, ow, *_ in doc['edges']]
        except (KeyError, TypeError, ValueError) as exc:
            raise RisouavError(f'malformed nodes/edges ({exc})', str(path))
        for u, v, *_ in edges:
            if u not in nodes or v not in nodes:
                raise RisouavError(f'edge {u} -> {v} names a node that is not listed',
                                   str(path))
        return cls(nodes, edges)

    def digraph(self, speed=None, speed_cap=math.inf):
        """Build the networkx DiGraph with 'length' (m) and 'time' (s) on each edge."""
        import networkx as nx
        g = nx.DiGraph()
        for k, xy in self.nodes.items():
            g.add_node(k, xy=xy)
        for u, v, length, tag, hw, ow in self.edges:
            kmh = tag if tag is not None else DEFAULT_SPEED_KMH.get(hw, FALLBACK_SPEED_KMH)
            mps = min(speed if speed is not None else kmh / 3.6, speed_cap)
            pairs = [(u, v)] if ow else [(u, v), (v, u)]
            for a, b in pairs:
                t = length / mps
                if not g.has_edge(a, b) or g[a][b]['time'] > t:
                    g.add_edge(a, b, length=length, time=t, speed=mps)
        return g

    def snap(self, xy, what):
        """(node id, distance) of the nearest node to xy within SNAP_DISTANCE."""
        if not self.nodes:
            raise RisouavError('the street graph has no nodes (a map imported from GeoJSON '
                               'has no streets)', what)
        ids = np.fromiter(self.nodes, dtype=np.int64)
        pts = np.array([self.nodes[k] for k in ids])
        d = np.hypot(pts[:, 0] - xy[0], pts[:, 1] - xy[1])
        i = int(np.argmin(d))
        if d[i] > SNAP_DISTANCE:
            raise RisouavError(
                f'({xy[0]:.1f}, {xy[1]:.1f}) m is {d[i]:.0f} m from the nearest drivable '
                f'street node, farther than the snap distance of {SNAP_DISTANCE:g} m', what)
        return int(ids[i]), float(d[i])


@dataclass
class StreetPath:
    """A driven path: polyline (n, 2) in ENU m, cumulative time (n,) in s, its nodes."""

    xy: np.ndarray
    times: np.ndarray
    nodes: list

    @property
    def length(self):
        """Path length in m."""
        return float(np.sum(np.hypot(*np.diff(self.xy, axis=0).T)))

    @property
    def duration(self):
        """Travel time in s."""
        return float(self.times[-1])


def shortest_path(graph, src_xy, dst_xy, speed=None, speed_cap=math.inf, where='route'):
    """Fastest drivable path between the nodes nearest src_xy and dst_xy (Dijkstra on time)."""
    import networkx as nx
    a, _ = graph.snap(src_xy, f'{where}: --from')
    b, _ = graph.snap(dst_xy, f'{where}: --to')
    if a == b:
        raise RisouavError('--from and --to snap to the same street node: no route to drive',
                           where)
    g = graph.digraph(speed, speed_cap)
    try:
        nodes = nx.dijkstra_path(g, a, b, weight='time')
    except nx.NetworkXNoPath:
        raise RisouavError(f'no drivable path from node {a} to node {b} (one-way streets or '
                           'a disconnected part of the street graph)', where)
    xy = np.array([graph.nodes[k] for k in nodes])
    dt = [g[u][v]['time'] for u, v in zip(nodes[:-1], nodes[1:])]
    return StreetPath(xy, np.concatenate([[0.0], np.cumsum(dt)]), nodes)


# ------------------------------------------------------------------------------ resampling
def _candidates(path, step):
    """Points every step m along the path plus its vertices: (s, xy (m, 2), t (m,))."""
    seg = np.hypot(*np.diff(path.xy, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.union1d(np.arange(0.0, cum[-1], step), cum)
    s = s[np.concatenate([[True], np.diff(s) > 1e-6])]
    x = np.interp(s, cum, path.xy[:, 0])
    y = np.interp(s, cum, path.xy[:, 1])
    t = np.interp(s, cum, path.times)
    return s, np.column_stack([x, y]), t


def resample(path, radius, v_max, max_leg=None, tolerance=TOLERANCE, step=SAMPLE_STEP,
             allowed=None, where='route'):
    """
    Route points R (K+1, 2) and segment times T (K,) along a path (see the module docstring).

    radius: the planner's sphere radius r (legs >= 2 r); v_max: the UAV's V_max (each leg's
    chord speed must be <= SPEED_MARGIN x v_max); allowed: optional callable (m, 2) -> bool
    mask of candidate points a route point may take (on the street, outside buildings).
    Returns (R, T, tolerance used).
    """
    min_leg = 2.0 * radius
    max_leg = max(max_leg or 6.0 * radius, 2.5 * radius)
    s, xy, t = _candidates(path, step)
    ok = np.ones(len(s), bool) if allowed is None else np.asarray(allowed(xy), bool)
    ok[0] = ok[-1] = True
    if np.hypot(*(xy[-1] - xy[0])) < min_leg:
        raise RisouavError(f'from and to are {np.hypot(*(xy[-1] - xy[0])):.1f} m apart on the '
                           f'streets: a route needs at least 2 r = {min_leg:g} m', where)
    tol = tolerance
    while True:
        sol = _fewest_legs(s, xy, t, ok, min_leg, max_leg, tol, SPEED_MARGIN * v_max)
        if sol is not None:
            break
        if tol > 1000:
            raise RisouavError(f'no resampling of the path into legs of {min_leg:g}-'
                               f'{max_leg:g} m within V_max', where)
        tol *= 2.0
    idx = np.array(sol)
    return xy[idx], np.diff(t[idx]), tol


def _fewest_legs(s, xy, t, ok, min_leg, max_leg, tol, v_cap):
    """Index chain from 0 to the last candidate with the fewest legs, or None."""
    m = len(s)
    inf = 1 << 30
    cost = np.full(m, inf, dtype=np.int64)
    dev_sum = np.full(m, np.inf)
    prev = np.full(m, -1, dtype=np.int64)
    cost[0], dev_sum[0] = 0, 0.0
    for a in range(m - 1):
        if cost[a] >= inf or not ok[a]:
            continue
        hi = np.searchsorted(s, s[a] + max_leg, side='right')
        bs = np.arange(a + 1, hi)
        if bs.size == 0:
            continue
        d = xy[bs] - xy[a]
        chord = np.hypot(d[:, 0], d[:, 1])
        good = ok[bs] & (chord >= min_leg) & (chord <= v_cap * (t[bs] - t[a]) + 1e-9)
        if not good.any():
            continue
        # max distance of the path points between a and b from the chord a-b
        inner = xy[a + 1:hi] - xy[a]                                 # (w, 2)
        u = d / np.maximum(chord, 1e-12)[:, None]                    # (nb, 2)
        cross = np.abs(u[:, 0:1] * inner[None, :, 1] - u[:, 1:2] * inner[None, :, 0])
        along = u[:, 0:1] * inner[None, :, 0] + u[:, 1:2] * inner[None, :, 1]
        # beyond an end: the distance to that end (a path that overshoots the chord)
        over = np.maximum(np.maximum(-along, along - chord[:, None]), 0.0)
        dist = np.hypot(cross, over)
        mask = np.arange(inner.shape[0])[None, :] < (bs - a - 1)[:, None]   # strictly inside
        dev = np.where(mask, dist, 0.0).max(axis=1)
        good &= dev <= tol
        for b, dv in zip(bs[good], dev[good]):
            c = cost[a] + 1
            if c < cost[b] or (c == cost[b] and dev_sum[a] + dv < dev_sum[b]):
                cost[b], dev_sum[b], prev[b] = c, dev_sum[a] + dv, a
    if cost[m - 1] >= inf:
        return None
    chain = [m - 1]
    while chain[-1] != 0:
        chain.append(int(prev[chain[-1]]))
    return chain[::-1]


def spheres_disjoint(points, radius):
    """Tell whether every pair of route points is at least 2 r apart (spheres disjoint)."""
    p = np.asarray(points, float)
    d = np.hypot(p[:, None, 0] - p[None, :, 0], p[:, None, 1] - p[None, :, 1])
    d[np.diag_indices(len(p))] = np.inf
    return bool(d.min() >= 2 * radius - 1e-9)


def default_route(graph, target_s=60.0, speed_cap=math.inf, center=(0.0, 0.0)):
    """
    Pick the ends of a deterministic first route; None if the graph has none.

    From the node nearest center (of the largest strongly connected part) to the node whose
    fastest drive from there takes closest to target_s seconds (ties: the smaller node id).
    """
    import networkx as nx
    if not graph.nodes:
        return None
    g = graph.digraph(None, speed_cap)
    ids = sorted(graph.nodes)
    pts = np.array([graph.nodes[k] for k in ids])
    d = np.hypot(pts[:, 0] - center[0], pts[:, 1] - center[1])
    # the start must reach the rest of the city: the nearest node of the largest SCC
    comp = max(nx.strongly_connected_components(g), key=len)
    order = [ids[i] for i in np.argsort(d, kind='stable') if ids[i] in comp]
    if not order:
        return None
    a = order[0]
    dist = nx.single_source_dijkstra_path_length(g, a, weight='time')
    b = min(dist, key=lambda k: (abs(dist[k] - target_s), k))
    if b == a:
        return None
    return graph.nodes[a], graph.nodes[b]


def street_route(graph, src_xy, dst_xy, radius, v_max, speed=None, world=None,
                 mt_height=1.5, where='route'):
    """
    Fastest path from src_xy to dst_xy resampled into (R (K+1, 2), T (K,), path, tolerance).

    speed: one speed for every edge (m/s; must be <= SPEED_MARGIN x v_max), else maxspeed or
    the class default capped at SPEED_MARGIN x v_max. world: the scenario's World; route points
    then avoid buildings (a street centre line under a building passage).
    """
    cap = SPEED_MARGIN * v_max
    if speed is not None:
        if not (math.isfinite(speed) and speed > 0):
            raise RisouavError(f'--speed must be a positive number of m/s, got {speed}', where)
        if speed > cap + 1e-9:
            raise RisouavError(f'--speed {speed:g} m/s is above what the UAV can follow: '
                               f'{SPEED_MARGIN:g} x V_max = {cap:g} m/s', where)
    path = shortest_path(graph, src_xy, dst_xy, speed, cap, where)

    def on_street(xy):
        ground = np.column_stack([xy, np.full(len(xy), mt_height)])
        return world.contains_xy(xy) & ~world.inside(ground)
    pts, times, tol = resample(path, radius, v_max, where=where,
                               allowed=on_street if world is not None else None)
    return pts, times, path, tol


def replace_block(text, key, block):
    """
    Replace the top-level ``key:`` block of a YAML text by block (text ending in a newline).

    The block runs from the ``key:`` line to the next top-level line; comments and blank lines
    at column 0 just before that line stay (they introduce the next section). A missing block
    is appended. Everything else of the file, comments included, is kept as it was.
    """
    lines = text.splitlines(keepends=True)
    start = next((i for i, ln in enumerate(lines) if ln.startswith(f'{key}:')), None)
    if start is None:
        return text + ('' if text.endswith('\n') or not text else '\n') + '\n' + block
    end = start + 1
    while end < len(lines) and (lines[end][:1] in (' ', '\t', '#', '\n', '\r', '')
                                or not lines[end].strip()):
        end += 1
    keep = end
    while keep > start + 1 and (lines[keep - 1].startswith('#') or not lines[keep - 1].strip()):
        keep -= 1
    tail = lines[keep:end]
    if tail and tail[0].strip():          # a comment right after the block: keep a gap
        tail = ['\n'] + tail
    elif not tail and end < len(lines):
        tail = ['\n']
    return ''.join(lines[:start]) + block + ''.join(tail) + ''.join(lines[end:])
