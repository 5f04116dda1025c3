"""The ambulance's map route R[k] with segment travel times T[k] (eq. (13), Table I rows 1-2)."""

from dataclasses import dataclass
import pathlib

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


def load_route_file(path):
    """
    Load a route file (route_id, route_points [[x, y], ...], segment_times [T1, ...]).

    The route listener's and the ambulance's file input; RisouavError naming the file and the
    key on any problem.
    """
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
