"""
run_node's exit code: a node that fails says `fatal` and exits 1; a SIGINT is a clean stop.

Both with the SingleThreadedExecutor and with the EventsExecutor (whose spin() would not
return after a signal: the child would hang until killed).

Each case runs in a child process with real rclpy, as a node's executable does. The
shutdown race: rclpy's signal thread wakes the executor, which can raise, and shuts the context
down a moment later (seen at a mission's end). The child models it: its callback starts a
thread that shuts rclpy down 0.3 s later, and raises at once.
"""

import queue
import signal
import subprocess
import sys
import textwrap
import threading

import pytest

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
            if sys.argv[1] == 'idle':
                print('tick', flush=True)
                return
            if sys.argv[1] == 'shutdown':
                threading.Thread(target=lambda: (time.sleep(0.3), rclpy.shutdown())).start()
            raise RuntimeError('probe failure')

    sys.exit(run_node(Failing, events=sys.argv[2] == 'events'))
''')


EXECUTORS = ['single', 'events']


def run_child(mode, executor):
    return subprocess.run([sys.executable, '-c', CHILD, mode, executor], capture_output=True,
                          text=True, timeout=60)


@pytest.mark.parametrize('executor', EXECUTORS)
def test_a_failing_node_says_fatal_and_exits_1(executor):
    p = run_child('fail', executor)
    assert p.returncode == 1, (p.returncode, p.stderr)
    assert 'fatal: probe failure' in p.stderr, p.stderr


@pytest.mark.parametrize('executor', EXECUTORS)
def test_an_exception_just_before_the_shutdown_is_a_clean_stop(executor):
    p = run_child('shutdown', executor)
    assert p.returncode == 0, (p.returncode, p.stderr)
    assert 'fatal' not in p.stderr, p.stderr


@pytest.mark.parametrize('executor', EXECUTORS)
@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM])
def test_a_signal_stops_a_spinning_node_with_exit_0(executor, signum):
    child = subprocess.Popen([sys.executable, '-c', CHILD, 'idle', executor],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    first = queue.Queue()
    threading.Thread(target=lambda: first.put(child.stdout.readline()), daemon=True).start()
    try:
        assert first.get(timeout=30) == 'tick\n'  # spinning: its timer fired
        child.send_signal(signum)
        code = child.wait(timeout=20)
    finally:
        child.kill()
        _, err = child.communicate()
    assert code == 0, (code, err)
    assert 'fatal' not in err, err
