"""`risouav demo`: the main job on the embedded default scenario, as far as it is built."""

import argparse


def main(argv):
    """Run the demo: today, validate the embedded default route and print it."""
    parser = argparse.ArgumentParser(prog='risouav demo')
    parser.add_argument('--out', default='out/demo', help='output directory')
    parser.parse_args(argv)
    from risouav_planner.route import make_route
    route = make_route([[0, 0], [100, 0], [100, 100]], [8.0, 8.3], 'default')
    print(f'route {route.route_id}: {len(route.route_points)} points, {route.duration:.1f} s')
    return 0
