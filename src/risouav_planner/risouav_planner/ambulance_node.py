"""
ambulance: a simulated ground vehicle driving the route, publishing its pose and progress.

It also plays the dispatcher sharing the route from off board: given a `route_key_file`, it
signs ambulance/route (risouav_planner.auth), as route_listener then requires.
"""

import time

from geometry_msgs.msg import Vector3
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from risouav_msgs.msg import AmbulanceState as AmbulanceStateMsg
from risouav_msgs.msg import MapRoute as MapRouteMsg
from std_srvs.srv import Trigger

from risouav_planner.ambulance import AmbulanceDrive
from risouav_planner.auth import load_key, sign_message, Signer
from risouav_planner.ros import Diagnostics, LATCHED_QOS, point, run_node
from risouav_planner.route import load_route_file
from risouav_planner.scenario import load_scenario, Scenario

DEFAULT_MT_HEIGHT = Scenario.mt_height   # a route file has no height: the scenario default


def _route_from_params(scenario_dir, route_file, mt_height):
    """(route, antenna height): the scenario's route.mt_height unless mt_height >= 0 is given."""
    if scenario_dir:
        sc = load_scenario(scenario_dir)
        return sc.route, (mt_height if mt_height >= 0 else sc.mt_height)
    return load_route_file(route_file), (mt_height if mt_height >= 0 else DEFAULT_MT_HEIGHT)


class Ambulance(Node):
    """
    Publishes ambulance/state at `rate` Hz and shares its route on ambulance/route.

    The state's position is the antenna's p^MT, z = its height above the street (issue 15).
    """

    def __init__(self):
        super().__init__('ambulance')
        d = ParameterDescriptor
        p = self.declare_parameter
        p('scenario', '', d(description='scenario directory (route taken from it)',
                            read_only=True))
        p('route_file', '', d(description='route YAML, when no scenario is given',
                              read_only=True))
        p('mt_height', -1.0, d(description='antenna height above the street, m (negative: '
                               "the scenario's route.mt_height; 1.5 with a route file)",
                               read_only=True))
        p('route_id', '', d(description='route id to share (default: scenario name)',
                            read_only=True))
        p('rate', 10.0, d(description='publish rate, Hz', read_only=True))
        p('autostart', False, d(description='start driving immediately', read_only=True))
        p('delay', 0.0, d(description='seconds before leaving R[0]', read_only=True))
        p('late_factor', 1.0, d(description='T[k] stretch (1.2 = 20% late)', read_only=True))
        p('stop_at', -1, d(description='route point index to stop at (-1: none)',
                           read_only=True))
        p('stop_duration', 0.0, d(description='seconds stopped at stop_at', read_only=True))
        p('speed_noise', 0.0, d(description='relative std of segment durations',
                                read_only=True))
        p('seed', 0, d(description='random seed of the speed noise', read_only=True))
        p('route_key_file', '', d(description='key file (mode 600) to sign ambulance/route '
                                  'with; empty = unsigned', read_only=True))
        g = self.get_parameter
        self._diag = Diagnostics(self)
        route, mt_height = _route_from_params(g('scenario').value, g('route_file').value,
                                              float(g('mt_height').value))
        route_id = g('route_id').value or route.route_id
        stops = {g('stop_at').value: g('stop_duration').value} if g('stop_at').value >= 0 else {}
        self._drive = AmbulanceDrive(route, g('delay').value, g('late_factor').value, stops,
                                     g('speed_noise').value, g('seed').value, mt_height)
        self._route_id = route_id
        self._start = None
        self._state_pub = self.create_publisher(AmbulanceStateMsg, 'ambulance/state', 10)
        self._route_pub = self.create_publisher(MapRouteMsg, 'ambulance/route', LATCHED_QOS)
        msg = MapRouteMsg(route_id=route_id,
                          route_points=[point(pt) for pt in route.route_points],
                          segment_times=[float(t) for t in route.segment_times])
        msg.header.frame_id = 'map'
        msg.header.stamp = self.get_clock().now().to_msg()
        if g('route_key_file').value:
            sign_message(Signer(load_key(g('route_key_file').value)), msg, time.time_ns())
            self.get_logger().info(f'route {route_id!r} signed with key {msg.auth.key_id}')
        self._route_pub.publish(msg)
        self.create_service(Trigger, '~/start', self._on_start)
        self.create_service(Trigger, '~/reset', self._on_reset)
        if g('autostart').value:
            self._begin()
        self.create_timer(1.0 / g('rate').value, self._tick)

    def _begin(self):
        self._start = self.get_clock().now()
        self.get_logger().info(f'driving route {self._route_id!r} '
                               f'({self._drive.duration:.1f} s with perturbations)')

    def _on_start(self, request, response):
        if self._start is None:
            self._begin()
            response.success, response.message = True, 'driving'
        else:
            response.success, response.message = False, 'already driving'
        return response

    def _on_reset(self, request, response):
        """Back to R[0], waiting for ~/start: the next mission on the same graph."""
        self._start = None
        self.get_logger().info(f'reset: back at R[0] of route {self._route_id!r}, waiting')
        response.success, response.message = True, 'back at R[0], waiting for start'
        return response

    def _tick(self):
        elapsed = 0.0
        if self._start is not None:
            elapsed = (self.get_clock().now() - self._start).nanoseconds * 1e-9
        s = self._drive.state_at(elapsed)
        moving = self._start is not None
        msg = AmbulanceStateMsg(route_id=self._route_id, position=point(s.antenna),
                                velocity=Vector3(x=float(s.velocity[0]) if moving else 0.0,
                                                 y=float(s.velocity[1]) if moving else 0.0),
                                route_time=s.route_time, segment=s.segment,
                                segment_fraction=s.segment_fraction,
                                speed=s.speed if moving else 0.0,
                                finished=s.finished)
        msg.header.frame_id = 'map'
        msg.header.stamp = self.get_clock().now().to_msg()
        self._state_pub.publish(msg)
        state = 'finished' if s.finished else ('driving' if self._start else 'waiting')
        self._ticks = getattr(self, '_ticks', 0) + 1
        if self._ticks % 10 == 1:  # diagnostics at about 1 Hz
            self._diag.report('ok', state, route_time=f'{s.route_time:.2f}', segment=s.segment)


def main(args=None):
    """Entry point of the ambulance executable."""
    return run_node(Ambulance, args)
