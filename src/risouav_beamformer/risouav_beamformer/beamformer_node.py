"""beamformer: RIS phase shifts and the link quality they achieve, on every vehicle pose."""

import math

from geometry_msgs.msg import PoseStamped
import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.qos import qos_profile_sensor_data
from risouav_msgs.msg import AmbulanceState, LinkQuality, PhaseShifts
from risouav_planner import channel
from risouav_planner.errors import RisouavError
from risouav_planner.evaluation.metrics import link_samples
from risouav_planner.ros import (Diagnostics, ManagedNode, point, quaternion_yaw, run_managed,
                                 scenario_parameters)

from risouav_beamformer.beamforming import beamform, carry_to, loss_db, PHASE_MODES

MAX_CARRY = 1.0   # s: an ambulance report older than this is used where it was, not carried


def _lag(later, earlier):
    """Return later - earlier of two builtin_interfaces/Time in s, exactly (no float epoch)."""
    return (later.sec - earlier.sec) + 1e-9 * (later.nanosec - earlier.nanosec)


class Beamformer(ManagedNode):
    """
    Computes Theta for the flown geometry (heading and antenna height included) and its SNR (8).

    The phases are the exact per-element optimum (phase_mode 'exact', the default) or the
    paper's far-field (17) ('far_field'), for the scenario's array (the paper's ULA, or the
    N x N planar RIS of channel.model 'physical': M = N^2 phases, element i N + j, and
    phi_bsru / phi_rumt the cosines along the heading axis a), focused on the ambulance
    antenna at its 3-D position carried to the pose's stamp with the reported velocity. The
    serving base station is the one with the best SNR among those with LoS on both links. The
    SNR includes the Rayleigh direct link of eq. (5) (a seeded CSCG draw per pose); the
    reflected term counts only when both RIS links have LoS, as eq. (4) models blockage. The
    reported SNRs and coherent losses (applied and far-field) come from
    beamforming.evaluate_phases, which places the elements from the pose's quaternion and sums
    the exact per-element paths with the scenario's per-element link budget.
    """

    def __init__(self):
        super().__init__('beamformer')

    def configure(self):
        """Parameters and the scenario, the phase and link publishers."""
        d = ParameterDescriptor
        self._scenario, seed = scenario_parameters(self, 'seed of the Rayleigh direct link')
        self.declare_parameter('varpi', 0.0, d(description='common phase offset of (17), rad'))
        self.declare_parameter('heading_model', '', d(
            description="direction cosines: 'geometric' (along the heading) or 'paper'; "
                        'empty: the scenario setting'))
        self.declare_parameter('phase_mode', 'exact', d(
            description="phases applied: 'exact' (per-element path lengths) or 'far_field' "
                        "(the paper's eq. (17)); both are reported", read_only=True))
        self.declare_parameter('align_direct', True, d(
            description='add arg g_direct to varpi: the reflected sum in phase with the direct '
                        'link (beamforming.beamform)', read_only=True))
        self._align = bool(self.get_parameter('align_direct').value)
        self._mode = self.get_parameter('phase_mode').value
        if self._mode not in PHASE_MODES:
            raise RisouavError(f"phase_mode must be one of {', '.join(PHASE_MODES)}, got "
                               f'{self._mode!r}', 'beamformer')
        self._rng = np.random.default_rng(seed + 17)
        self._diag = Diagnostics(self)
        self._phase_pub = self.create_lifecycle_publisher(PhaseShifts, 'phase_shifts', 10)
        self._link_pub = self.create_lifecycle_publisher(LinkQuality, 'link_quality', 10)
        self._mt = None
        self._count = 0
        self._errors = 0

    def activate(self):
        """Take the ambulance's reports and the vehicle's poses."""
        self.create_subscription(AmbulanceState, 'ambulance/state', self._on_mt, 10)
        self.create_subscription(PoseStamped, 'vehicle_pose', self._on_pose,
                                 qos_profile_sensor_data)

    def _on_mt(self, msg):
        p = np.array([msg.position.x, msg.position.y, msg.position.z])
        v = np.array([msg.velocity.x, msg.velocity.y, msg.velocity.z])
        if np.isfinite(p).all() and np.isfinite(v).all():
            self._mt = (p, v, msg.header.stamp)
        else:
            self._errors += 1
            self.get_logger().error(f'ambulance report rejected: not finite ({p}, {v})')
            self._diag.report('error', 'non-finite ambulance report rejected',
                              rejected=self._errors)

    def _on_pose(self, msg):
        if self._mt is None:
            return
        pos, q = msg.pose.position, msg.pose.orientation
        uav = np.array([pos.x, pos.y, pos.z])
        yaw = quaternion_yaw(q)
        quat = (q.x, q.y, q.z, q.w)
        if not (np.isfinite(uav).all() and np.isfinite(quat).all() and math.isfinite(yaw)):
            self._errors += 1
            self.get_logger().error(f'pose rejected: not finite ({uav.tolist()}, yaw {yaw})')
            self._diag.report('error', 'non-finite vehicle pose rejected', rejected=self._errors)
            return
        try:
            self._beamform(msg, uav, yaw, quat)
        except RisouavError as exc:
            self._errors += 1
            self.get_logger().error(f'beamforming failed: {exc}')
            self._diag.report('error', f'beamforming failed: {exc}', rejected=self._errors)

    def _beamform(self, msg, uav, yaw, quat):
        sc, cs = self._scenario, self._scenario.channel
        p, v, stamp = self._mt
        mt = carry_to(p, v, _lag(msg.header.stamp, stamp), MAX_CARRY)
        link = link_samples(sc, uav[None], mt[None])
        j = int(link['bs'][0]) if link['bs'][0] >= 0 else 0
        bs = sc.base_stations[j]
        los_ru, los_rm = bool(link['los_bsru'][0]), bool(link['los_rumt'][0])
        d_direct = float(np.linalg.norm(bs.position - mt))
        g_direct = channel.direct_link_gain(d_direct, cs, self._rng)
        varpi = float(self.get_parameter('varpi').value)
        beam = beamform(uav, yaw, quat, mt, bs.position, cs, bs.tx_power_dbm, self._mode, varpi,
                        self.get_parameter('heading_model').value or None, g_direct,
                        los_ru and los_rm, self._align)
        out = PhaseShifts(phase_shifts=beam.theta.tolist(), mode=beam.mode,
                          phi_bsru=beam.phi_bsru, phi_rumt=beam.phi_rumt, varpi=beam.varpi,
                          yaw=yaw,
                          wavelength=cs.wavelength, element_spacing=cs.element_spacing,
                          uav_position=msg.pose.position, mt_position=point(mt),
                          bs_position=point(bs.position), bs_id=bs.id)
        out.header = msg.header
        self._phase_pub.publish(out)
        snr_db = float(channel.db(max(beam.snr, 1e-30)))
        quality = LinkQuality(snr_db=snr_db, rate=float(channel.achievable_rate(beam.snr)),
                              snr_min_db=cs.snr_min_db, los_bsru=los_ru, los_rumt=los_rm,
                              los_bsmt=bool(link['los_bsmt'][0]), bs_id=bs.id,
                              phase_mode=beam.mode,
                              coherent_loss_db=loss_db(beam.efficiency),
                              snr_far_field_db=float(channel.db(max(beam.snr_far_field, 1e-30))),
                              far_field_loss_db=loss_db(beam.efficiency_far_field))
        quality.header = msg.header
        self._link_pub.publish(quality)
        self._count += 1
        if self._count % 30 == 1:  # about 1 Hz at the telemetry rate
            ok = los_ru and los_rm and snr_db >= cs.snr_min_db
            self._diag.report('ok' if ok else 'warn',
                              f'SNR {snr_db:.1f} dB via {bs.id}' + ('' if ok else ' (degraded)'),
                              los_bsru=los_ru, los_rumt=los_rm, rejected=self._errors,
                              phase_mode=beam.mode,
                              coherent_loss_db=f'{quality.coherent_loss_db:.2f}')


def main(args=None):
    """Entry point of the beamformer executable."""
    return run_managed(Beamformer, args)
