r"""
Real cities from OpenStreetMap: building footprints and the street graph in a scenario's ENU frame.

Input: an OSM file (.osm.pbf, or OSM XML; read with pyosmium) or a GeoJSON FeatureCollection
of WGS84 building footprints (Polygon/MultiPolygon, optional ``height`` / ``building:levels``
properties), cut to a WGS84 bbox (S, W, N, E).

Buildings: closed ways and multipolygon relations tagged ``building=*`` (not ``building=no``),
assembled by libosmium (a building cut at the extract's edge, whose nodes are missing, has no
valid ring and is left out; ``building:part`` objects are not buildings).
Height, in this order: the ``height`` tag ('12', '12 m', '12.5m', '40 ft', "40'6\"");
else ``building:levels`` x LEVEL_HEIGHT (3 m per storey); else the default height (10 m, or
``default_height``). An unparseable or implausible value (<= 0, > 2000 m; > 200 levels)
falls through to the next source.

Footprints are simplified (SIMPLIFY_TOL, 0.5 m, topology kept), projected into the local ENU
frame at the origin (default the bbox centre at 0 m; risouav_planner.geo, exact topocentric)
and clipped to the map bounds, the largest ENU rectangle inside the bbox. Then the merge rule,
"tallest wins": footprints that overlap or share an edge form one group; in each group every
point keeps the height of the tallest footprint over it (the skyline is exact: no volume is
added or lost), pieces of equal height are united into one footprint, lower ones lose the
part under a taller one. A group of equal heights becomes one footprint. Pieces thinner than
MIN_WIDTH (0.5 m: slivers of almost coincident edges) are dropped; coordinates are rounded to
1 cm. Counts: footprints (OSM buildings in the bounds), height sources (tagged, levels,
default), merged_footprints (footprints minus groups), merged_groups (groups of >= 2),
buildings (footprints written).

Streets: ways whose ``highway`` is in DRIVABLE (motorway, trunk, primary, secondary,
tertiary and their _link roads, unclassified, residential, living_street, road, service), not
``area=yes``, not ``service=parking_aisle|drive-through``, not ``access=no|private`` unless
``emergency=yes|designated``. Each way node is a graph node (ENU x, y); each pair of
consecutive nodes an edge with its length in m, its ``maxspeed`` in km/h (parse_maxspeed:
'50', '30 mph', 'FI:urban', 'walk'; None if untagged or unparseable) and its direction
(``oneway=yes|true|1``, ``-1`` reversed, ``junction=roundabout`` and motorways one-way unless
``oneway=no``). Edges with an end outside the bounds are dropped. streets.json holds them
(see streets.py).

Refused (RisouavError): a malformed bbox, one that misses the extent of the file's buildings
and streets or holds no building, a bbox side over 50 km or under 10 m, a file that is not
OSM PBF/XML or GeoJSON. No rclpy.
"""

from dataclasses import dataclass, field
import json
import math
import pathlib
import re

import numpy as np

from risouav_planner.errors import RisouavError
from risouav_planner.geo import EnuFrame, GeoOrigin
from risouav_planner.world import MAX_BUILDING_HEIGHT

LEVEL_HEIGHT = 3.0        # m per storey (building:levels)
DEFAULT_HEIGHT = 10.0     # m, a building with neither height nor levels
SIMPLIFY_TOL = 0.5        # m, Douglas-Peucker tolerance of a footprint (topology kept)
MIN_WIDTH = 0.5           # m, thinner pieces (slivers) are dropped
MAX_LEVELS = 200
MAX_BBOX_M = 50_000.0     # m, a bbox side beyond a city district is refused
DRIVABLE = ('motorway', 'motorway_link', 'trunk', 'trunk_link', 'primary', 'primary_link',
            'secondary', 'secondary_link', 'tertiary', 'tertiary_link', 'unclassified',
            'residential', 'living_street', 'road', 'service')
_NO_SERVICE = ('parking_aisle', 'drive-through')
# maxspeed zone tags (km/h): implicit limits of the common country codes
_ZONES = {'urban': 50.0, 'rural': 80.0, 'motorway': 120.0, 'trunk': 100.0,
          'living_street': 20.0, 'walk': 7.0, 'zone30': 30.0, 'zone:30': 30.0,
          'zone20': 20.0, 'zone:20': 20.0, 'school': 30.0, 'pedestrian_zone': 20.0}
_KMH_PER_MPH = 1.609344
_M_PER_FT = 0.3048


# ------------------------------------------------------------------------------ parsing
def _float(text):
    try:
        v = float(text)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def parse_coords(text, what, n=(2,)):
    """Parse 'A,B[,C]' into a tuple of finite floats (counts in n); RisouavError otherwise."""
    parts = str(text).split(',')
    vals = [_float(p.strip()) for p in parts]
    if len(parts) not in n or any(v is None for v in vals):
        counts = ' or '.join(str(k) for k in n)
        raise RisouavError(f'expected {counts} comma-separated numbers, got {text!r}', what)
    return tuple(vals)


def parse_latlon(text, what, with_height=False):
    """Parse 'LAT,LON' (or 'LAT,LON,H' when with_height) in WGS84 degrees."""
    vals = parse_coords(text, what, (3,) if with_height else (2,))
    if not -90.0 <= vals[0] <= 90.0 or not -180.0 <= vals[1] <= 180.0:
        raise RisouavError(f'latitude must be in [-90, 90] and longitude in [-180, 180], got '
                           f'{text!r}', what)
    return vals


def parse_bbox(text, what='--bbox'):
    """Parse 'S,W,N,E' (WGS84 degrees) with S < N and W < E; RisouavError otherwise."""
    s, w, n, e = parse_coords(text, what, (4,))
    if not (-90.0 <= s < n <= 90.0) or not (-180.0 <= w < e <= 180.0):
        raise RisouavError(f'expected S,W,N,E with -90 <= S < N <= 90 and -180 <= W < E <= 180'
                           f', got {text!r}', what)
    return s, w, n, e


def parse_height(value):
    r"""Parse a height tag in metres ('12', '12 m', '12,5 m', '40 ft', "40'6\"") or None."""
    if value is None:
        return None
    t = str(value).strip().lower().replace(',', '.')
    m = re.fullmatch(r"(\d+(?:\.\d+)?)\s*'\s*(?:(\d+(?:\.\d+)?)\s*\")?", t)
    if m:
        v = float(m.group(1)) * _M_PER_FT + float(m.group(2) or 0.0) * 0.0254
    else:
        m = re.fullmatch(r'(\d+(?:\.\d+)?|\.\d+)\s*(m|meters?|metres?|ft|feet)?', t)
        if not m:
            return None
        v = float(m.group(1)) * (_M_PER_FT if m.group(2) in ('ft', 'feet') else 1.0)
    return v if 0.0 < v <= MAX_BUILDING_HEIGHT else None


def parse_levels(value):
    """Storeys of building:levels ('5', '2.5') or None (non-numeric, <= 0, > 200)."""
    v = _float(str(value).strip().replace(',', '.')) if value is not None else None
    return v if v is not None and 0.0 < v <= MAX_LEVELS else None


def parse_maxspeed(value):
    """Speed limit in km/h of a maxspeed tag ('50', '30 mph', 'FI:urban', 'walk') or None."""
    if value is None:
        return None
    t = str(value).strip().lower().split(';')[0].strip()
    m = re.fullmatch(r'(\d+(?:\.\d+)?)\s*(km/h|kmh|kph|mph|knots)?', t)
    if m:
        v = float(m.group(1))
        if m.group(2) == 'mph':
            v *= _KMH_PER_MPH
        elif m.group(2) == 'knots':
            v *= 1.852
        return v if 0.0 < v <= 300.0 else None
    zone = t.split(':', 1)[1] if ':' in t else t
    return _ZONES.get(zone)


def building_height(tags, default_height):
    """(height m, source 'tagged' | 'levels' | 'default') of a building's tags."""
    h = parse_height(tags.get('height'))
    if h is not None:
        return h, 'tagged'
    lv = parse_levels(tags.get('building:levels'))
    if lv is not None:
        return lv * LEVEL_HEIGHT, 'levels'
    return float(default_height), 'default'


def drivable(tags):
    """Tell whether a way with these tags is a street an ambulance drives on (see DRIVABLE)."""
    if tags.get('highway') not in DRIVABLE or tags.get('area') == 'yes':
        return False
    if tags.get('service') in _NO_SERVICE:
        return False
    if tags.get('access') in ('no', 'private') and \
            tags.get('emergency') not in ('yes', 'designated'):
        return False
    return True


def oneway(tags):
    """Direction of travel: 1 along the way, -1 against it, 0 both ways."""
    o = tags.get('oneway')
    if o in ('yes', 'true', '1'):
        return 1
    if o in ('-1', 'reverse'):
        return -1
    if o == 'no':
        return 0
    if tags.get('junction') in ('roundabout', 'circular') or \
            tags.get('highway') in ('motorway', 'motorway_link'):
        return 1
    return 0


# ------------------------------------------------------------------------------ reading
@dataclass
class RawOsm:
    """Buildings and drivable ways of a file in WGS84, before cutting and projecting."""

    buildings: list = field(default_factory=list)  # (name, [(outer (n,2), [inner]), ...], tags)
    ways: list = field(default_factory=list)       # (way id, [node ids], (n,2) lon/lat, tags)
    extent: tuple = None                           # (min lon, min lat, max lon, max lat)


def _sniff(path):
    """'geojson', 'xml' or 'pbf' from the first bytes of a file."""
    try:
        with open(path, 'rb') as fh:
            head = fh.read(512)
    except OSError as exc:
        raise RisouavError(f'cannot read the OSM file ({exc.strerror or exc})', str(path))
    if not head:
        raise RisouavError('the file is empty (expected an OSM PBF file)', str(path))
    text = head.lstrip(b'\xef\xbb\xbf \t\r\n')
    if text.startswith(b'{'):
        return 'geojson'
    if text.startswith(b'<'):
        return 'xml'
    return 'pbf'


def read_osm(path):
    """Read buildings and drivable ways of an OSM PBF/XML file (pyosmium)."""
    import osmium
    path = pathlib.Path(path)
    fmt = _sniff(path)
    if fmt == 'geojson':
        return read_geojson(path)
    raw = RawOsm()
    pts = []
    try:
        fp = osmium.FileProcessor(osmium.io.File(str(path), 'pbf' if fmt == 'pbf' else 'osm'))
        # only tagged objects reach Python (the location cache still sees every node)
        fp = fp.with_areas(osmium.filter.KeyFilter('building')).with_locations() \
            .with_filter(osmium.filter.KeyFilter('building', 'highway'))
        for o in fp:
            if o.is_way():
                tags = dict(o.tags)
                if drivable(tags):
                    refs, ll = [], []
                    for n in o.nodes:
                        if n.location.valid():   # a way cut at the extract's edge
                            refs.append(n.ref)
                            ll.append((n.location.lon, n.location.lat))
                    if len(refs) >= 2:
                        raw.ways.append((o.id, refs, np.array(ll), tags))
                        pts.append(raw.ways[-1][2])
            elif o.is_area():
                tags = dict(o.tags)
                if tags.get('building', 'no') == 'no':
                    continue
                rings = []
                for outer in o.outer_rings():
                    ext = np.array([(p.lon, p.lat) for p in outer])
                    holes = [np.array([(p.lon, p.lat) for p in inner])
                             for inner in o.inner_rings(outer)]
                    rings.append((ext, holes))
                    pts.append(ext)
                name = f"osm-{'w' if o.from_way() else 'r'}{o.orig_id()}"
                raw.buildings.append((name, rings, tags))
    except RuntimeError as exc:   # libosmium's io and format errors
        raise RisouavError(f'not a readable OSM {fmt.upper()} file ({exc})', str(path))
    if not pts:
        raise RisouavError('no buildings and no drivable streets in the file (expected an '
                           'OSM extract of a city)', str(path))
    # the data's extent: of the buildings and streets (what an import can use)
    pts = np.concatenate(pts)
    raw.extent = (pts[:, 0].min(), pts[:, 1].min(), pts[:, 0].max(), pts[:, 1].max())
    return raw


def read_geojson(path):
    """Read a GeoJSON FeatureCollection of WGS84 building footprints as RawOsm (no ways)."""
    path = pathlib.Path(path)
    try:
        doc = json.loads(path.read_bytes().decode('utf-8'))
    except (OSError, ValueError) as exc:
        raise RisouavError(f'cannot read the GeoJSON file ({exc})', str(path))
    if not isinstance(doc, dict) or doc.get('type') != 'FeatureCollection' or \
            not isinstance(doc.get('features'), list):
        raise RisouavError('expected a GeoJSON FeatureCollection', str(path))
    raw = RawOsm()
    allpts = []
    for i, f in enumerate(doc['features']):
        g = f.get('geometry') if isinstance(f, dict) else None
        props = (f.get('properties') or {}) if isinstance(f, dict) else {}
        if not isinstance(g, dict) or g.get('type') not in ('Polygon', 'MultiPolygon') or \
                not isinstance(props, dict):
            raise RisouavError('expected a Feature with a Polygon or MultiPolygon geometry',
                               f'{path}: features[{i}]')
        polys = [g['coordinates']] if g['type'] == 'Polygon' else g['coordinates']
        rings = []
        try:
            for poly in polys:
                ext = np.asarray(poly[0], float)[:, :2]
                holes = [np.asarray(r, float)[:, :2] for r in poly[1:]]
                rings.append((ext, holes))
                allpts.append(ext)
        except (TypeError, ValueError, IndexError) as exc:
            raise RisouavError(f'geometry: expected [lon, lat] rings ({exc})',
                               f'{path}: features[{i}]')
        tags = {k: str(v) for k, v in props.items() if v is not None}
        name = str(props.get('name') or props.get('id') or f'feature-{i}')
        raw.buildings.append((name, rings, tags))
    if not allpts:
        raise RisouavError('the FeatureCollection has no building footprints', str(path))
    pts = np.concatenate(allpts)
    if not np.isfinite(pts).all() or np.abs(pts[:, 0]).max() > 180 or \
            np.abs(pts[:, 1]).max() > 90:
        raise RisouavError('coordinates must be WGS84 [lon, lat] degrees', str(path))
    raw.extent = (pts[:, 0].min(), pts[:, 1].min(), pts[:, 0].max(), pts[:, 1].max())
    return raw


# ------------------------------------------------------------------------------ import
@dataclass
class CityMap:
    """An imported city in ENU metres: footprints, street graph, bounds, origin, counts."""

    origin: GeoOrigin
    bounds: tuple                 # ((xmin, ymin), (xmax, ymax))
    buildings: list               # (shapely Polygon, height, name, source)
    nodes: dict                   # OSM node id -> (x, y)
    edges: list                   # (u, v, length m, maxspeed km/h | None, highway, oneway, way)
    counts: dict
    bbox: tuple


def _bounds_rect(frame, bbox, up):
    """Largest ENU rectangle inside the bbox (its edges are projected, not straight in ENU)."""
    s, w, n, e = bbox
    t = np.linspace(0.0, 1.0, 33)
    west = frame.to_enu(s + (n - s) * t, np.full_like(t, w), np.full_like(t, up))
    east = frame.to_enu(s + (n - s) * t, np.full_like(t, e), np.full_like(t, up))
    south = frame.to_enu(np.full_like(t, s), w + (e - w) * t, np.full_like(t, up))
    north = frame.to_enu(np.full_like(t, n), w + (e - w) * t, np.full_like(t, up))
    return ((float(west[:, 0].max()), float(south[:, 1].max())),
            (float(east[:, 0].min()), float(north[:, 1].min())))


def _tallest_wins(members):
    """
    Apply the merge rule to one group of touching footprints [(poly, h, name, source)].

    Returns [(poly, h, name, source, merged names)]: one piece per height level, each the
    union of the footprints of that height minus everything under a taller one.
    """
    from shapely.ops import unary_union
    if len(members) == 1:
        p, h, name, src = members[0]
        return [(p, h, name, src, [name])]
    out, covered = [], None
    for h in sorted({m[1] for m in members}, reverse=True):
        level = [m for m in members if m[1] == h]
        geom = unary_union([m[0] for m in level])
        piece = geom if covered is None else geom.difference(covered)
        covered = geom if covered is None else unary_union([covered, geom])
        names = sorted(m[2] for m in level)
        out.append((piece, h, names[0], level[0][3], [m[2] for m in members]))
    return out


def _polygons(geom):
    """Return the valid Polygons of a geometry (collections and MultiPolygons split)."""
    import shapely
    if geom.is_empty:
        return []
    if not geom.is_valid:
        geom = shapely.make_valid(geom)
    if geom.geom_type == 'Polygon':
        return [geom]
    if hasattr(geom, 'geoms'):
        return [p for g in geom.geoms for p in _polygons(g)]
    return []


def build_city(raw, bbox, default_height=DEFAULT_HEIGHT, origin=None, where='import'):
    """Cut, project, merge and simplify a RawOsm to a CityMap (see the module docstring)."""
    import shapely
    from shapely.geometry import box as shapely_box, Polygon
    from shapely.strtree import STRtree
    s, w, n, e = bbox
    if not (isinstance(default_height, (int, float)) and
            0 < default_height <= MAX_BUILDING_HEIGHT):
        raise RisouavError(f'--default-height must be in (0, {MAX_BUILDING_HEIGHT:g}] m, got '
                           f'{default_height!r}', where)
    x0, y0, x1, y1 = raw.extent
    if e < x0 or w > x1 or n < y0 or s > y1:
        raise RisouavError(
            f'bbox {s:.6f},{w:.6f},{n:.6f},{e:.6f} (S,W,N,E) is outside the data of the file '
            f'(which covers S,W,N,E = {y0:.6f},{x0:.6f},{y1:.6f},{x1:.6f})', where)
    # the bbox centre, rounded to 1e-7 deg (1 cm) so that the file shows it as given
    origin = origin or GeoOrigin(round((s + n) / 2, 7), round((w + e) / 2, 7), 0.0)
    frame = EnuFrame(origin)
    (bx0, by0), (bx1, by1) = _bounds_rect(frame, bbox, origin.alt)
    if bx1 - bx0 > MAX_BBOX_M or by1 - by0 > MAX_BBOX_M:
        raise RisouavError(f'bbox of {bx1 - bx0:.0f} x {by1 - by0:.0f} m is larger than a city '
                           f'district ({MAX_BBOX_M:g} m a side)', where)
    if bx1 - bx0 < 10.0 or by1 - by0 < 10.0:
        raise RisouavError(f'bbox of {bx1 - bx0:.1f} x {by1 - by0:.1f} m is too small for a '
                           'map (10 m a side at least)', where)
    rect = shapely_box(bx0, by0, bx1, by1)

    def enu(ll):
        ll = np.asarray(ll, float)
        p = frame.to_enu(ll[:, 1], ll[:, 0], np.full(len(ll), origin.alt))
        return p[:, :2]

    # --- buildings: height, project, simplify, clip
    sources = {'tagged': 0, 'levels': 0, 'default': 0}
    feats = []
    for name, rings, tags in raw.buildings:
        xs = [r[0] for r in rings]
        ll = np.concatenate(xs)
        if ll[:, 0].max() < w or ll[:, 0].min() > e or ll[:, 1].max() < s or \
                ll[:, 1].min() > n:
            continue
        h, src = building_height(tags, default_height)
        polys = []
        for ext, holes in rings:
            if len(ext) < 4:
                continue
            poly = Polygon(enu(ext), [enu(r) for r in holes if len(r) >= 4])
            poly = poly.simplify(SIMPLIFY_TOL, preserve_topology=True)
            polys.extend(_polygons(poly.intersection(rect)))
        polys = [p for p in polys if p.area > 0]
        if not polys:
            continue
        sources[src] += 1
        geom = shapely.union_all(polys) if len(polys) > 1 else polys[0]
        feats.append((geom, h, name, src))
    if not feats:
        raise RisouavError(f'no buildings in bbox {s},{w},{n},{e} (S,W,N,E)', where)

    # --- merge rule: groups of overlapping / edge-sharing footprints, tallest wins
    tree = STRtree([f[0] for f in feats])
    parent = list(range(len(feats)))

    def root(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i
    a_idx, b_idx = tree.query([f[0] for f in feats], predicate='intersects')
    for a, b in zip(a_idx, b_idx):
        if a < b:
            inter = feats[a][0].intersection(feats[b][0])
            # sharing an edge (or overlapping) merges; touching at a corner does not
            if inter.area > 0 or inter.length > 0:
                parent[root(a)] = root(b)
    groups = {}
    for i in range(len(feats)):
        groups.setdefault(root(i), []).append(feats[i])
    buildings = []
    merged_groups = 0
    for members in sorted(groups.values(), key=lambda m: min(x[2] for x in m)):
        merged_groups += len(members) > 1
        for piece, h, name, src, names in _tallest_wins(members):
            piece = shapely.set_precision(piece, 0.01)
            parts = [p for p in _polygons(piece)
                     if p.area > 0 and not p.buffer(-MIN_WIDTH / 2).is_empty]
            for j, p in enumerate(sorted(parts, key=lambda q: -q.area)):
                label = name + (f'+{len(names) - 1}' if len(names) > 1 else '') + \
                    (f'#{j}' if j else '')
                buildings.append((p, float(h), label, src))
    if not buildings:
        raise RisouavError(f'no buildings in bbox {s},{w},{n},{e} (S,W,N,E) after clipping',
                           where)

    # --- streets
    nodes, edges = {}, []
    for way_id, refs, ll, tags in raw.ways:
        xy = enu(ll)
        inb = (xy[:, 0] >= bx0) & (xy[:, 0] <= bx1) & (xy[:, 1] >= by0) & (xy[:, 1] <= by1)
        d = oneway(tags)
        speed = parse_maxspeed(tags.get('maxspeed'))
        for i in range(len(refs) - 1):
            if not (inb[i] and inb[i + 1]) or refs[i] == refs[i + 1]:
                continue
            u, v = refs[i], refs[i + 1]
            length = float(np.hypot(*(xy[i + 1] - xy[i])))
            if length <= 0:
                continue
            nodes[u] = (float(xy[i, 0]), float(xy[i, 1]))
            nodes[v] = (float(xy[i + 1, 0]), float(xy[i + 1, 1]))
            if d == -1:
                u, v = v, u
            edges.append((u, v, length, speed, tags['highway'], d != 0, way_id))
    counts = {'buildings': len(buildings), 'footprints': len(feats),
              'height_sources': sources, 'merged_footprints': len(feats) - len(groups),
              'merged_groups': merged_groups, 'street_nodes': len(nodes),
              'street_edges': len(edges),
              'street_length_m': round(sum(x[2] for x in edges), 1)}
    return CityMap(origin, ((bx0, by0), (bx1, by1)), buildings, nodes, edges, counts, bbox)


def import_city(path, bbox, default_height=DEFAULT_HEIGHT, origin=None):
    """Read an OSM PBF/XML or GeoJSON file and build the CityMap of bbox."""
    raw = read_osm(path)
    return build_city(raw, bbox, default_height, origin, where=str(path))


# ------------------------------------------------------------------------------ writing
def buildings_geojson(city):
    """Return the buildings as the scenario's GeoJSON FeatureCollection (ENU m, height)."""
    from shapely.geometry import mapping
    feats = []
    for poly, h, name, src in city.buildings:
        g = mapping(poly)
        g = {'type': 'Polygon', 'coordinates': [[[round(x, 2), round(y, 2)] for x, y in ring]
                                                for ring in g['coordinates']]}
        feats.append({'type': 'Feature', 'properties': {'height': round(h, 2), 'name': name,
                                                        'height_source': src},
                      'geometry': g})
    return {'type': 'FeatureCollection', 'features': feats}


def pick_base_station(city, mast=5.0):
    """
    Place the BS on a tall roof: the tallest footprint of >= 100 m^2 (ties: larger area).

    Placed at the footprint's pole of inaccessibility (the interior point farthest from its
    edges), mast m above the roof. Deterministic for a given map.
    """
    from shapely.ops import polylabel
    cands = [b for b in city.buildings if b[0].area >= 100.0] or city.buildings
    poly, h, name, _ = max(cands, key=lambda b: (b[1], b[0].area, b[2]))
    p = polylabel(poly, tolerance=0.1)
    return (round(p.x, 2), round(p.y, 2), round(h + mast, 2)), name, h


# Limits, planner, channel and energy of maps/dense_urban (the paper's settings; see the
# comments there), written into an imported city's scenario.yaml.
_SCENARIO_TAIL = '''\
# limits, planner, channel, energy: maps/dense_urban's values (the paper's; the reasons are
# in that file's comments), not tuned to this city: Stage 1 plans with them (map README).
limits:
  # V_max 12, U_max 8 m/s, W_max pi/6 rad per Stage 2 slot (paper); PX4's default
  # multicopter accelerations
  v_max: 12.0
  u_max: 8.0
  w_max_per_slot: 0.5235987755982988
  v_dot_max: 5.0
  u_dot_max: 3.0
  w_dot_max: 6.0
  z_min: 35.0
  z_max: 130.0
  clearance: 3.0

planner:
  samples_per_point: 6
  sphere_radius: 15.0
  max_offset: 50.0
  slots_per_segment: 25
  samples_per_slot: 20
  seed: 7
  max_draws: 5000
  los_margin: 3.0
  smoothness: 1000.0

channel:
  p_bs_dbm: 30.0
  noise_dbm: -80.0
  rho_db: 10.0
  gamma: 2.5
  wavelength: 0.01
  element_spacing: 0.005
  num_elements: 256
  snr_min_db: 0.0
  heading_model: geometric

energy:
  alpha_1: 1.0
  alpha_2: 0.5
  literal_sum: false
'''


def _fmt_pts(points):
    return '[' + ', '.join(f'[{x:.2f}, {y:.2f}]' for x, y in points) + ']'


def route_block(points, times, route_id, mt_height=1.5, comment=''):
    """Return the ``route:`` block of a scenario.yaml (text, ending in a newline)."""
    lines = ['route:', f'  id: {json.dumps(str(route_id))}']
    if comment:
        lines += [f'  # {c}' for c in comment.split('\n')]
    lines += [f'  points: {_fmt_pts(points)}',
              '  segment_times: [' + ', '.join(f'{t:.2f}' for t in times) + ']',
              f'  mt_height: {float(mt_height)!r}']
    return '\n'.join(lines) + '\n'


def uav_block(start, yaw):
    """Return the ``uav:`` block: start above R[0] (see start_above)."""
    return ('uav:\n  # above R[0], over the roofs next to it (risouav route sets it)\n'
            f'  start: [{start[0]:.2f}, {start[1]:.2f}, {start[2]:.1f}]\n'
            f'  start_yaw: {yaw:.4f}\n')


def start_above(buildings, points, clearance=3.0, z=60.0):
    """UAV start over R[0] at z (60 m) or higher above roofs within clearance + 1 m of it."""
    from shapely.geometry import Point
    p = Point(points[0])
    near = [h for poly, h, *_ in buildings if poly.distance(p) <= clearance + 1.0]
    z = max([z] + [h + clearance + 2.0 for h in near])
    d = np.asarray(points[1], float) - np.asarray(points[0], float)
    return (float(points[0][0]), float(points[0][1]), z), math.atan2(d[1], d[0])


def scenario_text(name, city, bs, route, source, start=None):
    """
    scenario.yaml of an imported city: origin, bounds, the BS, the route, dense_urban limits.

    bs: ((x, y, z), why); route: (points, times, comment); source: a line naming the input.
    """
    (x0, y0), (x1, y1) = city.bounds
    o = city.origin
    s, w, n, e = city.bbox
    c = city.counts
    srcs = c['height_sources']
    pos, why = bs
    points, times, comment = route
    if start is None:
        start = start_above(city.buildings, points)
    desc = (f'OpenStreetMap city imported by `risouav map import` from {source}, bbox '
            f'S,W,N,E = {s},{w},{n},{e}: {c["buildings"]} building footprints, '
            f'{c["street_edges"]} street edges. Map data (c) OpenStreetMap contributors, '
            'ODbL 1.0.')
    head = (
        '# RISoUAV scenario from OpenStreetMap (risouav map import; see the map README).\n'
        '# Local ENU frame at `origin`, metres, seconds, radians.\n'
        f'name: {json.dumps(name)}\n'
        f'description: {json.dumps(desc)}\n\n'
        f'origin: {{lat: {o.lat!r}, lon: {o.lon!r}, alt: {o.alt!r}}}   # bbox centre\n\n'
        'map:\n'
        f'  # {c["buildings"]} footprints from {c["footprints"]} OSM buildings (heights: '
        f'{srcs["tagged"]} tagged, {srcs["levels"]} from levels x {LEVEL_HEIGHT:g} m, '
        f'{srcs["default"]} default)\n'
        '  buildings: buildings.geojson\n'
        '  streets: streets.json          # drivable street graph (risouav route)\n'
        f'  bounds: [[{x0:.2f}, {y0:.2f}], [{x1:.2f}, {y1:.2f}]]   # the bbox, in ENU\n\n'
        'base_stations:\n'
        f'  # {why}\n'
        f'  - id: bs0\n    position: [{pos[0]:.2f}, {pos[1]:.2f}, {pos[2]:.2f}]\n'
        '    tx_power_dbm: 30.0\n\n')
    return (head + route_block(points, times, 'osm-route', comment=comment) + '\n'
            + uav_block(*start) + '\n' + _SCENARIO_TAIL)


def free_route(city, radius=15.0, margin=5.0, speed=6.0):
    """
    Return a two-point placeholder route in free space (a map without streets: GeoJSON).

    R[0]: the free point (margin m from every building) nearest the bounds' centre; R[1]:
    4 r away in the first of 16 directions (from east, anticlockwise) whose leg stays free.
    """
    import shapely
    from shapely.geometry import box as shapely_box, LineString, Point
    from shapely.ops import nearest_points
    (x0, y0), (x1, y1) = city.bounds
    rect = shapely_box(x0 + margin, y0 + margin, x1 - margin, y1 - margin)
    blocked = shapely.union_all([b[0].buffer(margin) for b in city.buildings])
    free = rect.difference(blocked)
    if free.is_empty:
        raise RisouavError('no free space for a route between the buildings', 'import')
    c = Point((x0 + x1) / 2, (y0 + y1) / 2)
    a = c if free.contains(c) else nearest_points(free, c)[0]
    a = np.array([a.x, a.y])
    for k in range(16):
        ang = 2 * math.pi * k / 16
        b = a + 4 * radius * np.array([math.cos(ang), math.sin(ang)])
        if free.buffer(1e-6).contains(LineString([a, b])):
            length = 4 * radius
            return [a.tolist(), b.tolist()], [length / speed]
    raise RisouavError(f'no free straight leg of {4 * radius:g} m for a placeholder route',
                       'import')
