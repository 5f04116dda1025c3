"""
The MAVLink side of the bridge: the link, PX4's protocol facts, the offboard sequence.

Pure cores (no rclpy): `link` (MavlinkLink, a MAVLink 2 endpoint that counts and drops
garbage), `px4` (mode words, masks, ENU <-> NED), `offboard` (OffboardSequence, the offboard
state machine and setpoint guard), `telemetry` (TelemetryObserver, what received messages say
of the vehicle). On top: `bridge_node`, the mavlink_bridge node that joins them to ROS.
"""
