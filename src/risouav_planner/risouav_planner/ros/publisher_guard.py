"""
Planner-internal topics taken only from their expected publisher (issue 14), by the ROS graph.

rclpy 7.1.6 (Jazzy) hands a subscription callback no publisher identity (its MessageInfo has
timestamps and sequence numbers only), so a message cannot be traced to its writer. The guard
therefore refuses every message of a topic while any writer other than the expected node's
one is on it, and for `quarantine_s` after the last such writer left (its messages may still
be queued): it fails closed, and an intruder can silence the topic but not steer the UAV.
Once the topic is clean again, a latched topic is subscribed afresh so that the expected
publisher's last message, refused meanwhile, is delivered again.

Node names are not authenticated either: a second writer claiming the expected name counts
as an intruder too, but a process that kills the expected node and takes its name is beyond
this guard (it is the same user, who can read the keys anyway).
"""

import time

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.qos import DurabilityPolicy, QoSProfile

from risouav_planner.ros.diagnostics import Diagnostics

UNKNOWN_NAME = '_NODE_NAME_UNKNOWN_'   # what the graph says of a writer of no known node
CHECK_PERIOD_S = 0.5
OK_PERIOD_S = 5.0                      # a clean topic is reported this often (and on change)


def node_name(namespace, name):
    """Fully qualified node name from a graph entry's namespace and name."""
    if name == UNKNOWN_NAME:
        return 'a writer of no ROS node'
    return f'{namespace.rstrip("/")}/{name}'


def foreign_writers(publishers, expected):
    """
    Names of the writers on a topic that are not the expected node's one writer.

    publishers: the graph's TopicEndpointInfo list; a second writer under the expected name is
    listed as such (two nodes claim that name).
    """
    names = [node_name(p.node_namespace, p.node_name) for p in publishers]
    foreign = [n for n in names if n != expected]
    if names.count(expected) > 1:
        foreign.append(f'{expected} ({names.count(expected)} writers claim that name)')
    return foreign


class PublisherGuard:
    """
    A subscription whose callback only sees messages while the expected node alone writes.

    qos: a QoSProfile or a depth, as for create_subscription; expected: the node's name
    (relative names are in the subscribing node's namespace), '' for no check at all.
    """

    def __init__(self, node, msg_type, topic, callback, qos, expected,
                 quarantine_s=2.0, period_s=CHECK_PERIOD_S):
        self._node = node
        qos = QoSProfile(depth=qos) if isinstance(qos, int) else qos
        self._args = (msg_type, topic, self._on_message, qos)
        self._callback = callback
        self._latched = qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
        self.topic = node.resolve_topic_name(topic)
        self.expected = self._qualified(expected) if expected else ''
        self._quarantine_s = quarantine_s
        self._intruded_at = None      # monotonic time an intruder was last seen
        self._missed = False          # a message was refused since the topic was last clean
        self._reported = (0.0, None)  # (monotonic time, level) of the last report
        self.counters = {'accepted': 0, 'refused': 0}
        self.intruders = []
        self._sub = node.create_subscription(*self._args)
        self._diag = None
        if self.expected:
            self._diag = Diagnostics(node, f'{node.get_fully_qualified_name()}: publishers of '
                                     f'{self.topic}')
            node.create_timer(period_s, self._check)

    @classmethod
    def from_parameter(cls, node, parameter, default, msg_type, topic, callback, qos):
        """Declare the read-only parameter naming the expected publisher, and guard topic."""
        node.declare_parameter(parameter, default, ParameterDescriptor(
            description=f'the only node whose {topic} is taken (relative names are in this '
                        f"node's namespace); empty = anyone's (unprotected)", read_only=True))
        return cls(node, msg_type, topic, callback, qos, node.get_parameter(parameter).value)

    def _qualified(self, name):
        if name.startswith('/'):
            return name
        return f'{self._node.get_namespace().rstrip("/")}/{name}'

    def _look(self, now):
        """Update the intruder list from the graph; return whether messages may pass now."""
        self.intruders = foreign_writers(self._node.get_publishers_info_by_topic(self.topic),
                                         self.expected)
        if self.intruders:
            self._intruded_at = now
        return self._intruded_at is None or now - self._intruded_at >= self._quarantine_s

    def _on_message(self, msg):
        if not self.expected:
            self.counters['accepted'] += 1
            self._callback(msg)
            return
        now = time.monotonic()
        if not self._look(now):
            self.counters['refused'] += 1
            self._missed = True
            self._report(now)
            return
        self.counters['accepted'] += 1
        self._callback(msg)

    def _check(self):
        """Timer: an intruder raises the ERROR at once, not only when a message comes."""
        now = time.monotonic()
        clean = self._look(now)
        if clean and self._missed:
            self._missed = False
            if self._latched:  # the expected publisher's last message, refused meanwhile
                self._node.destroy_subscription(self._sub)
                self._sub = self._node.create_subscription(*self._args)
        self._report(now, force=True)

    def _report(self, now, force=False):
        """ERROR at most every CHECK_PERIOD_S while refusing; OK on change and every 5 s."""
        if self.intruders:
            level, text = 'error', (f'refusing {self.topic} from {", ".join(self.intruders)}: '
                                    f'only {self.expected} may publish it')
        elif self._intruded_at is not None and now - self._intruded_at < self._quarantine_s:
            level, text = 'error', (f'refusing {self.topic} for {self._quarantine_s:.0f} s '
                                    f'after an intruder left')
        else:
            level, text = 'ok', f'{self.topic} from {self.expected} only'
        last, last_level = self._reported
        period = CHECK_PERIOD_S if level == 'error' else OK_PERIOD_S
        if level == last_level and (now - last < period or not force and level == 'ok'):
            return
        self._reported = (now, level)
        if level == 'error':
            self._node.get_logger().error(text, throttle_duration_sec=5.0)
        self._diag.report(level, text, **dict(self.counters, expected=self.expected))
