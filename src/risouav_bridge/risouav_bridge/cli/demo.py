"""`risouav demo`: the main job on the embedded default scenario (what `make demo` runs)."""

import argparse
import os

from risouav_bridge.cli import mission


def default_scenario():
    """Return the path of the embedded default scenario, maps/dense_urban."""
    root = os.environ.get('RISOUAV_ROOT') or os.getcwd()
    return os.path.join(root, 'maps', 'dense_urban')


def add_arguments(parser):
    """Add the demo's options: where to write, which seed."""
    parser.add_argument('--out', default='out/demo', help='output directory')
    parser.add_argument('--seed', type=int, default=0, help='random seed')


def main(args):
    """Plan and fly the whole mission on maps/dense_urban; write the results to --out."""
    parser = argparse.ArgumentParser(prog='risouav mission', allow_abbrev=False)
    mission.add_arguments(parser)
    return mission.main(parser.parse_args(
        [default_scenario(), '--out', args.out, '--seed', str(args.seed)]))
