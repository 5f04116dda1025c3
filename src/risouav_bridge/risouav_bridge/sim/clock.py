"""
The simulator's time on /clock (risouav_sim --clock): the one time base of a graph on sim time.

PX4 SITL runs in lockstep with its simulator, and the simulator (Gazebo) publishes its time on
/clock for the nodes with use_sim_time. risouav_sim does the same: its physics time t is the
vehicle's time_boot and, published here, every node's ROS time. A machine that cannot keep F
times real time then slows the whole graph alike, instead of leaving the vehicle behind the
ambulance. ROS time is the wall time of the sim's start plus t, so that stamps read as dates
and are never 0 (ROS's "no time yet"). rclpy is imported only here, only with --clock.
"""

import time


class ClockPublisher:
    """Publish rosgraph_msgs/Clock every 1/rate s of sim time."""

    def __init__(self, rate_hz, epoch_ns=None):
        import rclpy
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions
        from rosgraph_msgs.msg import Clock
        if not rate_hz > 0:
            raise ValueError(f'--clock-rate must be > 0, got {rate_hz}')
        self._msg = Clock()
        self.period = 1.0 / rate_hz
        self.epoch_ns = time.time_ns() if epoch_ns is None else int(epoch_ns)
        self._next = 0.0
        self.published = 0
        self._context = rclpy.Context()
        # the sim's own SIGINT/SIGTERM handlers stay: rclpy must not take them
        rclpy.init(context=self._context, signal_handler_options=SignalHandlerOptions.NO)
        self._node = rclpy.create_node('risouav_sim', context=self._context)
        # reliable, depth 1: TimeSource's best-effort subscription and a recorder both take it
        self._pub = self._node.create_publisher(
            Clock, '/clock', QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE))

    def __call__(self, t):
        """Publish sim time t (s since the sim started) when a period has passed."""
        if t < self._next:
            return
        self._next = t + self.period - 1e-9
        ns = self.epoch_ns + int(round(t * 1e9))
        self._msg.clock.sec, self._msg.clock.nanosec = divmod(ns, 1_000_000_000)
        self._pub.publish(self._msg)
        self.published += 1

    def close(self):
        """Destroy the node and shut its context down."""
        self._node.destroy_node()
        self._context.try_shutdown()
