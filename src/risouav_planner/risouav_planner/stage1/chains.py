"""
Exact minimum-energy chain and exact chain count for Stage 1 (Table I rows 6-12).

The paper enumerates the prospective chains Xi_1..Xi_aleph through the random candidates
Q[k, q_k] and keeps the one of minimum energy (15). Because the speed limits (1) couple one step,
and the acceleration limits (14) and the energy (15) couple only two consecutive steps, a dynamic
programme over (previous candidate, current candidate) pairs gives the same exact minimum in
O(K Q^3) instead of O(Q^K), and the same recursion counts the valid chains (the paper's aleph)
exactly. Counts are carried modulo several primes (so that numpy can do the sums with BLAS) and
recombined with the Chinese remainder theorem into an exact Python int: they exceed 2^64.

Everything here works on plain arrays. The physics (inputs (13), limits (1) and (14), energy
(15)) comes in through an EnergyModel: its reference functions (the energy module's, with the
contract signatures) are used by the brute-force enumerators, and a vectorised kernel that
evaluates the same formulas on (previous step, current step) tensors is used by the DP. The
tests check that both agree on random instances.
"""

from dataclasses import dataclass, field
import math
import time
from typing import Callable, List, Optional

import numpy as np

from risouav_planner.errors import RisouavError

TWO_PI = 2.0 * np.pi
CHUNK_ELEMENTS = 1 << 15      # (i-block, H, J) tensor size of the DP kernel
EDGE_LOS_MARGIN = 0.0         # LoS margin (m) at the interior instants of a Stage 1 edge


@dataclass
class ChainProblem:
    """
    The layered graph of Stage 1.

    Layer 0 is the UAV's start pose (one fixed node); layer k = 1..K holds the Q_k accepted
    candidates Q[k, q] of route point R[k] (positions (Q_k, 3), yaws (Q_k,)). segment_times[k-1]
    is T[k]. edge_ok[k-1] (Q_{k-1}, Q_k) marks pairs whose straight flight is collision-free
    (None: all pairs are); the speed limits (1) are applied on top of it by the solver.
    """

    start_position: np.ndarray
    start_yaw: float
    positions: List[np.ndarray]
    yaws: List[np.ndarray]
    segment_times: np.ndarray
    edge_ok: Optional[List[np.ndarray]] = None

    @property
    def num_steps(self):
        """K, the number of route segments."""
        return len(self.positions)

    def layer(self, k):
        """Positions (Q,3) and yaws (Q,) of layer k (0 = the start pose)."""
        if k == 0:
            return (np.asarray(self.start_position, float).reshape(1, 3),
                    np.asarray([self.start_yaw], float))
        return np.asarray(self.positions[k - 1], float), np.asarray(self.yaws[k - 1], float)


@dataclass
class EnergyModel:
    """
    Inputs (13), limits (1)/(14) and energy (15) of Stage 1.

    segment_inputs(p_prev, yaw_prev, p_next, yaw_next, T) -> U (..., 4); speed_ok(U) -> bool;
    accel_ok(U_prev, U_next, T) -> bool; step_energy(U_prev, U_next, T) -> float: the reference
    functions (broadcasting, contract signatures with limits/settings bound). The scalar fields
    parametrise the vectorised DP kernel, which evaluates the same formulas:
    step energy = alpha_1 (|v_x| + |v_y| + |u| + |omega|) + alpha_2 sum |Delta U| / T (the
    paper's v_x + v_y without absolute values when literal_sum), acceleration
    |Delta (v_x, v_y)| / T <= v_dot_max (the paper's |Delta |(v_x, v_y)|| when accel_literal),
    |Delta u| / T <= u_dot_max, |Delta omega| / T <= w_dot_max. from_hover: the first step
    starts from U = 0 (hover), for both (14) and (15).
    """

    segment_inputs: Callable
    speed_ok: Callable
    accel_ok: Callable
    step_energy: Callable
    alpha_1: float
    alpha_2: float
    literal_sum: bool
    v_dot_max: float
    u_dot_max: float
    w_dot_max: float
    from_hover: bool = True
    accel_literal: bool = False


@dataclass
class ChainSolution:
    """Result of the DP: minimum energy (15), chosen candidate per layer 1..K, exact count."""

    feasible: bool
    energy: float
    chain: Optional[np.ndarray]
    valid_chains: int
    inputs: Optional[np.ndarray]
    dead_step: Optional[int] = None
    dead_reason: str = ''
    reachable: List[np.ndarray] = field(default_factory=list)
    edge_counts: List[int] = field(default_factory=list)


# ---------------------------------------------------------------------------------------------
# exact counting modulo primes


def _is_prime(n):
    """Deterministic Miller-Rabin for n < 3.3e24."""
    if n < 2:
        return False
    small = (2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37)
    for p in small:
        if n % p == 0:
            return n == p
    d, s = n - 1, 0
    while d % 2 == 0:
        d //= 2
        s += 1
    for a in small:
        x = pow(a, d, n)
        if x in (1, n - 1):
            continue
        for _ in range(s - 1):
            x = x * x % n
            if x == n - 1:
                break
        else:
            return False
    return True


def _primes_below(limit, count):
    """Return the `count` largest primes below limit."""
    out = []
    n = limit - 1
    while len(out) < count:
        if _is_prime(n):
            out.append(n)
        n -= 1
    return out


def _modulus_set(layer_sizes):
    """
    Primes whose product exceeds the number of all chains prod Q_k.

    A sum of at most max(Q) residues below p must stay below 2^52 so that float64 matrix
    products are exact.
    """
    qmax = max(max(layer_sizes), 2)
    limit = 2 ** 52 // qmax
    bits = sum(math.log2(max(q, 1)) for q in layer_sizes) + 1.0
    count = int(bits // math.log2(limit / 2)) + 1
    return np.array(_primes_below(limit, count), dtype=float)


def _crt(residues, moduli):
    """Chinese remainder theorem: the unique x < prod(moduli) with x = r_i mod m_i."""
    x, m = 0, 1
    for r, p in zip(residues, moduli):
        r, p = int(r), int(p)
        t = ((r - x) * pow(m, -1, p)) % p
        x += m * t
        m *= p
    return x


# ---------------------------------------------------------------------------------------------
# the DP


def step_inputs(problem, model):
    """U[k, q_{k-1}^k] of eq. (13) for every pair of consecutive layers: list of (Qa, Qb, 4)."""
    out = []
    for k in range(1, problem.num_steps + 1):
        pa, ya = problem.layer(k - 1)
        pb, yb = problem.layer(k)
        out.append(np.asarray(model.segment_inputs(
            pa[:, None, :], ya[:, None], pb[None, :, :], yb[None, :],
            float(problem.segment_times[k - 1])), dtype=float))
    return out


def edge_masks(problem, model, inputs):
    """Pairs that are collision-free and within the speed limits (1): list of (Qa, Qb) bool."""
    masks = []
    for k, u in enumerate(inputs):
        ok = np.asarray(model.speed_ok(u), dtype=bool)
        if problem.edge_ok is not None:
            ok = ok & np.asarray(problem.edge_ok[k], dtype=bool)
        masks.append(ok)
    return masks


def _first_step(model, u1, t1):
    """Energy and acceleration check of the first step, from hover (U = 0) when from_hover."""
    zero = np.zeros_like(u1)
    if model.from_hover:
        e = np.asarray(model.step_energy(zero, u1, t1), dtype=float)
        ok = np.asarray(model.accel_ok(zero, u1, t1), dtype=bool)
    else:
        e = _input_term(model, u1)
        ok = np.ones(u1.shape[:-1], dtype=bool)
    return e, ok


def _input_term(model, u):
    """alpha_1 (v_x + v_y + |u| + |omega|) of eq. (15), |v_x| + |v_y| unless literal_sum."""
    if model.literal_sum:
        h = u[..., 0] + u[..., 1]
    else:
        h = np.abs(u[..., 0]) + np.abs(u[..., 1])
    return model.alpha_1 * (h + np.abs(u[..., 2]) + np.abs(u[..., 3]))


def _transition(model, ua, ub, t, best):
    """
    Evaluate best[h, i] + the alpha_2 terms of (15) and the limits (14) for all (i, h, j).

    ua = U[k-1] (H, I, 4), ub = U[k] (I, J, 4), best (H, I); returns the (I, H, J) totals, inf
    where (14) fails, and the (I, H, J) float 0/1 mask of (14) for the count. Middle index
    first so that the count's matrix product over h needs no transpose; computed in place so
    that Q = 100 needs a handful of 8 MB tensors.
    """
    h, i = ua.shape[:2]
    j = ub.shape[1]
    ut = np.ascontiguousarray(ua.transpose(1, 0, 2))        # (I, H, 4)
    acc = np.empty((i, h, j))
    tmp = np.empty((i, h, j))
    sq = np.empty((i, h, j))
    work = sq if model.accel_literal else np.empty((i, h, j))
    bad = np.empty((i, h, j), dtype=bool)
    cmp = np.empty((i, h, j), dtype=bool)
    np.subtract(ub[:, None, :, 0], ut[:, :, None, 0], out=acc)
    np.subtract(ub[:, None, :, 1], ut[:, :, None, 1], out=tmp)
    if model.accel_literal:
        va = np.hypot(ut[..., 0], ut[..., 1])
        vb = np.hypot(ub[..., 0], ub[..., 1])
        np.subtract(vb[:, None, :], va[:, :, None], out=sq)
        np.abs(sq, out=sq)
        np.greater(sq, model.v_dot_max * t, out=bad)
    else:
        # |Delta (v_x, v_y)| <= v_dot_max T, compared squared (hypot is slow on tensors)
        np.multiply(acc, acc, out=sq)
        sq += np.square(tmp, out=work)
        np.greater(sq, (model.v_dot_max * t) ** 2, out=bad)
    np.abs(acc, out=acc)
    np.abs(tmp, out=tmp)
    acc += tmp
    for c, lim in ((2, model.u_dot_max), (3, model.w_dot_max)):
        np.subtract(ub[:, None, :, c], ut[:, :, None, c], out=tmp)
        np.abs(tmp, out=tmp)
        acc += tmp
        np.greater(tmp, lim * t, out=cmp)
        bad |= cmp
    acc *= model.alpha_2 / t
    acc += best.T[:, :, None]
    np.copyto(acc, np.inf, where=bad)
    np.logical_not(bad, out=bad)
    return acc, bad


def solve_chains(problem, model, count=True):
    """
    Minimum of eq. (15) over all valid chains and their exact number aleph (Table I rows 8-12).

    State: the pair (candidate at k-1, candidate at k), i.e. the step k with its input U[k].
    best[k][i, j] = alpha_1-term(U[k][i,j]) + min_h (best[k-1][h, i] + alpha_2-term(h, i, j))
    over the h for which (14) holds between U[k-1][h,i] and U[k][i,j]; count[k][i, j] is the sum
    of count[k-1][h, i] over the same h. This is exact, not a heuristic: (14) and (15) involve
    only two consecutive steps, so the best chain through a pair extends the best chain ending
    in it. The paper enumerates instead; see brute_force_chains for that.
    """
    times = np.asarray(problem.segment_times, dtype=float)
    k_steps = problem.num_steps
    inputs = step_inputs(problem, model)
    edges = edge_masks(problem, model, inputs)
    sizes = [1] + [len(p) for p in problem.positions]
    moduli = _modulus_set(sizes) if count else None
    sol = ChainSolution(False, math.inf, None, 0, None,
                        edge_counts=[int(e.sum()) for e in edges])

    e1, ok1 = _first_step(model, inputs[0], times[0])
    ok = edges[0] & ok1
    best = np.where(ok, e1, np.inf)
    cnt = ok[:, :, None] * np.ones(len(moduli)) if count else None
    back = []
    sol.reachable.append(ok)
    if not ok.any():
        sol.dead_step = 1
        sol.dead_reason = 'edges' if not edges[0].any() else 'accel'
        return sol
    for k in range(2, k_steps + 1):
        ua, ub = inputs[k - 2], inputs[k - 1]
        new = np.empty(ub.shape[:2])
        arg = np.empty(ub.shape[:2], dtype=np.int32)
        cnt_new = np.empty(ub.shape[:2] + (len(moduli),)) if count else None
        cp_all = np.ascontiguousarray(cnt.transpose(1, 2, 0)) if count else None  # (I, P, H)
        # blocks of middle candidates i keep the (block, H, J) tensors in cache
        block = max(1, CHUNK_ELEMENTS // max(1, ua.shape[0] * ub.shape[1]))
        for i0 in range(0, ub.shape[0], block):
            sl = slice(i0, i0 + block)
            tot, ok_t = _transition(model, ua[:, sl], ub[sl], times[k - 1], best[:, sl])
            a = np.argmin(tot, axis=1)                                   # (i, J)
            arg[sl] = a
            new[sl] = np.take_along_axis(tot, a[:, None, :], axis=1)[:, 0, :]
            if count:
                # cnt_new[i, j, p] = sum_h cnt[h, i, p] ok_t[i, h, j], exact in float64 (see
                # _modulus_set); unreachable (h, i) carry a zero count
                prod = np.matmul(cp_all[sl], ok_t.view(np.uint8).astype(float))  # (i, P, J)
                cnt_new[sl] = np.fmod(prod.transpose(0, 2, 1), moduli)
        new[~edges[k - 1]] = np.inf
        reach = np.isfinite(new)
        new += _input_term(model, ub)
        new[~reach] = np.inf
        if count:
            cnt_new *= edges[k - 1][:, :, None]
            cnt = cnt_new
        back.append(arg.astype(np.int32))
        best = new
        sol.reachable.append(reach)
        if not reach.any():
            sol.dead_step = k
            sol.dead_reason = 'edges' if not edges[k - 1].any() else 'accel'
            return sol
    flat = int(np.argmin(best))
    i_last, j_last = np.unravel_index(flat, best.shape)
    chain = np.empty(k_steps + 1, dtype=int)       # chain[k] = candidate index at layer k
    chain[k_steps], chain[k_steps - 1] = j_last, i_last
    for k in range(k_steps, 1, -1):
        chain[k - 2] = back[k - 2][chain[k - 1], chain[k]]
    sol.feasible = True
    sol.energy = float(best[i_last, j_last])
    sol.chain = chain[1:]
    sol.inputs = np.stack([inputs[k][chain[k], chain[k + 1]] for k in range(k_steps)])
    if count:
        res = np.fmod(cnt.astype(np.int64).reshape(-1, len(moduli)).sum(axis=0),
                      moduli.astype(np.int64))
        sol.valid_chains = _crt(res.tolist(), moduli.astype(np.int64).tolist())
    return sol


def chain_energy(problem, model, chain):
    """Eq. (15) of one chain (indices into layers 1..K), with the reference functions."""
    inputs = step_inputs(problem, model)
    times = np.asarray(problem.segment_times, dtype=float)
    prev = np.zeros(4)
    total = 0.0
    last = 0
    for k, q in enumerate(chain):
        u = inputs[k][last, q]
        if k == 0 and not model.from_hover:
            total += float(_input_term(model, u))
        else:
            total += float(model.step_energy(prev, u, times[k]))
        prev, last = u, q
    return total


# ---------------------------------------------------------------------------------------------
# brute force: the paper's enumeration


def _chains_block(problem, model, inputs, edges, idx):
    """Check and price the chains idx (n, K) with the reference functions."""
    times = np.asarray(problem.segment_times, dtype=float)
    n, k_steps = idx.shape
    prev_idx = np.zeros(n, dtype=int)
    prev_u = np.zeros((n, 4))
    ok = np.ones(n, dtype=bool)
    energy = np.zeros(n)
    for k in range(k_steps):
        u = inputs[k][prev_idx, idx[:, k]]
        ok &= edges[k][prev_idx, idx[:, k]]
        if k == 0 and not model.from_hover:
            energy += _input_term(model, u)
        else:
            ok &= np.asarray(model.accel_ok(prev_u, u, times[k]), dtype=bool)
            energy += np.asarray(model.step_energy(prev_u, u, times[k]), dtype=float)
        prev_idx, prev_u = idx[:, k], u
    return ok, energy


def brute_force_chains(problem, model, block=1 << 16):
    """
    Enumerate as the paper does (Table I rows 8-12): all prod Q_k chains, each checked.

    No pruning and no recursion: each chain's steps are checked against (1), (14) and the
    collision mask and its energy (15) is summed with the reference functions. Returns
    (min energy or inf, chain indices or None, number of valid chains).
    """
    inputs = step_inputs(problem, model)
    edges = edge_masks(problem, model, inputs)
    sizes = [len(p) for p in problem.positions]
    total = int(np.prod(sizes, dtype=object))
    best, best_chain, count = math.inf, None, 0
    for start in range(0, total, block):
        flat = np.arange(start, min(total, start + block))
        idx = np.stack(np.unravel_index(flat, sizes), axis=1)
        ok, energy = _chains_block(problem, model, inputs, edges, idx)
        count += int(ok.sum())
        if ok.any():
            e = np.where(ok, energy, np.inf)
            m = int(np.argmin(e))
            if e[m] < best:
                best, best_chain = float(e[m]), idx[m].copy()
    return best, best_chain, count


def valid_chain_energies(problem, model, limit=200000):
    """
    Energies (15) of every valid chain, by pruned breadth-first enumeration (the RRT view).

    Branches are cut as soon as a step violates (1), (14) or the collision mask, as in the
    paper's tree. Returns (energies (aleph,), chains (aleph, K)) or None when more than `limit`
    partial chains would be alive at some layer.
    """
    inputs = step_inputs(problem, model)
    edges = edge_masks(problem, model, inputs)
    times = np.asarray(problem.segment_times, dtype=float)
    e1, ok1 = _first_step(model, inputs[0], times[0])
    ok1 = ok1[0] & edges[0][0]
    chains = np.flatnonzero(ok1)[:, None]
    energy = e1[0][ok1]
    last_u = inputs[0][0][ok1]
    for k in range(1, problem.num_steps):
        qn = inputs[k].shape[1]
        n = len(chains)
        if n * qn > limit * 4:
            return None
        prev = np.repeat(chains[:, -1], qn)
        nxt = np.tile(np.arange(qn), n)
        up = np.repeat(last_u, qn, axis=0)
        un = inputs[k][prev, nxt]
        ok = edges[k][prev, nxt] & np.asarray(model.accel_ok(up, un, times[k]), dtype=bool)
        en = np.repeat(energy, qn) + np.asarray(model.step_energy(up, un, times[k]), float)
        chains = np.concatenate([np.repeat(chains, qn, axis=0), nxt[:, None]], axis=1)[ok]
        energy, last_u = en[ok], un[ok]
        if len(chains) > limit:
            return None
    return energy, chains


# ---------------------------------------------------------------------------------------------
# the tube planner on a scenario (Table I)

REASONS = ('accepted', 'outside_map', 'altitude', 'inside_building', 'no_los_ru_mt',
           'no_los_bs_ru', 'snr_below_min', 'overlap')


def energy_model(scenario):
    """Bind the energy module's (13)-(15) to a scenario's limits and weights (EnergyModel)."""
    from risouav_planner import energy
    lim, es = scenario.limits, scenario.energy
    return EnergyModel(
        segment_inputs=energy.segment_inputs,
        speed_ok=lambda u: energy.speed_ok(u, lim),
        accel_ok=lambda ua, ub, t: energy.accel_ok(ua, ub, t, lim),
        step_energy=lambda ua, ub, t: energy.step_energy(ua, ub, t, es),
        alpha_1=es.alpha_1, alpha_2=es.alpha_2, literal_sum=es.literal_sum,
        v_dot_max=lim.v_dot_max, u_dot_max=lim.u_dot_max, w_dot_max=lim.w_dot_max)


@dataclass
class PoseCheck:
    """Eq. (11) for N poses: reason code per pose, serving BS, SNR, LoS flags, eq. (19) cost."""

    reason: np.ndarray          # (N,) int index into REASONS; 0 = all checks passed
    bs_index: np.ndarray        # (N,) serving station (-1 when none has LoS on both links)
    snr: np.ndarray             # (N,) linear SNR with the serving station (0 when none)
    los_bs_ru: np.ndarray       # (N,) bool, for the serving (or best) station
    los_ru_mt: np.ndarray       # (N,) bool
    cost: np.ndarray            # (N,) eq. (19) |Delta_RUMT| |Delta_BSRU| (power-equivalent)

    @property
    def valid(self):
        """Poses that pass every check of (11) (before the sphere overlap test)."""
        return self.reason == 0


def check_poses(scenario, positions, mt, margin=None):
    """
    Check LoS (4)/(11), SNR >= SNR_min and clearance of N UAV positions for MT positions mt.

    Each pose is served by the base station with the best SNR among those with LoS on both the
    BS-RIS and the RIS-MT link (multi-BS extension: the paper has one station). Checks run
    cheapest first and each pose records the first one it fails. mt: (3,) or (N, 3).

    Departure from the paper: with scenario.planner.los_margin = d > 0 a link only counts as
    LoS when it also holds from the six points p +- d along each axis (the serving station
    must see all seven). The paper checks the exact point; a vehicle that tracks it with an
    error of a few metres then loses LoS near building edges (measured in closed loop with the
    simulated vehicle: bench/closed_loop.py). margin overrides the scenario's los_margin.
    """
    from risouav_planner import channel
    p = np.asarray(positions, float).reshape(-1, 3)
    n = len(p)
    mt = np.broadcast_to(np.asarray(mt, float), (n, 3))
    world, lim, ch = scenario.world, scenario.limits, scenario.channel
    reason = np.zeros(n, dtype=int)
    todo = np.ones(n, dtype=bool)

    def fail(mask, code):
        hit = todo & ~mask
        reason[hit] = code
        todo[hit] = False

    fail(np.asarray(world.contains_xy(p), bool), 1)
    fail((p[:, 2] >= lim.z_min) & (p[:, 2] <= lim.z_max), 2)
    idx = np.flatnonzero(todo)
    ok = np.ones(n, dtype=bool)
    ok[idx] = ~np.asarray(world.inside(p[idx]), bool)
    fail(ok, 3)
    if margin is None:
        margin = float(getattr(scenario.planner, 'los_margin', 0.0))
    offsets = [np.zeros(3)]
    if margin > 0:
        offsets += list(np.vstack([np.eye(3), -np.eye(3)]) * margin)

    def clear(a_of, b_of, sel):
        """Check LoS of the segments a_of(q) -> b_of(q) for every offset pose q of p[sel]."""
        ok = np.ones(sel.size, dtype=bool)
        for off in offsets:
            live = np.flatnonzero(ok)
            if not live.size:
                break
            q = p[sel[live]] + off
            ok[live] = world.segments_clear(a_of(q, sel[live]), b_of(q, sel[live]))
        return ok

    los_mt = np.zeros(n, dtype=bool)
    idx = np.flatnonzero(todo)
    los_mt[idx] = clear(lambda q, i: q, lambda q, i: mt[i], idx)
    fail(los_mt, 4)
    nb = len(scenario.base_stations)
    snr_all = np.zeros((nb, n))
    los_all = np.zeros((nb, n), dtype=bool)
    idx = np.flatnonzero(todo)
    pmax = max(b.tx_power_dbm for b in scenario.base_stations)
    for b, bs in enumerate(scenario.base_stations):
        if idx.size:
            los_all[b, idx] = clear(lambda q, i: np.broadcast_to(bs.position, q.shape),
                                    lambda q, i: q, idx)
            sub = idx[los_all[b, idx]]
            if sub.size:
                snr_all[b, sub] = channel.snr_coherent(p[sub], mt[sub], bs.position,
                                                       bs.tx_power_dbm, ch)
    any_los = los_all.any(axis=0)
    fail(any_los, 5)
    masked = np.where(los_all, snr_all, -np.inf)
    bs_index = np.where(any_los, np.argmax(masked, axis=0), -1)
    snr = np.where(any_los, masked.max(axis=0), 0.0)
    fail(snr >= 10.0 ** (ch.snr_min_db / 10.0), 6)
    idx = np.flatnonzero(todo)
    ok = np.ones(n, dtype=bool)
    if idx.size:
        ok[idx] = world.points_clear(p[idx], lim.clearance)
    fail(ok, 3)
    cost = np.full(n, np.inf)
    for b, bs in enumerate(scenario.base_stations):
        sel = bs_index == b
        d1 = np.linalg.norm(p[sel] - mt[sel], axis=1)
        d2 = np.linalg.norm(p[sel] - bs.position, axis=1)
        cost[sel] = d1 * d2 * 10.0 ** ((pmax - bs.tx_power_dbm) / (10.0 * scenario.channel.gamma))
    los_bs = los_all[np.maximum(bs_index, 0), np.arange(n)] & (bs_index >= 0)
    return PoseCheck(reason, bs_index, snr, los_bs, los_mt, cost)


@dataclass
class CandidateSet:
    """All draws at one route point R[k]: pose, why each rejected one was rejected, BS, SNR."""

    k: int
    positions: np.ndarray       # (D, 3) every drawn position
    yaws: np.ndarray            # (D,)
    reasons: List[str]          # (D,) 'accepted' or the first failed check
    bs_ids: List[str]           # (D,) serving station ('' when none)
    snr: np.ndarray             # (D,) linear
    accepted: np.ndarray        # indices into the draws, in acceptance order (the Q[k, q])

    def counts(self):
        """Count the draws per reason."""
        out = {}
        for r in self.reasons:
            out[r] = out.get(r, 0) + 1
        return out


@dataclass
class TubePlan:
    """
    The tube path Phi of Table I row 13, with what Stage 2 and the nodes need.

    Layer 0 is the UAV's start pose; layers 1..K are the chosen spheres S[k, q_k]. centres
    (K+1, 3), yaws (K+1,), bs_ids (K+1,), snr (K+1,) linear, inputs U[k] (K, 4), times (K+1,)
    on the route's schedule, energy (15) in the paper's units, energy_joules from the propulsion
    model, valid_chains (aleph, exact), candidates per route point, runtime_s.
    """

    scenario_name: str
    seed: Optional[int]
    route: object
    times: np.ndarray
    centres: np.ndarray
    radius: float
    yaws: np.ndarray
    bs_ids: List[str]
    snr: np.ndarray
    inputs: np.ndarray
    energy: float
    energy_joules: float
    valid_chains: int
    chain: np.ndarray
    candidates: List[CandidateSet]
    runtime_s: float
    attempts: List[dict]
    problem: ChainProblem = None
    model: EnergyModel = None
    slot_cache: dict = field(default_factory=dict)

    @property
    def num_segments(self):
        """K."""
        return len(self.centres) - 1


def _sample_point(scenario, rng, k, mt, q_target, radius, max_draws, accepted_spheres,
                  overlap):
    """Table I rows 3-5 at route point R[k]: draw until Q_k are accepted or max_draws spent."""
    pl, lim = scenario.planner, scenario.limits
    centre = scenario.route.route_points[k]
    pos_all, yaw_all, reasons, bs_ids, snr_all, accepted = [], [], [], [], [], []
    mine = []
    draws = 0
    batch = max(4 * q_target, 32)
    while len(accepted) < q_target and draws < max_draws:
        n = min(batch, max_draws - draws)
        ang = rng.uniform(-np.pi, np.pi, n)
        rad = pl.max_offset * np.sqrt(rng.random(n))
        z = rng.uniform(lim.z_min, lim.z_max, n)
        yaw = rng.uniform(-np.pi, np.pi, n)
        p = np.column_stack([centre[0] + rad * np.cos(ang), centre[1] + rad * np.sin(ang), z])
        chk = check_poses(scenario, p, mt)
        if pl.los_margin > 0:  # few poses pass (11) with the margin: check more per call
            batch = min(2 * batch, 512)
        for i in range(n):
            code = int(chk.reason[i])
            if code == 0 and overlap != 'none':
                others = mine if overlap == 'point' else accepted_spheres + mine
                if others and np.min(np.linalg.norm(np.array(others) - p[i], axis=1)) \
                        < 2 * radius:
                    code = REASONS.index('overlap')
            pos_all.append(p[i])
            yaw_all.append(yaw[i])
            reasons.append(REASONS[code])
            b = int(chk.bs_index[i])
            bs_ids.append(scenario.base_stations[b].id if b >= 0 else '')
            snr_all.append(float(chk.snr[i]))
            draws += 1
            if code == 0:
                accepted.append(len(pos_all) - 1)
                mine.append(p[i])
                if len(accepted) == q_target:
                    break
    return CandidateSet(k, np.array(pos_all).reshape(-1, 3), np.array(yaw_all), reasons,
                        bs_ids, np.array(snr_all), np.array(accepted, dtype=int))


def _collision_masks(scenario, problem, model, route=None, los_points=0):
    """
    Table I 'valid direct path': swept-sphere (clearance) test of pairs within speed (1).

    Departure from the paper (los_points > 0): a pair is also only valid when, at each of
    los_points evenly spaced interior instants of its straight flight (the Stage 2 slot
    instants, E - 1 of them), the pose on the chord or one of the six at +- r/2 along the axes
    around it passes check_poses against the ambulance at the same instant on the route's
    schedule. The paper checks LoS at the route points only, so that its tube can run
    between them through places without LoS, where Stage 2 then finds no valid slot position
    and a flown vehicle loses the link. Returns (masks, los_masks): the combined validity and,
    for the diagnosis, the pairs that were clear of buildings but lost LoS on the way.
    """
    inputs = step_inputs(problem, model)
    masks, los_masks = [], []
    times = np.concatenate([[0.0], np.cumsum(problem.segment_times)])
    if route is not None:
        times = np.asarray(route.times, float)
    for k, u in enumerate(inputs):
        pa, _ = problem.layer(k)
        pb, _ = problem.layer(k + 1)
        ok = np.asarray(model.speed_ok(u), bool)
        lost = np.zeros_like(ok)
        ia, ib = np.nonzero(ok)
        if ia.size:
            ok[ia, ib] = scenario.world.sweeps_clear(pa[ia], pb[ib], scenario.limits.clearance)
        ia, ib = np.nonzero(ok)
        if ia.size and los_points > 0 and route is not None:
            f = np.arange(1, los_points + 1) / (los_points + 1)
            pts = pa[ia][:, None, :] + f[None, :, None] * (pb[ib] - pa[ia])[:, None, :]
            mt = scenario.mt_position(times[k] + f * (times[k + 1] - times[k]))
            mt = np.broadcast_to(mt[None], pts.shape).reshape(-1, 3)
            pts = pts.reshape(-1, 3)
            # some pose of each slot's sphere around the chord must pass: the chord point or
            # one of the six at +- r/2 along the axes (Stage 2 samples the whole sphere)
            seen = np.zeros(len(pts), dtype=bool)
            spread = 0.5 * scenario.planner.sphere_radius
            for off in [np.zeros(3)] + list(np.vstack([np.eye(3), -np.eye(3)]) * spread):
                todo = np.flatnonzero(~seen)
                if not todo.size:
                    break
                seen[todo] = check_poses(scenario, pts[todo] + off, mt[todo],
                                         margin=EDGE_LOS_MARGIN).valid
            good = seen.reshape(len(ia), los_points).all(axis=1)
            ok[ia, ib] = good
            lost[ia[~good], ib[~good]] = True
        masks.append(ok)
        los_masks.append(lost)
    return masks, los_masks


def _explain(scenario, problem, model, sol, cands, lost=None):
    """Say which segment, and which limit, leaves no valid chain."""
    k = sol.dead_step
    route = scenario.route
    times = np.asarray(problem.segment_times)
    inputs = step_inputs(problem, model)
    u = inputs[k - 1]
    ra, rb = route.route_points[k - 1], route.route_points[k]
    where = (f'segment {k} (R[{k - 1}] = ({ra[0]:.0f}, {ra[1]:.0f}) -> R[{k}] = '
             f'({rb[0]:.0f}, {rb[1]:.0f}), T[{k}] = {times[k - 1]:g} s)')
    lim = scenario.limits
    if k >= 2:
        reach_i = sol.reachable[k - 2].any(axis=0)
    else:
        reach_i = np.ones(1, dtype=bool)
    u_r = u[reach_i]
    speed = np.asarray(model.speed_ok(u_r), bool)
    coll = np.asarray(problem.edge_ok[k - 1], bool)[reach_i] if problem.edge_ok else None
    n_pairs = u_r.shape[0] * u_r.shape[1]
    if not speed.any():
        vh = np.hypot(u_r[..., 0], u_r[..., 1])
        vz = np.abs(u_r[..., 2])
        wz = np.abs(u_r[..., 3])
        ratio = np.maximum(np.maximum(vh / lim.v_max, vz / lim.u_max), wz / lim.w_max)
        m = np.unravel_index(np.argmin(ratio), ratio.shape)
        return (f'{where}: none of the {n_pairs} candidate pairs from the reachable '
                f'candidates is within the speed limits (1): the closest needs '
                f'{vh[m]:.1f} m/s horizontally (V_max = {lim.v_max:g}), {vz[m]:.1f} m/s '
                f'vertically (U_max = {lim.u_max:g}) and {wz[m]:.2f} rad/s of yaw rate '
                f'(W_max = {lim.w_max:.2f})')
    if lost is not None and coll is not None and not (coll & speed).any() and \
            np.asarray(lost[k - 1], bool)[reach_i].any():
        return (f'{where}: the {int(speed.sum())} candidate pairs within the speed limits all '
                f'collide with a building or lose LoS/SNR (11) between the route points '
                f'(los_margin {scenario.planner.los_margin:g} m)')
    if coll is not None and not (coll & speed).any():
        return (f'{where}: the {int(speed.sum())} candidate pairs within the speed limits all '
                f'collide with a building (clearance {lim.clearance:g} m)')
    if k == 1:
        return (f'{where}: no first step from hover at the start pose respects the '
                f'acceleration limits (14) (v_dot_max = {lim.v_dot_max:g} m/s^2, u_dot_max = '
                f'{lim.u_dot_max:g} m/s^2, w_dot_max = {lim.w_dot_max:g} rad/s^2)')
    return (f'{where}: the flyable pairs exist but none continues a valid chain from segment '
            f'{k - 1} within the acceleration limits (14) at R[{k - 1}] (v_dot_max = '
            f'{lim.v_dot_max:g} m/s^2, u_dot_max = {lim.u_dot_max:g} m/s^2, w_dot_max = '
            f'{lim.w_dot_max:g} rad/s^2)')


def plan_tube(scenario, route=None, rng=None, start=None, progress=None, retries=0,
              overlap='all', grow=2.0, shrink=None, edge_los_points=None):
    """
    Stage 1, Table I: the energy-efficient, LoS-secured tube path.

    route: the ambulance's MapRoute (default scenario.route); rng: the run's numpy Generator
    (default seeded with scenario.planner.seed); start: (position (3,), yaw) of the UAV
    (default the scenario's start pose), the fixed layer 0; progress: callable(str) for status
    lines. Rows 3-5: draw poses around each R[k] until Q_k pass (11) and their spheres of
    radius r do not overlap an accepted sphere (overlap='all' as in the paper, 'point' only
    within the same route point, 'none'). Rows 6-12: the exact DP (solve_chains) instead of the
    paper's enumeration, same optimum. On failure, with retries=N, retry up to N times with
    grow x the samples and draws and shrink x the radius (default 0.75; 1, the radius kept,
    when planner.los_margin > 0: the margin already thins Stage 2's slot samples, and a smaller
    sphere leaves too few of them to chain within V_max); then raise RisouavError naming the
    route point or segment and the constraint that leaves no valid chain. edge_los_points:
    LoS instants checked inside each edge (see _collision_masks; default E - 1 when the
    scenario sets planner.los_margin > 0, the LoS-robust planner, else 0 as in the paper). The
    DP stays exact: these checks only remove edges, as the collision test does.
    """
    from dataclasses import replace
    from risouav_planner import energy
    t0 = time.perf_counter()
    if route is not None:
        scenario = replace(scenario, route=route)
    route = scenario.route
    if rng is None:
        rng = np.random.default_rng(scenario.planner.seed)
    if start is None:
        start = (scenario.uav_start, scenario.uav_start_yaw)
    start_pos = np.asarray(start[0], float).reshape(3)
    start_yaw = float(start[1])
    say = progress or (lambda msg: None)
    if shrink is None:
        shrink = 1.0 if scenario.planner.los_margin > 0 else 0.75
    if edge_los_points is None:
        edge_los_points = (scenario.planner.slots_per_segment - 1
                           if scenario.planner.los_margin > 0 else 0)
    model = energy_model(scenario)
    k_steps = len(route.segment_times)
    q, draws, radius = (scenario.planner.samples_per_point, scenario.planner.max_draws,
                        scenario.planner.sphere_radius)
    attempts = []
    message = ''
    for attempt in range(retries + 1):
        attempts.append({'samples_per_point': q, 'max_draws': draws, 'sphere_radius': radius})
        cands, spheres = [], []
        message = ''
        for k in range(1, k_steps + 1):
            mt = scenario.mt_position(route.times[k])
            cs = _sample_point(scenario, rng, k, mt, q, radius, draws, spheres, overlap)
            cands.append(cs)
            spheres.extend(cs.positions[cs.accepted].tolist())
            say(f'stage 1: R[{k}] {len(cs.accepted)}/{q} candidates '
                f'({len(cs.reasons)} draws)')
            if len(cs.accepted) == 0:
                counts = ', '.join(f'{r} {c}' for r, c in sorted(cs.counts().items()))
                rp = route.route_points[k]
                message = (f'route point R[{k}] = ({rp[0]:.0f}, {rp[1]:.0f}): no candidate '
                           f'passed the LoS/SNR/clearance checks of (11) and the sphere '
                           f'overlap test in {len(cs.reasons)} draws ({counts})')
                break
        if not message:
            problem = ChainProblem(
                start_pos, start_yaw, [c.positions[c.accepted] for c in cands],
                [c.yaws[c.accepted] for c in cands], np.asarray(route.segment_times, float))
            problem.edge_ok, lost = _collision_masks(scenario, problem, model, route,
                                                     edge_los_points)
            say('stage 1: dynamic programme over candidate pairs')
            sol = solve_chains(problem, model)
            if sol.feasible:
                break
            message = _explain(scenario, problem, model, sol, cands, lost)
        if attempt < retries:
            say(f'stage 1: no valid chain ({message}); retrying')
            q, draws, radius = int(math.ceil(q * grow)), int(math.ceil(draws * grow)), \
                radius * shrink
    else:
        if retries:
            message += (f' (after {retries + 1} attempts, last with Q_k = {q}, '
                        f'r = {radius:g} m)')
        raise RisouavError(message + '; more samples (planner.samples_per_point, '
                           'planner.max_draws) or a smaller planner.sphere_radius may help',
                           f'stage 1 on {scenario.name}')
    chosen = [cands[k].accepted[sol.chain[k]] for k in range(k_steps)]
    centres = np.vstack([start_pos[None]] + [cands[k].positions[chosen[k]][None]
                                             for k in range(k_steps)])
    yaws = np.array([start_yaw] + [cands[k].yaws[chosen[k]] for k in range(k_steps)])
    chk0 = check_poses(scenario, start_pos[None], scenario.mt_position(0.0))
    b0 = int(chk0.bs_index[0])
    bs_ids = [scenario.base_stations[b0].id if b0 >= 0 else ''] + [
        cands[k].bs_ids[chosen[k]] for k in range(k_steps)]
    snr = np.array([float(chk0.snr[0])] + [cands[k].snr[chosen[k]] for k in range(k_steps)])
    joules = float(energy.propulsion_energy(centres, route.times))
    return TubePlan(
        scenario_name=scenario.name, seed=scenario.planner.seed, route=route,
        times=np.asarray(route.times, float), centres=centres, radius=radius, yaws=yaws,
        bs_ids=bs_ids, snr=snr, inputs=sol.inputs, energy=sol.energy, energy_joules=joules,
        valid_chains=sol.valid_chains, chain=sol.chain, candidates=cands,
        runtime_s=time.perf_counter() - t0, attempts=attempts, problem=problem, model=model)
