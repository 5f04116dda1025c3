"""`risouav log reproduce FILE --scenario DIR`: fly a recorded flight's planning again."""

import os
import sys

from risouav_planner.errors import RisouavError

from risouav_bridge.log.reproduce import reproduce
from risouav_bridge.run.values import positive


def add_arguments(parser):
    """Add the command's arguments to parser (a sub-command of `risouav log`)."""
    parser.add_argument('file', help='recorded mission: MCAP file or bag directory')
    parser.add_argument('--scenario', required=True, help='scenario directory it flew')
    parser.add_argument('--seed', type=int, default=None,
                        help='planner seed (default: the recorded tube\'s)')
    parser.add_argument('--rate', type=positive, default=1.0, help='replay speed factor')
    parser.add_argument('--tolerance', type=float, default=0.0,
                        help='m (and m/s) setpoints may differ by (default 0: identical)')
    parser.add_argument('-o', '--out', default=None,
                        help='output directory (default <file>_reproduced)')
    parser.add_argument('--verbose', action='store_true', help="echo the nodes' output")


def main(args):
    """Run the parsed command: print the summary; 0 reproduced, 1 not, 2 could not run."""
    try:
        r = reproduce(args.file, args.scenario, args.seed, args.rate, args.out, args.tolerance,
                      args.verbose)
    except RisouavError as exc:
        print(f'risouav log reproduce: {exc}', file=sys.stderr)
        return 2
    print(f"setpoints: {r['setpoints_compared']} compared, {r['setpoints_identical']} "
          f"identical, {r['setpoints_within_tolerance']} within {r['tolerance_m']:g} m; "
          f"{100 * r['following_reproduced_fraction']:.1f} % of the "
          f"{r['following_recorded']} following setpoints reproduced; max position "
          f"difference {r['max_position_difference_m']:.3g} m")
    print(f"tube: {'identical' if r['tube_identical'] else 'DIFFERENT'}; "
          f"{'REPRODUCED' if r['ok'] else 'NOT REPRODUCED'} "
          f"({os.path.join(os.path.dirname(r['reproduced_log']), 'reproduce.json')})")
    return 0 if r['ok'] else 1
