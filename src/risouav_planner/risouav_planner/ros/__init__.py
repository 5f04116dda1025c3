"""
ROS 2 plumbing for the RISoUAV nodes (the only place outside the nodes that imports rclpy).

node: run loop, QoS, background node, scenario parameters; diagnostics: /diagnostics status;
workers: newest-job-wins worker thread; conversions: core plans <-> messages;
publisher_guard: a topic taken only from its expected node (issue 14); lifecycle: the managed
(lifecycle) node pattern of the planners and the beamformer, ManagedNode and run_managed;
polled: subscriptions a node drains at its own rate; clock: the node's time and its /clock.
"""

from risouav_planner.ros.conversions import (from_point, nav_path, point, quaternion_yaw,
                                             route_from_msg, tube_from_msg, tube_markers,
                                             tube_plan_from_msg, tube_to_msg, yaw_quaternion)
from risouav_planner.ros.diagnostics import Diagnostics, LEVELS
from risouav_planner.ros.lifecycle import ManagedNode, run_managed
from risouav_planner.ros.node import BackgroundNode, LATCHED_QOS, run_node, scenario_parameters
from risouav_planner.ros.polled import PolledSubscription
from risouav_planner.ros.publisher_guard import PublisherGuard
from risouav_planner.ros.workers import LatestJobWorker

__all__ = [
    'BackgroundNode', 'Diagnostics', 'LATCHED_QOS', 'LEVELS', 'LatestJobWorker', 'ManagedNode',
    'PolledSubscription', 'PublisherGuard', 'from_point', 'nav_path', 'point', 'quaternion_yaw',
    'route_from_msg', 'run_managed', 'run_node',
    'scenario_parameters', 'tube_from_msg', 'tube_markers', 'tube_plan_from_msg', 'tube_to_msg',
    'yaw_quaternion',
]
