"""
RIS phase shifts of eq. (17) for a uniform linear array of M elements, and their exactness.

Eq. (17) is a far-field (plane-wave) rule: it assumes every element sees the BS and the MT in
the same directions. ``exact_phase_shifts`` instead uses the exact path length
|p_m - p_BS| + |p_MT - p_m| of every element m at its position on the array, which is the true
optimum (it puts every reflected path in phase whatever the amplitudes).
``far_field_error`` reports how far the phases of (17) are from that optimum and the coherent
gain they lose. At the paper's geometry (lambda = 1 cm, d = lambda / 2; UAV at 100 m, BS
300 m away, ambulance 60 m aside) the array centred under the UAV loses 0.001 dB at M = 64,
0.27 dB at M = 256 (1.28 m, Fraunhofer distance 2 L^2 / lambda = 328 m), 4.5 dB at M = 512
and 12.4 dB at M = 1024: beyond a few hundred elements (17) is far from optimal there
(see src/risouav_beamformer/test/test_beamforming.py and bench/bench_physics.py).
"""

import numpy as np
from risouav_planner.channel import direction_cosines

TWO_PI = 2.0 * np.pi


def phase_shifts(num_elements, element_spacing, wavelength, phi_bsru, phi_rumt, varpi=0.0):
    """
    Phase shifts vartheta_m, eq. (17), wrapped to [0, 2 pi).

    vartheta_m = 2 pi d (m - 1) / lambda * (phi_BSRU - phi_RUMT) + varpi, m = 1..M, which
    cancels the steering phases of (6) and (7) so that the M reflected paths add coherently.
    phi may be scalars or arrays (...,); the result is (..., M).
    """
    m = np.arange(num_elements, dtype=float)
    dphi = np.asarray(phi_bsru, float) - np.asarray(phi_rumt, float)
    theta = TWO_PI * element_spacing / wavelength * dphi[..., None] * m + varpi
    return np.mod(theta, TWO_PI)


def element_positions(uav, yaw, num_elements, element_spacing):
    """
    Compute the element positions (M, 3): element m at p + (m - (M - 1) / 2) d a.

    a = (cos yaw, sin yaw, 0): the ULA lies along the heading, centred under the UAV position
    p at which the direction cosines of (17) are evaluated (the paper's p_m = p for all m is
    the limit of a point-sized array). Element 1 (m = 0) stays the phase reference.
    """
    a = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    m = np.arange(num_elements, dtype=float) - 0.5 * (num_elements - 1)
    return np.asarray(uav, float)[None, :] + (m * element_spacing)[:, None] * a


def exact_path_lengths(uav, yaw, mt, bs, num_elements, element_spacing):
    """Exact path lengths (M,) BS -> element m -> MT, and the per-element distances."""
    p = element_positions(uav, yaw, num_elements, element_spacing)
    d_in = np.linalg.norm(p - np.asarray(bs, float), axis=1)
    d_out = np.linalg.norm(np.asarray(mt, float) - p, axis=1)
    return d_in + d_out, d_in, d_out


def exact_phase_shifts(uav, yaw, mt, bs, num_elements, element_spacing, wavelength):
    """
    Compute the exact optimal phase shifts (M,) in [0, 2 pi) from per-element path lengths.

    vartheta_m = 2 pi (L_m - L_1) / lambda cancels each path's propagation phase
    e^{-j 2 pi L_m / lambda} exactly (spherical wavefronts), so all terms add in phase.
    """
    L, _, _ = exact_path_lengths(uav, yaw, mt, bs, num_elements, element_spacing)
    return np.mod(TWO_PI * (L - L[0]) / wavelength, TWO_PI)


def exact_reflected_gain(uav, yaw, mt, bs, theta, num_elements, element_spacing, wavelength,
                         rho, gamma):
    """
    Compute the near-field-exact reflected channel sum_m a_m e^{j(theta_m - 2 pi L_m / lambda)}.

    Amplitudes a_m = rho / sqrt((d_in,m d_out,m)^gamma) per element (eqs. (6)-(7) per element,
    rho linear), phases from the exact path lengths L_m. Returns the complex gain.
    """
    L, d_in, d_out = exact_path_lengths(uav, yaw, mt, bs, num_elements, element_spacing)
    amp = rho / np.sqrt((d_in * d_out) ** gamma)
    return np.sum(amp * np.exp(1j * (np.asarray(theta, float) - TWO_PI * (L - L[0])
                                     / wavelength)))


def far_field_error(uav, yaw, mt, bs, num_elements, element_spacing, wavelength,
                    model='geometric'):
    """
    Measure how far the far-field phases of eq. (17) are from the exact per-element optimum.

    Returns a dict: max_phase_error and rms_phase_error (rad, after removing the best common
    phase), efficiency = |sum e^{j err_m}| / M (1 = coherent) and loss_db = -20 log10 of it,
    for the direction cosines of ``model`` ('geometric' or 'paper') at the UAV position.
    """
    phi_in, phi_out = direction_cosines(np.asarray(uav, float)[None], np.array([yaw]),
                                        np.asarray(bs, float), np.asarray(mt, float)[None],
                                        model)
    ff = phase_shifts(num_elements, element_spacing, wavelength, phi_in[0], phi_out[0])
    ex = exact_phase_shifts(uav, yaw, mt, bs, num_elements, element_spacing, wavelength)
    z = np.exp(1j * (ff - ex))
    common = np.angle(np.sum(z))
    err = np.angle(z * np.exp(-1j * common))
    eff = float(np.abs(np.sum(z)) / num_elements)
    return {'max_phase_error': float(np.max(np.abs(err))),
            'rms_phase_error': float(np.sqrt(np.mean(err ** 2))),
            'efficiency': eff, 'loss_db': float(-20.0 * np.log10(max(eff, 1e-300)))}
