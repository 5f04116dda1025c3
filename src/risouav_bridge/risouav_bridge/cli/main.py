"""The risouav command: one entry point for the project's tools (plan, mission, evaluate, log)."""

import argparse
import importlib
import sys

# verb -> its module in risouav_bridge.cli (add_arguments, main), in the order `risouav -h`
# lists them. Imported on use: a command imports its own verb only (all verbs: ~1 s).
VERBS = {'plan': 'plan', 'mission': 'mission', 'demo': 'demo', 'launch': 'launch',
         'replay': 'replay', 'log': 'log', 'ground': 'ground', 'evaluate': 'evaluate',
         'topic': 'topic', 'node': 'node', 'param': 'param', 'service': 'service',
         'map': 'map', 'route': 'route'}


def verb_module(name):
    """Return the module of verb `name`."""
    return importlib.import_module(f'risouav_bridge.cli.{VERBS[name]}')


def build_parser(only=None):
    """Build the parser of `risouav`, one sub-parser per verb (only: build just that verb's)."""
    parser = argparse.ArgumentParser(prog='risouav', description=__doc__, allow_abbrev=False)
    verbs = parser.add_subparsers(dest='verb', required=True, metavar='command',
                                  help='what to run: ' + ', '.join(VERBS))
    for name in VERBS:
        if only is not None and name != only:
            continue
        verb = verb_module(name)
        summary = verb.__doc__.strip().split('\n')[0]
        sub = verbs.add_parser(name, help=summary, description=summary, allow_abbrev=False,
                               formatter_class=argparse.RawDescriptionHelpFormatter,
                               **getattr(verb, 'PARSER_OPTIONS', {}))
        verb.add_arguments(sub)
    return parser


def main(argv=None):
    """Run `risouav <command> ...`; returns the command's exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    # the verb is the first argument (the top level has no option but -h): build only its
    # parser; `risouav -h` or an unknown verb gets the whole parser and its listing or error
    first = argv[0] if argv else None
    args = build_parser(first if first in VERBS else None).parse_args(argv)
    return verb_module(args.verb).main(args)


if __name__ == '__main__':
    sys.exit(main())
