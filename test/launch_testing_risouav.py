"""
pytest fixtures in the shape of launch_testing, over the project's launcher.

- `launch(file, **args)` starts a YAML launch file's processes (each its own process group),
  `launch.assert_wait_for(text, process, timeout)` waits for a line of output,
  `launch.shutdown()` stops them as launch does and returns the exit codes for post-shutdown
  assertions (`assert_exit_codes`).
- `test_node` is an rclpy node in its own context on the test's ROS_DOMAIN_ID, spun in a
  background thread, with `wait_for_message`, `collect` and `wait_for_topic` helpers.
- Every process started through these fixtures is reaped at teardown, even when the test
  failed or timed out, and again at the end of the session.
"""

import atexit
import os
import signal
import threading
import time

import pytest
from risouav_bridge.launcher import Launch, LaunchDescription

_ALL_LAUNCHES = []


def _reap_all():
    for launch in _ALL_LAUNCHES:
        for proc in launch.processes.values():
            if proc.popen.poll() is None:
                proc.signal(signal.SIGKILL)
            try:
                proc.popen.wait(timeout=2)
            except Exception:
                pass


atexit.register(_reap_all)


def assert_exit_codes(codes, allowed=(0,)):
    """launch_testing's assertExitCodes: every process exited with an allowed code."""
    bad = {name: code for name, code in codes.items() if code not in allowed}
    assert not bad, f'processes exited with unexpected codes: {bad}'


class LaunchUnderTest(Launch):
    """A started launch file with launch_testing-style helpers."""

    def assert_wait_for(self, text, process, timeout=30.0):
        """launch_testing's assertWaitFor: a line containing text appears on process output."""
        line = self[process].wait_for_output(text, timeout)
        assert line is not None, (
            f'{process!r} did not print {text!r} within {timeout} s; exit code '
            f'{self[process].returncode}; output:\n{self[process].output[-4000:]}')
        return line

    def output(self, process):
        """Everything a process printed."""
        return self[process].output


@pytest.fixture
def launch(ros_domain):
    """Start launch files: call it with (path, only=None, echo=False, **args); auto-stopped."""
    started = []

    def start(path, only=None, echo=False, **arguments):
        desc = LaunchDescription(path, {k: str(v) for k, v in arguments.items()})
        lut = LaunchUnderTest(desc, echo=echo)
        _ALL_LAUNCHES.append(lut)
        started.append(lut)
        return lut.start(only)

    yield start
    for lut in started:
        lut.shutdown(sigint_timeout=5.0, sigterm_timeout=3.0)


class TestNode:
    """An rclpy node for a test, spinning in its own context and thread."""

    def __init__(self, context, name='test_node'):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        self.node = rclpy.create_node(name, context=context)
        self._executor = SingleThreadedExecutor(context=context)
        self._executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        while not self._stop.is_set():
            try:
                self._executor.spin_once(timeout_sec=0.05)
            except Exception:
                if self._stop.is_set():
                    return
                raise

    def collect(self, msg_type, topic, qos=10):
        """Subscribe and return a list that fills with every message received."""
        received = []
        self.node.create_subscription(msg_type, topic, received.append, qos)
        return received

    def wait_for_message(self, msg_type, topic, timeout=30.0, predicate=None, qos=10):
        """Return the first message on topic (matching predicate); fail on timeout."""
        received = self.collect(msg_type, topic, qos)
        return wait_until(lambda: next((m for m in list(received)
                                        if predicate is None or predicate(m)), None),
                          timeout, f'no message on {topic!r} within {timeout} s')

    def wait_for_topic(self, topic, timeout=30.0):
        """Wait until some node publishes topic; return its type names."""
        def found():
            for name, types in self.node.get_topic_names_and_types():
                if name == topic or name.lstrip('/') == topic.lstrip('/'):
                    return types
            return None
        return wait_until(found, timeout, f'topic {topic!r} did not appear within {timeout} s')

    def destroy(self):
        """Stop spinning and destroy the node."""
        self._stop.set()
        self._thread.join(timeout=2)
        self.node.destroy_node()


def wait_until(condition, timeout, message='condition not met'):
    """Poll condition() until it returns something truthy; return it or fail the test."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(message)


@pytest.fixture
def test_node(ros_context):
    """A TestNode on the test's own ROS domain."""
    node = TestNode(ros_context, f'test_node_{os.getpid()}')
    yield node
    node.destroy()
