"""
run_node's exit code: a node that fails says `fatal` and exits 1; a SIGINT is a clean stop.

Each case runs in a child process with real rclpy, as a node's executable does. The
shutdown race: rclpy's signal thread wakes the executor, which can raise, and shuts the context
down a moment later (seen at a mission's end). The child models it: its callback starts a
thread that shuts rclpy down 0.3 s later, and raises at once.
"""

import subprocess
import sys
import textwrap

CHILD = textwrap.dedent('''
    import sys, threading, time
    import rclpy
    from rclpy.node import Node
    from risouav_planner.ros import run_node

    class Failing(Node):
        def __init__(self):
            super().__init__('run_node_probe')
            self.create_timer(0.2, self._tick)

        def _tick(self):
            if sys.argv[1] == 'shutdown':
                threading.Thread(target=lambda: (time.sleep(0.3), rclpy.shutdown())).start()
            raise RuntimeError('probe failure')

    sys.exit(run_node(Failing))
''')


def run_child(mode):
    return subprocess.run([sys.executable, '-c', CHILD, mode], capture_output=True,
                          text=True, timeout=60)


def test_a_failing_node_says_fatal_and_exits_1():
    p = run_child('fail')
    assert p.returncode == 1, (p.returncode, p.stderr)
    assert 'fatal: probe failure' in p.stderr, p.stderr


def test_an_exception_just_before_the_shutdown_is_a_clean_stop():
    p = run_child('shutdown')
    assert p.returncode == 0, (p.returncode, p.stderr)
    assert 'fatal' not in p.stderr, p.stderr
