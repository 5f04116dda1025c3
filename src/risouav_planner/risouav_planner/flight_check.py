"""
Independent verification of a trajectory (planned or flown) against the paper's constraints.

Given sampled UAV positions and the ambulance's positions at the same instants, it recomputes
from the map and the channel model alone, not from any planner flag: the LoS flags of eq. (4)
for every base station, the serving station (best coherent SNR (18) among those with LoS on
both links), the SNR (8) with the phase shifts (17), and the motion maxima against the limits of
(1) and (14). The mission report and the end-to-end tests use it.
"""

import numpy as np

from risouav_planner import channel


def link_samples(scenario, uav, mt):
    """
    Compute LoS and SNR along a trajectory: per sample the serving station and its link state.

    uav (N, 3) and mt (N, 2 or 3) in ENU metres (2-D: at the scenario's mt_height). Returns a
    dict of arrays: bs (index of the serving station, -1 when none has LoS on both links),
    los_bsru, los_rumt, los_bsmt (bool, of the serving station or of the best-SNR station when
    none serves), snr_db (coherent SNR of that station; blocked links still report the
    free-space figure).
    """
    uav = np.atleast_2d(np.asarray(uav, float))
    mt = np.atleast_2d(np.asarray(mt, float))
    if mt.shape[1] == 2:  # on the street: at the ambulance's antenna height, as planned
        mt = np.column_stack([mt, np.full(len(mt), scenario.mt_height)])
    world = scenario.world
    n, nbs = len(uav), len(scenario.base_stations)
    los_ru = np.zeros((n, nbs), bool)
    los_bm = np.zeros((n, nbs), bool)
    snr = np.zeros((n, nbs))
    los_rm = world.segments_clear(uav, mt)
    for j, bs in enumerate(scenario.base_stations):
        pos = np.broadcast_to(bs.position, uav.shape)
        los_ru[:, j] = world.segments_clear(pos, uav)
        los_bm[:, j] = world.segments_clear(pos, mt)
        snr[:, j] = channel.snr_coherent(uav, mt, bs.position, bs.tx_power_dbm,
                                         scenario.channel)
    ok = los_ru & los_rm[:, None]
    score = np.where(ok, snr, -np.inf)
    best_ok = np.argmax(score, axis=1)
    best_any = np.argmax(snr, axis=1)
    served = ok.any(axis=1)
    pick = np.where(served, best_ok, best_any)
    rows = np.arange(n)
    return {
        'bs': np.where(served, pick, -1),
        'los_bsru': los_ru[rows, pick],
        'los_rumt': los_rm,
        'los_bsmt': los_bm[rows, pick],
        'snr_db': channel.db(snr[rows, pick]),
    }


def motion_maxima(times, positions, velocities=None, yaws=None, window=0.5):
    """
    Maximum speeds and accelerations of a sampled trajectory, for the limits of (1) and (14).

    Velocities default to finite differences of the positions. Accelerations are differences
    over at least `window` seconds, so that sampling jitter does not read as a spike. As in
    (14), a_h is the rate of change of the horizontal speed v and a_v that of u; a_h_vector is
    the change of the horizontal velocity vector (it includes the centripetal part of turning,
    which (14) does not limit: the model (1) bounds turning by W_max instead). With yaws, w is
    the largest yaw rate and w_dot its rate of change. Returns a dict of floats.
    """
    t = np.asarray(times, float)
    p = np.asarray(positions, float)
    zero = {'v_h': 0.0, 'u': 0.0, 'a_h': 0.0, 'a_v': 0.0, 'a_h_vector': 0.0, 'w': 0.0,
            'w_dot': 0.0}
    if len(t) < 2:
        return zero
    if velocities is None:
        dt = np.diff(t)
        v = np.diff(p, axis=0) / dt[:, None]
        tv = t[:-1] + dt / 2
    else:
        v = np.asarray(velocities, float)
        tv = t
    speed = np.hypot(v[:, 0], v[:, 1])
    out = dict(zero, v_h=float(np.max(speed)), u=float(np.max(np.abs(v[:, 2]))))

    def rate(x, tx):
        j = np.searchsorted(tx, tx + window)
        i = np.flatnonzero(j < len(tx))
        if i.size == 0:
            return np.zeros((0,) + x.shape[1:])
        j = j[i]
        d = (tx[j] - tx[i]).reshape((-1,) + (1,) * (x.ndim - 1))
        return (x[j] - x[i]) / d

    a = rate(v, tv)
    if len(a):
        out['a_h'] = float(np.max(np.abs(rate(speed, tv))))
        out['a_v'] = float(np.max(np.abs(a[:, 2])))
        out['a_h_vector'] = float(np.max(np.hypot(a[:, 0], a[:, 1])))
    if yaws is not None and len(t) > 1:
        yaw = np.unwrap(np.asarray(yaws, float))
        w = rate(yaw, t)
        if len(w):
            out['w'] = float(np.max(np.abs(w)))
            wd = rate(w, t[:len(w)])
            out['w_dot'] = float(np.max(np.abs(wd))) if len(wd) else 0.0
    return out


def percentile_summary(values, qs=(50, 95)):
    """{'p50': ..., 'p95': ...} of finite values (NaN when there are none)."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    return {f'p{q}': (float(np.percentile(v, q)) if v.size else float('nan')) for q in qs}
