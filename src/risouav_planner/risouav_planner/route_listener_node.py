"""
route_listener: takes the ambulance's map route, validates it, republishes it latched.

The route comes from off board (the dispatcher): with a `route_key_file` only a route signed
with that key, fresh and not replayed, is taken (risouav_planner.auth, issue 14). Without one
every route is taken, as before, and the diagnostics say so (WARN).
"""

import time

from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from risouav_msgs.msg import MapRoute as MapRouteMsg

from risouav_planner.auth import load_key, Verifier, WINDOW_S
from risouav_planner.errors import RisouavError
from risouav_planner.route import check_route_on_map, load_route_file, make_route
from risouav_planner.ros import (Diagnostics, from_point, LATCHED_QOS, ManagedNode, point,
                                 run_managed)
from risouav_planner.scenario import load_scenario

UNAUTHENTICATED = 'routes are unauthenticated: no route_key_file'


class RouteListener(ManagedNode):
    """Validates incoming routes; the last good route stays in force on bad input."""

    def __init__(self):
        super().__init__('route_listener')

    def configure(self):
        """Parameters, the route key and the scenario; the latched route publisher."""
        self.declare_parameter('route_file', '', ParameterDescriptor(
            description='YAML file with route_points [[x, y], ...] and segment_times [s, ...]',
            read_only=True))
        self.declare_parameter('scenario', '', ParameterDescriptor(
            description='scenario directory: routes are checked against its map and limits',
            read_only=True))
        self.declare_parameter('route_key_file', '', ParameterDescriptor(
            description='key file (32 bytes or 64 hex, mode 600) the dispatcher signs routes '
                        'with; empty = routes are taken unsigned (unauthenticated)',
            read_only=True))
        self.declare_parameter('auth_window', WINDOW_S, ParameterDescriptor(
            description='s: a signed route stamped further than this from now is stale',
            read_only=True,
            floating_point_range=[FloatingPointRange(from_value=1.0, to_value=600.0)]))
        key_file = self.get_parameter('route_key_file').value
        self._verifier = None
        if key_file:
            self._verifier = Verifier([load_key(key_file)],
                                      self.get_parameter('auth_window').value)
        self._scenario = None
        if self.get_parameter('scenario').value:
            self._scenario = load_scenario(self.get_parameter('scenario').value)
        self._pub = self.create_lifecycle_publisher(MapRouteMsg, 'route', LATCHED_QOS)
        self._diag = Diagnostics(self)
        self._route = None
        if self._verifier is None:
            self.get_logger().warn(UNAUTHENTICATED)

    def activate(self):
        """Listen for routes (latched: a route shared before activation is still heard)."""
        self.create_subscription(MapRouteMsg, 'route_in', self._on_route, LATCHED_QOS)
        route_file = self.get_parameter('route_file').value
        if route_file:
            self._load_file(route_file)
        else:
            self._diag.report(self._ok, 'waiting for a route' + self._note,
                              **self._auth_values())

    @property
    def _ok(self):
        """Level of a good state: WARN while anyone's route is taken."""
        return 'ok' if self._verifier is not None else 'warn'

    @property
    def _note(self):
        return '' if self._verifier is not None else f' ({UNAUTHENTICATED})'

    def _auth_values(self):
        if self._verifier is None:
            return {'authentication': 'none'}
        return dict(self._verifier.counters, authentication='HMAC-SHA256',
                    key_id=','.join(self._verifier.key_ids))

    def _load_file(self, path):
        try:
            route = load_route_file(path, self._scenario)  # WGS84 files need its origin
        except RisouavError as exc:
            self._reject(str(exc))
            return
        self._accept(route)

    def _on_route(self, msg):
        where = f'route {msg.route_id!r}'
        if self._verifier is not None:
            try:
                self._verifier.verify_message(msg, time.time_ns(), where)
            except RisouavError as exc:
                self._reject(str(exc))
                return
        try:
            route = make_route([from_point(p) for p in msg.route_points], list(msg.segment_times),
                               msg.route_id, where=where)
        except RisouavError as exc:
            self._reject(str(exc))
            return
        self._accept(route)

    def _reject(self, why):
        self.get_logger().error(f'route rejected: {why}')
        kept = self._route.route_id if self._route else 'none'
        self._diag.report('error', f'route rejected: {why}', route_in_force=kept,
                          **self._auth_values())

    def _accept(self, route):
        if self._scenario is not None:
            try:
                check_route_on_map(route, self._scenario, where=f'route {route.route_id!r}')
            except RisouavError as exc:
                self._reject(str(exc))
                return
        self._route = route
        msg = MapRouteMsg(route_id=route.route_id,
                          route_points=[point(p) for p in route.route_points],
                          segment_times=[float(t) for t in route.segment_times])
        msg.header.frame_id = 'map'
        msg.header.stamp = self.get_clock().now().to_msg()
        self._pub.publish(msg)
        self.get_logger().info(f'route {route.route_id!r} accepted: {len(route.route_points)} '
                               f'points, {route.duration:.1f} s')
        self._diag.report(self._ok, 'route accepted' + self._note,
                          route_in_force=route.route_id, points=len(route.route_points),
                          **self._auth_values())


def main(args=None):
    """Entry point of the route_listener executable."""
    return run_managed(RouteListener, args)
