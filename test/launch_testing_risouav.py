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
- At the end of the session, any project process (risouav_sim, the nodes, mcap_recorder, the
  fault proxy, `risouav mission`) started by this session and still alive fails the run and is
  killed. Processes are recognised by a token in their environment, inherited from the session,
  so that other sessions' processes on the same machine are left alone.
"""

import atexit
import os
import signal
import subprocess
import time

import pytest
from risouav_bridge.run.launcher import Launch, LaunchDescription
from risouav_planner.ros import BackgroundNode

_ALL_LAUNCHES = []
SESSION_TOKEN = f'{os.getpid()}-{time.time_ns()}'
os.environ['RISOUAV_TEST_SESSION'] = SESSION_TOKEN  # inherited by everything a test starts
PROJECT_EXECUTABLES = {'risouav_sim', 'mavlink_bridge', 'route_listener', 'tube_planner',
                       'receding_horizon', 'beamformer', 'ambulance', 'mcap_recorder',
                       'risouav_fault_proxy', 'scene_publisher', 'mission_executive',
                       'lifecycle_manager'}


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


def session_processes(token=SESSION_TOKEN):
    """Return [(pid, command line)] of live project processes started by this session."""
    found = []
    for entry in os.listdir('/proc'):
        if not entry.isdigit() or int(entry) == os.getpid():
            continue
        try:
            with open(f'/proc/{entry}/environ', 'rb') as f:
                if f'RISOUAV_TEST_SESSION={token}'.encode() not in f.read().split(b'\0'):
                    continue
            with open(f'/proc/{entry}/stat') as f:
                if f.read().rsplit(')', 1)[1].split()[0] == 'Z':
                    continue  # exited, not yet reaped
            with open(f'/proc/{entry}/cmdline', 'rb') as f:
                argv = [a.decode(errors='replace') for a in f.read().split(b'\0') if a]
        except OSError:
            continue  # gone meanwhile, or not ours to read
        names = [os.path.basename(a) for a in argv[:2]]
        if PROJECT_EXECUTABLES & set(names) or \
                ('risouav' in names and 'mission' in argv[1:3]):
            found.append((int(entry), ' '.join(argv)))
    return found


def pytest_sessionfinish(session, exitstatus):
    """Fail the run if a project process this session started outlived it; kill those."""
    left = session_processes()
    for pid, _ in left:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    _reap_all()
    if left:
        text = 'project processes left behind (killed now):\n' + '\n'.join(
            f'  pid {pid}: {cmd[:200]}' for pid, cmd in left)
        reporter = session.config.pluginmanager.get_plugin('terminalreporter')
        if reporter is not None:
            reporter.write_sep('=', 'risouav processes left behind', red=True)
            reporter.write_line(text)
        else:
            print(text)
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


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


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Keep each phase's report on the item, so that fixtures can see whether the test failed."""
    outcome = yield
    report = outcome.get_result()
    setattr(item, f'rep_{report.when}', report)


TAIL_ON_FAILURE = 3000  # characters of each process's output printed when a test failed


@pytest.fixture
def launch(ros_domain, request):
    """Start launch files: call it with (path, only=None, echo=False, **args); auto-stopped."""
    started = []

    def start(path, only=None, echo=False, **arguments):
        desc = LaunchDescription(path, {k: str(v) for k, v in arguments.items()})
        lut = LaunchUnderTest(desc, echo=echo)
        _ALL_LAUNCHES.append(lut)
        started.append(lut)
        return lut.start(only)

    yield start
    failed = getattr(request.node, 'rep_call', None)
    if failed is not None and failed.failed:
        # the graph's side of a failure: what each process printed last (CI keeps only this)
        for lut in started:
            for name, proc in lut.processes.items():
                print(f'----- {name} (exit {proc.popen.poll()}), last output:\n'
                      f'{proc.output[-TAIL_ON_FAILURE:]}')
    for lut in started:
        lut.shutdown(sigint_timeout=5.0, sigterm_timeout=3.0)


class TestNode(BackgroundNode):
    """An rclpy node for a test, spinning in its own context and thread."""

    def __init__(self, context, name='test_node'):
        super().__init__(context, name)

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


def stop_process_group(proc, timeout=20):
    """SIGINT a process started with start_new_session, SIGKILL it if it does not exit."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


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
