"""Conversions between the core's plans and risouav_msgs / standard messages."""

import math

from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion, Twist, Vector3
from nav_msgs.msg import Path
import numpy as np
from risouav_msgs.msg import TubePath, TubeSphere
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from risouav_planner.route import make_route
from risouav_planner.tube import TubePlan


def point(xyz):
    """[x, y(, z)] -> geometry_msgs/Point."""
    return Point(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2]) if len(xyz) > 2 else 0.0)


def from_point(p):
    """geometry_msgs/Point -> [x, y, z]."""
    return [p.x, p.y, p.z]


def yaw_quaternion(yaw):
    """Heading about +z (ENU) as a quaternion."""
    return Quaternion(z=math.sin(yaw / 2.0), w=math.cos(yaw / 2.0))


def quaternion_yaw(q):
    """Heading about +z of a quaternion."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def route_from_msg(msg, where=None):
    """risouav_msgs/MapRoute -> validated MapRoute (RisouavError on bad content)."""
    return make_route([[p.x, p.y] for p in msg.route_points], list(msg.segment_times),
                      msg.route_id, where=where or f'route {msg.route_id!r}')


def tube_to_msg(plan, route_id, seed):
    """Convert a Stage 1 TubePlan to risouav_msgs/TubePath (header left for the node to stamp)."""
    msg = TubePath(route_id=route_id, energy=float(plan.energy),
                   energy_joules=float(plan.energy_joules), valid_chains=str(plan.valid_chains),
                   seed=int(seed), segment_times=[float(t) for t in plan.route.segment_times])
    for k, (c, yaw) in enumerate(zip(plan.centres, plan.yaws)):
        msg.spheres.append(TubeSphere(k=k, center=point(c), radius=float(plan.radius),
                                      yaw=float(yaw), bs_id=str(plan.bs_ids[k]),
                                      snr_db=float(10 * np.log10(max(plan.snr[k], 1e-30)))))
    for u in plan.inputs:
        msg.inputs.append(Twist(linear=Vector3(x=float(u[0]), y=float(u[1]), z=float(u[2])),
                                angular=Vector3(z=float(u[3]))))
    msg.header.frame_id = 'map'
    return msg


def tube_from_msg(msg):
    """risouav_msgs/TubePath -> dict of arrays (centres (K+1,3), yaws, radius, bs_ids, ...)."""
    return {
        'route_id': msg.route_id,
        'centres': np.array([[s.center.x, s.center.y, s.center.z] for s in msg.spheres]),
        'yaws': np.array([s.yaw for s in msg.spheres]),
        'radius': float(msg.spheres[0].radius) if msg.spheres else 0.0,
        'bs_ids': [s.bs_id for s in msg.spheres],
        'inputs': np.array([[u.linear.x, u.linear.y, u.linear.z, u.angular.z]
                            for u in msg.inputs]).reshape(-1, 4),
        'segment_times': np.array(msg.segment_times),
        'energy': msg.energy, 'energy_joules': msg.energy_joules,
        'valid_chains': int(msg.valid_chains or 0), 'seed': msg.seed,
    }


def nav_path(positions, yaws, stamp, frame='map', times=None):
    """nav_msgs/Path through positions (N,3) with headings; poses stamped at times if given."""
    path = Path()
    path.header.frame_id = frame
    path.header.stamp = stamp
    for i, (p, yaw) in enumerate(zip(positions, yaws)):
        ps = PoseStamped(pose=Pose(position=point(p), orientation=yaw_quaternion(float(yaw))))
        ps.header.frame_id = frame
        ps.header.stamp = times[i] if times is not None else stamp
        path.poses.append(ps)
    return path


def tube_markers(centres, radius, stamp, world=None, frame='map'):
    """MarkerArray: one translucent sphere per tube sphere, the chain as a line, buildings."""
    out = MarkerArray()
    out.markers.append(Marker(action=Marker.DELETEALL))
    for i, c in enumerate(centres):
        m = Marker(ns='tube', id=i, type=Marker.SPHERE, action=Marker.ADD,
                   pose=Pose(position=point(c), orientation=Quaternion(w=1.0)),
                   scale=Vector3(x=2 * radius, y=2 * radius, z=2 * radius),
                   color=ColorRGBA(r=0.2, g=0.9, b=0.3, a=0.35))
        out.markers.append(m)
    line = Marker(ns='tube_chain', id=0, type=Marker.LINE_STRIP, action=Marker.ADD,
                  pose=Pose(orientation=Quaternion(w=1.0)), scale=Vector3(x=1.0),
                  color=ColorRGBA(r=0.1, g=0.6, b=0.1, a=1.0),
                  points=[point(c) for c in centres])
    out.markers.append(line)
    if world is not None:
        tri = world.vertices[world.faces].reshape(-1, 3)
        out.markers.append(Marker(
            ns='buildings', id=0, type=Marker.TRIANGLE_LIST, action=Marker.ADD,
            pose=Pose(orientation=Quaternion(w=1.0)), scale=Vector3(x=1.0, y=1.0, z=1.0),
            color=ColorRGBA(r=0.6, g=0.6, b=0.65, a=0.8), points=[point(p) for p in tri]))
    for m in out.markers:
        m.header.frame_id = frame
        m.header.stamp = stamp
    return out


def tube_plan_from_msg(msg, route):
    """
    Rebuild the Stage 1 TubePlan that Stage 2 needs from a TubePath message and its route.

    The candidates and the chain indices stay on the planner's side; Stage 2 uses the spheres
    (centres, radius, headings, serving stations), the inputs and the route's schedule.
    """
    t = tube_from_msg(msg)
    snr = np.array([10 ** (s.snr_db / 10) for s in msg.spheres])
    return TubePlan(
        scenario_name='', seed=int(msg.seed), route=route, times=route.times,
        centres=t['centres'], radius=t['radius'], yaws=t['yaws'], bs_ids=t['bs_ids'], snr=snr,
        inputs=t['inputs'], energy=t['energy'], energy_joules=t['energy_joules'],
        valid_chains=t['valid_chains'], chain=np.zeros(0, int), candidates=[], runtime_s=0.0,
        attempts=[])
