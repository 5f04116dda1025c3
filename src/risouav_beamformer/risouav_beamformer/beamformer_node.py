"""beamformer: RIS phase shifts (17) and the link quality achieved, on every vehicle pose."""

import math

from geometry_msgs.msg import PoseStamped
import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from risouav_msgs.msg import AmbulanceState, LinkQuality, PhaseShifts
from risouav_planner import channel
from risouav_planner.errors import RisouavError
from risouav_planner.flight_check import link_samples
from risouav_planner.ros import (Diagnostics, point, quaternion_yaw, run_node,
                                 scenario_parameters)

from risouav_beamformer.beamforming import phase_shifts


class Beamformer(Node):
    """
    Computes Theta for the flown geometry (heading included) and the SNR (8) it gives.

    The serving base station is the one with the best SNR among those with LoS on both links.
    The SNR includes the Rayleigh direct link of eq. (5) (a seeded CSCG draw per pose); the
    reflected term counts only when both RIS links have LoS, as eq. (4) models blockage.
    """

    def __init__(self):
        super().__init__('beamformer')
        d = ParameterDescriptor
        self._scenario, seed = scenario_parameters(self, 'seed of the Rayleigh direct link')
        self.declare_parameter('varpi', 0.0, d(description='common phase offset of (17), rad'))
        self.declare_parameter('heading_model', '', d(
            description="direction cosines: 'geometric' (along the heading) or 'paper'; "
                        'empty: the scenario setting'))
        self._rng = np.random.default_rng(seed + 17)
        self._diag = Diagnostics(self)
        self._phase_pub = self.create_publisher(PhaseShifts, 'phase_shifts', 10)
        self._link_pub = self.create_publisher(LinkQuality, 'link_quality', 10)
        self._mt = None
        self._count = 0
        self._errors = 0
        self.create_subscription(AmbulanceState, 'ambulance/state', self._on_mt, 10)
        self.create_subscription(PoseStamped, 'vehicle_pose', self._on_pose,
                                 qos_profile_sensor_data)

    def _on_mt(self, msg):
        p = np.array([msg.position.x, msg.position.y, 0.0])
        if np.isfinite(p).all():
            self._mt = p

    def _on_pose(self, msg):
        if self._mt is None:
            return
        pos = msg.pose.position
        uav = np.array([pos.x, pos.y, pos.z])
        yaw = quaternion_yaw(msg.pose.orientation)
        if not (np.isfinite(uav).all() and math.isfinite(yaw)):
            self._errors += 1
            self.get_logger().error(f'pose rejected: not finite ({uav.tolist()}, yaw {yaw})')
            self._diag.report('error', 'non-finite vehicle pose rejected', rejected=self._errors)
            return
        try:
            self._beamform(msg, uav, yaw)
        except RisouavError as exc:
            self._errors += 1
            self.get_logger().error(f'beamforming failed: {exc}')
            self._diag.report('error', f'beamforming failed: {exc}', rejected=self._errors)

    def _beamform(self, msg, uav, yaw):
        sc, cs = self._scenario, self._scenario.channel
        mt = self._mt
        link = link_samples(sc, uav[None], mt[None])
        j = int(link['bs'][0]) if link['bs'][0] >= 0 else 0
        bs = sc.base_stations[j]
        model = self.get_parameter('heading_model').value or cs.heading_model
        phi_in, phi_out = channel.direction_cosines(uav, np.array([yaw]), bs.position, mt,
                                                    model)
        varpi = float(self.get_parameter('varpi').value)
        theta = phase_shifts(cs.num_elements, cs.element_spacing, cs.wavelength,
                             float(phi_in[0]), float(phi_out[0]), varpi)
        los_ru, los_rm = bool(link['los_bsru'][0]), bool(link['los_rumt'][0])
        d_direct = float(np.linalg.norm(bs.position - mt))
        g_direct = channel.rayleigh_direct_gain(d_direct, channel.from_db(cs.rho_db), cs.gamma,
                                                self._rng)
        reflected = channel.reflected_gain(uav, np.array([yaw]), mt, bs.position, theta, cs,
                                           model)[0] if los_ru and los_rm else 0.0
        snr = (channel.dbm_to_watt(bs.tx_power_dbm) * abs(g_direct + reflected) ** 2
               / channel.dbm_to_watt(cs.noise_dbm))
        out = PhaseShifts(phase_shifts=theta.tolist(), phi_bsru=float(phi_in[0]),
                          phi_rumt=float(phi_out[0]), varpi=varpi, yaw=yaw,
                          wavelength=cs.wavelength, element_spacing=cs.element_spacing,
                          uav_position=msg.pose.position, mt_position=point(mt),
                          bs_position=point(bs.position), bs_id=bs.id)
        out.header = msg.header
        self._phase_pub.publish(out)
        snr_db = float(channel.db(max(snr, 1e-30)))
        quality = LinkQuality(snr_db=snr_db, rate=float(channel.achievable_rate(snr)),
                              snr_min_db=cs.snr_min_db, los_bsru=los_ru, los_rumt=los_rm,
                              los_bsmt=bool(link['los_bsmt'][0]), bs_id=bs.id)
        quality.header = msg.header
        self._link_pub.publish(quality)
        self._count += 1
        if self._count % 30 == 1:  # about 1 Hz at the telemetry rate
            ok = los_ru and los_rm and snr_db >= cs.snr_min_db
            self._diag.report('ok' if ok else 'warn',
                              f'SNR {snr_db:.1f} dB via {bs.id}' + ('' if ok else ' (degraded)'),
                              los_bsru=los_ru, los_rumt=los_rm, rejected=self._errors)


def main(args=None):
    """Entry point of the beamformer executable."""
    return run_node(Beamformer, args)
