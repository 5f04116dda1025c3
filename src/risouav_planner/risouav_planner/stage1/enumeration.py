"""
The paper's enumeration of Stage 1's chains (Table I rows 8-12), the reference for the DP.

brute_force_chains checks every one of the prod Q_k chains; valid_chain_energies prunes the
tree as soon as a step fails, like the paper's RRT. Both use the reference functions of the
EnergyModel, so that the tests can hold solve_chains' vectorised kernel against them.
"""

import math

import numpy as np

from risouav_planner.stage1.chains import edge_masks, first_step, input_term, step_inputs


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
            energy += input_term(model, u)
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
    e1, ok1 = first_step(model, inputs[0], times[0])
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
