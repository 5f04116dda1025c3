"""tube_planner: runs Stage 1 (Table I) on every accepted route, off the callback threads."""

import threading

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from risouav_msgs.msg import MapRoute as MapRouteMsg
from risouav_msgs.msg import MissionStatus, TubePath, VehicleState
from nav_msgs.msg import Path
from visualization_msgs.msg import MarkerArray

from risouav_planner.errors import RisouavError
from risouav_planner.ros import (Diagnostics, LATCHED_QOS, LatestJobWorker, ManagedNode,
                                 nav_path, PublisherGuard, route_from_msg, run_managed,
                                 scenario_parameters, tube_markers, tube_to_msg)
from risouav_planner.stage1 import plan_tube


class TubePlanner(ManagedNode):
    """Plans a tube per route; a failed plan keeps the last good tube in force."""

    def __init__(self):
        super().__init__('tube_planner')

    def configure(self):
        """Parameters and the scenario, the latched tube publishers, the planning thread."""
        d = ParameterDescriptor
        self._scenario, self._seed = scenario_parameters(self, 'random seed of Stage 1')
        self.declare_parameter('retries', 2, d(description='automatic retries with more '
                                               'samples and a smaller radius', read_only=True))
        self._retries = int(self.get_parameter('retries').value)
        self._diag = Diagnostics(self)
        self._tube_pub = self.create_lifecycle_publisher(TubePath, 'tube_path', LATCHED_QOS)
        self._path_pub = self.create_lifecycle_publisher(Path, 'tube_path/path', LATCHED_QOS)
        self._marker_pub = self.create_lifecycle_publisher(MarkerArray, 'tube_path/markers',
                                                           LATCHED_QOS)
        self._status_pub = self.create_lifecycle_publisher(MissionStatus, 'tube_planner/status',
                                                           10)
        self._lock = threading.Lock()
        self._vehicle = None
        self._last_good = None
        self._worker = LatestJobWorker(self._plan, on_error=self._on_plan_error)

    def activate(self):
        """Take routes (from route_listener only) and the vehicle's state."""
        self._route_guard = PublisherGuard.from_parameter(  # issue 14: /route is internal
            self, 'expected_route_publisher', 'route_listener', MapRouteMsg, 'route',
            self._on_route, LATCHED_QOS)
        self.create_subscription(VehicleState, 'vehicle_state', self._on_vehicle, 10)
        self._status(MissionStatus.IDLE, 'waiting for a route')

    def cleanup(self):
        """Stop the planning thread."""
        self._worker.stop()

    def _on_plan_error(self, msg, exc):
        """Report a bug in planning one route; keep the last good tube, plan the next."""
        self.get_logger().error(f'planning {msg.route_id!r} failed: {exc!r}')
        self._status(MissionStatus.ERROR, f'planning {msg.route_id!r} failed: '
                     f'{type(exc).__name__}: {exc}', msg.route_id)

    def _status(self, state, message, route_id=''):
        names = {MissionStatus.IDLE: 'IDLE', MissionStatus.PLANNING: 'PLANNING',
                 MissionStatus.READY: 'READY', MissionStatus.ERROR: 'ERROR'}
        msg = MissionStatus(state=state, state_name=names[state], node=self.get_name(),
                            message=message, route_id=route_id)
        msg.header.stamp = self.get_clock().now().to_msg()
        self._status_pub.publish(msg)
        level = 'error' if state == MissionStatus.ERROR else 'ok'
        self._diag.report(level, message, route_id=route_id,
                          tube_in_force=self._last_good or 'none')

    def _on_vehicle(self, msg):
        with self._lock:
            self._vehicle = msg

    def _on_route(self, msg):
        self._worker.submit(msg)

    def _start_pose(self):
        """Plan from the UAV's current state when it is flying (a route arriving mid-flight)."""
        with self._lock:
            v = self._vehicle
        if v is not None and v.armed and v.landed_state == VehicleState.LANDED_STATE_IN_AIR:
            return (np.array([v.position.x, v.position.y, v.position.z]), v.yaw)
        return None

    def _plan(self, msg):
        try:
            route = route_from_msg(msg)
        except RisouavError as exc:
            self.get_logger().error(f'route not planned: {exc}')
            self._status(MissionStatus.ERROR, f'route {msg.route_id!r} not planned: {exc}',
                         msg.route_id)
            return
        self._status(MissionStatus.PLANNING, f'planning route {route.route_id!r}',
                     route.route_id)
        start = self._start_pose()
        try:
            plan = plan_tube(self._scenario, route=route, rng=np.random.default_rng(self._seed),
                             start=start, retries=self._retries,
                             progress=lambda line: self.get_logger().info(line))
        except RisouavError as exc:
            self.get_logger().error(f'Stage 1 found no tube for {route.route_id!r}: {exc}')
            self._status(MissionStatus.ERROR, f'no valid tube for {route.route_id!r}: {exc}',
                         route.route_id)
            return
        now = self.get_clock().now().to_msg()
        tube = tube_to_msg(plan, route.route_id, self._seed)
        tube.header.stamp = now
        self._tube_pub.publish(tube)
        self._path_pub.publish(nav_path(plan.centres, plan.yaws, now))
        self._marker_pub.publish(tube_markers(plan.centres, plan.radius, now,
                                              self._scenario.world))
        self._last_good = route.route_id
        self.get_logger().info(
            f'tube for {route.route_id!r}: {len(plan.centres)} spheres, energy '
            f'{plan.energy:.2f} ({plan.energy_joules:.0f} J), {plan.valid_chains} valid chains, '
            f'{plan.runtime_s:.2f} s')
        self._status(MissionStatus.READY, 'tube path published', route.route_id)


def main(args=None):
    """Entry point of the tube_planner executable."""
    return run_managed(TubePlanner, args)
