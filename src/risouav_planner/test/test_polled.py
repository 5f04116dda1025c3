"""
PolledSubscription with real rclpy: nothing reaches the callback until drain(), then all.

The oracle is the sequence the test publishes: drain() must hand over each message once, in
the order sent, while an executor spinning the node delivers none of them.
"""

import threading
import time

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Int32

from risouav_planner.ros import PolledSubscription


class Pair:
    """A node with a PolledSubscription spun by an executor, and a publisher node."""

    def __init__(self, context, depth):
        self.node = rclpy.create_node('polled_probe', context=context)
        self.got = []
        self.sub = PolledSubscription(self.node, Int32, 'numbers',
                                      lambda m: self.got.append(m.data), depth)
        self.pub_node = rclpy.create_node('numbers_source', context=context)
        self.pub = self.pub_node.create_publisher(
            Int32, 'numbers', QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
        self._executor = SingleThreadedExecutor(context=context)
        self._executor.add_node(self.node)
        self._executor.add_node(self.pub_node)
        self._stop = False
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()
        deadline = time.monotonic() + 15
        while self.pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            time.sleep(0.05)

    def _spin(self):
        while not self._stop:
            self._executor.spin_once(timeout_sec=0.05)

    def send(self, values):
        for v in values:
            self.pub.publish(Int32(data=v))

    def drain_until(self, n, timeout=10.0):
        """Drain until n messages came (or the timeout); return the drain counts."""
        counts = []
        deadline = time.monotonic() + timeout
        while len(self.got) < n and time.monotonic() < deadline:
            counts.append(self.sub.drain())
            time.sleep(0.05)
        return counts

    def close(self):
        self._stop = True
        self._thread.join(timeout=2)
        self.node.destroy_node()
        self.pub_node.destroy_node()


@pytest.fixture
def pair(ros_context):
    p = Pair(ros_context, depth=100)
    yield p
    p.close()


def test_drain_hands_over_every_message_in_order_and_the_executor_none(pair):
    pair.send(range(60))
    time.sleep(1.0)                      # the executor spins all the while
    assert pair.got == []
    pair.drain_until(60)
    assert pair.got == list(range(60))
    pair.send(range(60, 70))
    pair.drain_until(70)
    assert pair.got == list(range(70))   # each once
    assert pair.sub.drain() == 0


def test_keep_last_depth_keeps_the_newest(ros_context):
    p = Pair(ros_context, depth=10)
    try:
        p.send(range(40))
        time.sleep(1.0)
        p.drain_until(10)
        assert p.got == list(range(30, 40))
    finally:
        p.close()
