"""
A managed node with real rclpy, driven over lifecycle_msgs directly (no lifecycle manager).

It runs with the end-to-end tests, after the introspection tests: run before them in one
pytest process it left the CLI tests' in-process target partly undiscoverable by new
participants (3 of 3 runs; without it 1 of 1 passed; the mechanism is not known).

route_listener runs as its own process with autostart false. The test node calls its
/route_listener/change_state and get_state services itself, offers routes on route_in at 5 Hz
from a plain rclpy publisher and counts what a plain rclpy subscriber gets on /route: nothing
while unconfigured or inactive, routes while active, nothing again after deactivate, and routes
once more after a second activate. A bad scenario makes configure fail: success false, the
node stays unconfigured, and the reason is on /diagnostics; with autostart it is the process's
fatal start-up error, as before lifecycle nodes.
"""

import subprocess
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Point
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
import pytest
from risouav_msgs.msg import MapRoute
from risouav_planner.ros import LATCHED_QOS

from launch_testing_risouav import wait_until

pytestmark = pytest.mark.e2e


@pytest.fixture
def listener(ros_domain, request):
    """route_listener as a process with autostart false (extra parameters from the marker)."""
    extra = getattr(request, 'param', [])
    proc = subprocess.Popen(['route_listener', '--ros-args', '-p', 'autostart:=false', *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []
    threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()
    yield proc, lines
    proc.terminate()
    proc.wait(20)


def _call(node, srv_type, name, request, timeout=30.0):
    client = node.create_client(srv_type, name)
    try:
        assert client.wait_for_service(timeout_sec=timeout), f'{name} not available'
        future = client.call_async(request)
        wait_until(future.done, timeout, f'{name} did not answer')
        return future.result()
    finally:
        node.destroy_client(client)


def _state(node):
    return _call(node, GetState, '/route_listener/get_state', GetState.Request()).current_state


def _change(node, transition):
    request = ChangeState.Request(transition=Transition(id=transition))
    return _call(node, ChangeState, '/route_listener/change_state', request).success


class RouteOffer:
    """Offers a new valid route on route_in every 0.2 s (a plain rclpy publisher)."""

    def __init__(self, node):
        self._pub = node.create_publisher(MapRoute, 'route_in', LATCHED_QOS)
        self.count = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.is_set():
            self.count += 1
            self._pub.publish(MapRoute(route_id=f'r{self.count}',
                                       route_points=[Point(), Point(x=50.0)],
                                       segment_times=[10.0]))
            time.sleep(0.2)

    def stop(self):
        """Stop offering."""
        self._stop.set()
        self._thread.join(2)


def test_route_listener_publishes_only_while_active(listener, test_node):
    node = test_node.node
    routes = []
    node.create_subscription(MapRoute, 'route', lambda m: routes.append((time.monotonic(), m)),
                             LATCHED_QOS)
    offer = RouteOffer(node)
    try:
        assert _state(node).id == State.PRIMARY_STATE_UNCONFIGURED
        time.sleep(2.0)
        assert routes == [], 'published while unconfigured'
        assert _change(node, Transition.TRANSITION_CONFIGURE)
        assert _state(node).label == 'inactive'
        time.sleep(2.0)
        assert routes == [], 'published while inactive'
        assert _change(node, Transition.TRANSITION_ACTIVATE)
        assert _state(node).id == State.PRIMARY_STATE_ACTIVE
        wait_until(lambda: len(routes) >= 5, 30, 'no routes while active')
        assert all(m.route_points[1].x == 50.0 for _, m in routes)
        assert _change(node, Transition.TRANSITION_DEACTIVATE)
        t_off = time.monotonic()
        assert _state(node).label == 'inactive'
        time.sleep(0.5)  # what was in flight at the deactivate arrives
        n = len(routes)
        time.sleep(2.5)
        assert len(routes) == n, f'{len(routes) - n} routes published after deactivate'
        # a transition the state machine does not allow from inactive is refused
        assert not _change(node, Transition.TRANSITION_DEACTIVATE)
        assert _change(node, Transition.TRANSITION_ACTIVATE)
        wait_until(lambda: len(routes) >= n + 5, 30, 'no routes after the second activate')
        assert _change(node, Transition.TRANSITION_DEACTIVATE)
        assert _change(node, Transition.TRANSITION_CLEANUP)
        assert _state(node).label == 'unconfigured'
        assert _change(node, Transition.TRANSITION_CONFIGURE)  # configurable again
        assert _change(node, Transition.TRANSITION_INACTIVE_SHUTDOWN)
        assert _state(node).label == 'finalized'
        print(f'route_listener: {len(routes)} routes of {offer.count} offered, none after '
              f'the deactivate at {t_off:.1f}')
    finally:
        offer.stop()


@pytest.mark.parametrize('listener', [['-p', 'scenario:=/nonexistent/scenario']],
                         indirect=True)
def test_a_bad_scenario_fails_configure_with_the_reason(listener, test_node):
    node = test_node.node
    diags = test_node.collect(DiagnosticArray, '/diagnostics', 50)
    assert _state(node).label == 'unconfigured'
    assert not _change(node, Transition.TRANSITION_CONFIGURE)
    assert _state(node).label == 'unconfigured'
    status = wait_until(lambda: next((s for d in list(diags) for s in d.status
                                      if s.name == '/route_listener' and s.level == s.ERROR),
                                     None), 10, 'no ERROR diagnostic for the failed configure')
    assert status.message.startswith('configure failed: ') and 'nonexistent' in status.message
    assert dict((v.key, v.value) for v in status.values)['lifecycle'] == 'unconfigured'
    proc, lines = listener
    wait_until(lambda: any('configure failed' in line for line in lines), 10, 'not logged')
    assert proc.poll() is None  # a managed node stays up for the manager to report


def test_a_bad_scenario_with_autostart_is_the_fatal_start_up_error(ros_domain):
    run = subprocess.run(['route_listener', '--ros-args', '-p',
                          'scenario:=/nonexistent/scenario'], capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 1, run.stderr
    assert 'fatal: ' in run.stderr and 'nonexistent' in run.stderr
