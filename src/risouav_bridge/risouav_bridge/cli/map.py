"""
`risouav map import FILE --bbox S,W,N,E --out DIR`: a city from OpenStreetMap as a scenario.

FILE is an OSM PBF (or OSM XML) extract, or a GeoJSON FeatureCollection of WGS84 building
footprints. Writes DIR/buildings.geojson (ENU footprints with heights), DIR/streets.json (the
drivable street graph; empty for GeoJSON) and DIR/scenario.yaml (origin at the bbox centre,
bounds = the bbox, one base station on the tallest roof or --bs, a first ~60 s route from the
street node nearest the centre, dense_urban's limits). Rules: risouav_planner.osm.
Exit 2 with one message on a bad input.
"""

import json
import os
import pathlib
import sys
import tempfile

from risouav_planner import osm, streets
from risouav_planner.errors import RisouavError
from risouav_planner.geo import EnuFrame, GeoOrigin
from risouav_planner.scenario import load_scenario
from risouav_planner.world import World


def add_arguments(parser):
    """Add the sub-command import with its arguments."""
    parser.description = __doc__
    sub = parser.add_subparsers(dest='cmd', required=True, metavar='command')
    p = sub.add_parser('import', help='buildings and streets of an OSM extract as a scenario',
                       allow_abbrev=False)
    p.add_argument('file', help='OSM .pbf (or .osm XML) file, or a GeoJSON FeatureCollection')
    p.add_argument('--bbox', required=True, help='S,W,N,E in WGS84 degrees')
    p.add_argument('--out', required=True, help='scenario directory to write (maps/NAME)')
    p.add_argument('--bs', default=None,
                   help='LAT,LON,H: the base station (H metres above the ENU ground plane); '
                        'default a mast 5 m above the tallest roof')
    p.add_argument('--default-height', type=float, default=osm.DEFAULT_HEIGHT,
                   help=f'height of a building without height or levels tags (default '
                        f'{osm.DEFAULT_HEIGHT:g} m)')
    p.add_argument('--origin', default=None,
                   help='LAT,LON[,ALT] of the ENU origin (default the bbox centre, alt 0)')
    p.add_argument('--name', default=None, help='scenario name (default the folder name)')
    p.add_argument('--json', default=None, metavar='FILE',
                   help="write the summary as JSON to FILE ('-' for stdout)")


def _import(ns):
    bbox = osm.parse_bbox(ns.bbox)
    origin = None
    if ns.origin is not None:
        vals = osm.parse_coords(ns.origin, '--origin', (2, 3))
        origin = GeoOrigin(*vals)
    bs_ll = osm.parse_latlon(ns.bs, '--bs', with_height=True) if ns.bs is not None else None
    src = pathlib.Path(ns.file)
    if not src.is_file():
        raise RisouavError('no such file', str(src))
    city = osm.import_city(src, bbox, ns.default_height, origin)
    out = pathlib.Path(ns.out)
    name = ns.name or out.resolve().name
    if bs_ll is not None:
        frame = EnuFrame(city.origin)
        x, y, _ = frame.to_enu(bs_ll[0], bs_ll[1], city.origin.alt).tolist()
        pos = (x, y, bs_ll[2])
        (x0, y0), (x1, y1) = city.bounds
        if not (x0 <= x <= x1 and y0 <= y <= y1) or not 0.0 <= bs_ll[2] <= 10000.0:
            raise RisouavError(f'{ns.bs} is outside the bbox (or H outside [0, 10000] m): '
                               'the base station must be on the map', '--bs')
        why = f'from --bs {ns.bs} (LAT,LON,H above the ground plane)'
    else:
        pos, bname, h = osm.pick_base_station(city)
        why = (f'a 5 m mast on the tallest roof of >= 100 m^2: {bname}, {h:g} m (pole of '
               'inaccessibility of its footprint)')
    world = World.from_polygons([b[0] for b in city.buildings],
                                [b[1] for b in city.buildings], bounds_xy=city.bounds)
    graph = streets.StreetGraph(city.nodes, [e[:6] for e in city.edges])
    radius, v_max = 15.0, 12.0     # the scenario's planner.sphere_radius and limits.v_max
    ends = streets.default_route(graph, 60.0, streets.SPEED_MARGIN * v_max)
    route = None
    if ends is not None:
        try:
            pts, times, path, _ = streets.street_route(graph, ends[0], ends[1], radius, v_max,
                                                       world=world, where='default route')
            route = (pts.tolist(), times.tolist(),
                     f'first route (risouav map import): the street node nearest the centre '
                     f'to the one ~60 s away, {path.length:.0f} m in {path.duration:.1f} s;\n'
                     'replace it with `risouav route DIR --from LAT,LON --to LAT,LON`')
        except RisouavError:
            route = None
    if route is None:
        pts, times = osm.free_route(city, radius)
        route = (pts, times, 'placeholder (no street graph): two free points')
    # written next to DIR first and moved in once it loads: a failure leaves DIR as it was
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out.parent, prefix=f'.{out.name}.') as tmp:
        tmp = pathlib.Path(tmp)
        (tmp / 'buildings.geojson').write_text(json.dumps(osm.buildings_geojson(city)) + '\n')
        (tmp / 'streets.json').write_text(json.dumps(streets.streets_document(city)) + '\n')
        text = osm.scenario_text(name, city, (pos, why), route, src.name)
        (tmp / 'scenario.yaml').write_text(text)
        try:
            load_scenario(tmp)    # what we wrote must load
        except RisouavError as exc:
            raise RisouavError(str(exc).replace(str(tmp), str(out)))
        out.mkdir(exist_ok=True)
        for f in ('buildings.geojson', 'streets.json', 'scenario.yaml'):
            os.replace(tmp / f, out / f)
    c = dict(city.counts)
    c.update({'scenario': str(out / 'scenario.yaml'), 'origin': vars(city.origin),
              'bounds': [list(city.bounds[0]), list(city.bounds[1])],
              'base_station': list(pos), 'route_points': len(route[0]),
              'route_time_s': round(sum(route[1]), 2)})
    return c


def main(args):
    """Run `risouav map import`; returns 0, or 2 with one message on a bad input."""
    try:
        c = _import(args)
    except RisouavError as exc:
        print(f'risouav map import: {exc}', file=sys.stderr)
        return 2
    s = c['height_sources']
    say = sys.stderr if args.json == '-' else sys.stdout
    print(f"{c['buildings']} buildings from {c['footprints']} OSM footprints "
          f"(heights: {s['tagged']} tagged, {s['levels']} from levels, {s['default']} "
          f"default; {c['merged_footprints']} merged into touching neighbours in "
          f"{c['merged_groups']} groups)", file=say)
    print(f"streets: {c['street_nodes']} nodes, {c['street_edges']} edges, "
          f"{c['street_length_m']:.0f} m", file=say)
    print(f"wrote {c['scenario']} (route: {c['route_points']} points, "
          f"{c['route_time_s']:.1f} s)", file=say)
    if args.json:
        text = json.dumps(c, indent=1) + '\n'
        if args.json == '-':
            sys.stdout.write(text)
        else:
            pathlib.Path(args.json).write_text(text)
    return 0
