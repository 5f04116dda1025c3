"""
UAV inputs, limits and energy: eqs. (1), (2), (13)-(15), plus a physical propulsion model.

The paper's energy indicator (2)/(15) adds v_x + v_y without absolute values, which would
reward flying towards -x and -y (a negative "energy"). We use |v_x| + |v_y| by default and keep
the literal form as ``EnergySettings.literal_sum = True`` for comparison.

The indicator of (15) is dimensionless bookkeeping (speeds plus accelerations); to report a plan
in joules we also provide the rotary-wing propulsion power of Zeng, Xu and Zhang, "Energy
Minimization for Wireless Communication with Rotary-Wing UAV", IEEE TWC 2019, eq. (12), with
their parameters, plus a climb term W u for climbing.
"""

import numpy as np

from risouav_planner.errors import RisouavError

# Zeng et al. 2019, Table I: blade profile power P0, induced power in hover Pi, rotor tip speed,
# mean rotor induced velocity in hover, fuselage drag ratio, rotor solidity, rotor disc area,
# air density, and aircraft weight W (N), used for the climb term.
ZENG_P0 = 79.86
ZENG_PI = 88.63
ZENG_U_TIP = 120.0
ZENG_V0 = 4.03
ZENG_D0 = 0.6
ZENG_S = 0.05
ZENG_A = 0.503
AIR_DENSITY = 1.225
ZENG_WEIGHT = 20.0


def wrap_angle(a):
    """Wrap angles to [-pi, pi)."""
    return np.mod(np.asarray(a, float) + np.pi, 2.0 * np.pi) - np.pi


def segment_inputs(p_prev, yaw_prev, p_next, yaw_next, T):
    """
    Compute the inputs U[k] = [v_x, v_y, u, omega] (..., 4) of a step, eq. (13).

    U = (Q[k] - Q[k-1]) / T[k]; omega uses the wrapped heading change (the shorter turn),
    which the paper's plain difference of yaw samples leaves implicit.
    """
    p_prev = np.asarray(p_prev, float)
    p_next = np.asarray(p_next, float)
    T = np.asarray(T, float)
    if np.any(~np.isfinite(T) | (T <= 0)):
        raise RisouavError('segment times T must be positive and finite', 'segment_inputs')
    v = (p_next - p_prev) / T[..., None]
    w = wrap_angle(np.asarray(yaw_next, float) - np.asarray(yaw_prev, float)) / T
    return np.concatenate([v, w[..., None]], axis=-1)


def speed_ok(U, limits):
    """Speed limits of eq. (1): sqrt(v_x^2 + v_y^2) <= V_max, |u| <= U_max, |omega| <= W_max."""
    U = np.asarray(U, float)
    return ((np.hypot(U[..., 0], U[..., 1]) <= limits.v_max)
            & (np.abs(U[..., 2]) <= limits.u_max) & (np.abs(U[..., 3]) <= limits.w_max))


def accel_ok(U_prev, U_next, T_next, limits, literal=False):
    """
    Acceleration limits of eq. (14) between consecutive steps.

    The paper bounds |v[k] - v[k-1]| / T[k] with v the horizontal speed magnitude, which lets a
    U-turn at constant speed pass; by default we bound the horizontal velocity *vector* change
    |(v_x, v_y)[k] - (v_x, v_y)[k-1]| / T[k] (stricter, physically the acceleration).
    ``literal=True`` uses the paper's speed-magnitude form.
    """
    U_prev = np.asarray(U_prev, float)
    U_next = np.asarray(U_next, float)
    T = np.asarray(T_next, float)
    if literal:
        dv = np.abs(np.hypot(U_next[..., 0], U_next[..., 1])
                    - np.hypot(U_prev[..., 0], U_prev[..., 1]))
    else:
        dv = np.hypot(U_next[..., 0] - U_prev[..., 0], U_next[..., 1] - U_prev[..., 1])
    du = np.abs(U_next[..., 2] - U_prev[..., 2])
    dw = np.abs(U_next[..., 3] - U_prev[..., 3])
    return ((dv <= limits.v_dot_max * T) & (du <= limits.u_dot_max * T)
            & (dw <= limits.w_dot_max * T))


def step_energy(U_prev, U_next, T_next, settings):
    """
    One term k of the energy indicator, eq. (15).

    alpha_1 (|v_x| + |v_y| + |u| + |omega|) + alpha_2 (|dv_x| + |dv_y| + |du| + |domega|) / T[k],
    with U_prev = 0 for the first step from the start pose (starting from hover). With
    settings.literal_sum the first bracket uses the paper's v_x + v_y (no absolute values).
    As in the paper's (15), the speed term is not multiplied by T[k].
    """
    U_prev = np.asarray(U_prev, float)
    U_next = np.asarray(U_next, float)
    T = np.asarray(T_next, float)
    if settings.literal_sum:
        horiz = U_next[..., 0] + U_next[..., 1]
    else:
        horiz = np.abs(U_next[..., 0]) + np.abs(U_next[..., 1])
    speed = horiz + np.abs(U_next[..., 2]) + np.abs(U_next[..., 3])
    accel = np.abs(U_next - U_prev).sum(axis=-1) / T
    return settings.alpha_1 * speed + settings.alpha_2 * accel


def propulsion_power(v_h, u=0.0, weight=ZENG_WEIGHT):
    """
    Rotary-wing propulsion power in W (Zeng et al. 2019, eq. (12)) plus a climb term.

    P(V) = P0 (1 + 3 V^2 / U_tip^2) + Pi (sqrt(1 + V^4 / (4 v0^4)) - V^2 / (2 v0^2))^(1/2)
           + d0 rho s A V^3 / 2, with V the horizontal speed; climbing at u > 0 adds W u
    (the rate of potential energy, W = 20 N as Zeng's example weight). Descent adds nothing:
    no energy is recovered (conservative).
    """
    V = np.asarray(v_h, float)
    u = np.asarray(u, float)
    blade = ZENG_P0 * (1.0 + 3.0 * V ** 2 / ZENG_U_TIP ** 2)
    induced = ZENG_PI * np.sqrt(np.sqrt(1.0 + V ** 4 / (4.0 * ZENG_V0 ** 4))
                                - V ** 2 / (2.0 * ZENG_V0 ** 2))
    parasite = 0.5 * ZENG_D0 * AIR_DENSITY * ZENG_S * ZENG_A * V ** 3
    return blade + induced + parasite + weight * np.maximum(u, 0.0)


def propulsion_energy(positions, times, weight=ZENG_WEIGHT):
    """
    Propulsion energy in J of a trajectory through positions (N,3) at times (N,).

    Constant velocity between consecutive samples: sum_i P(|dxy_i| / dt_i, dz_i / dt_i) dt_i.
    """
    p = np.asarray(positions, float)
    t = np.asarray(times, float)
    if p.ndim != 2 or p.shape[1] != 3 or t.shape != (len(p),):
        raise RisouavError(f'expected positions (N, 3) and times (N,), got {p.shape} and '
                           f'{t.shape}', 'propulsion_energy')
    dt = np.diff(t)
    if np.any(~np.isfinite(dt) | (dt <= 0)) or not np.isfinite(p).all():
        raise RisouavError('times must increase strictly and positions be finite',
                           'propulsion_energy')
    d = np.diff(p, axis=0)
    v_h = np.hypot(d[:, 0], d[:, 1]) / dt
    u = d[:, 2] / dt
    return float(np.sum(propulsion_power(v_h, u, weight) * dt))
