"""
The ambulance's map route R[k] with segment travel times T[k] (eq. (13), Table I rows 1-2).

Route files: YAML in ENU (route_id, route_points, segment_times), or WGS84 routes converted
to ENU through the scenario's origin (risouav_planner.geo.EnuFrame): a GeoJSON LineString
(.geojson/.json; a Feature, a FeatureCollection of one, or a bare geometry) with per-vertex
times (property `times`, s; `coordTimes`, ISO 8601; or a 4th coordinate, s) or a speed
profile (`speed_mps`, one number or one per segment), and GPX tracks (.gpx; every <trkpt>
with its <time>). Vertex heights are ignored: the route runs on the street.
"""

from dataclasses import dataclass
import datetime
import math
import pathlib
import re
import xml.etree.ElementTree as ElementTree

import numpy as np
import yaml

from risouav_planner.errors import RisouavError


@dataclass(frozen=True)
class MapRoute:
    """Route points R[k] (K+1, 2) in ENU metres and segment times T[k] (K,) in seconds."""

    route_points: np.ndarray
    segment_times: np.ndarray
    route_id: str = ''

    @property
    def times(self):
        """Schedule time at each route point: 0 at R[0], T = sum T[k] at R[K] (Table I row 2)."""
        return np.concatenate([[0.0], np.cumsum(self.segment_times)])

    @property
    def duration(self):
        """Total travel time T = sum_k T[k]."""
        return float(np.sum(self.segment_times))

    def position_at(self, t):
        """Ambulance position p^MT at schedule time t (linear along each segment)."""
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        times = self.times
        x = np.interp(t, times, self.route_points[:, 0])
        y = np.interp(t, times, self.route_points[:, 1])
        return np.stack([x, y], axis=-1)


def _all_numbers(value):
    """Tell whether value is a (nested) list/array of real numbers (not bool, str, None)."""
    if isinstance(value, np.ndarray):
        return value.dtype.kind in 'iuf'
    if isinstance(value, (list, tuple)):
        return all(_all_numbers(v) for v in value)
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_))


def make_route(route_points, segment_times, route_id='', where='route'):
    """Validate and build a MapRoute; raise RisouavError naming the first problem found."""
    for name, value in (('route_points', route_points), ('segment_times', segment_times)):
        if not _all_numbers(value):
            raise RisouavError(f'{name} must be a list of numbers, got {value!r}', where)
    try:
        pts = np.asarray(route_points, dtype=float)
        times = np.asarray(segment_times, dtype=float)
    except (TypeError, ValueError) as exc:
        raise RisouavError(f'route points and segment times must be numbers ({exc})', where)
    if pts.ndim != 2 or pts.shape[1] not in (2, 3):
        raise RisouavError(
            f'route_points must be a list of [x, y] points, got shape {pts.shape}', where)
    pts = pts[:, :2]
    if len(pts) < 2:
        raise RisouavError(f'a route needs at least two route points, got {len(pts)}', where)
    if times.ndim != 1 or len(times) != len(pts) - 1:
        raise RisouavError(
            f'segment_times must have one entry per segment ({len(pts) - 1}), '
            f'got {times.size}', where)
    bad = np.flatnonzero(~np.isfinite(pts).all(axis=1))
    if bad.size:
        raise RisouavError(f'route point R[{bad[0]}] is not finite: {pts[bad[0]].tolist()}', where)
    bad = np.flatnonzero(~np.isfinite(times) | (times <= 0))
    if bad.size:
        k = bad[0] + 1
        raise RisouavError(
            f'segment time T[{k}] must be a positive finite number of seconds, '
            f'got {times[bad[0]]}', where)
    return MapRoute(pts, times, str(route_id))


def read_text_file(path, what):
    """Return the text of a UTF-8 file; RisouavError (naming the file) otherwise."""
    path = pathlib.Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise RisouavError(f'cannot read the {what} ({exc.strerror or exc})', str(path))
    try:
        return data.decode('utf-8')
    except UnicodeDecodeError as exc:
        raise RisouavError(f'the {what} is not UTF-8 text (byte 0x{data[exc.start]:02x} at '
                           f'offset {exc.start})', str(path))


def read_yaml_file(path, what):
    """Return the YAML document of a UTF-8 file; RisouavError if unreadable or invalid."""
    text = read_text_file(path, what)
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        problem = ' '.join(str(exc).split())
        raise RisouavError(f'the {what} is not valid YAML ({problem})', str(path))


def load_route_file(path, scenario=None):
    """
    Load a route file: YAML (ENU), GeoJSON or GPX (WGS84, see the module docstring).

    The route listener's and the ambulance's file input; RisouavError naming the file and the
    key on any problem. A WGS84 route needs `scenario` (a Scenario) with an origin; its
    vertices must lie within the scenario's map bounds.
    """
    suffix = pathlib.Path(path).suffix.lower()
    if suffix in ('.geojson', '.json', '.gpx'):
        return _load_wgs84_route(path, suffix, scenario)
    doc = read_yaml_file(path, 'route file')
    if not isinstance(doc, dict):
        raise RisouavError('expected a mapping with route_points and segment_times',
                           str(path))
    for key in ('route_points', 'segment_times'):
        if key not in doc:
            raise RisouavError(f'{key}: missing', str(path))
    unknown = sorted(set(doc) - {'route_id', 'route_points', 'segment_times'})
    if unknown:
        raise RisouavError(f'{unknown[0]}: unknown key (known: route_id, route_points, '
                           'segment_times)', str(path))
    route_id = doc.get('route_id', pathlib.Path(path).stem)
    if not isinstance(route_id, (str, int)) or isinstance(route_id, bool):
        raise RisouavError(f'route_id: expected a string, got {route_id!r}', str(path))
    return make_route(doc['route_points'], doc['segment_times'], route_id, where=str(path))


def _times_from_iso(values, where, what):
    """Seconds from the first of ISO 8601 times (naive ones taken as UTC)."""
    stamps = []
    for i, v in enumerate(values):
        try:
            t = datetime.datetime.fromisoformat(str(v).strip())
        except ValueError:
            raise RisouavError(f'{what} of vertex {i}: not an ISO 8601 time: {v!r}', where)
        if t.tzinfo is None:
            t = t.replace(tzinfo=datetime.timezone.utc)
        stamps.append(t.timestamp())
    return [t - stamps[0] for t in stamps]


def _geojson_line(doc, where):
    """Return (coordinates, properties) of the one LineString of a GeoJSON document."""
    if not isinstance(doc, dict):
        raise RisouavError('expected a GeoJSON object', where)
    props = {}
    if doc.get('type') == 'FeatureCollection':
        feats = doc.get('features')
        if not isinstance(feats, list) or len(feats) != 1:
            raise RisouavError('a FeatureCollection route must hold exactly one feature, got '
                               f'{len(feats) if isinstance(feats, list) else feats!r}', where)
        doc = feats[0]
    if isinstance(doc, dict) and doc.get('type') == 'Feature':
        props = doc.get('properties') or {}
        if not isinstance(props, dict):
            raise RisouavError('Feature properties must be an object', where)
        doc = doc.get('geometry')
    if not isinstance(doc, dict) or doc.get('type') != 'LineString':
        kind = doc.get('type') if isinstance(doc, dict) else doc
        raise RisouavError(f'expected a LineString geometry, got {kind!r}', where)
    coords = doc.get('coordinates')
    if not isinstance(coords, list) or not all(
            isinstance(c, list) and 2 <= len(c) <= 4 and _all_numbers(c) for c in coords):
        raise RisouavError('LineString coordinates must be [lon, lat(, alt(, t))] numbers',
                           where)
    return coords, props


def _parse_geojson(text, where):
    """Return (lat, lon, times or None, speed or None, route_id) of a GeoJSON route."""
    import json
    try:
        doc = json.loads(text)
    except ValueError as exc:
        raise RisouavError(f'the route file is not valid JSON ({exc})', where)
    coords, props = _geojson_line(doc, where)
    lon = [float(c[0]) for c in coords]
    lat = [float(c[1]) for c in coords]
    given = [k for k in ('times', 'coordTimes', 'speed_mps') if k in props]
    if all(len(c) == 4 for c in coords) and coords:
        given.append('4th coordinate')
    if len(given) != 1:
        raise RisouavError('give exactly one of properties times (s), coordTimes (ISO 8601), '
                           f'speed_mps, or a 4th coordinate (s); got {given or "none"}', where)
    times = speed = None
    if given[0] == 'times':
        times = props['times']
        if not isinstance(times, list) or not _all_numbers(times):
            raise RisouavError(f'times must be a list of numbers (s), got {times!r}', where)
    elif given[0] == 'coordTimes':
        if not isinstance(props['coordTimes'], list):
            raise RisouavError('coordTimes must be a list of ISO 8601 times', where)
        times = _times_from_iso(props['coordTimes'], where, 'coordTimes')
    elif given[0] == 'speed_mps':
        speed = props['speed_mps']
        if not _all_numbers(speed) or isinstance(speed, list) and len(speed) != len(coords) - 1:
            raise RisouavError(f'speed_mps must be a number or one number per segment '
                               f'({len(coords) - 1}), got {speed!r}', where)
    else:
        times = [float(c[3]) for c in coords]
    route_id = props.get('route_id', props.get('name', pathlib.Path(where).stem))
    return lat, lon, times, speed, route_id


_GPX_NS = re.compile(r'^\{http://www\.topografix\.com/GPX/1/[01]\}')


def _parse_gpx(text, where):
    """Return (lat, lon, times, None, route_id) of the one track of a GPX 1.0/1.1 file."""
    if re.search(r'<!\s*(DOCTYPE|ENTITY)', text, re.IGNORECASE):
        raise RisouavError('GPX with a DTD or entity declarations refused (XML entity '
                           'expansion)', where)
    try:
        root = ElementTree.fromstring(text)
    except ElementTree.ParseError as exc:
        raise RisouavError(f'the route file is not valid XML ({exc})', where)

    def name(el):
        return _GPX_NS.sub('', el.tag)
    if name(root) != 'gpx' or not _GPX_NS.match(root.tag):
        raise RisouavError(f'expected a GPX 1.0/1.1 document, got <{root.tag}>', where)
    tracks = [el for el in root if name(el) == 'trk']
    if len(tracks) != 1:
        raise RisouavError(f'a GPX route must hold exactly one <trk>, got {len(tracks)}',
                           where)
    route_id = pathlib.Path(where).stem
    lat, lon, stamps = [], [], []
    for el in tracks[0]:
        if name(el) == 'name' and (el.text or '').strip():
            route_id = el.text.strip()
        if name(el) != 'trkseg':
            continue
        for pt in el:
            if name(pt) != 'trkpt':
                continue
            i = len(lat)
            try:
                lat.append(float(pt.attrib['lat']))
                lon.append(float(pt.attrib['lon']))
            except (KeyError, ValueError):
                raise RisouavError(f'trkpt {i}: lat and lon attributes must be numbers, got '
                                   f'{dict(pt.attrib)}', where)
            time_el = [c for c in pt if name(c) == 'time']
            if not time_el:
                raise RisouavError(f'trkpt {i}: no <time> (a GPX route needs one per point)',
                                   where)
            stamps.append(time_el[0].text or '')
    if not lat:
        raise RisouavError('the GPX track has no <trkpt>', where)
    return lat, lon, _times_from_iso(stamps, where, 'time'), None, route_id


def _load_wgs84_route(path, suffix, scenario):
    """Load a GeoJSON or GPX route and convert it to ENU through the scenario's origin."""
    where = str(path)
    origin = getattr(scenario, 'origin', None)
    if origin is None:
        raise RisouavError('a WGS84 route (GeoJSON/GPX) needs a scenario with an origin '
                           '{lat, lon, alt} to convert it to the map frame', where)
    text = read_text_file(path, 'route file')
    parse = _parse_gpx if suffix == '.gpx' else _parse_geojson
    lat, lon, times, speed, route_id = parse(text, where)
    if len(lat) < 2:
        raise RisouavError(f'a route needs at least two points, got {len(lat)}', where)
    for i, (la, lo) in enumerate(zip(lat, lon)):
        if not (math.isfinite(la) and math.isfinite(lo) and abs(la) <= 90 and abs(lo) <= 180):
            raise RisouavError(f'vertex {i}: ({la}, {lo}) is not a WGS84 lat, lon', where)
    from risouav_planner.geo import EnuFrame
    enu = EnuFrame(origin).to_enu(lat, lon, np.full(len(lat), origin.alt))[:, :2]
    lo_b, hi_b = scenario.world.bounds
    outside = np.flatnonzero(((enu < lo_b[:2]) | (enu > hi_b[:2])).any(axis=1))
    if outside.size:
        i = int(outside[0])
        raise RisouavError(
            f'vertex {i} (lat {lat[i]:.7f}, lon {lon[i]:.7f}; ENU {np.round(enu[i], 1).tolist()}'
            f' m) is outside the map bounds {lo_b[:2].tolist()} .. {hi_b[:2].tolist()}', where)
    if times is not None:
        if len(times) != len(lat):
            raise RisouavError(f'{len(times)} times for {len(lat)} vertices', where)
        t = np.asarray(times, dtype=float)
        bad = np.flatnonzero(~(np.diff(t) > 0))
        if bad.size or not np.isfinite(t).all():
            i = int(bad[0]) + 1 if bad.size else int(np.flatnonzero(~np.isfinite(t))[0])
            raise RisouavError(f'times must increase strictly and be finite: vertex {i} at '
                               f'{t[i]:g} s after {t[i - 1]:g} s', where)
        segment_times = np.diff(t)
    else:
        v = np.broadcast_to(np.asarray(speed, dtype=float), (len(lat) - 1,))
        if not (np.isfinite(v) & (v > 0)).all():
            raise RisouavError(f'speed_mps must be > 0, got {speed!r}', where)
        segment_times = np.linalg.norm(np.diff(enu, axis=0), axis=1) / v
        zero = np.flatnonzero(~(segment_times > 0))
        if zero.size:
            raise RisouavError(f'segment {zero[0] + 1} has length 0: a speed profile cannot '
                               'time it', where)
    if not isinstance(route_id, (str, int)) or isinstance(route_id, bool):
        raise RisouavError(f'route_id: expected a string, got {route_id!r}', where)
    return make_route(enu, segment_times, route_id, where=where)


def check_route_on_map(route, scenario, where='route'):
    """
    Check a route against a scenario's map and UAV limits; raise RisouavError on the first issue.

    Each R[k] must lie inside the map and outside every building, and the UAV must be able to
    follow: even with the largest allowed offset from both ends, segment k needs a horizontal
    speed of (|R[k] - R[k-1]| - 2 max_offset) / T[k], which must not exceed V_max.
    """
    world = scenario.world
    pts = route.route_points
    inside_map = world.contains_xy(pts)
    for k in np.flatnonzero(~inside_map):
        raise RisouavError(f'route point R[{k}] {pts[k].tolist()} is outside the map', where)
    ground = np.column_stack([pts, np.full(len(pts), 0.5)])
    for k in np.flatnonzero(world.inside(ground)):
        raise RisouavError(f'route point R[{k}] {pts[k].tolist()} is inside a building', where)
    lengths = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    need = (lengths - 2 * scenario.planner.max_offset) / route.segment_times
    for i in np.flatnonzero(need > scenario.limits.v_max):
        raise RisouavError(
            f'segment {i + 1} (R[{i}] -> R[{i + 1}], {lengths[i]:.0f} m in '
            f'{route.segment_times[i]:g} s) needs a UAV speed of at least {need[i]:.1f} m/s, '
            f'above V_max = {scenario.limits.v_max:g} m/s', where)
    return route
