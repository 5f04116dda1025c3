"""The risouav command: one entry point for the project's tools (plan, mission, evaluate, log)."""

import argparse
import sys

from risouav_bridge.cli import demo, evaluate, ground, launch, log, map as map_cli, mission, \
    node, param, plan, replay, route as route_cli, service, topic

# verb -> its module (add_arguments, main), in the order `risouav -h` lists them.
VERBS = {'plan': plan, 'mission': mission, 'demo': demo, 'launch': launch, 'replay': replay,
         'log': log, 'ground': ground, 'evaluate': evaluate, 'topic': topic, 'node': node,
         'param': param, 'service': service, 'map': map_cli, 'route': route_cli}


def build_parser():
    """Build the parser of `risouav`, one sub-parser per verb."""
    parser = argparse.ArgumentParser(prog='risouav', description=__doc__, allow_abbrev=False)
    verbs = parser.add_subparsers(dest='verb', required=True, metavar='command',
                                  help='what to run: ' + ', '.join(VERBS))
    for name, verb in VERBS.items():
        summary = verb.__doc__.strip().split('\n')[0]
        sub = verbs.add_parser(name, help=summary, description=summary, allow_abbrev=False,
                               formatter_class=argparse.RawDescriptionHelpFormatter,
                               **getattr(verb, 'PARSER_OPTIONS', {}))
        verb.add_arguments(sub)
    return parser


def main(argv=None):
    """Run `risouav <command> ...`; returns the command's exit code."""
    args = build_parser().parse_args(argv)
    return VERBS[args.verb].main(args)


if __name__ == '__main__':
    sys.exit(main())
