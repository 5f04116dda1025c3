"""
A node's time for its own loops and timeouts: the ROS clock on /clock, or the steady clock.

With `use_sim_time` (issue 17: `risouav mission --speed F`, where risouav_sim publishes its
physics time on /clock) every period, timeout and age a node measures must be in that time, or
a graph run at F times real time would see its timeouts F times too long. Without it, ROS time
is the system clock, which NTP can step; loops and timeouts then use time.monotonic, as they
always did. The choice is made once, when the node starts: a time base that changed in flight
would make every stored time meaningless.
"""

import threading
import time

from rclpy.clock import JumpThreshold
from rclpy.duration import Duration
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.time_source import CLOCK_TOPIC
from rosgraph_msgs.msg import Clock

from risouav_planner.ros.polled import NotOnExecutor, PolledSubscription

# Longest wall wait between two checks of `running` while sleeping (shutdown is noticed).
WAKE_S = 0.05
# Longest wall wait of the ClockReceiver between two checks of close() and the context.
CLOCK_WAIT_S = 0.2


class NodeTime:
    """now() and sleep() of one node, on /clock when the node has use_sim_time."""

    def __init__(self, node):
        self._clock = node.get_clock()
        self.simulated = bool(node.get_parameter('use_sim_time').value)
        self._tick = threading.Condition()
        self._jump = None
        if self.simulated:
            # woken by every /clock message: a sleep ends at the first tick past its time
            self._jump = self._clock.create_jump_callback(
                JumpThreshold(min_forward=Duration(nanoseconds=1), min_backward=None,
                              on_clock_change=True),
                post_callback=self._on_jump)

    def _on_jump(self, _jump):
        with self._tick:
            self._tick.notify_all()

    def started(self):
        """Tell whether the clock runs: a simulated one reads 0 until its first tick."""
        return not self.simulated or self._clock.now().nanoseconds > 0

    def now(self):
        """Seconds on the node's time base (arbitrary origin; differences are what count)."""
        if self.simulated:
            return self._clock.now().nanoseconds * 1e-9
        return time.monotonic()

    def sleep_until(self, t, running=lambda: True):
        """Sleep until now() >= t (True), or until running() turns false (False)."""
        if not self.simulated:
            while running():
                left = t - time.monotonic()
                if left <= 0:
                    return True
                time.sleep(min(left, WAKE_S))
            return False
        with self._tick:
            while running():
                if self.started() and self.now() >= t:
                    return True
                self._tick.wait(WAKE_S)
        return False

    def sleep(self, seconds, running=lambda: True):
        """Sleep for `seconds` of the node's time; False if running() turned false first."""
        return self.sleep_until(self.now() + seconds, running)

    def wait_started(self, running=lambda: True):
        """Wait for a simulated clock's first tick (at once on the steady clock)."""
        with self._tick:
            while running() and not self.started():
                self._tick.wait(WAKE_S)
        return self.started()

    def close(self):
        """Drop the /clock jump callback."""
        if self._jump is not None:
            self._jump.unregister()
            self._jump = None


class ClockReceiver:
    """
    A node's /clock taken on a thread of its own instead of on the node's executor.

    rclpy's executors cost about 600 us of CPU per wake-up (they build a wait set of the whole
    node each time), so at `--speed 4` /clock, 100 messages a second to each of a mission's
    eleven processes, took a third of a two-core machine. This thread waits on the /clock
    subscription alone and sets the node's clocks as rclpy's TimeSource does (its
    clock_callback), so timers, jump callbacks and NodeTime see the same time; the executor
    then wakes only when a timer is due or another message comes. The subscription is the
    node's own (same topic, QoS and node in the graph), a PolledSubscription no executor runs.
    Only for a node started with use_sim_time; close() before destroying the node.
    """

    def __init__(self, node):
        self._ts = node._time_source  # rclpy has no public handle on a node's TimeSource
        self._stop = False
        self._thread = None
        if not self._ts.ros_time_is_active:
            return
        node.destroy_subscription(self._ts._clock_sub)
        self._ts._clock_sub = None
        # use_sim_time set false then true again: rclpy would subscribe a second time
        self._ts._subscribe_to_clock_topic = lambda: None
        self._clock = PolledSubscription(
            node, Clock, CLOCK_TOPIC, self._ts.clock_callback,
            QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
        self._wake = node.create_guard_condition(lambda: None,
                                                 callback_group=NotOnExecutor())
        self._context = node.context
        self._thread = threading.Thread(target=self._run, name='clock', daemon=True)
        self._thread.start()

    def _run(self):
        sub, wake = self._clock.subscription.handle, self._wake.handle
        wait_set = _rclpy.WaitSet(1, 1, 0, 0, 0, 0, self._context.handle)
        try:
            while not self._stop and self._context.ok():
                with sub, wake:
                    wait_set.clear_entities()
                    wait_set.add_subscription(sub)
                    wait_set.add_guard_condition(wake)
                    wait_set.wait(int(CLOCK_WAIT_S * 1e9))
                if not self._stop:
                    self._clock.drain()
        except Exception:  # the context or the node went away under the wait: nothing to tell
            if not self._stop and self._context.ok():
                raise

    def close(self):
        """Stop the thread (before the node is destroyed)."""
        if self._thread is None:
            return
        self._stop = True
        try:
            self._wake.trigger()
        except Exception:
            pass  # already destroyed: the wait's timeout ends it
        self._thread.join(timeout=2.0)
        self._thread = None
