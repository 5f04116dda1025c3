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
- Flyability (ours): the tube's centre line has a velocity jump at every sphere S[k] (up to
  ~12 m/s on dense_urban), and independent random samples one slot apart make slot-to-slot
  accelerations of 100+ m/s^2, which a vehicle with the limits of (14) cannot track (it lags by
  metres and loses LoS near building edges). reference_line rounds the centre line's corners
  with acceleration-limited blends (REF_ACCEL_FRACTION of v_dot_max / u_dot_max), the shared
  sample offsets trace parallel copies of that smooth line, and with planner.smoothness > 0 the
  DP adds the exact pairwise term smoothness * |(p_s - p_{s-1}) - (ref_s - ref_{s-1})|^2 to
  (19), so that the chosen chain follows the smooth line with a slowly changing offset. The
  optimum stays exact over the samples (the term couples only consecutive slots).
"""

from dataclasses import dataclass
import math
import time
from typing import List

import numpy as np

REACH_TOL = 1e-9
SHARED_FRACTION = 0.5
EXTRA_BATCHES = 20
MIN_REACHABLE = 8
THIN_BATCHES = 2
ESCALATIONS = 20
ESCALATE_SLOTS = 8
ESCALATE_FACTOR = 4
REF_ACCEL_FRACTION = 0.7      # reference_line's corner blends use this share of (14)


# ---------------------------------------------------------------------------------------------
# plain-array core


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


def _pair_cost(p_prev, p_next, dt, v_max, u_max, ref_step, smoothness):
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
            pair = _pair_cost(prev_pos, pos, dts[s], v_max, u_max,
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


def sample_ball(rng, centre, radius, n):
    """Draw n positions uniform in the ball of radius r around centre (Table II row 2)."""
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    rad = radius * rng.random(n) ** (1.0 / 3.0)
    return np.asarray(centre, float) + d * rad[:, None]


# ---------------------------------------------------------------------------------------------
# the receding horizon on a scenario and a tube (Table II)


@dataclass
class SlotCandidates:
    """Kept samples of one slot sphere S[k, eps]: positions, (19) cost, serving BS, SNR."""

    positions: np.ndarray       # (n, 3)
    cost: np.ndarray            # (n,)
    bs_index: np.ndarray        # (n,)
    snr: np.ndarray             # (n,) linear
    drawn: int                  # samples drawn (B, plus the sphere centre)


@dataclass
class Horizon:
    """
    One receding-horizon solution: H slots from the UAV's current position and route time.

    Per slot s: grid index and (k, eps), schedule time t, position, heading (from consecutive
    positions), velocity and yaw-rate feed-forward (the step into the slot), ambulance
    position, serving BS, linear SNR, LoS flags of both links, eq. (19) cost, reached (the step
    into the slot respects V_max/U_max), valid (LoS and SNR >= SNR_min held). Also the paper's
    independent per-slot choice and its speed violations, and the handovers between slots.
    """

    slot_index: np.ndarray
    k: np.ndarray
    eps: np.ndarray
    t: np.ndarray
    positions: np.ndarray
    yaws: np.ndarray
    velocities: np.ndarray
    yaw_rates: np.ndarray
    mt_positions: np.ndarray
    bs_ids: List[str]
    snr: np.ndarray
    los_bs_ru: np.ndarray
    los_ru_mt: np.ndarray
    cost: np.ndarray
    reached: np.ndarray
    valid: np.ndarray
    handovers: List[dict]
    independent_positions: np.ndarray
    independent_cost: np.ndarray
    independent_violations: np.ndarray
    runtime_s: float = 0.0

    @property
    def done(self):
        """Tell whether the route has no slot left ahead of route_time."""
        return len(self.t) == 0

    @property
    def feasible(self):
        """Every slot reachable from the previous one and valid (LoS, SNR >= SNR_min)."""
        return bool(self.reached.all() and self.valid.all())


def slot_grid(tube, slots_per_segment):
    """
    Table II row 1: E slots per tube segment Phi[k] on the route's schedule.

    Returns k (G,), eps (G,), t (G,) and the slot spheres' centres (G, 3), on the straight line
    between the tube's sphere centres (slot eps = E of segment k is the sphere S[k, q_k]).
    """
    key = ('grid', slots_per_segment)
    if key not in tube.slot_cache:
        k, eps, t = slot_schedule(tube.times, slots_per_segment)
        f = eps / int(slots_per_segment)
        c = tube.centres[k - 1] + f[:, None] * (tube.centres[k] - tube.centres[k - 1])
        tube.slot_cache[key] = (k, eps, t, c)
    return tube.slot_cache[key]


def slot_schedule(times, slots_per_segment):
    """
    Segment k (G,), slot eps (G,) and schedule time t (G,) of E slots per segment.

    times: the route's schedule t[0..K]; slot eps of segment k ends at t[k-1] + eps/E T[k].
    """
    times = np.asarray(times, float)
    e = int(slots_per_segment)
    k = np.repeat(np.arange(1, len(times)), e)
    eps = np.tile(np.arange(1, e + 1), len(times) - 1)
    return k, eps, times[k - 1] + eps / e * (times[k] - times[k - 1])


def reference_line(tube, t, limits):
    """
    Round the corners of the tube's centre line: positions, velocities, accelerations.

    The centre line runs straight between the sphere centres on the route's schedule, so its
    velocity U[k] jumps at each S[k] (and to hover at the end). Each jump dU is replaced by a
    linear velocity ramp of duration |dU| / a centred on the corner (a = REF_ACCEL_FRACTION x
    v_dot_max horizontally, x u_dot_max vertically; capped at the shorter neighbouring segment,
    where the blend is then steeper): the classic parabolic blend, which leaves the line
    untouched outside the blends and cuts a corner by |dU|^2 / (8 a). Before the route's start
    the line is extended backwards at U[1] (the start is handled by the receding loop, which
    accelerates from hover). t: (N,) schedule times. Returns (r, r_dot, r_ddot), each (N, 3).
    """
    key = ('reference', limits.v_dot_max, limits.u_dot_max)
    if key not in tube.slot_cache:
        c = np.asarray(tube.centres, float)
        tk = np.asarray(tube.times, float)
        seg = np.diff(tk)
        u = np.diff(c, axis=0) / seg[:, None]                        # U[k], (K, 3)
        du = np.diff(np.vstack([u, np.zeros((1, 3))]), axis=0)      # jump at corners 1..K
        span = np.minimum(seg, np.concatenate([seg[1:], [np.inf]]))
        a_h = REF_ACCEL_FRACTION * limits.v_dot_max
        a_v = REF_ACCEL_FRACTION * limits.u_dot_max
        tau_h = np.minimum(np.hypot(du[:, 0], du[:, 1]) / a_h, span)
        tau_v = np.minimum(np.abs(du[:, 2]) / a_v, span)
        tube.slot_cache[key] = (c, tk, u, du, tau_h, tau_v)
    c, tk, u, du, tau_h, tau_v = tube.slot_cache[key]
    t = np.atleast_1d(np.asarray(t, float))
    k = np.clip(np.searchsorted(tk, t, side='right') - 1, 0, len(u) - 1)
    base = c[k] + u[k] * (t - tk[k])[:, None]
    vel = u[k].copy()
    after = t >= tk[-1]
    base[after] = c[-1]
    vel[after] = 0.0
    acc = np.zeros_like(base)
    for j in range(len(du)):
        for axes, tau in (((0, 1), tau_h[j]), ((2,), tau_v[j])):
            if tau <= 0:
                continue
            s = t - tk[j + 1]
            x = np.clip(s + tau / 2, 0.0, tau)
            inside = (s > -tau / 2) & (s < tau / 2)
            # position: integral of (ramp - step); velocity: ramp - step; acceleration: 1/tau
            g = np.where(inside, x * x / (2 * tau) - np.maximum(s, 0.0), 0.0)
            h = np.where(inside, x / tau - (s >= 0), 0.0)
            for ax in axes:
                base[:, ax] += du[j, ax] * g
                vel[:, ax] += du[j, ax] * h
                acc[:, ax] += np.where(inside, du[j, ax] / tau, 0.0)
    return base, vel, acc


def _route_key(route):
    return (np.asarray(route.route_points).tobytes(), np.asarray(route.segment_times).tobytes())


def slot_candidates(scenario, tube, route, g, rng, samples_per_slot):
    """
    Table II rows 2-7 for grid slot g: B samples in S[k, eps] plus its centre, kept by (11).

    Each sample is uniform in the slot's sphere, but a fraction SHARED_FRACTION of them uses
    offsets from the centre drawn once per tube and shared by all slots (common random
    numbers): each such offset traces a parallel copy of the tube's smoothed centre line
    (reference_line; those outside the slot's sphere are dropped), which Stage 1 made flyable,
    so that the reachability constraint has flyable chains to choose from (independent samples
    one slot apart are rarely within V_max dt of each other). Cached on
    the tube (per route and B), so that a receding horizon samples each slot once.
    """
    from risouav_planner.stage1 import check_poses
    key = ('slot', g, samples_per_slot, _route_key(route))
    hit = tube.slot_cache.get(key)
    if hit is not None:
        return hit
    _, _, t, c = slot_grid(tube, scenario.planner.slots_per_segment)
    okey = ('offsets', samples_per_slot)
    if okey not in tube.slot_cache:
        tube.slot_cache[okey] = sample_ball(rng, np.zeros(3), tube.radius,
                                            int(samples_per_slot * SHARED_FRACTION))
    shared = tube.slot_cache[okey]
    fresh = sample_ball(rng, c[g], tube.radius, samples_per_slot - len(shared))
    if scenario.planner.smoothness > 0:
        ref = reference_line(tube, t[g:g + 1], scenario.limits)[0][0]
        pts = np.vstack([c[g][None], ref[None], ref + shared, fresh])
        pts = pts[np.linalg.norm(pts - c[g], axis=1) <= tube.radius]
    else:
        pts = np.vstack([c[g][None], c[g] + shared, fresh])
    mt = _mt_at(scenario, route, t[g])
    chk = check_poses(scenario, pts, mt)
    ok = chk.valid
    out = SlotCandidates(pts[ok], chk.cost[ok], chk.bs_index[ok], chk.snr[ok], len(pts))
    extra = 0
    while len(out.positions) == 0 and extra < EXTRA_BATCHES:
        # as Stage 1 keeps drawing: a slot whose B samples all fail (11) draws B more
        pts = sample_ball(rng, c[g], tube.radius, samples_per_slot)
        chk = check_poses(scenario, pts, mt)
        ok = chk.valid
        out = SlotCandidates(pts[ok], chk.cost[ok], chk.bs_index[ok], chk.snr[ok],
                             out.drawn + len(pts))
        extra += 1
    tube.slot_cache[key] = out
    return out


def prepare_slots(scenario, tube, route, rng, samples_per_slot=None):
    """
    Sample every grid slot and the grid-to-grid reachability ahead of the flight.

    The route is known before take-off, so the online node can do this once when the tube
    arrives; solve_horizon then only runs the DP. While going forward it tracks which samples
    can be reached from the start (the UAV starts at one point, so early slots have few). A
    slot with fewer than MIN_REACHABLE reachable kept samples gets extra samples drawn inside
    its sphere within reach (V_max dt, U_max dt) of reachable samples of the previous slot, in
    rounds of B: THIN_BATCHES rounds, or up to EXTRA_BATCHES while none is reachable. This
    grows the set of flyable chains forward like the paper's RRT. When a slot is still not
    reachable (LoS is lost where the reachable samples are), the ESCALATE_SLOTS slots before it
    get ESCALATE_FACTOR x B more uniform samples and the forward pass resumes from there (at
    most ESCALATIONS times per route). Returns the time taken (s).
    """
    from risouav_planner.stage1 import check_poses
    t0 = time.perf_counter()
    # the samples come from rng: a tube prepared again starts afresh (not from the samples and
    # transition matrices cached by the last preparation), so that tube and seed fix the slots
    for key in [k for k in tube.slot_cache if k[0] in ('slot', 'pair', 'offsets')]:
        del tube.slot_cache[key]
    b = int(samples_per_slot or scenario.planner.samples_per_slot)
    lim = scenario.limits
    _, _, tt, cc = slot_grid(tube, scenario.planner.slots_per_segment)
    times = np.concatenate([[float(tube.times[0])], tt])     # times[i] of cands[i]
    cands = [SlotCandidates(tube.centres[0].reshape(1, 3), np.zeros(1), np.zeros(1, int),
                            np.zeros(1), 1)]                 # cands[g + 1] = slot g
    fwd = [np.ones(1, dtype=bool)]

    def add(i, q):
        """Check q (n, 3) for cands[i] and append the valid ones."""
        q = q[np.linalg.norm(q - cc[i - 1], axis=1) <= tube.radius]
        if not len(q):
            return
        chk = check_poses(scenario, q, _mt_at(scenario, route, times[i]))
        ok = chk.valid
        c = cands[i]
        cands[i] = SlotCandidates(np.vstack([c.positions, q[ok]]),
                                  np.concatenate([c.cost, chk.cost[ok]]),
                                  np.concatenate([c.bs_index, chk.bs_index[ok]]),
                                  np.concatenate([c.snr, chk.snr[ok]]), c.drawn + len(q))

    def forward(i):
        mat = reachable(cands[i - 1].positions, cands[i].positions, times[i] - times[i - 1],
                        lim.v_max, lim.u_max)
        return (fwd[i - 1][:, None] & mat).any(axis=0)

    def grow(i):
        """Draw within reach of the reachable samples of cands[i - 1] (RRT-like)."""
        dt = times[i] - times[i - 1]
        prev = cands[i - 1].positions[fwd[i - 1]]
        src = prev[rng.permutation(len(prev))[:8]]
        n = max(1, b // len(src))
        ang = rng.uniform(-np.pi, np.pi, (len(src), n))
        rad = 0.999 * lim.v_max * dt * np.sqrt(rng.random((len(src), n)))
        dz = 0.999 * lim.u_max * dt * rng.uniform(-1, 1, (len(src), n))
        add(i, (src[:, None, :] + np.stack([rad * np.cos(ang), rad * np.sin(ang), dz],
                                           axis=-1)).reshape(-1, 3))

    escalations = 0
    i = 1
    while i <= len(tt):
        if i == len(cands):
            cands.append(slot_candidates(scenario, tube, route, i - 1, rng, b))
            fwd.append(None)
        fwd[i] = forward(i)
        rounds = 0
        while fwd[i - 1].any() and ((not fwd[i].any() and rounds < EXTRA_BATCHES)
                                    or (fwd[i].sum() < MIN_REACHABLE
                                        and rounds < THIN_BATCHES)):
            grow(i)
            fwd[i] = forward(i)
            rounds += 1
        if not fwd[i].any() and escalations < ESCALATIONS:
            # dead end: LoS is lost where the reachable samples are. Sample the previous
            # ESCALATE_SLOTS slots more densely (uniform in their spheres) and go again.
            escalations += 1
            i0 = max(1, i - ESCALATE_SLOTS)
            for m in range(i0, i + 1):
                add(m, sample_ball(rng, cc[m - 1], tube.radius, ESCALATE_FACTOR * b))
            i = i0
            continue
        i += 1
    _drop_dead_ends(cands, times, lim)
    for g in range(len(tt)):
        tube.slot_cache[('slot', g, b, _route_key(route))] = cands[g + 1]
        if g > 0:
            _grid_pair(scenario, tube, route, g, b, cands[g].positions, cands[g + 1].positions)
    return time.perf_counter() - t0


def _drop_dead_ends(cands, times, lim):
    """
    Keep only the samples from which some chain of reachable samples goes on to the last slot.

    A receding horizon sees E slots ahead: a chain that is optimal within them can end in a
    sample from which no later slot is reachable (LoS lost where the reachable samples are),
    and the committed plan then breaks V_max a horizon later. A backward pass over the slots
    marks the samples with a way to the end; the others are dropped (a slot where none has one
    keeps all its samples, and the pass restarts from it). cands[0] (the start) is kept.
    """
    alive = np.ones(len(cands[-1].positions), dtype=bool)
    for i in range(len(cands) - 2, 0, -1):
        mat = reachable(cands[i].positions, cands[i + 1].positions, times[i + 1] - times[i],
                        lim.v_max, lim.u_max)
        ok = (mat & alive[None, :]).any(axis=1) if alive.any() else np.zeros(len(mat), bool)
        if ok.any() and not ok.all():
            c = cands[i]
            cands[i] = SlotCandidates(c.positions[ok], c.cost[ok], c.bs_index[ok], c.snr[ok],
                                      c.drawn)
            alive = np.ones(int(ok.sum()), dtype=bool)
        else:
            alive = np.ones(len(cands[i].positions), dtype=bool)


def _mt_at(scenario, route, t):
    xy = route.position_at(t)
    return np.array([xy[0], xy[1], scenario.mt_height])


def _ref_step(scenario, tube, t_prev, t_next):
    """Step of reference_line from schedule time t_prev to t_next (3,)."""
    r = reference_line(tube, np.array([t_prev, t_next]), scenario.limits)[0]
    return r[1] - r[0]


def _grid_pair(scenario, tube, route, g, samples_per_slot, a, b):
    """
    Return the (cached) transition costs between kept samples of grid slots g-1 -> g.

    inf where not reachable under V_max/U_max, else the smoothness term (0 without it);
    float32 so that the whole route's matrices stay small.
    """
    key = ('pair', g, samples_per_slot, _route_key(route))
    hit = tube.slot_cache.get(key)
    if hit is None:
        _, _, t, _ = slot_grid(tube, scenario.planner.slots_per_segment)
        hit = _pair_cost(a, b, t[g] - t[g - 1], scenario.limits.v_max, scenario.limits.u_max,
                         _ref_step(scenario, tube, t[g - 1], t[g]),
                         scenario.planner.smoothness).astype(np.float32)
        tube.slot_cache[key] = hit
    return hit


def _dp_cached(start, cands, dts, pair_mats, v_max, u_max, ref_steps=None, smoothness=0.0):
    """horizon_dp with the grid-to-grid transition matrices given (first step computed)."""
    h = len(cands)
    pos = [c.positions for c in cands]
    cost = [c.cost for c in cands]
    if any(len(p) == 0 for p in pos):
        return horizon_dp(start, pos, cost, dts, v_max, u_max, ref_steps, smoothness)
    best = np.zeros(1)
    back = []
    reached = np.ones(h, dtype=bool)
    for s in range(h):
        pair = (_pair_cost(np.asarray(start, float).reshape(1, 3), pos[0], dts[0], v_max,
                           u_max, None if ref_steps is None else ref_steps[0], smoothness)
                if s == 0 else pair_mats[s])
        tot = best[:, None] + pair
        arg = np.argmin(tot, axis=0)
        new = tot[arg, np.arange(len(pos[s]))]
        if not np.isfinite(new).any():
            if s > 0:
                return horizon_dp(start, pos, cost, dts, v_max, u_max, ref_steps, smoothness)
            # the UAV is out of reach of slot 0 (behind the plan): as horizon_dp does, catch
            # up by the quickest candidate and run the cached DP on from it
            j0 = int(np.argmin(required_time(np.asarray(start, float).reshape(3), pos[0],
                                             v_max, u_max)))
            new = np.full(len(pos[0]), np.inf)
            new[j0] = 0.0
            reached[0] = False
        back.append(arg)
        best = new + cost[s]
    idx = np.empty(h, dtype=int)
    j = int(np.argmin(best))
    for s in range(h - 1, -1, -1):
        idx[s] = j
        j = int(back[s][j])
    return idx, reached


def solve_horizon(scenario, tube, route, uav_position, route_time, rng, horizon_slots=None,
                  uav_yaw=None, samples_per_slot=None):
    """
    Receding-horizon Stage 2 (Table II) from the UAV's current position and the route time.

    route_time: the ambulance's progress on the route's schedule (s since R[0] on schedule);
    the horizon is the next horizon_slots (default E) grid slots at least half a slot ahead.
    Within it, the exact DP minimises the sum of (19) with consecutive positions reachable
    under V_max/U_max (a departure from the paper's independent choice, which is computed too),
    plus the smoothness term against reference_line when planner.smoothness > 0.
    A slot with no kept sample falls back to its sphere centre, flagged not valid.
    """
    t0 = time.perf_counter()
    e = scenario.planner.slots_per_segment
    b = int(samples_per_slot or scenario.planner.samples_per_slot)
    h = int(horizon_slots or e)
    kk, eps, tt, cc = slot_grid(tube, e)
    dur = np.diff(np.concatenate([[tube.times[0]], tt]))
    ahead = np.flatnonzero(tt - route_time >= 0.5 * dur)
    sel = ahead[:h]
    start = np.asarray(uav_position, float).reshape(3)
    lim = scenario.limits
    cands = [slot_candidates(scenario, tube, route, int(g), rng, b) for g in sel]
    dts = np.diff(np.concatenate([[route_time], tt[sel]]))
    mats = [None] + [_grid_pair(scenario, tube, route, int(g), b, cands[s].positions,
                                cands[s + 1].positions)
                     for s, g in enumerate(sel[1:])]
    ref = reference_line(tube, np.concatenate([[route_time], tt[sel]]), lim)[0]
    idx, reached = _dp_cached(start, cands, dts, mats, lim.v_max, lim.u_max,
                              np.diff(ref, axis=0), scenario.planner.smoothness)
    n = len(sel)
    pos = np.empty((n, 3))
    cost = np.full(n, np.inf)
    snr = np.zeros(n)
    bsi = np.full(n, -1)
    valid = idx >= 0
    for s in range(n):
        if idx[s] >= 0:
            c = cands[s]
            pos[s], cost[s], snr[s], bsi[s] = (c.positions[idx[s]], c.cost[idx[s]],
                                               c.snr[idx[s]], c.bs_index[idx[s]])
        else:
            pos[s] = cc[sel[s]]
    mt = np.array([_mt_at(scenario, route, t) for t in tt[sel]]).reshape(-1, 3)
    los_bs = valid.copy()
    los_mt = valid.copy()
    if (~valid).any():
        from risouav_planner.stage1 import check_poses
        bad = np.flatnonzero(~valid)
        chk = check_poses(scenario, pos[bad], mt[bad])
        los_bs[bad], los_mt[bad] = chk.los_bs_ru, chk.los_ru_mt
        bsi[bad], snr[bad], cost[bad] = chk.bs_index, chk.snr, chk.cost
    yaw0 = tube.yaws[0] if uav_yaw is None else uav_yaw
    yaws = headings(start, pos, yaw0)
    prev = np.vstack([start[None], pos[:-1]]) if n else np.zeros((0, 3))
    vel = (pos - prev) / dts[:, None] if n else np.zeros((0, 3))
    yaw_rates = wrap(np.diff(np.concatenate([[yaw0], yaws]))) / dts if n else np.zeros(0)
    ids = [scenario.base_stations[i].id if i >= 0 else '' for i in bsi]
    handovers = [{'slot_index': int(sel[s]), 't': float(tt[sel[s]]), 'from': ids[s - 1],
                  'to': ids[s]} for s in range(1, n) if ids[s] != ids[s - 1]]
    ind = independent_choice([c.cost for c in cands])
    ind_pos = np.array([cands[s].positions[j] if j >= 0 else cc[sel[s]]
                        for s, j in enumerate(ind)]).reshape(-1, 3)
    ind_cost = np.array([cands[s].cost[j] if j >= 0 else np.inf for s, j in enumerate(ind)])
    ind_viol = speed_violations(start, ind_pos, dts, lim.v_max, lim.u_max) if n else \
        np.zeros(0, bool)
    return Horizon(
        slot_index=sel, k=kk[sel], eps=eps[sel], t=tt[sel], positions=pos, yaws=yaws,
        velocities=vel, yaw_rates=yaw_rates, mt_positions=mt, bs_ids=ids, snr=snr,
        los_bs_ru=los_bs, los_ru_mt=los_mt, cost=cost, reached=reached, valid=valid,
        handovers=handovers, independent_positions=ind_pos, independent_cost=ind_cost,
        independent_violations=ind_viol, runtime_s=time.perf_counter() - t0)


@dataclass(kw_only=True)
class Trajectory(Horizon):
    """
    Stage 2 over the whole route: the first slot of each receding horizon, committed.

    The per-slot fields are Horizon's, one entry per committed slot (velocities: the step
    into each slot; independent_*: the paper's choice over all slots; runtime_s: all solves);
    plus the horizons solved, the whole-route DP optimum of (19) and the preparation time.
    """

    horizons: List[Horizon]
    runtime_per_slot_s: np.ndarray
    exact_cost: float
    prepare_s: float
    samples_per_slot: int

    @property
    def speed_violations_unconstrained(self):
        """Count the steps of the paper's independent choice that break V_max/U_max."""
        return int(np.sum(self.independent_violations))


def run_stage2(scenario, tube, rng, route=None, progress=None, horizon_slots=None,
               samples_per_slot=None):
    """
    Fly the receding horizon over the whole route on schedule: solve, commit slot 1, advance.

    Also the paper's independent choice over all slots (Table II rows 6-8 slot by slot) and how
    often it breaks V_max/U_max, and the exact whole-route DP optimum of (19) (the best any
    horizon could do with reachability), to show what the constraint costs.
    """
    route = route or tube.route
    say = progress or (lambda msg: None)
    e = scenario.planner.slots_per_segment
    b = int(samples_per_slot or scenario.planner.samples_per_slot)
    _, _, tt, cc = slot_grid(tube, e)
    say('stage 2: sampling the slots')
    prep = prepare_slots(scenario, tube, route, rng, b)
    pos = tube.centres[0].copy()
    yaw = float(tube.yaws[0])
    tau = float(tube.times[0])
    hs = []
    for g in range(len(tt)):
        hz = solve_horizon(scenario, tube, route, pos, tau, rng, horizon_slots, yaw, b)
        hs.append(hz)
        pos, yaw, tau = hz.positions[0].copy(), float(hz.yaws[0]), float(hz.t[0])
        if g % max(1, len(tt) // 10) == 0:
            say(f'stage 2: slot {g + 1}/{len(tt)} ({hz.runtime_s * 1e3:.1f} ms)')

    def first(attr):
        return np.array([getattr(h, attr)[0] for h in hs])

    ids = [h.bs_ids[0] for h in hs]
    handovers = [{'slot_index': int(hs[s].slot_index[0]), 't': float(hs[s].t[0]),
                  'from': ids[s - 1], 'to': ids[s]} for s in range(1, len(hs))
                 if ids[s] != ids[s - 1]]
    cands = [slot_candidates(scenario, tube, route, g, rng, b) for g in range(len(tt))]
    dts = np.diff(np.concatenate([[tube.times[0]], tt]))
    ind = independent_choice([c.cost for c in cands])
    ind_pos = np.array([cands[g].positions[j] if j >= 0 else cc[g] for g, j in enumerate(ind)])
    ind_cost = np.array([cands[g].cost[j] if j >= 0 else np.inf for g, j in enumerate(ind)])
    viol = speed_violations(tube.centres[0], ind_pos, dts, scenario.limits.v_max,
                            scenario.limits.u_max)
    idx, reached = horizon_dp(tube.centres[0], [c.positions for c in cands],
                              [c.cost for c in cands], dts, scenario.limits.v_max,
                              scenario.limits.u_max)
    exact = float(sum(cands[g].cost[j] for g, j in enumerate(idx) if j >= 0)) \
        if reached.all() else math.inf
    per_slot = ('slot_index', 'k', 'eps', 't', 'positions', 'yaws', 'velocities', 'yaw_rates',
                'mt_positions', 'snr', 'los_bs_ru', 'los_ru_mt', 'cost', 'reached', 'valid')
    runtimes = np.array([h.runtime_s for h in hs])
    return Trajectory(
        **{name: first(name) for name in per_slot}, bs_ids=ids, handovers=handovers,
        independent_positions=ind_pos, independent_cost=ind_cost,
        independent_violations=np.asarray(viol, bool), runtime_s=float(runtimes.sum()),
        horizons=hs, runtime_per_slot_s=runtimes, exact_cost=exact, prepare_s=prep,
        samples_per_slot=b)
