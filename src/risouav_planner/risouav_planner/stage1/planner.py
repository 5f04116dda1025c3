"""Stage 1 on a scenario (Table I): candidates, valid direct paths, the exact DP, the tube."""

from dataclasses import replace
import math
import time

import numpy as np

from risouav_planner import energy
from risouav_planner.errors import RisouavError
from risouav_planner.feasibility import check_poses
from risouav_planner.stage1.chains import ChainProblem, EnergyModel, solve_chains, step_inputs
from risouav_planner.stage1.sampling import sample_point
from risouav_planner.tube import TubePlan

EDGE_LOS_MARGIN = 0.0         # LoS margin (m) at the interior instants of a Stage 1 edge


def energy_model(scenario):
    """Bind the energy module's (13)-(15) to a scenario's limits and weights (EnergyModel)."""
    lim, es = scenario.limits, scenario.energy
    return EnergyModel(
        segment_inputs=energy.segment_inputs,
        speed_ok=lambda u: energy.speed_ok(u, lim),
        accel_ok=lambda ua, ub, t: energy.accel_ok(ua, ub, t, lim),
        step_energy=lambda ua, ub, t: energy.step_energy(ua, ub, t, es),
        alpha_1=es.alpha_1, alpha_2=es.alpha_2, literal_sum=es.literal_sum,
        v_dot_max=lim.v_dot_max, u_dot_max=lim.u_dot_max, w_dot_max=lim.w_dot_max)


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
            cs = sample_point(scenario, rng, k, mt, q, radius, draws, spheres, overlap)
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
