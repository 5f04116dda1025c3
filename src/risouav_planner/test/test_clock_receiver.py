"""
ClockReceiver with real rclpy: the clock follows /clock from a thread of its own.

A sim-time node's clock, timers and NodeTime follow /clock, with one /clock subscription in
the graph (also after use_sim_time is toggled), and the thread stops cleanly.

The oracle is what the test publishes on /clock (exact nanoseconds) and the graph's own count
of /clock subscriptions, seen from another node.
"""

import subprocess
import sys
import textwrap
import threading
import time

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from risouav_planner.ros.clock import ClockReceiver, NodeTime

STEP_NS = 50_000_000  # each /clock message: 50 ms of sim time


class Graph:
    """A sim-time node spun on its own executor thread, and a /clock publisher node."""

    def __init__(self, context, use_sim_time=True):
        self.node = rclpy.create_node(
            'clock_probe', context=context,
            parameter_overrides=[Parameter('use_sim_time', value=use_sim_time)])
        self.receiver = ClockReceiver(self.node)
        self.time = NodeTime(self.node)
        self.ticks = 0
        self.node.create_timer(0.1, self._tick)
        self.pub_node = rclpy.create_node('clock_source', context=context)
        self.pub = self.pub_node.create_publisher(
            Clock, '/clock', QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
        self._executor = SingleThreadedExecutor(context=context)
        self._executor.add_node(self.node)
        self._stop = False
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _tick(self):
        self.ticks += 1

    def _spin(self):
        while not self._stop:
            self._executor.spin_once(timeout_sec=0.05)

    def clock_subscribers(self, want, timeout=15.0):
        """Return the graph's /clock subscription count once it is `want` (or at the timeout)."""
        deadline = time.monotonic() + timeout
        while True:
            n = self.pub_node.count_subscribers('/clock')
            if n == want or time.monotonic() > deadline:
                return n
            time.sleep(0.05)

    def publish(self, first, count):
        """Publish /clock at first, first + STEP_NS, ...; return the last time published."""
        for k in range(count):
            t = first + k * STEP_NS
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = divmod(t, 1_000_000_000)
            self.pub.publish(msg)
            time.sleep(0.01)
        return t

    def now_ns(self):
        return self.node.get_clock().now().nanoseconds

    def wait_clock(self, want, timeout=10.0):
        deadline = time.monotonic() + timeout
        while self.now_ns() != want and time.monotonic() < deadline:
            time.sleep(0.01)
        return self.now_ns()

    def close(self):
        self._stop = True
        self._thread.join(timeout=2)
        self.receiver.close()
        self.node.destroy_node()
        self.pub_node.destroy_node()


@pytest.fixture
def graph(ros_context):
    g = Graph(ros_context)
    yield g
    g.close()


def test_the_clock_timers_and_node_time_follow_clock(graph):
    assert graph.clock_subscribers(1) == 1
    assert not graph.time.started()
    last = graph.publish(1_000_000_000, 60)            # 1.0 .. 3.95 s of sim time
    assert graph.wait_clock(last) == last
    assert graph.time.started() and graph.time.now() == pytest.approx(last * 1e-9)
    # a 0.1 s sim-time timer over 2.95 s of sim time (the first tick 0.1 s after 1.0 s)
    assert 27 <= graph.ticks <= 30, graph.ticks
    woke = []
    sleeper = threading.Thread(target=lambda: woke.append(graph.time.sleep_until(4.2)))
    sleeper.start()
    time.sleep(0.2)
    assert not woke                                     # 4.2 s not reached on /clock yet
    graph.publish(last + STEP_NS, 6)                    # to 4.25 s
    sleeper.join(timeout=5)
    assert woke == [True]


def test_use_sim_time_toggled_keeps_one_clock_subscription(graph):
    assert graph.clock_subscribers(1) == 1
    last = graph.publish(2_000_000_000, 5)
    assert graph.wait_clock(last) == last
    graph.node.set_parameters([Parameter('use_sim_time', value=False)])
    assert abs(graph.now_ns() - time.time_ns()) < 5e9   # system time while off
    graph.node.set_parameters([Parameter('use_sim_time', value=True)])
    last = graph.publish(9_000_000_000, 5)
    assert graph.wait_clock(last) == last
    time.sleep(0.5)
    assert graph.pub_node.count_subscribers('/clock') == 1


def test_a_wall_time_node_keeps_rclpy_as_it_is(ros_context):
    g = Graph(ros_context, use_sim_time=False)
    try:
        assert g.clock_subscribers(0, timeout=2.0) == 0
        assert 'clock' not in [t.name for t in threading.enumerate()]
        assert abs(g.now_ns() - time.time_ns()) < 5e9
    finally:
        g.close()


CHILD = textwrap.dedent('''
    import threading, time, sys
    import rclpy
    from rclpy.parameter import Parameter
    from risouav_planner.ros.clock import ClockReceiver
    rclpy.init()
    node = rclpy.create_node('clock_child',
                             parameter_overrides=[Parameter('use_sim_time', value=True)])
    rx = ClockReceiver(node)
    time.sleep(0.5)
    rx.close()
    names = [t.name for t in threading.enumerate()]
    node.destroy_node()
    rclpy.shutdown()
    print('threads', names)
''')


def test_close_ends_the_thread_and_the_process_exits_0(ros_domain):
    p = subprocess.run([sys.executable, '-c', CHILD], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 0, (p.returncode, p.stderr)
    assert "'clock'" not in p.stdout, p.stdout
    assert 'terminate' not in p.stderr, p.stderr
