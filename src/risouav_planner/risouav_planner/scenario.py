"""
Scenarios: one directory under maps/ with a scenario.yaml naming everything a mission needs.

The file gives, in a local ENU frame in metres: the buildings (GeoJSON footprints with a
``height``, watertight mesh files and/or a folder of mesh parts), base stations, the
ambulance route R[k] with segment times T[k] (eq. (13)), the UAV start pose, the UAV limits
of eqs. (1) and (14), the Stage 1/2 planner settings, the channel settings of eqs. (5)-(9)
and the energy weights of eq. (15).

Loading validates everything and raises RisouavError naming the file, the field and what was
expected: unknown keys (typos), missing keys, NaN/inf, non-positive T[k], fewer than two route
points, Z_min >= Z_max, an empty or unreadable map, a route point, base station or UAV start
inside a building; physically impossible values (a negative or inverted altitude band, a
start above Z_max or outside the map, a base station outside the map, element counts, sample
counts and heights far beyond any real system: see _CAPS), a missing section, a file that is
not UTF-8.

Channel: ``channel.model`` is 'paper' (default; rho_db, noise_dbm, num_elements given) or
'physical' (a link budget: the gains, array_size N of an N x N RIS, bandwidth_hz and
noise_figure_db given; rho_db, noise_dbm and num_elements derived, see _channel); the keys of
the other model are errors.

Open meshes: ``map.mesh_parts: DIR`` (relative to the scenario directory) is a folder of
PLY/OBJ/STL parts, grouped per building by the file stem up to the first '-'
(``building_12-itu_concrete.ply`` is a part of ``building_12``, the Blender-OSM / Sionna RT
export convention). A merged building that is not watertight (split per material, open at
the bottom) is loaded with world.py's open-building rule: LoS from its triangles, inside and
clearance from its footprint prism up to the roof. ``map.meshes`` still takes only watertight
meshes.

W_max: the paper gives W_max = pi/6 rad per slot. We read "slot" as a Stage 2 slot, whose mean
duration is sum_k T[k] / (K E), so ``w_max_per_slot`` in the file becomes
w_max = w_max_per_slot * K * E / sum_k T[k] rad/s (UavLimits.w_max). A file may instead give
``w_max`` directly in rad/s (exactly one of the two).
"""

from dataclasses import dataclass, field
import math
import pathlib

import numpy as np

from risouav_planner import channel as chan
from risouav_planner.errors import RisouavError
from risouav_planner.geo import GeoOrigin
from risouav_planner.route import make_route, MapRoute, read_yaml_file
from risouav_planner.world import MAX_COORD, World


@dataclass(frozen=True)
class BaseStation:
    """A base station n: id, position p_n^BS (3,) in ENU metres, transmit power in dBm."""

    id: str
    position: np.ndarray
    tx_power_dbm: float


@dataclass(frozen=True)
class UavLimits:
    """Limits of eqs. (1) and (14) in SI units (w in rad/s) plus the UAV clearance radius."""

    v_max: float
    u_max: float
    w_max: float
    v_dot_max: float
    u_dot_max: float
    w_dot_max: float
    z_min: float
    z_max: float
    clearance: float
    w_max_per_slot: float = float('nan')   # the paper's rad/slot value when the file gave it


@dataclass(frozen=True)
class PlannerSettings:
    """
    Stage 1 (Q_k, r, offset, max_draws) and Stage 2 (E, B) settings and the run's seed.

    Robustness settings (ours, not the paper's; 0 gives the paper's planner): los_margin (m),
    LoS (4)/(11) must also hold from the six axis offsets of +-los_margin around a pose, so
    that a tracking error of that size keeps both links; smoothness (dimensionless), weight of
    the Stage 2 pairwise term on how far each step departs from the tube's smoothed centre
    line, in units of eq. (19) (m^2) per m^2 of departure.
    """

    samples_per_point: int
    sphere_radius: float
    max_offset: float
    slots_per_segment: int
    samples_per_slot: int
    seed: int
    max_draws: int
    los_margin: float = 0.0
    smoothness: float = 0.0


@dataclass(frozen=True)
class ChannelSettings:
    """
    Channel of eqs. (5)-(9): powers in dBm, rho in dB (linear gain 10^(rho/10)), SI units.

    model='paper' (default): the paper's channel, the fields after heading_model unused.
    model='physical' (ours): the link budget of risouav_planner.channel; the loader derives
    rho_db = 20 log10(lambda / 4 pi), noise_dbm from bandwidth_hz and noise_figure_db and
    num_elements = array_size^2 (an N x N planar RIS); gains in dBi.
    """

    p_bs_dbm: float
    noise_dbm: float
    rho_db: float
    gamma: float
    wavelength: float
    element_spacing: float
    num_elements: int
    snr_min_db: float
    heading_model: str = 'geometric'
    model: str = 'paper'
    bs_gain_dbi: float = 0.0
    mt_gain_dbi: float = 0.0
    element_gain_dbi: float = 0.0
    element_pattern_q: float = 0.0
    array_size: int = 0
    bandwidth_hz: float = float('nan')
    noise_figure_db: float = float('nan')
    gamma_direct: float = float('nan')


@dataclass(frozen=True)
class EnergySettings:
    """Weights of eq. (15); literal_sum=True keeps the paper's v_x + v_y (no absolute values)."""

    alpha_1: float
    alpha_2: float
    literal_sum: bool = False


@dataclass(frozen=True)
class Scenario:
    """Everything a mission needs, loaded and validated from one scenario.yaml."""

    name: str
    directory: pathlib.Path
    world: World
    base_stations: list
    route: MapRoute
    uav_start: np.ndarray
    uav_start_yaw: float
    limits: UavLimits
    planner: PlannerSettings
    channel: ChannelSettings
    energy: EnergySettings
    mt_height: float = 1.5
    description: str = ''
    extra: dict = field(default_factory=dict)
    origin: GeoOrigin = None   # WGS84 anchor of the ENU frame (optional key origin)

    def mt_position(self, t):
        """Ambulance antenna position (..., 3) at schedule time t: route xy, z = mt_height."""
        xy = self.route.position_at(t)
        z = np.full(xy.shape[:-1] + (1,), self.mt_height)
        return np.concatenate([xy, z], axis=-1)

    @property
    def route_points_3d(self):
        """Route points R[k] (K+1, 3) at the ambulance antenna height."""
        r = self.route.route_points
        return np.column_stack([r, np.full(len(r), self.mt_height)])


# ------------------------------------------------------------------------------ schema
_REQ, _OPT = True, False
_SCHEMA = {
    'name': _REQ, 'description': _OPT,
    # origin: {lat, lon, alt} (WGS84 deg, m) of the ENU origin, optional (see _origin)
    'origin': _OPT,
    # map.streets: the street graph of an imported city (streets.json, read by risouav
    # route only; see risouav_planner.streets)
    'map': {'buildings': _OPT, 'meshes': _OPT, 'mesh_parts': _OPT, 'bounds': _REQ,
            'streets': _OPT},
    'base_stations': _REQ,
    'route': {'id': _OPT, 'points': _REQ, 'segment_times': _REQ, 'mt_height': _OPT},
    'uav': {'start': _REQ, 'start_yaw': _REQ},
    'limits': {'v_max': _REQ, 'u_max': _REQ, 'w_max': _OPT, 'w_max_per_slot': _OPT,
               'v_dot_max': _REQ, 'u_dot_max': _REQ, 'w_dot_max': _REQ, 'z_min': _REQ,
               'z_max': _REQ, 'clearance': _REQ},
    'planner': {'samples_per_point': _REQ, 'sphere_radius': _REQ, 'max_offset': _REQ,
                'slots_per_segment': _REQ, 'samples_per_slot': _REQ, 'seed': _REQ,
                'max_draws': _REQ, 'los_margin': _OPT, 'smoothness': _OPT},
    # noise_dbm, rho_db, num_elements: required by model 'paper', derived by 'physical'
    # (see _PHYSICAL_KEYS and _channel)
    'channel': {'p_bs_dbm': _REQ, 'noise_dbm': _OPT, 'rho_db': _OPT, 'gamma': _REQ,
                'wavelength': _REQ, 'element_spacing': _REQ, 'num_elements': _OPT,
                'snr_min_db': _REQ, 'heading_model': _OPT, 'model': _OPT,
                'bs_gain_dbi': _OPT, 'mt_gain_dbi': _OPT, 'element_gain_dbi': _OPT,
                'element_pattern_q': _OPT, 'array_size': _OPT, 'bandwidth_hz': _OPT,
                'noise_figure_db': _OPT, 'gamma_direct': _OPT},
    'energy': {'alpha_1': _REQ, 'alpha_2': _REQ, 'literal_sum': _OPT},
}
_BS_KEYS = {'id': _REQ, 'position': _REQ, 'tx_power_dbm': _OPT}
# channel keys per model: True = required, False = optional; keys of the other model are errors
_PAPER_KEYS = {'noise_dbm': True, 'rho_db': True, 'num_elements': True}
_PHYSICAL_KEYS = {'bs_gain_dbi': True, 'mt_gain_dbi': True, 'array_size': True,
                  'bandwidth_hz': True, 'noise_figure_db': True, 'element_gain_dbi': False,
                  'element_pattern_q': False, 'gamma_direct': False}

# Upper bounds far beyond any real system (a typo of a few orders of magnitude, or a value
# that would exhaust memory, is refused with its name rather than planned with).
_CAPS = {
    'channel.num_elements': 1 << 20,        # a 1024 x 1024 RIS
    'channel.array_size': 1 << 10,
    'planner.samples_per_point': 100_000, 'planner.samples_per_slot': 100_000,
    'planner.slots_per_segment': 10_000, 'planner.max_draws': 10_000_000,
}
MAX_ALTITUDE = 10_000.0  # m (Z_max, station and start heights)
MAX_SPEED = 1000.0       # m/s (V_max, U_max) and m/s^2 (accelerations)


class _Reader:
    """Typed field access that names file and field in every error."""

    def __init__(self, path):
        self.path = str(path)

    def fail(self, fld, expected, got=None):
        msg = f'{fld}: expected {expected}'
        if got is not None:
            msg += f', got {got!r}'
        raise RisouavError(msg, self.path)

    def keys(self, mapping, schema, prefix):
        if not isinstance(mapping, dict):
            self.fail(prefix or '(top level)', 'a mapping of keys', mapping)
        for k in mapping:
            if k not in schema:
                known = ', '.join(sorted(schema))
                self.fail(f'{prefix}{k}', f'a known key (unknown key; known: {known})')
        for k, req in schema.items():
            if (req is _REQ or isinstance(req, dict)) and k not in mapping:
                what = 'this section (missing)' if isinstance(req, dict) else 'this key (missing)'
                self.fail(f'{prefix}{k}', what)

    def number(self, d, key, prefix, positive=False, nonneg=False, maximum=None):
        v = d[key]
        fld = prefix + key
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.fail(fld, 'a number', v)
        try:
            v = float(v)
        except OverflowError:   # an integer beyond float range
            self.fail(fld, 'a finite number', v)
        if not math.isfinite(v):
            self.fail(fld, 'a finite number', v)
        if positive and v <= 0:
            self.fail(fld, 'a positive number', v)
        if nonneg and v < 0:
            self.fail(fld, 'a non-negative number', v)
        if maximum is not None and abs(v) > maximum:
            self.fail(fld, f'a number of magnitude at most {maximum:g}', v)
        return v

    def integer(self, d, key, prefix, minimum=1):
        v = d[key]
        cap = _CAPS.get(prefix + key)
        if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
            self.fail(prefix + key, f'an integer >= {minimum}', v)
        if cap is not None and v > cap:
            self.fail(prefix + key, f'an integer <= {cap} (a real system has far fewer)', v)
        return int(v)

    def vector(self, v, n, fld, maximum=MAX_COORD):
        if not isinstance(v, (list, tuple)) or len(v) != n or any(
                isinstance(x, bool) or not isinstance(x, (int, float)) for x in v):
            self.fail(fld, f'a list of {n} numbers', v)
        try:
            arr = np.asarray(v, dtype=float)
        except OverflowError:
            self.fail(fld, f'a list of {n} finite numbers', v)
        if not np.isfinite(arr).all():
            self.fail(fld, f'a list of {n} finite numbers', v)
        if np.abs(arr).max() > maximum:
            self.fail(fld, f'coordinates within {maximum:g} m of the origin', v)
        return arr

    def string(self, d, key, prefix, default=None):
        v = d.get(key, default)
        if isinstance(v, bool) or not isinstance(v, (str, int, float)) or v == '':
            self.fail(prefix + key, 'a non-empty string', v)
        return str(v)


def _channel(rd, c):
    """Validate the channel section for model 'paper' (default) or 'physical'."""
    p = 'channel.'
    kind = c.get('model', 'paper')
    if kind not in ('paper', 'physical'):
        rd.fail(p + 'model', "'paper' or 'physical'", kind)
    model = c.get('heading_model', 'geometric')
    if model not in ('geometric', 'paper'):
        rd.fail('channel.heading_model', "'geometric' or 'paper'", model)
    mine, other = ((_PAPER_KEYS, _PHYSICAL_KEYS) if kind == 'paper'
                   else (_PHYSICAL_KEYS, _PAPER_KEYS))
    for key in other:
        if key in c:
            why = ('a key of channel.model: physical' if kind == 'paper' else
                   'no such key with channel.model: physical, which derives rho_db from the '
                   'wavelength, noise_dbm from bandwidth_hz and noise_figure_db, and '
                   'num_elements = array_size^2')
            rd.fail(p + key, why + f' (unknown key for model {kind!r})')
    for key, req in mine.items():
        if req and key not in c:
            rd.fail(p + key, f'this key (missing; required by channel.model {kind!r})')
    common = dict(p_bs_dbm=rd.number(c, 'p_bs_dbm', p),
                  gamma=rd.number(c, 'gamma', p, positive=True),
                  wavelength=rd.number(c, 'wavelength', p, positive=True),
                  element_spacing=rd.number(c, 'element_spacing', p, positive=True),
                  snr_min_db=rd.number(c, 'snr_min_db', p), heading_model=model, model=kind)
    if kind == 'paper':
        channel = ChannelSettings(noise_dbm=rd.number(c, 'noise_dbm', p),
                                  rho_db=rd.number(c, 'rho_db', p),
                                  num_elements=rd.integer(c, 'num_elements', p), **common)
    else:
        if model != 'geometric':
            rd.fail(p + 'heading_model', "'geometric' with channel.model: physical (the "
                    "paper's heading-independent cosines are for its ULA)", model)
        lam, d = common['wavelength'], common['element_spacing']
        n = rd.integer(c, 'array_size', p)
        bw = rd.number(c, 'bandwidth_hz', p, positive=True)
        nf = rd.number(c, 'noise_figure_db', p, nonneg=True)
        gains = {k: rd.number(c, k, p) for k in ('bs_gain_dbi', 'mt_gain_dbi')}
        gains['element_gain_dbi'] = (rd.number(c, 'element_gain_dbi', p)
                                     if 'element_gain_dbi' in c
                                     else float(chan.aperture_gain_dbi(d, lam)))
        q = (rd.number(c, 'element_pattern_q', p, nonneg=True)
             if 'element_pattern_q' in c else 0.0)
        for key, lo, hi in (('bandwidth_hz', 1e3, 1e11), ('noise_figure_db', 0.0, 30.0)):
            v = bw if key == 'bandwidth_hz' else nf
            if not lo <= v <= hi:
                rd.fail(p + key, f'a value in [{lo:g}, {hi:g}] (physically plausible)', v)
        for key, v in gains.items():
            if not -30.0 <= v <= 60.0:
                rd.fail(p + key, 'an antenna gain in [-30, 60] dBi (physically plausible)', v)
        if q > 100.0:
            rd.fail(p + 'element_pattern_q', 'an exponent q of cos^q in [0, 100]', q)
        g_d = (rd.number(c, 'gamma_direct', p, positive=True) if 'gamma_direct' in c
               else chan.GAMMA_DIRECT_NLOS)
        if not 0.5 <= g_d <= 10.0:
            rd.fail(p + 'gamma_direct', 'a value in [0.5, 10] (physically plausible)', g_d)
        channel = ChannelSettings(
            noise_dbm=float(chan.thermal_noise_dbm(bw, nf)),
            rho_db=float(chan.free_space_reference_db(lam)), num_elements=n * n,
            array_size=n, bandwidth_hz=bw, noise_figure_db=nf, element_pattern_q=q,
            gamma_direct=g_d, **gains, **common)
    for key, lo, hi in (('p_bs_dbm', -100.0, 100.0), ('noise_dbm', -250.0, 100.0),
                        ('rho_db', -200.0, 200.0), ('gamma', 0.5, 10.0),
                        ('wavelength', 1e-4, 10.0), ('snr_min_db', -100.0, 200.0)):
        v = getattr(channel, key)
        if not lo <= v <= hi:
            rd.fail(p + key, f'a value in [{lo:g}, {hi:g}] (physically plausible)', v)
    if channel.element_spacing > 100 * channel.wavelength:
        rd.fail(p + 'element_spacing', 'a spacing of at most 100 wavelengths',
                channel.element_spacing)
    return channel


def _origin(rd, doc):
    """Read the optional WGS84 anchor ``origin: {lat, lon, alt}`` (alt optional, 0 m)."""
    o = doc.get('origin')
    if o is None:
        return None
    rd.keys(o, {'lat': _REQ, 'lon': _REQ, 'alt': _OPT}, 'origin.')
    lat = rd.number(o, 'lat', 'origin.', maximum=90.0)
    lon = rd.number(o, 'lon', 'origin.', maximum=180.0)
    alt = rd.number(o, 'alt', 'origin.', maximum=100000.0) if 'alt' in o else 0.0
    return GeoOrigin(lat, lon, alt)


def load_scenario(path):
    """
    Load and validate a scenario (a directory holding scenario.yaml, or the yaml file).

    Raises RisouavError naming the file, the field and what was expected on any problem.
    """
    path = pathlib.Path(path)
    yml = path / 'scenario.yaml' if path.is_dir() else path
    rd = _Reader(yml)
    doc = read_yaml_file(yml, 'scenario file')
    if doc is None:
        raise RisouavError('the scenario file is empty', str(yml))
    rd.keys(doc, _SCHEMA, '')
    name = doc['name']
    if not isinstance(name, str) or not name:
        rd.fail('name', 'a non-empty string', name)
    for sect, schema in _SCHEMA.items():
        if isinstance(schema, dict) and sect in doc:
            rd.keys(doc[sect], schema, f'{sect}.')
    directory = yml.parent

    # --- map
    m = doc['map']
    if not isinstance(m['bounds'], list) or len(m['bounds']) != 2:
        rd.fail('map.bounds', '[[xmin, ymin], [xmax, ymax]]', m['bounds'])
    blo = rd.vector(m['bounds'][0], 2, 'map.bounds[0]')
    bhi = rd.vector(m['bounds'][1], 2, 'map.bounds[1]')
    if not (bhi > blo).all():
        rd.fail('map.bounds', 'xmax > xmin and ymax > ymin', m['bounds'])
    geojson = m.get('buildings')
    meshes = m.get('meshes') or []
    parts = m.get('mesh_parts')
    if geojson is None and not meshes and parts is None:
        rd.fail('map', 'at least one of map.buildings (GeoJSON), map.meshes (mesh files) or '
                'map.mesh_parts (a folder of mesh parts)')
    if geojson is not None and not isinstance(geojson, str):
        rd.fail('map.buildings', 'a GeoJSON file name', geojson)
    if not isinstance(meshes, list) or not all(isinstance(x, str) for x in meshes):
        rd.fail('map.meshes', 'a list of mesh file names', meshes)
    if 'streets' in m and (not isinstance(m['streets'], str) or not m['streets']):
        rd.fail('map.streets', 'a street graph file name (streets.json)', m['streets'])
    if parts is not None and (not isinstance(parts, str) or not parts):
        rd.fail('map.mesh_parts', 'a folder name (of PLY/OBJ/STL mesh parts)', parts)
    world = World.from_files(
        geojson=directory / geojson if geojson is not None else None,
        meshes=[directory / x for x in meshes], bounds_xy=(blo, bhi),
        where=f'{yml}: map', mesh_parts=directory / parts if parts is not None else None)

    # --- channel and energy
    channel = _channel(rd, doc['channel'])
    e = doc['energy']
    lit = e.get('literal_sum', False)
    if not isinstance(lit, bool):
        rd.fail('energy.literal_sum', 'true or false', lit)
    energy = EnergySettings(alpha_1=rd.number(e, 'alpha_1', 'energy.', positive=True),
                            alpha_2=rd.number(e, 'alpha_2', 'energy.', positive=True),
                            literal_sum=lit)

    # --- planner
    q = doc['planner']
    p = 'planner.'
    seed = q['seed']
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        rd.fail('planner.seed', 'a non-negative integer', seed)
    planner = PlannerSettings(
        samples_per_point=rd.integer(q, 'samples_per_point', p),
        sphere_radius=rd.number(q, 'sphere_radius', p, positive=True),
        max_offset=rd.number(q, 'max_offset', p, nonneg=True),
        slots_per_segment=rd.integer(q, 'slots_per_segment', p),
        samples_per_slot=rd.integer(q, 'samples_per_slot', p),
        seed=int(seed), max_draws=rd.integer(q, 'max_draws', p),
        los_margin=rd.number(q, 'los_margin', p, nonneg=True) if 'los_margin' in q else 0.0,
        smoothness=rd.number(q, 'smoothness', p, nonneg=True) if 'smoothness' in q else 0.0)

    # --- route (make_route checks counts, finiteness and T[k] > 0)
    r = doc['route']
    pts = r['points']
    if not isinstance(pts, list) or len(pts) < 2:
        rd.fail('route.points', 'a list of at least two [x, y] route points', pts)
    pts = np.array([rd.vector(v, 2, f'route.points[{i}]') for i, v in enumerate(pts)])
    times = r['segment_times']
    if not isinstance(times, list):
        rd.fail('route.segment_times', 'a list of segment times T[k] in seconds', times)
    for i, t in enumerate(times):
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t) \
                or t <= 0:
            rd.fail(f'route.segment_times[{i}]',
                    f'T[{i + 1}] as a positive finite number of seconds', t)
    route = make_route(pts, times, rd.string(r, 'id', 'route.', name), where=f'{yml}: route')
    mt_height = (rd.number(r, 'mt_height', 'route.', nonneg=True, maximum=100.0)
                 if 'mt_height' in r else 1.5)
    ground = np.column_stack([pts, np.full(len(pts), mt_height)])
    inside = world.inside(ground)
    for k in np.flatnonzero(inside):
        rd.fail(f'route.points[{k}]', 'a route point on a street, outside every building',
                pts[k].tolist())
    for k in np.flatnonzero(~world.contains_xy(pts)):
        rd.fail(f'route.points[{k}]', 'a point inside map.bounds', pts[k].tolist())

    # --- limits
    lm = doc['limits']
    p = 'limits.'
    z_min = rd.number(lm, 'z_min', p, nonneg=True, maximum=MAX_ALTITUDE)
    z_max = rd.number(lm, 'z_max', p, positive=True, maximum=MAX_ALTITUDE)
    if not z_min < z_max:
        rd.fail('limits.z_min', f'Z_min < Z_max (z_max = {z_max})', z_min)
    if ('w_max' in lm) == ('w_max_per_slot' in lm):
        rd.fail('limits.w_max', 'exactly one of w_max (rad/s) or w_max_per_slot (rad/slot)')
    k_segments = len(route.segment_times)
    slot = route.duration / (k_segments * planner.slots_per_segment)
    if 'w_max' in lm:
        w_max = rd.number(lm, 'w_max', p, positive=True)
        w_slot = float('nan')
    else:
        w_slot = rd.number(lm, 'w_max_per_slot', p, positive=True)
        w_max = w_slot / slot
    limits = UavLimits(
        v_max=rd.number(lm, 'v_max', p, positive=True, maximum=MAX_SPEED),
        u_max=rd.number(lm, 'u_max', p, positive=True, maximum=MAX_SPEED), w_max=w_max,
        v_dot_max=rd.number(lm, 'v_dot_max', p, positive=True, maximum=MAX_SPEED),
        u_dot_max=rd.number(lm, 'u_dot_max', p, positive=True, maximum=MAX_SPEED),
        w_dot_max=rd.number(lm, 'w_dot_max', p, positive=True, maximum=MAX_SPEED),
        z_min=z_min, z_max=z_max,
        clearance=rd.number(lm, 'clearance', p, nonneg=True, maximum=100.0),
        w_max_per_slot=w_slot)
    if w_max > MAX_SPEED:
        rd.fail('limits.w_max', f'a yaw rate of at most {MAX_SPEED:g} rad/s', w_max)

    # --- base stations
    bss = doc['base_stations']
    if not isinstance(bss, list) or not bss:
        rd.fail('base_stations', 'a non-empty list of base stations')
    stations, seen = [], set()
    for i, b in enumerate(bss):
        pre = f'base_stations[{i}].'
        rd.keys(b, _BS_KEYS, pre)
        bid = rd.string(b, 'id', pre)
        if bid in seen:
            rd.fail(pre + 'id', 'a unique id', bid)
        seen.add(bid)
        pos = rd.vector(b['position'], 3, pre + 'position')
        if not world.contains_xy(pos[None, :2])[0] or not 0.0 <= pos[2] <= MAX_ALTITUDE:
            rd.fail(pre + 'position', 'a base station inside map.bounds, at a height in '
                    f'[0, {MAX_ALTITUDE:g}] m', pos.tolist())
        if world.inside(pos)[0]:
            rd.fail(pre + 'position', 'a base station outside every building (on a mast '
                    'above the roof, say)', pos.tolist())
        txp = (rd.number(b, 'tx_power_dbm', pre, maximum=100.0) if 'tx_power_dbm' in b
               else channel.p_bs_dbm)
        stations.append(BaseStation(bid, pos, txp))

    # --- UAV start
    u = doc['uav']
    start = rd.vector(u['start'], 3, 'uav.start')
    yaw = rd.number(u, 'start_yaw', 'uav.', maximum=100.0)
    if not world.contains_xy(start[None, :2])[0] or not 0.0 <= start[2] <= limits.z_max:
        rd.fail('uav.start', f'a start inside map.bounds at a height in [0, Z_max = '
                f'{limits.z_max:g}] m', start.tolist())
    if not world.points_clear(start, limits.clearance)[0]:
        rd.fail('uav.start', f'a start position outside every building and more than the '
                f'clearance {limits.clearance} m from all', start.tolist())

    desc = doc.get('description', '')
    if not isinstance(desc, (str, type(None))):
        rd.fail('description', 'a text', desc)
    return Scenario(
        name=name, directory=directory, world=world, base_stations=stations, route=route,
        uav_start=start, uav_start_yaw=yaw, limits=limits, planner=planner, channel=channel,
        energy=energy, mt_height=mt_height, description=str(desc or ''),
        origin=_origin(rd, doc))
