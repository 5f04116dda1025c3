"""receding_horizon: Stage 2 online, each slot, from the vehicle's and the ambulance's state."""

import time

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.time import Time
from risouav_msgs.msg import AmbulanceState, MissionStatus, Setpoint, TubePath, VehicleState
from risouav_msgs.msg import MapRoute as MapRouteMsg
from nav_msgs.msg import Path

from risouav_planner.conversions import nav_path, point, route_from_msg, tube_plan_from_msg
from risouav_planner.errors import RisouavError
from risouav_planner.receding import ProgressRate, RecedingHorizon
from risouav_planner.ros_util import Diagnostics, LATCHED_QOS, run_node, scenario_parameters


# Ambulance reports older than this are not planned from (it reports at 10 Hz).
STALE_AMBULANCE_S = 0.5


class RecedingHorizonNode(Node):
    """Publishes setpoints at `rate` Hz; re-solves the horizon when a new slot begins."""

    def __init__(self):
        super().__init__('receding_horizon')
        d = ParameterDescriptor
        self._scenario, self._seed = scenario_parameters(self, 'random seed of Stage 2')
        self.declare_parameter('rate', 10.0, d(description='setpoint rate, Hz', read_only=True))
        self.declare_parameter('horizon_slots', 0, d(
            description='slots per horizon (0: E, one segment)', read_only=True))
        self._horizon_slots = int(self.get_parameter('horizon_slots').value) or None
        self._diag = Diagnostics(self)
        self._sp_pub = self.create_publisher(Setpoint, 'setpoint', 10)
        self._path_pub = self.create_publisher(Path, 'horizon', 10)
        self._status_pub = self.create_publisher(MissionStatus, 'receding_horizon/status', 10)
        self._routes = {}
        self._tube_msg = None
        self._tubes = {}
        self._rh = None
        self._rh_stamp = None
        self._vehicle = None
        self._mt = None
        self._rate = ProgressRate()
        self._ticks = 0
        self.create_subscription(MapRouteMsg, 'route', self._on_route, LATCHED_QOS)
        self.create_subscription(TubePath, 'tube_path', self._on_tube, LATCHED_QOS)
        self.create_subscription(VehicleState, 'vehicle_state', self._on_vehicle, 10)
        self.create_subscription(AmbulanceState, 'ambulance/state', self._on_mt, 10)
        self.create_timer(1.0 / float(self.get_parameter('rate').value), self._tick)

    def _on_route(self, msg):
        try:
            self._routes[msg.route_id] = route_from_msg(msg)
        except RisouavError as exc:  # the route listener only forwards good routes
            self.get_logger().error(f'route ignored: {exc}')
            return
        self._install()

    def _on_tube(self, msg):
        self._tubes[msg.route_id] = msg
        self._install()

    def _install(self):
        """Follow the newest tube of the route the ambulance reports it is driving."""
        want = self._mt.route_id if self._mt is not None and self._mt.route_id else None
        if want is None and self._tubes:
            want = next(reversed(self._tubes))
        msg = self._tubes.get(want)
        if msg is None or msg.route_id not in self._routes:
            return
        stamp = (msg.route_id, msg.header.stamp.sec, msg.header.stamp.nanosec)
        if self._rh is not None and self._rh_stamp == stamp:
            return
        route = self._routes[msg.route_id]
        if len(msg.spheres) != len(route.route_points):
            self.get_logger().error(f'tube for {msg.route_id!r} has {len(msg.spheres)} spheres '
                                    f'for {len(route.route_points)} route points; ignored')
            return
        tube = tube_plan_from_msg(msg, route)
        self._rh = RecedingHorizon(self._scenario, tube, route,
                                   np.random.default_rng(self._seed), self._horizon_slots)
        self._rh_stamp = stamp
        self._tube_msg = msg
        self.get_logger().info(f'following tube of route {msg.route_id!r} (slots sampled in '
                               f'{self._rh.prepare_s:.2f} s)')

    def _on_vehicle(self, msg):
        if np.isfinite([msg.position.x, msg.position.y, msg.position.z]).all():
            self._vehicle = msg

    def _on_mt(self, msg):
        if np.isfinite([msg.position.x, msg.position.y, msg.route_time]).all():
            changed = self._mt is None or self._mt.route_id != msg.route_id
            self._mt = msg
            self._rate.add(time.monotonic(), msg.route_time)
            if changed:
                self._install()

    def _tick(self):
        self._ticks += 1
        if self._rh is None or self._vehicle is None or self._mt is None:
            if self._ticks % 10 == 1:
                missing = [n for n, v in (('tube', self._rh), ('vehicle', self._vehicle),
                                          ('ambulance', self._mt)) if v is None]
                self._diag.report('ok', f'waiting for {", ".join(missing)}')
            return
        v, mt = self._vehicle, self._mt
        age = (self.get_clock().now() - Time.from_msg(mt.header.stamp)).nanoseconds * 1e-9
        if age > STALE_AMBULANCE_S:
            # e.g. reports queued while a new tube's slots were being sampled: planning from
            # them would resume from where the ambulance was, not where it is
            if self._ticks % 10 == 1:
                self._diag.report('warn', f'ambulance report {age:.1f} s old: waiting')
            return
        started = mt.route_time > 0.0 or mt.speed > 0.0
        uav = np.array([v.position.x, v.position.y, v.position.z])
        try:
            cmd = self._rh.update(uav, v.yaw, mt.route_time, self._rate.rate, started,
                                  now=self.get_clock().now().nanoseconds * 1e-9)
        except RisouavError as exc:
            self.get_logger().error(f'Stage 2 failed: {exc}')
            self._diag.report('error', f'Stage 2 failed: {exc}')
            return
        now = self.get_clock().now()
        sp = Setpoint(position=point(cmd.position), yaw=cmd.yaw, segment=cmd.segment,
                      slot=cmd.slot, route_time=cmd.route_time, bs_id=cmd.bs_id)
        sp.velocity.x, sp.velocity.y, sp.velocity.z = (float(c) for c in cmd.velocity)
        sp.header.frame_id = 'map'
        eta = cmd.eta if np.isfinite(cmd.eta) else 0.0
        sp.header.stamp = (now + Duration(seconds=eta)).to_msg()
        self._sp_pub.publish(sp)
        h = self._rh.horizon
        if h is not None and not h.done and self._ticks % 2 == 0:
            self._path_pub.publish(nav_path(h.positions, h.yaws, now.to_msg()))
        if self._ticks % 10 == 0:
            times = self._rh.solve_times[-50:]
            p99 = 1000 * float(np.percentile(times, 99)) if times else 0.0
            state = (MissionStatus.FOLLOWING if started else MissionStatus.READY)
            status = MissionStatus(state=state, state_name='FOLLOWING' if started else 'READY',
                                   node=self.get_name(), route_id=self._tube_msg.route_id,
                                   segment=cmd.segment, slot=cmd.slot, route_time=mt.route_time,
                                   message=f'{self._rh.solves} horizons solved')
            status.header.stamp = now.to_msg()
            self._status_pub.publish(status)
            self._diag.report('ok', 'following' if started else 'holding the start pose',
                              solves=self._rh.solves, solve_p99_ms=f'{p99:.2f}',
                              segment=cmd.segment, slot=cmd.slot)


def main(args=None):
    """Entry point of the receding_horizon executable."""
    return run_node(RecedingHorizonNode, args)
