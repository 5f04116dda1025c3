"""
WGS84 route files (GeoJSON, GPX) converted to ENU through the scenario's origin.

The expected ENU points come from PROJ's geocentric CRS (EPSG:4979 -> EPSG:4978) and the
ECEF -> ENU rotation written out here, not from risouav_planner.geo's topocentric pipeline;
one value is checked by hand (an arc-second of latitude is M * pi / 648000 m).
"""

import json
import math
import pathlib
import shutil

from geo_oracle import to_enu, to_geodetic
import numpy as np
import pytest
from risouav_planner.errors import RisouavError
from risouav_planner.route import load_route_file
from risouav_planner.scenario import load_scenario

ROOT = pathlib.Path(__file__).resolve().parents[3]
ORIGIN = (60.1699, 24.9384, 25.0)   # lat, lon, ellipsoidal height (Helsinki)
A, F = 6378137.0, 1 / 298.257223563
E2 = F * (2 - F)


def scenario_with_origin(directory, origin=ORIGIN):
    """Copy maps/dense_urban to directory with `origin` added; return its path."""
    dst = pathlib.Path(directory) / 'dense_urban_geo'
    shutil.copytree(ROOT / 'maps' / 'dense_urban', dst)
    text = (dst / 'scenario.yaml').read_text()
    if origin is not None:
        text += f'\norigin: {{lat: {origin[0]}, lon: {origin[1]}, alt: {origin[2]}}}\n'
    (dst / 'scenario.yaml').write_text(text)
    return dst


@pytest.fixture(scope='module')
def scenario(tmp_path_factory):
    """Return dense_urban with an origin (bounds x -140..350, y -140..210 m)."""
    return load_scenario(scenario_with_origin(tmp_path_factory.mktemp('geo')))


def enu_independent(lat, lon, h, origin=ORIGIN):
    """ENU (m) of WGS84 points by the tests' own ECEF construction."""
    return to_enu(lat, lon, h, origin)


def geodetic_independent(enu, origin=ORIGIN):
    """WGS84 (lat, lon, h) of ENU points by the tests' own ECEF construction."""
    return to_geodetic(enu, origin)


# ENU vertices of a route inside the map (a street corner route) and their WGS84 positions
ENU = np.array([[0.0, 0.0, 0.0], [70.0, 0.0, 0.0], [70.0, 70.0, 0.0], [280.0, 140.0, 0.0]])
GEO = geodetic_independent(ENU)
TIMES = [0.0, 9.0, 17.5, 44.0]


def write(tmp_path, name, text):
    """Write a route file; return its path."""
    path = tmp_path / name
    path.write_text(text)
    return path


def feature(props, coords=None):
    """Return a GeoJSON Feature of the route's vertices with properties."""
    coords = coords if coords is not None else [[lo, la, 10.0] for la, lo, _ in GEO]
    return {'type': 'Feature', 'properties': props,
            'geometry': {'type': 'LineString', 'coordinates': coords}}


def test_hand_value_an_arc_second_of_latitude(scenario, tmp_path):
    m = A * (1 - E2) / (1 - E2 * math.sin(math.radians(ORIGIN[0])) ** 2) ** 1.5
    north = m * math.pi / 648000.0   # one arc-second of latitude, ~30.95 m at 60.17 N
    lat1 = ORIGIN[0] + 1 / 3600
    path = write(tmp_path, 'r.geojson', json.dumps(feature(
        {'times': [0, 5]}, [[ORIGIN[1], ORIGIN[0]], [ORIGIN[1], lat1]])))
    route = load_route_file(path, scenario)
    assert route.route_points[0] == pytest.approx([0.0, 0.0], abs=1e-6)
    # the meridian arc; the chord is shorter by (north/2)^3/(3 M^2)-ish, far below 1 mm
    assert route.route_points[1] == pytest.approx([0.0, north], abs=1e-3)


def test_geojson_feature_with_times(scenario, tmp_path):
    path = write(tmp_path, 'route.geojson', json.dumps(feature({'times': TIMES,
                                                                'route_id': 'hki-1'})))
    route = load_route_file(path, scenario)
    # vertex heights are ignored: each vertex is taken at the origin's height
    want = enu_independent(GEO[:, 0], GEO[:, 1], np.full(4, ORIGIN[2]))[:, :2]
    assert np.abs(route.route_points - want).max() < 1e-3
    assert np.abs(route.route_points - ENU[:, :2]).max() < 0.01   # 280 m: curvature << 1 cm
    assert route.segment_times == pytest.approx(np.diff(TIMES))
    assert route.route_id == 'hki-1'


def test_geojson_bare_geometry_with_4th_coordinate_and_collection(scenario, tmp_path):
    geom = {'type': 'LineString',
            'coordinates': [[lo, la, 0.0, t + 100.0] for (la, lo, _), t in zip(GEO, TIMES)]}
    route = load_route_file(write(tmp_path, 'g.json', json.dumps(geom)), scenario)
    assert route.segment_times == pytest.approx(np.diff(TIMES))
    assert route.route_id == 'g'
    coll = {'type': 'FeatureCollection', 'features': [feature({'times': TIMES})]}
    route = load_route_file(write(tmp_path, 'c.geojson', json.dumps(coll)), scenario)
    assert np.abs(route.route_points - ENU[:, :2]).max() < 0.01


def test_geojson_coord_times_iso(scenario, tmp_path):
    iso = ['2026-12-21T10:00:00Z', '2026-12-21T10:00:09Z', '2026-12-21T10:00:17.5Z',
           '2026-12-21T12:00:44+02:00']   # the same instant as 10:00:44Z
    path = write(tmp_path, 'r.geojson', json.dumps(feature({'coordTimes': iso})))
    assert load_route_file(path, scenario).segment_times == pytest.approx(np.diff(TIMES))


def test_geojson_speed_profile(scenario, tmp_path):
    want = enu_independent(GEO[:, 0], GEO[:, 1], np.full(4, ORIGIN[2]))[:, :2]
    lengths = np.linalg.norm(np.diff(want, axis=0), axis=1)   # 70, 70, 234.8 m
    path = write(tmp_path, 'r.geojson', json.dumps(feature({'speed_mps': 7.0})))
    got = load_route_file(path, scenario).segment_times
    assert got == pytest.approx(lengths / 7.0, abs=1e-4)
    path = write(tmp_path, 's.geojson', json.dumps(feature({'speed_mps': [5.0, 7.0, 10.0]})))
    assert load_route_file(path, scenario).segment_times == pytest.approx(
        lengths / [5.0, 7.0, 10.0], abs=1e-4)
    assert lengths[0] == pytest.approx(70.0, abs=1e-3)


GPX = '''<?xml version="1.0" encoding="UTF-8"?>
<gpx version="1.1" creator="test" xmlns="http://www.topografix.com/GPX/1/1">
  <trk><name>ambulance run</name>
    <trkseg>
{pts}
    </trkseg>
  </trk>
</gpx>
'''


def gpx_points(times=None, geo=GEO):
    """Return <trkpt> lines of the vertices with ISO times (s after 10:00:00Z)."""
    times = TIMES if times is None else times
    return '\n'.join(
        f'      <trkpt lat="{la:.10f}" lon="{lo:.10f}"><ele>12.0</ele>'
        f'<time>2026-12-21T10:{int(t) // 60:02d}:{t % 60:06.3f}Z</time></trkpt>'
        for (la, lo, _), t in zip(geo, times))


def test_gpx_track(scenario, tmp_path):
    route = load_route_file(write(tmp_path, 'run.gpx', GPX.format(pts=gpx_points())), scenario)
    want = enu_independent(GEO[:, 0], GEO[:, 1], np.full(4, ORIGIN[2]))[:, :2]
    assert np.abs(route.route_points - want).max() < 1e-3
    assert route.segment_times == pytest.approx(np.diff(TIMES))
    assert route.route_id == 'ambulance run'
    # GPX 1.0 namespace, two segments concatenated
    text = GPX.format(pts=gpx_points()).replace('GPX/1/1', 'GPX/1/0').replace(
        '</trkpt>\n      <trkpt lat="' + f'{GEO[2, 0]:.10f}',
        '</trkpt>\n    </trkseg><trkseg>\n      <trkpt lat="' + f'{GEO[2, 0]:.10f}')
    assert text.count('<trkseg>') == 2
    assert len(load_route_file(write(tmp_path, 'v10.gpx', text), scenario).route_points) == 4


@pytest.mark.parametrize('name, text, match', [
    ('a.geojson', '{"type": "Feature", ', 'not valid JSON'),
    ('a.geojson', json.dumps({'type': 'Point', 'coordinates': [24.9, 60.1]}), 'LineString'),
    ('a.geojson', json.dumps(feature({})), 'exactly one of'),
    ('a.geojson', json.dumps(feature({'times': [0, 1, 2]})), '3 times for 4 vertices'),
    ('a.geojson', json.dumps(feature({'times': [0, 9, 9, 20]})), 'increase strictly'),
    ('a.geojson', json.dumps(feature({'times': [0, 9, 5, 20]})), 'vertex 2 at 5 s'),
    ('a.geojson', json.dumps(feature({'speed_mps': 0})), 'speed_mps must be > 0'),
    ('a.geojson', json.dumps(feature({'speed_mps': [1, 2]})), 'one number per segment'),
    ('a.geojson', json.dumps(feature({'times': TIMES}, [[24.9384, 60.1699], [24.9, 91.0]])),
     'not a WGS84'),
    ('a.gpx', '<gpx><trk/></gpx>', 'GPX 1.0/1.1'),
    ('a.gpx', GPX.format(pts=gpx_points())[:-20], 'not valid XML'),
    ('a.gpx', GPX.format(pts=gpx_points()).replace('<time>', '<tim>').replace(
        '</time>', '</tim>'), 'no <time>'),
    ('a.gpx', GPX.format(pts=gpx_points(times=[0, 9, 8, 44])), 'increase strictly'),
    ('a.gpx', GPX.format(pts=gpx_points()).replace(
        '<trk>', '<trk></trk><trk>'), 'exactly one <trk>'),
    ('a.gpx', GPX.format(pts=gpx_points()).replace('lat="', 'lat="x'), 'must be numbers'),
])
def test_malformed_files_are_refused(scenario, tmp_path, name, text, match):
    with pytest.raises(RisouavError, match=match):
        load_route_file(write(tmp_path, name, text), scenario)


def test_outside_the_map_bounds(scenario, tmp_path):
    far = geodetic_independent([[0.0, 0.0, 0.0], [400.0, 0.0, 0.0]])   # x max is 350 m
    coords = [[lo, la] for la, lo, _ in far]
    path = write(tmp_path, 'r.geojson', json.dumps(feature({'times': [0, 60]}, coords)))
    with pytest.raises(RisouavError, match=r'vertex 1 .*outside the map bounds'):
        load_route_file(path, scenario)


def test_gpx_entities_refused(scenario, tmp_path):
    bomb = ('<?xml version="1.0"?>\n<!DOCTYPE gpx [<!ENTITY a "aaaaaaaaaa">'
            '<!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;">]>\n' + GPX.split('\n', 1)[1])
    with pytest.raises(RisouavError, match='DTD or entity'):
        load_route_file(write(tmp_path, 'bomb.gpx', bomb), scenario)


def test_no_origin_is_an_error(tmp_path):
    path = write(tmp_path, 'r.geojson', json.dumps(feature({'times': TIMES})))
    with pytest.raises(RisouavError, match='needs a scenario with an origin'):
        load_route_file(path)
    plain = load_scenario(ROOT / 'maps' / 'dense_urban')
    assert plain.origin is None
    with pytest.raises(RisouavError, match='needs a scenario with an origin'):
        load_route_file(path, plain)
    with pytest.raises(RisouavError, match='needs a scenario with an origin'):
        load_route_file(write(tmp_path, 'r.gpx', GPX.format(pts=gpx_points())), plain)


def test_yaml_route_unchanged(tmp_path):
    path = write(tmp_path, 'r.yaml', 'route_points: [[0, 0], [10, 0]]\nsegment_times: [2]\n')
    route = load_route_file(path)
    assert route.route_points.tolist() == [[0.0, 0.0], [10.0, 0.0]] and route.route_id == 'r'
