"""
Stage 2 of the paper (Table II): the receding-horizon trajectory through the tube path.

Each tube segment Phi[k] is split into E slots; each slot's sphere S[k, eps] (radius r, centre
on the straight line between the tube's sphere centres, at the slot's time on the route's
schedule) receives B random positions; those with LoS on both links (4), (11) and SNR >= SNR_min
are kept, and eq. (19) (|Delta_RUMT| |Delta_BSRU|, to be minimised) is evaluated for each.

Departures from the paper, and why:
- The paper picks each slot's position independently and assumes the speed limit holds inside
  the tube (Sec. III-B); it does not: two spheres of radius r one slot apart can hold positions
  2 r apart. We add the constraint that consecutive slot positions are reachable within the
  slot's duration under V_max (horizontal) and U_max (vertical) and solve the horizon exactly
  over the sampled positions with a DP over slots. The paper's independent choice is still
  computed and reported: how often it breaks the speed limit, and what the constraint costs in
  (19).
- With several base stations each position is served by the station giving it the best SNR with
  LoS on both links; (19) is then taken for that station, scaled by (P_max / P_n)^(1/gamma) so
  that stations of different power compare by SNR (with equal powers this is exactly (19)).
- The horizon is re-solved from the UAV's current position and the ambulance's current progress
  (route time on the schedule): a late or early ambulance shifts the slots instead of breaking
  the plan. The slot grid stays on the schedule, so sampled slots are cached and reused.
- Heading from consecutive positions, as in the paper (Sec. III-B, Stage 2).
"""

import math

import numpy as np

REACH_TOL = 1e-9


# ---------------------------------------------------------------------------------------------
# plain-array core


def reachable(p_prev, p_next, dt, v_max, u_max):
    """
    True where p_next is reachable from p_prev within dt under eq. (1).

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


def horizon_dp(start, positions, costs, dts, v_max, u_max):
    """
    Exact minimum of sum (19) over one position per slot, consecutive positions reachable.

    start (3,): the UAV's current position; positions[s] (n_s, 3) and costs[s] (n_s,): the kept
    samples of slot s and their (19) values; dts[s]: time from slot s-1 (or now) to slot s.
    best_s[j] = costs_s[j] + min over reachable i of best_{s-1}[i] is exact because
    reachability only links consecutive slots. When no reachable chain continues past slot s
    (or a slot has no samples) the chain is continued from the best prefix by the candidate
    that is quickest to reach, flagged as not reachable, and the DP restarts from there.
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
            ok = reachable(prev_pos, pos, dts[s], v_max, u_max)
            tot = np.where(ok, best[:, None], np.inf)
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


def brute_force_horizon(start, positions, costs, dts, v_max, u_max):
    """Every combination of one sample per slot; (min sum of (19), indices) among reachable."""
    import itertools
    best, best_idx = math.inf, None
    for combo in itertools.product(*[range(len(p)) for p in positions]):
        prev = np.asarray(start, float)
        total = 0.0
        for s, j in enumerate(combo):
            p = positions[s][j]
            if not reachable(prev[None], p[None], dts[s], v_max, u_max)[0, 0]:
                break
            total += costs[s][j]
            prev = p
        else:
            if total < best:
                best, best_idx = total, np.array(combo)
    return best, best_idx


def independent_choice(costs):
    """The paper's Table II rows 6-8 taken slot by slot: the minimum of (19) in each slot."""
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


def sample_ball(rng, centre, radius, n):
    """n positions uniform in the ball of radius r around centre (Table II row 2)."""
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    rad = radius * rng.random(n) ** (1.0 / 3.0)
    return np.asarray(centre, float) + d * rad[:, None]
