"""`risouav plan SCENARIO ...`: plan offline (Stage 1 and Stage 2), risouav_planner.plan_cli."""

from risouav_planner import plan_cli

# plan_cli parses and documents (-h) its own options: nothing after `plan` is an option here.
PARSER_OPTIONS = {'prefix_chars': '\0', 'add_help': False}


def add_arguments(parser):
    """Take every argument as it comes, for plan_cli."""
    parser.add_argument('argv', nargs='*', help="plan_cli's arguments (risouav plan -h)")


def main(args):
    """Run plan_cli on the arguments; returns its exit code."""
    return plan_cli.main(args.argv)
