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

# Longest wall wait between two checks of `running` while sleeping (shutdown is noticed).
WAKE_S = 0.05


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
