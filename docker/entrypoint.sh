#!/usr/bin/env bash
# Run a command inside the RISoUAV environment (ROS 2 + the built workspace).
set -e
source /opt/risouav/ros2_ws/env.sh
exec "$@"
