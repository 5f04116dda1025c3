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
contract signatures) are used by the brute-force enumerators (stage1/enumeration.py), and a
vectorised kernel that evaluates the same formulas on (previous step, current step) tensors is
used by the DP. The tests check that both agree on random instances.
"""

from dataclasses import dataclass, field
import math
from typing import Callable, List, Optional

import numpy as np

from risouav_planner.stage1.counting import crt, modulus_set

CHUNK_ELEMENTS = 1 << 15      # (i-block, H, J) tensor size of the DP kernel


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


def first_step(model, u1, t1):
    """Energy and acceleration check of the first step, from hover (U = 0) when from_hover."""
    zero = np.zeros_like(u1)
    if model.from_hover:
        e = np.asarray(model.step_energy(zero, u1, t1), dtype=float)
        ok = np.asarray(model.accel_ok(zero, u1, t1), dtype=bool)
    else:
        e = input_term(model, u1)
        ok = np.ones(u1.shape[:-1], dtype=bool)
    return e, ok


def input_term(model, u):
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
    in it. The paper enumerates instead; see enumeration.brute_force_chains for that.
    """
    times = np.asarray(problem.segment_times, dtype=float)
    k_steps = problem.num_steps
    inputs = step_inputs(problem, model)
    edges = edge_masks(problem, model, inputs)
    sizes = [1] + [len(p) for p in problem.positions]
    moduli = modulus_set(sizes) if count else None
    sol = ChainSolution(False, math.inf, None, 0, None,
                        edge_counts=[int(e.sum()) for e in edges])

    e1, ok1 = first_step(model, inputs[0], times[0])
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
        new += input_term(model, ub)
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
        sol.valid_chains = crt(res.tolist(), moduli.astype(np.int64).tolist())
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
            total += float(input_term(model, u))
        else:
            total += float(model.step_energy(prev, u, times[k]))
        prev, last = u, q
    return total
