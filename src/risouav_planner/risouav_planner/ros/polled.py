"""
Subscriptions a node takes at its own rate instead of one executor wake-up per message.

rclpy's executor costs about 600 us of CPU per wake-up: it builds a wait set of the whole
node each time. A node that reads its inputs when its own timer or loop runs (the scene
publisher at 4 Hz, the mission executive's feedback loop, the mission monitor's samples)
paid that for every vehicle_state, link_quality and setpoint (about 300 a second at
`--speed 4`). A PolledSubscription sits in a callback group no executor runs; `drain()`,
called where the node reads, hands every message that came since to the callback, in order.
Nothing is skipped, so input checks and their counts stay as they were, as long as no more
than `depth` messages come between two drains (the subscription's KEEP_LAST depth).
"""

from rclpy.callback_groups import CallbackGroup
from rclpy.exceptions import InvalidHandle
from rclpy.qos import QoSProfile


class NotOnExecutor(CallbackGroup):
    """A callback group no executor runs: its entities stay out of the executor's wait set."""

    def can_execute(self, entity):
        return False

    def beginning_execution(self, entity):
        return False

    def ending_execution(self, entity):
        pass


class PolledSubscription:
    """A node's subscription whose messages drain() delivers, on the caller's thread."""

    def __init__(self, node, msg_type, topic, callback, depth=100):
        qos = depth if isinstance(depth, QoSProfile) else QoSProfile(depth=int(depth))
        self._callback = callback
        self._type = msg_type
        self.subscription = node.create_subscription(msg_type, topic, callback, qos,
                                                     callback_group=NotOnExecutor())

    def drain(self, limit=10000):
        """Pass every waiting message to the callback, oldest first; return how many."""
        n = 0
        while n < limit:
            handle = self.subscription.handle
            try:
                with handle:
                    taken = handle.take_message(self._type, False)
            except InvalidHandle:  # destroyed with its node
                break
            if taken is None:
                break
            n += 1
            self._callback(taken[0])
        return n
