"""`risouav demo`: the main job on the embedded default scenario (what `make demo` runs)."""

import argparse
import os


def default_scenario():
    """Return the path of the embedded default scenario, maps/dense_urban."""
    root = os.environ.get('RISOUAV_ROOT') or os.getcwd()
    return os.path.join(root, 'maps', 'dense_urban')


def main(argv):
    """Plan and fly the whole mission on maps/dense_urban; write the results to --out."""
    parser = argparse.ArgumentParser(prog='risouav demo', description=main.__doc__)
    parser.add_argument('--out', default='out/demo', help='output directory')
    parser.add_argument('--seed', type=int, default=0, help='random seed')
    ns = parser.parse_args(argv)
    from risouav_bridge import mission
    return mission.main([default_scenario(), '--out', ns.out, '--seed', str(ns.seed)])
