"""mavlink_bridge: the link between the ROS graph and a PX4-style autopilot over MAVLink."""

import os
import threading
import time

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from risouav_msgs.msg import VehicleState
from risouav_planner.ros_util import Diagnostics, run_node

os.environ.setdefault('MAVLINK20', '1')
from pymavlink import mavutil  # noqa: E402  (MAVLINK20 must be set before the import)


class MavlinkBridge(Node):
    """Sends an onboard-controller HEARTBEAT and reports the vehicle's link state."""

    def __init__(self):
        super().__init__('mavlink_bridge')
        self.declare_parameter('connection', 'udpin:0.0.0.0:14540', ParameterDescriptor(
            description='pymavlink connection URL', read_only=True))
        self.declare_parameter('link_timeout', 3.0, ParameterDescriptor(
            description='seconds without HEARTBEAT before the link is lost'))
        url = self.get_parameter('connection').value
        self._mav = mavutil.mavlink_connection(url, source_system=1, source_component=191)
        self._pub = self.create_publisher(VehicleState, 'vehicle_state', 10)
        self._diag = Diagnostics(self)
        self._last_heartbeat = None
        self._armed = False
        self._running = True
        self._rx = threading.Thread(target=self._receive, daemon=True)
        self._rx.start()
        self.create_timer(1.0, self._on_heartbeat_timer)

    def _receive(self):
        while self._running:
            msg = self._mav.recv_match(type='HEARTBEAT', blocking=True, timeout=0.2)
            if msg is not None and msg.get_srcComponent() == 1:
                self._last_heartbeat = time.monotonic()
                self._armed = bool(msg.base_mode & 128)

    def _on_heartbeat_timer(self):
        self._mav.mav.heartbeat_send(
            mavutil.mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavutil.mavlink.MAV_AUTOPILOT_INVALID,
            0, 0, mavutil.mavlink.MAV_STATE_ACTIVE)
        timeout = self.get_parameter('link_timeout').value
        alive = (self._last_heartbeat is not None and
                 time.monotonic() - self._last_heartbeat < timeout)
        state = VehicleState(link_alive=alive, armed=self._armed)
        state.header.stamp = self.get_clock().now().to_msg()
        self._pub.publish(state)
        self._diag.report('ok' if alive else 'warn', 'link alive' if alive else 'no vehicle')

    def destroy_node(self):
        """Stop the receive thread before the node goes."""
        self._running = False
        self._rx.join(timeout=1.0)
        self._mav.close()
        super().destroy_node()


def main(args=None):
    """Entry point of the mavlink_bridge executable."""
    return run_node(MavlinkBridge, args)
