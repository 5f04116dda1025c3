"""beamformer: publishes the RIS phase shifts (17) for every vehicle pose."""

import math

from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from risouav_msgs.msg import PhaseShifts
from risouav_planner.ros_util import Diagnostics, run_node, to_point

from risouav_beamformer.beamforming import phase_shifts


def _direction_cosine(vector, yaw):
    """Cosine of the angle between a 3D vector and the array axis along the heading."""
    axis = (math.cos(yaw), math.sin(yaw), 0.0)
    norm = math.sqrt(sum(v * v for v in vector))
    return sum(a * v for a, v in zip(axis, vector)) / norm if norm > 0 else 0.0


class Beamformer(Node):
    """Computes phase shifts for the current BS-RIS-MT geometry, heading included."""

    def __init__(self):
        super().__init__('beamformer')
        p = self.declare_parameter
        p('num_elements', 256, ParameterDescriptor(description='RIS elements M'))
        p('wavelength', 0.01, ParameterDescriptor(description='carrier wavelength lambda, m'))
        p('element_spacing', 0.005, ParameterDescriptor(description='element spacing d, m'))
        p('bs_position', [0.0, 0.0, 25.0], ParameterDescriptor(description='BS ENU, m'))
        p('mt_position', [0.0, 0.0, 0.0], ParameterDescriptor(description='MT ENU, m'))
        self._pub = self.create_publisher(PhaseShifts, 'phase_shifts', 10)
        self._diag = Diagnostics(self)
        self.create_subscription(PoseStamped, 'vehicle_pose', self._on_pose, 10)

    def _on_pose(self, msg):
        g = self.get_parameter
        pos = msg.pose.position
        q = msg.pose.orientation
        yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
        bs = g('bs_position').value
        mt = g('mt_position').value
        incoming = (pos.x - bs[0], pos.y - bs[1], pos.z - bs[2])
        outgoing = (mt[0] - pos.x, mt[1] - pos.y, mt[2] - pos.z)
        phi_bsru = _direction_cosine(incoming, yaw)
        phi_rumt = _direction_cosine(outgoing, yaw)
        lam = g('wavelength').value
        d = g('element_spacing').value
        out = PhaseShifts(
            phase_shifts=phase_shifts(g('num_elements').value, d, lam, phi_bsru,
                                      phi_rumt).tolist(),
            phi_bsru=phi_bsru, phi_rumt=phi_rumt, varpi=0.0, yaw=yaw, wavelength=lam,
            element_spacing=d, uav_position=pos, mt_position=to_point(mt),
            bs_position=to_point(bs))
        out.header = msg.header
        self._pub.publish(out)


def main(args=None):
    """Entry point of the beamformer executable."""
    return run_node(Beamformer, args)
