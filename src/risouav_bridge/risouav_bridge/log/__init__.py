"""
Logs of a flight: rosbag2-compatible MCAP, and what the project does with them.

Core (no rclpy): `mcap_schema` (schema text and QoS metadata as rosbag2 writes them),
`mcap_io` (BagWriter, read_log, recover), `decode` (Decoder, to_plain: messages decoded with
the schemas stored in the log), `tools` (log_summary, export, plot, slot_minima).
On top (ROS): `recorder_node` (the mcap_recorder node), `replay` (publishing a log again),
`reproduce` (a recorded flight's planning flown again against fresh planner nodes).
"""
