"""
`risouav route DIR --from LAT,LON --to LAT,LON`: an ambulance route on the city's streets.

The fastest drivable path on DIR's street graph (map.streets, default streets.json, from
`risouav map import`), resampled into route points the planner takes: legs of at least 2 r
(planner.sphere_radius), each within reach of the UAV (ambulance speed <= 0.75 V_max), the
path's corners kept (risouav_planner.streets). Written into DIR/scenario.yaml (its route and
uav blocks, the UAV start moved above R[0]; the rest of the file kept) or, with --out FILE, a
route file for the route listener: YAML in ENU, or with a .geojson/.json name a WGS84 GeoJSON
LineString with per-vertex times. Exit 2 with one message on a bad input.
"""

import json
import math
import pathlib
import sys

import numpy as np
import yaml

from risouav_planner import osm, streets
from risouav_planner.errors import RisouavError
from risouav_planner.geo import EnuFrame
from risouav_planner.route import read_yaml_file
from risouav_planner.scenario import load_scenario


def add_arguments(parser):
    """Add the scenario directory, --from, --to, --speed, --out and --id."""
    parser.description = __doc__
    parser.add_argument('scenario', help='scenario directory made by `risouav map import`')
    parser.add_argument('--from', dest='src', required=True, help='LAT,LON (WGS84 degrees)')
    parser.add_argument('--to', dest='dst', required=True, help='LAT,LON (WGS84 degrees)')
    parser.add_argument('--speed', type=float, default=None,
                        help='ambulance speed on every street, m/s (default: maxspeed tags, '
                             'class defaults for untagged, capped at 0.75 V_max)')
    parser.add_argument('--out', default=None,
                        help='write a route file here instead of the scenario: YAML (ENU), or '
                             'GeoJSON (WGS84) for a .geojson/.json name')
    parser.add_argument('--id', default='osm-route', help='route id (default osm-route)')


def _route(ns):
    src = osm.parse_latlon(ns.src, '--from')
    dst = osm.parse_latlon(ns.dst, '--to')
    if src == dst:
        raise RisouavError('they are the same point', '--from and --to')
    if ns.speed is not None and not (math.isfinite(ns.speed) and ns.speed > 0):
        raise RisouavError(f'expected a positive number of m/s, got {ns.speed}', '--speed')
    directory = pathlib.Path(ns.scenario)
    yml = directory / 'scenario.yaml' if directory.is_dir() else directory
    scenario = load_scenario(yml)
    if scenario.origin is None:
        raise RisouavError('the scenario has no origin (lat/lon cannot be placed on its map)',
                           str(yml))
    doc = read_yaml_file(yml, 'scenario file')
    graph = streets.StreetGraph.load(yml.parent / doc['map'].get('streets', 'streets.json'))
    frame = EnuFrame(scenario.origin)
    a = frame.to_enu(src[0], src[1], scenario.origin.alt)[:2]
    b = frame.to_enu(dst[0], dst[1], scenario.origin.alt)[:2]
    pts, times, path, tol = streets.street_route(
        graph, a, b, scenario.planner.sphere_radius, scenario.limits.v_max, ns.speed,
        world=scenario.world, mt_height=scenario.mt_height, where='street graph')
    legs = np.hypot(*np.diff(pts, axis=0).T)
    summary = {'length_m': path.length, 'time_s': float(np.sum(times)), 'points': len(pts),
               'legs_m': (float(legs.min()), float(legs.max())),
               'max_leg_speed': float((legs / times).max()), 'tolerance_m': tol,
               'disjoint': streets.spheres_disjoint(pts, scenario.planner.sphere_radius)}
    if ns.out is not None:
        out = pathlib.Path(ns.out)
        if out.suffix.lower() in ('.geojson', '.json'):
            # a WGS84 GeoJSON LineString with per-vertex times (route.py's GeoJSON route)
            ll = frame.to_geodetic(np.column_stack([pts, np.full(len(pts),
                                                                 scenario.origin.alt)]))
            stamps = np.concatenate([[0.0], np.cumsum(times)])
            coords = [[round(float(lon), 8), round(float(lat), 8)] for lat, lon, _ in ll]
            doc = {'type': 'Feature',
                   'properties': {'route_id': ns.id,
                                  'times': [round(float(t), 2) for t in stamps]},
                   'geometry': {'type': 'LineString', 'coordinates': coords}}
            out.write_text(json.dumps(doc) + '\n')
        elif out.suffix.lower() == '.gpx':
            raise RisouavError('write a .yaml (ENU) or .geojson/.json (WGS84) route file',
                               '--out')
        else:
            points = [[round(float(x), 2), round(float(y), 2)] for x, y in pts]
            doc = {'route_id': ns.id, 'route_points': points,
                   'segment_times': [round(float(t), 2) for t in times]}
            out.write_text(yaml.safe_dump(doc, default_flow_style=None, sort_keys=False))
        summary['written'] = ns.out
        return summary
    old = yml.read_text()
    comment = (f'risouav route --from {ns.src} --to {ns.dst}'
               + (f' --speed {ns.speed:g}' if ns.speed is not None else '')
               + f': {path.length:.0f} m of streets in {np.sum(times):.1f} s,\n'
               f'{len(pts) - 1} legs of {legs.min():.0f}-{legs.max():.0f} m (>= 2 r), '
               f'at most {summary["max_leg_speed"]:.1f} m/s')
    text = streets.replace_block(old, 'route', osm.route_block(
        pts.round(2), times.round(2), ns.id, scenario.mt_height, comment))
    start = osm.start_above([(bd[0], bd[1]) for bd in _footprints(scenario)], pts,
                            scenario.limits.clearance)
    text = streets.replace_block(text, 'uav', osm.uav_block(*start))
    yml.write_text(text)
    try:
        load_scenario(yml)
    except RisouavError:
        yml.write_text(old)     # leave the scenario as it was
        raise
    summary['written'] = str(yml)
    return summary


def _footprints(scenario):
    """(shapely polygon, height) of the scenario's GeoJSON buildings (for the UAV start)."""
    from risouav_planner.world import load_geojson
    doc = read_yaml_file(scenario.directory / 'scenario.yaml', 'scenario file')
    name = doc['map'].get('buildings')
    return load_geojson(scenario.directory / name) if name else []


def main(args):
    """Run `risouav route`; returns 0, or 2 with one message on a bad input."""
    try:
        s = _route(args)
    except RisouavError as exc:
        print(f'risouav route: {exc}', file=sys.stderr)
        return 2
    print(f"route: {s['length_m']:.0f} m, {s['time_s']:.1f} s, {s['points']} points (legs "
          f"{s['legs_m'][0]:.0f}-{s['legs_m'][1]:.0f} m, at most {s['max_leg_speed']:.1f} m/s)"
          f"; wrote {s['written']}")
    if not s['disjoint']:
        print('risouav route: warning: two non-consecutive route points are closer than 2 r '
              '(the path passes itself)', file=sys.stderr)
    return 0
