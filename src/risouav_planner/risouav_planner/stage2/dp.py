"""
The horizon DP of Stage 2 on plain arrays: reachability (1), the exact minimum of (19), headings.

The paper picks each slot's position independently (Table II rows 6-8); horizon_dp adds the
constraint that consecutive positions are reachable under V_max and U_max and stays exact over
the samples, because the constraint and the smoothness term couple only consecutive slots.
"""

import itertools
import math

import numpy as np

REACH_TOL = 1e-9


def reachable(p_prev, p_next, dt, v_max, u_max):
    """
    Tell where p_next is reachable from p_prev within dt under eq. (1).

    |Delta xy| <= V_max dt and |Delta z| <= U_max dt; p_prev (A, 3), p_next (B, 3) -> (A, B).
    """
    d = p_next[None, :, :] - p_prev[:, None, :]
    horiz = np.hypot(d[..., 0], d[..., 1])
    return ((horiz <= v_max * dt * (1 + REACH_TOL) + REACH_TOL)
            & (np.abs(d[..., 2]) <= u_max * dt * (1 + REACH_TOL) + REACH_TOL))


def required_time(p_prev, p_next, v_max, u_max):
    """Shortest time to fly p_prev -> p_next under V_max and U_max (broadcasting, (..., 3))."""
    d = np.asarray(p_next) - np.asarray(p_prev)
    return np.maximum(np.hypot(d[..., 0], d[..., 1]) / v_max, np.abs(d[..., 2]) / u_max)


def step_cost(p_prev, p_next, ref_step, smoothness):
    """Pairwise term smoothness |(p_next - p_prev) - ref_step|^2: (A, 3), (B, 3) -> (A, B)."""
    d = p_next[None, :, :] - p_prev[:, None, :] - np.asarray(ref_step, float)
    return smoothness * np.einsum('abk,abk->ab', d, d)


def pair_cost(p_prev, p_next, dt, v_max, u_max, ref_step, smoothness):
    """Reachability (inf where not) plus the smoothness term: (A, B) float."""
    ok = reachable(p_prev, p_next, dt, v_max, u_max)
    if smoothness > 0 and ref_step is not None:
        c = step_cost(p_prev, p_next, ref_step, smoothness)
    else:
        c = np.zeros(ok.shape)
    c[~ok] = np.inf
    return c


def horizon_dp(start, positions, costs, dts, v_max, u_max, ref_steps=None, smoothness=0.0):
    """
    Exact minimum of sum (19) over one position per slot, consecutive positions reachable.

    start (3,): the UAV's current position; positions[s] (n_s, 3) and costs[s] (n_s,): the kept
    samples of slot s and their (19) values; dts[s]: time from slot s-1 (or now) to slot s.
    best_s[j] = costs_s[j] + min over reachable i of best_{s-1}[i] is exact because
    reachability only links consecutive slots. When no reachable chain continues past slot s
    (or a slot has no samples) the chain is continued from the best prefix by the candidate
    that is quickest to reach, flagged as not reachable, and the DP restarts from there.
    With smoothness > 0 and ref_steps[s] (3,) (the reference step into slot s), the pairwise
    term step_cost is added to each reachable transition; still exact (it couples only
    consecutive slots).
    Returns (indices (H,) with -1 for an empty slot, reached (H,) bool).
    """
    h = len(positions)
    idx = np.full(h, -1, dtype=int)
    reached = np.zeros(h, dtype=bool)
    s0 = 0
    anchor = np.asarray(start, dtype=float).reshape(1, 3)
    while s0 < h:
        best = np.zeros(1)
        prev_pos = anchor
        back = []
        s = s0
        while s < h:
            pos = positions[s]
            if len(pos) == 0:
                break
            pair = pair_cost(prev_pos, pos, dts[s], v_max, u_max,
                             None if ref_steps is None else ref_steps[s], smoothness)
            tot = best[:, None] + pair
            arg = np.argmin(tot, axis=0)
            new = tot[arg, np.arange(len(pos))]
            if not np.isfinite(new).any():
                break
            back.append(arg)
            best = new + costs[s]
            prev_pos = pos
            s += 1
        # backtrack slots s0 .. s-1
        if s > s0:
            j = int(np.argmin(best))
            for t in range(s - 1, s0 - 1, -1):
                idx[t] = j
                reached[t] = True
                j = int(back[t - s0][j])
            anchor = positions[s - 1][idx[s - 1]].reshape(1, 3)
        if s >= h:
            break
        # slot s: empty, or nothing reachable: catch up by the quickest candidate
        if len(positions[s]):
            need = required_time(anchor[0], positions[s], v_max, u_max)
            idx[s] = int(np.argmin(need))
            anchor = positions[s][idx[s]].reshape(1, 3)
        s0 = s + 1
    return idx, reached


def brute_force_horizon(start, positions, costs, dts, v_max, u_max, ref_steps=None,
                        smoothness=0.0):
    """Every combination of one sample per slot; (min sum of (19) + step terms, indices)."""
    best, best_idx = math.inf, None
    for combo in itertools.product(*[range(len(p)) for p in positions]):
        prev = np.asarray(start, float)
        total = 0.0
        for s, j in enumerate(combo):
            p = positions[s][j]
            if not reachable(prev[None], p[None], dts[s], v_max, u_max)[0, 0]:
                break
            total += costs[s][j]
            if smoothness > 0 and ref_steps is not None:
                total += float(step_cost(prev[None], p[None], ref_steps[s], smoothness)[0, 0])
            prev = p
        else:
            if total < best:
                best, best_idx = total, np.array(combo)
    return best, best_idx


def independent_choice(costs):
    """Choose as the paper's Table II rows 6-8, slot by slot: the minimum of (19) in each."""
    return np.array([int(np.argmin(c)) if len(c) else -1 for c in costs], dtype=int)


def speed_violations(start, path, dts, v_max, u_max):
    """Which steps start -> path[0] -> path[1] ... exceed V_max or U_max ((H,) bool)."""
    pts = np.vstack([np.asarray(start, float).reshape(1, 3), path])
    need = required_time(pts[:-1], pts[1:], v_max, u_max)
    return need > np.asarray(dts) * (1 + REACH_TOL) + REACH_TOL


def headings(start, path, start_yaw):
    """Heading theta of each slot from consecutive positions (kept when hovering in place)."""
    pts = np.vstack([np.asarray(start, float).reshape(1, 3), path])
    d = np.diff(pts, axis=0)
    yaw = np.empty(len(path))
    last = float(start_yaw)
    for s in range(len(path)):
        if math.hypot(d[s, 0], d[s, 1]) > 1e-6:
            last = math.atan2(d[s, 1], d[s, 0])
        yaw[s] = last
    return yaw


def wrap(a):
    """Angle wrapped to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi
