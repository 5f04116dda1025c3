"""
Channel of the BS-RIS-ambulance link: gains (5)-(7), SNR (8), rate (9), coherent SNR (18).

Geometry. The RIS is a uniform linear array (ULA) of M elements with spacing d lying along the
UAV heading a = (cos theta, sin theta, 0). Element m (0-based) sits at p + m d a. A plane wave
from the BS travelling along u_in = (p - p_BS) / |p - p_BS| reaches element m after an extra
path m d (a . u_in); the wave leaving element m towards the MT along
u_out = (p_MT - p) / |p_MT - p| has a path shorter by m d (a . u_out). Hence, with the paper's
steering vectors (6)-(7) and g_RUMT^H Theta g_BSRU in (8):

    phi_BSRU = a . u_in     (cosine of the AoA w.r.t. the array axis)
    phi_RUMT = a . u_out    (cosine of the AoD w.r.t. the array axis)

and the phases (17) make all M reflected paths add coherently. This is ``model='geometric'``,
which depends on the heading. The paper instead writes phi as the ratio of the horizontal to
the full distance (Section II-D), which is heading-independent (as if each link were
aligned with the array's vertical plane); that is ``model='paper'``, kept for comparison.

Units: powers in dBm are converted to W; rho is given in dB and used as the linear gain
10^(rho/10) at the 1 m reference distance; distances in metres.
"""

import numpy as np

from risouav_planner.errors import RisouavError

TWO_PI = 2.0 * np.pi


def db(x):
    """Power ratio in dB: 10 log10(x)."""
    with np.errstate(divide='ignore'):
        return 10.0 * np.log10(np.asarray(x, float))


def from_db(x):
    """Linear power ratio of x dB."""
    return 10.0 ** (np.asarray(x, float) / 10.0)


def dbm_to_watt(p_dbm):
    """Power in W of p_dbm dBm."""
    return 10.0 ** ((np.asarray(p_dbm, float) - 30.0) / 10.0)


def _vec3(x, n, name):
    x = np.asarray(x, float)
    if x.ndim == 1:
        x = np.broadcast_to(x, (n, 3))
    if x.shape != (n, 3):
        raise RisouavError(f'{name} must have shape (3,) or ({n}, 3), got {x.shape}', 'channel')
    return x


def _points(uav, mt, bs):
    uav = np.asarray(uav, float)
    if uav.ndim == 1:
        uav = uav[None]
    n = len(uav)
    uav = _vec3(uav, n, 'uav')
    mt = np.asarray(mt, float)
    if mt.shape[-1] == 2:          # ambulance given on the street plane: z = 0
        mt = np.concatenate([mt, np.zeros(mt.shape[:-1] + (1,))], axis=-1)
    mt = _vec3(mt, n, 'mt')
    bs = _vec3(bs, n, 'bs')
    for name, v in (('uav', uav), ('mt', mt), ('bs', bs)):
        if not np.isfinite(v).all():
            raise RisouavError(f'{name} positions must be finite', 'channel')
    return uav, mt, bs


def link_distances(uav, mt, bs):
    """Distances |Delta^BSRU| and |Delta^RUMT| (N,), eq. (3), with p_m = p (paper)."""
    uav, mt, bs = _points(uav, mt, bs)
    return np.linalg.norm(uav - bs, axis=1), np.linalg.norm(mt - uav, axis=1)


def direction_cosines(uav, yaw, bs, mt, model='geometric'):
    """
    Compute the direction cosines (phi_BSRU, phi_RUMT) (N,) of the AoA and AoD, eqs. (6)-(7).

    model='geometric': cosines w.r.t. the ULA axis along the heading (see the module
    docstring). model='paper': the paper's heading-independent ratios of horizontal to full
    distance.
    """
    uav, mt, bs = _points(uav, mt, bs)
    d_in = uav - bs
    d_out = mt - uav
    n_in = np.linalg.norm(d_in, axis=1)
    n_out = np.linalg.norm(d_out, axis=1)
    if np.any(n_in == 0) or np.any(n_out == 0):
        raise RisouavError('the UAV coincides with the base station or the ambulance', 'channel')
    if model == 'geometric':
        yaw = np.broadcast_to(np.asarray(yaw, float), (len(uav),))
        ax, ay = np.cos(yaw), np.sin(yaw)
        phi_bsru = (ax * d_in[:, 0] + ay * d_in[:, 1]) / n_in
        phi_rumt = (ax * d_out[:, 0] + ay * d_out[:, 1]) / n_out
    elif model == 'paper':
        phi_bsru = np.hypot(d_in[:, 0], d_in[:, 1]) / n_in
        phi_rumt = np.hypot(d_out[:, 0], d_out[:, 1]) / n_out
    else:
        raise RisouavError(f"heading model must be 'geometric' or 'paper', got {model!r}",
                           'channel')
    return phi_bsru, phi_rumt


def steering_vector(num_elements, element_spacing, wavelength, phi):
    """ULA response [1, e^{-j 2 pi d phi / lambda}, ..., e^{-j 2 pi (M-1) d phi / lambda}]."""
    m = np.arange(num_elements, dtype=float)
    phi = np.asarray(phi, float)
    return np.exp(-1j * TWO_PI * element_spacing / wavelength * phi[..., None] * m)


def link_gains(uav, yaw, mt, bs, channel_settings, model=None):
    """
    Compute the channel vectors g_BSRU and g_RUMT (N, M), eqs. (6) and (7).

    Amplitudes sqrt(rho |Delta|^-gamma) times the ULA steering vectors.
    """
    cs = channel_settings
    phi_in, phi_out = direction_cosines(uav, yaw, bs, mt, model or cs.heading_model)
    d_in, d_out = link_distances(uav, mt, bs)
    rho = from_db(cs.rho_db)
    a_in = np.sqrt(rho * d_in ** -cs.gamma)
    a_out = np.sqrt(rho * d_out ** -cs.gamma)
    sv = steering_vector
    return (a_in[:, None] * sv(cs.num_elements, cs.element_spacing, cs.wavelength, phi_in),
            a_out[:, None] * sv(cs.num_elements, cs.element_spacing, cs.wavelength, phi_out))


def reflected_gain(uav, yaw, mt, bs, phase_shifts, channel_settings, model=None):
    """
    Compute the reflected channel g_RUMT^H Theta g_BSRU (N,) complex, the RIS term of eq. (8).

    phase_shifts (M,) or (N, M): vartheta_m of Theta = diag(e^{j vartheta_m}). Computed as
    a_BSRU a_RUMT sum_m e^{j(vartheta_m + 2 pi d m (phi_RUMT - phi_BSRU) / lambda)}, the same
    product as (6)-(8) with one complex exponential per element instead of three.
    """
    cs = channel_settings
    uav, mt, bs = _points(uav, mt, bs)
    phi_in, phi_out = direction_cosines(uav, yaw, bs, mt, model or cs.heading_model)
    d_in = np.linalg.norm(uav - bs, axis=1)
    d_out = np.linalg.norm(mt - uav, axis=1)
    amp = from_db(cs.rho_db) / np.sqrt((d_in * d_out) ** cs.gamma)
    m = np.arange(cs.num_elements, dtype=float)
    k = TWO_PI * cs.element_spacing / cs.wavelength
    arg = np.asarray(phase_shifts, float) + k * (phi_out - phi_in)[:, None] * m
    return amp * np.exp(1j * arg).sum(axis=-1)


def snr(uav, yaw, mt, bs, phase_shifts, tx_power_dbm, channel_settings, g_direct=0.0,
        model=None):
    """
    Compute the SNR of eq. (8) (linear, (N,)) for given phase shifts and direct-link gain.

    P_BS |g_BSMT + g_RUMT^H Theta g_BSRU|^2 / sigma^2; g_direct = 0 when the direct link is
    ignored (blocked), or a draw of rayleigh_direct_gain.
    """
    cs = channel_settings
    h = np.asarray(g_direct) + reflected_gain(uav, yaw, mt, bs, phase_shifts, cs, model)
    return dbm_to_watt(tx_power_dbm) * np.abs(h) ** 2 / dbm_to_watt(cs.noise_dbm)


def coherent_amplitude(uav, mt, bs, channel_settings):
    """|g_RUMT^H Theta g_BSRU| with the phases (17): M rho / sqrt((d1 d2)^gamma), eq. (18)."""
    cs = channel_settings
    d_in, d_out = link_distances(uav, mt, bs)
    return cs.num_elements * from_db(cs.rho_db) / np.sqrt((d_in * d_out) ** cs.gamma)


def snr_coherent(uav, mt, bs, tx_power_dbm, channel_settings):
    """
    Compute the SNR (linear, (N,)) of eq. (8) with the optimal phases (17), RIS path only.

    P_BS (M rho)^2 / ((d1 d2)^gamma sigma^2), the square of eq. (18)'s amplitude; independent
    of the heading, which is what Stage 1 and Stage 2 plan with.
    """
    amp = coherent_amplitude(uav, mt, bs, channel_settings)
    return dbm_to_watt(tx_power_dbm) * amp ** 2 / dbm_to_watt(channel_settings.noise_dbm)


def rayleigh_direct_gain(distance, rho, gamma, rng):
    """
    Draw the direct BS-MT gain of eq. (5): sqrt(rho d^-gamma) g~, g~ ~ CN(0, 1).

    rho is the linear reference gain (from_db(rho_db)); rng a numpy Generator (seeded per
    run), so the draw is reproducible.
    """
    d = np.asarray(distance, float)
    z = rng.standard_normal(d.shape + (2,))     # (re, im) pairs: a prefix of draws is stable
    g = (z[..., 0] + 1j * z[..., 1]) / np.sqrt(2.0)
    return np.sqrt(rho * d ** -gamma) * g


def achievable_rate(snr_linear):
    """Achievable rate of eq. (9) in bit/s/Hz: log2(1 + SNR)."""
    return np.log2(1.0 + np.asarray(snr_linear, float))
