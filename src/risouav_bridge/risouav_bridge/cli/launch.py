"""`risouav launch FILE [name:=value ...]`: run a ROS 2 YAML launch file's processes."""

import signal
import sys
import threading

from risouav_planner.errors import RisouavError

from risouav_bridge.run.launcher import Launch, LaunchDescription, parse_launch_arguments


def add_arguments(parser):
    """Add the launch file, its arguments and --exit-on-any."""
    parser.add_argument('file', help='ROS 2 YAML launch file')
    parser.add_argument('arguments', nargs='*', help='launch arguments name:=value')
    parser.add_argument('--exit-on-any', action='store_true',
                        help='shut everything down when any process exits')


def main(args):
    """
    Run until Ctrl-C (or SIGTERM, SIGHUP) or a process exits; 0 when every one ended cleanly.

    SIGTERM and SIGHUP (docker stop, systemd, a closed terminal) stop the graph in launch's
    order exactly as SIGINT does, so that no process is left running.
    """
    try:
        launch = Launch(LaunchDescription(args.file, parse_launch_arguments(args.arguments)))
        launch.start()
    except RisouavError as exc:
        print(f'risouav launch: {exc}', file=sys.stderr)
        return 2
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, lambda *_: stop.set())
    try:
        while not stop.is_set():
            done = [n for n in launch.exited() if not launch[n].spec.respawn]
            if done and (args.exit_on_any or len(done) == len(launch.processes)):
                break
            stop.wait(0.2)
    finally:
        codes = launch.shutdown()
    for name, code in codes.items():
        again = launch.respawns.get(name, 0)
        print(f'[launcher] {name} exited with {code}' +
              (f' (respawned {again} times)' if again else ''))
    return 0 if all(c in (0, -signal.SIGINT) for c in codes.values()) else 1
