"""The risouav command: one entry point for the project's tools (plan, mission, replay, log)."""

import argparse
import sys


def main(argv=None):
    """Dispatch `risouav <command> ...` to the command's module."""
    parser = argparse.ArgumentParser(prog='risouav', description=__doc__)
    parser.add_argument('command', choices=sorted(COMMANDS), help='what to run')
    parser.add_argument('args', nargs=argparse.REMAINDER, help='arguments of the command')
    ns = parser.parse_args(argv)
    module_name, func_name = COMMANDS[ns.command]
    module = __import__(module_name, fromlist=[func_name])
    return getattr(module, func_name)(ns.args)


# command -> (module, function taking argv); commands register here as they are built.
COMMANDS = {
    'demo': ('risouav_bridge.demo', 'main'),
    'log': ('risouav_bridge.log_tools', 'main'),
    'replay': ('risouav_bridge.replay', 'main'),
    'launch': ('risouav_bridge.launcher', 'main'),
    'mission': ('risouav_bridge.mission', 'main'),
    'plan': ('risouav_planner.plan_cli', 'main'),
}


if __name__ == '__main__':
    sys.exit(main())
