"""
Planner benchmarks (issue 4): Stage 1 on dense_urban and on the OSM city maps/helsinki (issue
16), the DP at K = 50 / Q = 100, brute force against the DP, and Stage 2 per-slot runtime with
B = 200.

`python bench/run.py planner`.
"""

import math
import pathlib
import time
import tracemalloc

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
MAP = ROOT / 'maps' / 'dense_urban'


def _random_problem(rng, k_steps, q):
    from risouav_planner import stage1
    lo, hi = [-40, -40, -40], [40, 40, 40]
    pos = [np.array([30.0 * (k + 1), 0.0, 80.0]) + rng.uniform(lo, hi, size=(q, 3))
           for k in range(k_steps)]
    yaws = [rng.uniform(-np.pi, np.pi, q) for _ in range(k_steps)]
    return stage1.ChainProblem(np.array([0.0, 0.0, 80.0]), 0.0, pos, yaws,
                               np.full(k_steps, 6.0))


def _model(scenario):
    from risouav_planner import stage1
    return stage1.energy_model(scenario)


def run():
    """Return the benchmark rows."""
    from risouav_planner import stage1, stage2
    from risouav_planner.scenario import load_scenario
    rows = []
    scenario = load_scenario(MAP)

    # Stage 1 on dense_urban, paper settings: sampling + LoS + collision + DP
    times, attempts = [], []
    for seed in range(7):
        t0 = time.perf_counter()
        tube = stage1.plan_tube(scenario, rng=np.random.default_rng(seed), retries=2)
        attempts.append(len(tube.attempts))
        times.append(time.perf_counter() - t0)
    rows.append({'figure': 'stage1 dense_urban (median of 7 seeds)',
                 'value': float(np.median(times)), 'unit': 's', 'target': '< 0.5',
                 'settings': {'Q_k': scenario.planner.samples_per_point, 'K': 8,
                              'seeds': list(range(7)), 'max_s': max(times),
                              'attempts': attempts}})

    # Stage 1 on the real city (OpenStreetMap, issue 16): the same, after one warm-up plan
    # (the first plan in a fresh process also loads the map and the compiled kernels)
    city = load_scenario(ROOT / 'maps' / 'helsinki')
    t0 = time.perf_counter()
    stage1.plan_tube(city, rng=np.random.default_rng(99), retries=2)
    cold = time.perf_counter() - t0
    times = []
    for seed in range(5):
        t0 = time.perf_counter()
        stage1.plan_tube(city, rng=np.random.default_rng(seed), retries=2)
        times.append(time.perf_counter() - t0)
    rows.append({'figure': 'stage1 helsinki, OSM real city (median of 5 seeds)',
                 'value': float(np.median(times)), 'unit': 's', 'target': '< 2',
                 'settings': {'buildings': city.world.num_buildings,
                              'route_points': len(city.route.route_points),
                              'seeds': list(range(5)), 'max_s': max(times),
                              'first_plan_in_process_s': cold}})

    # the DP alone at K = 50, Q = 100 (with the exact count)
    model = _model(scenario)
    problem = _random_problem(np.random.default_rng(0), 50, 100)
    tracemalloc.start()
    t0 = time.perf_counter()
    sol = stage1.solve_chains(problem, model)
    dp_t = time.perf_counter() - t0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    t0 = time.perf_counter()
    stage1.solve_chains(problem, model)
    dp_t2 = time.perf_counter() - t0
    settings = {'K': 50, 'Q': 100, 'count': True, 'feasible': sol.feasible,
                'valid_chains_digits': len(str(sol.valid_chains))}
    rows.append({'figure': 'stage1 DP K=50 Q=100', 'value': min(dp_t, dp_t2), 'unit': 's',
                 'target': '< 2', 'settings': settings})
    rows.append({'figure': 'stage1 DP K=50 Q=100 peak memory', 'value': peak / 2 ** 20,
                 'unit': 'MiB', 'target': '< 1024', 'settings': settings})

    # brute force (the paper's enumeration of all prod Q_k chains) against the DP
    q = 6
    rng = np.random.default_rng(1)
    best = None
    for k_steps in range(4, 12):
        problem = _random_problem(rng, k_steps, q)
        est = None if best is None else best[1] * q * 1.1
        if est is not None and est > 10.0:
            break
        t0 = time.perf_counter()
        e_bf, _, n_bf = stage1.brute_force_chains(problem, model)
        bf_t = time.perf_counter() - t0
        t0 = time.perf_counter()
        sol = stage1.solve_chains(problem, model)
        dp_t = time.perf_counter() - t0
        assert sol.valid_chains == n_bf
        assert n_bf == 0 or math.isclose(sol.energy, e_bf, rel_tol=1e-9)
        best = (k_steps, bf_t, dp_t, n_bf)
    k_steps, bf_t, dp_t, n_bf = best
    rows.append({'figure': f'brute force / DP at K={k_steps} Q={q}', 'value': bf_t / dp_t,
                 'unit': 'x', 'target': '',
                 'settings': {'K': k_steps, 'Q': q, 'chains': q ** k_steps,
                              'valid_chains': n_bf, 'brute_force_s': bf_t, 'dp_s': dp_t}})

    # Stage 2 per slot, B = 200, receding horizon E = 25 over the 200 slots of dense_urban
    rng = np.random.default_rng(scenario.planner.seed)
    tube = stage1.plan_tube(scenario, rng=rng)
    traj = stage2.run_stage2(scenario, tube, rng, samples_per_slot=200)
    rt = traj.runtime_per_slot_s * 1e3
    s2 = {'B': 200, 'E': scenario.planner.slots_per_segment, 'slots': len(rt),
          'prepare_s': traj.prepare_s, 'p50_ms': float(np.percentile(rt, 50)),
          'unreachable_steps': int((~traj.reached).sum())}
    rows.append({'figure': 'stage2 per slot p99 (prepared slots)',
                 'value': float(np.percentile(rt, 99)), 'unit': 'ms', 'target': '< 10',
                 'settings': s2})
    # the same without preparation: each call samples the slot entering the horizon
    rng = np.random.default_rng(scenario.planner.seed)
    tube = stage1.plan_tube(scenario, rng=rng)
    pos, tau, lazy = tube.centres[0], 0.0, []
    for _ in range(len(rt)):
        hz = stage2.solve_horizon(scenario, tube, tube.route, pos, tau, rng,
                                  samples_per_slot=200)
        lazy.append(hz.runtime_s * 1e3)
        pos, tau = hz.positions[0], float(hz.t[0])
    rows.append({'figure': 'stage2 per slot p99 (sampling online)',
                 'value': float(np.percentile(lazy, 99)), 'unit': 'ms', 'target': '',
                 'settings': {'B': 200, 'p50_ms': float(np.percentile(lazy, 50)),
                              'first_call_ms': lazy[0]}})
    from risouav_planner.evaluation import metrics
    t = np.concatenate([[tube.times[0]], traj.t])
    p = np.vstack([tube.centres[0], traj.positions])
    y = np.concatenate([[tube.yaws[0]], traj.yaws])
    viol = metrics.step_violations(t, p, y, scenario.limits)
    rows.append({'figure': 'stage2 committed steps over a limit of (1)/(14)',
                 'value': float(viol['speed'] + viol['yaw_rate'] + viol['acceleration']),
                 'unit': 'steps', 'target': '<= 0',
                 'settings': {'B': 200, **viol}})
    rows.append({'figure': 'stage2 committed slots valid (11)',
                 'value': float(np.mean(traj.valid)), 'unit': 'fraction', 'target': '',
                 'settings': {'B': 200, 'slots': len(traj.valid),
                              'los_margin_m': scenario.planner.los_margin}})
    rows.append({'figure': 'stage2 paper independent choice: speed violations',
                 'value': float(traj.speed_violations_unconstrained), 'unit': 'steps',
                 'target': '', 'settings': {'B': 200, 'of_steps': len(rt)}})
    ind = float(np.sum(traj.independent_cost))
    rows.append({'figure': 'stage2 reachability cost in (19)',
                 'value': 100.0 * (float(np.sum(traj.cost)) / ind - 1.0), 'unit': '%',
                 'target': '', 'settings': {'B': 200, 'constrained': float(np.sum(traj.cost)),
                                            'independent': ind,
                                            'exact_whole_route': traj.exact_cost}})
    return rows
