"""
scene_publisher: the mission as a 3-D scene and map positions for Foxglove/Lichtblick.

Subscribes to what the graph already publishes (vehicle_state, ambulance/state, tube_path,
horizon, setpoint, link_quality) and publishes foxglove_msgs (viz.scene builds the content):

- scene/static (SceneUpdate, latched): buildings, base stations and the route, once. A topic
  of its own so that a viewer that seeks in a recording (it takes the last message of each
  topic before the seek) or joins late still has the buildings.
- scene (SceneUpdate, `rate` Hz): tube, committed horizon, setpoint, UAV with its RIS array
  axis, ambulance, and the BS-RIS and RIS-ambulance links coloured by the beamformer's LoS.
- location/uav, location/ambulance (LocationFix, `rate` Hz) where the scenario has an origin.

An input that is not finite (or names an unknown base station) is logged, counted on
/diagnostics and dropped: the scene keeps the last good state. foxglove_port > 0 also serves
the same messages on foxglove-sdk's WebSocket server for watching a mission as it flies.
"""

import math

from foxglove_msgs.msg import (ArrowPrimitive, Color, CubePrimitive, CylinderPrimitive,
                               KeyValuePair, LinePrimitive, LocationFix, ModelPrimitive,
                               SceneEntity, SceneEntityDeletion, SceneUpdate, SpherePrimitive,
                               TextPrimitive, TriangleListPrimitive)
from geometry_msgs.msg import Point
from nav_msgs.msg import Path
import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from risouav_msgs.msg import AmbulanceState, LinkQuality, Setpoint, TubePath, VehicleState
from risouav_planner.geo import EnuFrame
from risouav_planner.ros import (Diagnostics, LATCHED_QOS, PolledSubscription, run_node,
                                 scenario_parameters)

from risouav_bridge.viz.scene import (dynamic_entities, finite, location_fix, SceneState,
                                      scenario_buildings, static_entities)

# dict field name -> ROS message class of its value (lists: of each item)
_CLASSES = {
    'entities': SceneEntity, 'deletions': SceneEntityDeletion, 'metadata': KeyValuePair,
    'arrows': ArrowPrimitive, 'cubes': CubePrimitive, 'spheres': SpherePrimitive,
    'cylinders': CylinderPrimitive, 'lines': LinePrimitive, 'triangles': TriangleListPrimitive,
    'texts': TextPrimitive, 'models': ModelPrimitive, 'colors': Color, 'points': Point,
}
STATIC_TO_LIVE_S = 2.0   # the live server has no latching: static entities resent this often


def fill(msg, fields):
    """Copy a scene dict into a ROS message field for field; returns msg."""
    for k, v in fields.items():
        if isinstance(v, dict):
            fill(getattr(msg, k), v)
        elif isinstance(v, list) and k in _CLASSES:
            setattr(msg, k, [fill(_CLASSES[k](), x) for x in v])
        else:
            setattr(msg, k, v)
    return msg


def scene_update(entities, stamp):
    """Make a SceneUpdate of scene entities, each stamped with stamp (builtin Time)."""
    msg = SceneUpdate(entities=[fill(SceneEntity(), e) for e in entities])
    for e in msg.entities:
        e.timestamp = stamp
    return msg


class ScenePublisher(Node):
    """Publishes the static scene once, the dynamic scene and the LocationFixes at `rate`."""

    def __init__(self):
        super().__init__('scene_publisher')
        d = ParameterDescriptor
        sc, _ = scenario_parameters(self, 'unused (the scene draws no random numbers)')
        self.declare_parameter('rate', 4.0, d(description='dynamic scene rate, Hz',
                                              read_only=True))
        self.declare_parameter('foxglove_port', 0, d(
            description='port of a foxglove-sdk WebSocket server with the scene (0: off)',
            read_only=True))
        self.declare_parameter('foxglove_host', '127.0.0.1', d(
            description='address the WebSocket server binds to', read_only=True))
        self._scenario = sc
        self._bs = {b.id: np.asarray(b.position, float) for b in sc.base_stations}
        cs = sc.channel
        if cs.array_size:        # the physical model's N x N planar RIS
            side = cs.array_size * cs.element_spacing
            ris = (side, side)
        else:                    # the paper's ULA of M elements along the axis
            ris = (cs.num_elements * cs.element_spacing, 0.05)
        self._state = SceneState(ris_length=ris[0], ris_width=ris[1])
        self._static = static_entities(
            scenario_buildings(self.get_parameter('scenario').value),
            [(b.id, b.position) for b in sc.base_stations], sc.route_points_3d)
        self._frame = EnuFrame(sc.origin) if sc.origin is not None else None
        self._velocity = {'uav': np.zeros(3), 'ambulance': np.zeros(3)}
        self._rejected = {}
        self._reported_bad = 0
        self._published = 0
        self._diag = Diagnostics(self)

        self._static_pub = self.create_publisher(SceneUpdate, 'scene/static', LATCHED_QOS)
        self._scene_pub = self.create_publisher(SceneUpdate, 'scene', 10)
        self._fix_pubs = {}
        if self._frame is not None:
            self._fix_pubs = {n: self.create_publisher(LocationFix, f'location/{n}', 10)
                              for n in ('uav', 'ambulance')}
        # the frequent inputs are taken when the scene is built (ros.polled), each of them
        self._inputs = [PolledSubscription(self, *a) for a in (
            (VehicleState, 'vehicle_state', self._on_vehicle),
            (AmbulanceState, 'ambulance/state', self._on_ambulance),
            (Path, 'horizon', self._on_horizon), (Setpoint, 'setpoint', self._on_setpoint),
            (LinkQuality, 'link_quality', self._on_link))]
        self.create_subscription(TubePath, 'tube_path', self._on_tube, LATCHED_QOS)

        self._live = None
        self._live_static_at = -math.inf
        port = int(self.get_parameter('foxglove_port').value)
        if port:
            self._start_live(port, self.get_parameter('foxglove_host').value)
        self._static_pub.publish(scene_update(self._static, self.get_clock().now().to_msg()))
        self.get_logger().info(f'{len(self._static)} static entities published on '
                               f'{self._static_pub.topic_name}')
        rate = float(self.get_parameter('rate').value)
        self.create_timer(1.0 / rate if rate > 0 else 0.25, self._publish)
        self.create_timer(1.0, self._report)

    # ------------------------------------------------------------------ inputs
    def _reject(self, what, detail):
        """Count and log a garbage input; the state keeps its last good value."""
        self._rejected[what] = self._rejected.get(what, 0) + 1
        self.get_logger().error(f'{what} rejected: {detail}', throttle_duration_sec=5.0)

    def _on_vehicle(self, msg):
        p, v = msg.position, msg.velocity
        pos, vel = [p.x, p.y, p.z], [v.x, v.y, v.z]
        if not finite(pos, vel, msg.yaw):
            return self._reject('vehicle_state', f'not finite ({pos}, yaw {msg.yaw})')
        self._state.uav = (np.array(pos), float(msg.yaw))
        self._velocity['uav'] = np.array(vel)

    def _on_ambulance(self, msg):
        p, v = msg.position, msg.velocity
        pos, vel = [p.x, p.y, p.z], [v.x, v.y, v.z]
        if not finite(pos, vel):
            return self._reject('ambulance/state', f'not finite ({pos}, {vel})')
        self._state.ambulance = np.array(pos)
        self._velocity['ambulance'] = np.array(vel)

    def _on_tube(self, msg):
        c = np.array([[s.center.x, s.center.y, s.center.z] for s in msg.spheres]).reshape(-1, 3)
        r = np.array([s.radius for s in msg.spheres], float)
        if not len(r) or not finite(c, r) or (r <= 0).any():
            return self._reject('tube_path', f'{len(r)} spheres, not all finite with r > 0')
        self._state.tube = (c, r)

    def _on_horizon(self, msg):
        h = np.array([[q.pose.position.x, q.pose.position.y, q.pose.position.z]
                      for q in msg.poses]).reshape(-1, 3)
        if not finite(h):
            return self._reject('horizon', 'positions not finite')
        self._state.horizon = h

    def _on_setpoint(self, msg):
        p = [msg.position.x, msg.position.y, msg.position.z]
        if not finite(p):
            return self._reject('setpoint', f'not finite ({p})')
        self._state.setpoint = np.array(p)

    def _on_link(self, msg):
        if msg.bs_id not in self._bs:
            return self._reject('link_quality', f'unknown base station {msg.bs_id!r}')
        self._state.link = (self._bs[msg.bs_id], bool(msg.los_bsru), bool(msg.los_rumt),
                            msg.bs_id)

    # ------------------------------------------------------------------ outputs
    def _fixes(self):
        """Make the LocationFix dicts, by name, of what is known (none without an origin)."""
        out = {}
        if self._frame is None:
            return out
        if self._state.uav is not None:
            p, yaw = self._state.uav
            out['uav'] = location_fix(self._frame, p, yaw, self._velocity['uav'], 'ris')
        if self._state.ambulance is not None:
            v = self._velocity['ambulance']
            yaw = math.atan2(v[1], v[0]) if math.hypot(v[0], v[1]) > 0.1 else None
            out['ambulance'] = location_fix(self._frame, self._state.ambulance, yaw, v,
                                            'ambulance_cross')
        return out

    def _drain(self):
        for sub in self._inputs:
            sub.drain()

    def _publish(self):
        self._drain()
        now = self.get_clock().now()
        stamp = now.to_msg()
        entities = dynamic_entities(self._state)
        fixes = self._fixes()
        if entities:
            self._scene_pub.publish(scene_update(entities, stamp))
            self._published += 1
        for name, fields in fixes.items():
            msg = fill(LocationFix(), fields)
            msg.timestamp = stamp
            self._fix_pubs[name].publish(msg)
        if self._live is not None:
            self._to_live(now.nanoseconds, entities, fixes)

    def _start_live(self, port, host):
        try:
            from risouav_bridge.viz.live import LiveServer
            self._live = LiveServer(port, host)
            self.get_logger().info(f'Foxglove WebSocket server on ws://{host}:'
                                   f'{self._live.port}')
        except Exception as exc:  # no SDK, port taken: the ROS topics go on without it
            self._live = None
            self.get_logger().error(f'Foxglove WebSocket server not started: {exc}')
            self._diag.report('error', f'Foxglove WebSocket server not started: {exc}')

    def _to_live(self, now_ns, entities, fixes):
        try:
            if (now_ns - self._live_static_at) * 1e-9 >= STATIC_TO_LIVE_S:
                self._live.log(self._static_pub.topic_name, 'SceneUpdate',
                               {'entities': self._static}, now_ns)
                self._live_static_at = now_ns
            if entities:
                self._live.log(self._scene_pub.topic_name, 'SceneUpdate',
                               {'entities': entities}, now_ns)
            for name, fields in fixes.items():
                self._live.log(self._fix_pubs[name].topic_name, 'LocationFix', fields, now_ns)
        except Exception as exc:  # a viewer's trouble must not stop the ROS scene
            self.get_logger().error(f'Foxglove WebSocket logging failed: {exc}',
                                    throttle_duration_sec=5.0)
            self._rejected['live'] = self._rejected.get('live', 0) + 1

    def _report(self):
        self._drain()
        missing = [n for n in ('uav', 'ambulance', 'tube', 'link')
                   if getattr(self._state, n) is None]
        bad = sum(self._rejected.values())
        new, self._reported_bad = bad - self._reported_bad, bad
        level = 'warn' if new else 'ok'   # warn while garbage arrives, totals stay as values
        if new:
            text = f'{new} inputs rejected in the last second (last good state kept)'
        else:
            text = 'waiting for ' + ', '.join(missing) if missing else 'publishing'
        self._diag.report(level, text, published=self._published,
                          geodetic=self._frame is not None,
                          live_port=self._live.port if self._live is not None else 0,
                          **{f'rejected_{k}': v for k, v in self._rejected.items()})

    def destroy_node(self):
        """Stop the WebSocket server."""
        if self._live is not None:
            self._live.stop()
        super().destroy_node()


def main(args=None):
    """Entry point of the scene_publisher executable."""
    return run_node(ScenePublisher, args)
