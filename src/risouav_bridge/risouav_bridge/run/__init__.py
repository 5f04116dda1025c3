"""
Running the graph as processes (no rclpy): the YAML launcher and the link's fault proxy.

- `launcher`: LaunchDescription (a ROS 2 YAML launch file parsed), Launch and RunningProcess
  (started processes, their output, launch's shutdown order), `launch_file_path` (the
  package's installed launch files), `free_udp_port`.
- `fault_proxy`: FaultProxy, the UDP proxy that puts loss, latency and cuts on the MAVLink
  link (the risouav_fault_proxy executable).
- `lifecycle_manager`: the lifecycle manager's core (ordered bring-up, heartbeat, safe
  take-down; pure); `lifecycle_manager_node` is its rclpy node (the `lifecycle_manager`
  executable).
"""
