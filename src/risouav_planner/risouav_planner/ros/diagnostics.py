"""Per-node status on /diagnostics (diagnostic_msgs), the one place levels are named."""

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

LEVELS = {'ok': DiagnosticStatus.OK, 'warn': DiagnosticStatus.WARN,
          'error': DiagnosticStatus.ERROR, 'stale': DiagnosticStatus.STALE}


class Diagnostics:
    """Publishes one DiagnosticStatus for a node on /diagnostics."""

    def __init__(self, node, name=None):
        self._node = node
        self._name = name or node.get_fully_qualified_name()
        self._pub = node.create_publisher(DiagnosticArray, '/diagnostics', 10)

    def report(self, level, message, **values):
        """Publish a status: level is 'ok', 'warn', 'error' or 'stale'."""
        status = DiagnosticStatus(
            level=LEVELS[level], name=self._name, message=str(message),
            hardware_id='risouav',
            values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self._node.get_clock().now().to_msg()
        self._pub.publish(msg)
