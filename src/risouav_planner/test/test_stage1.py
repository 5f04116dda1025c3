"""Stage 1 (Table I): exact DP against the paper's enumeration, counting, and the tube planner."""

from dataclasses import replace
import math
from types import SimpleNamespace

import numpy as np
import pytest

from risouav_planner import channel, energy, stage1
from risouav_planner.errors import RisouavError
from risouav_planner.feasibility import REASONS
from risouav_planner.scenario import load_scenario


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def _paper_model(alpha_1=1.0, alpha_2=0.5, literal_sum=False, v_max=12.0, u_max=8.0,
                 w_max=np.pi / 6, v_dot_max=3.0, u_dot_max=2.0, w_dot_max=0.5, from_hover=True,
                 accel_literal=False):
    """State (13), (1), (14), (15) independently, written from the paper."""
    def segment_inputs(pa, ya, pb, yb, t):
        d = (np.asarray(pb) - np.asarray(pa)) / t
        w = _wrap(np.asarray(yb) - np.asarray(ya)) / t
        d, w = np.broadcast_arrays(d, w[..., None])
        return np.concatenate([d, w[..., :1]], axis=-1)

    def speed_ok(u):
        return ((np.hypot(u[..., 0], u[..., 1]) <= v_max) & (np.abs(u[..., 2]) <= u_max)
                & (np.abs(u[..., 3]) <= w_max))

    def accel_ok(ua, ub, t):
        ua, ub = np.broadcast_arrays(ua, ub)
        if accel_literal:
            dv = np.abs(np.hypot(ub[..., 0], ub[..., 1]) - np.hypot(ua[..., 0], ua[..., 1]))
        else:
            dv = np.hypot(ub[..., 0] - ua[..., 0], ub[..., 1] - ua[..., 1])
        return ((dv <= v_dot_max * t) & (np.abs(ub[..., 2] - ua[..., 2]) <= u_dot_max * t)
                & (np.abs(ub[..., 3] - ua[..., 3]) <= w_dot_max * t))

    def step_energy(ua, ub, t):
        ua, ub = np.broadcast_arrays(ua, ub)
        vx, vy = ub[..., 0], ub[..., 1]
        h = vx + vy if literal_sum else np.abs(vx) + np.abs(vy)
        e1 = alpha_1 * (h + np.abs(ub[..., 2]) + np.abs(ub[..., 3]))
        return e1 + alpha_2 * np.abs(ub - ua).sum(axis=-1) / t

    return stage1.EnergyModel(segment_inputs, speed_ok, accel_ok, step_energy, alpha_1, alpha_2,
                              literal_sum, v_dot_max, u_dot_max, w_dot_max, from_hover,
                              accel_literal)


def _random_problem(rng, k_steps, q_max, collide=0.15):
    sizes = rng.integers(1, q_max + 1, size=k_steps)
    times = rng.uniform(3.0, 9.0, size=k_steps)
    centre = np.zeros(3)
    pos, yaws, edges = [], [], []
    prev = 1
    for k in range(k_steps):
        centre = centre + np.array([rng.uniform(10, 50), rng.uniform(-30, 30), 0.0])
        p = centre + rng.uniform([-40, -40, 35], [40, 40, 90], size=(sizes[k], 3))
        pos.append(p)
        yaws.append(rng.uniform(-np.pi, np.pi, size=sizes[k]))
        edges.append(rng.random((prev, sizes[k])) >= collide)
        prev = sizes[k]
    return stage1.ChainProblem(np.array([0.0, 0.0, 40.0]), 0.0, pos, yaws, times, edges)


def _random_model(rng):
    return _paper_model(
        alpha_1=rng.uniform(0.1, 2), alpha_2=rng.uniform(0.1, 2),
        literal_sum=bool(rng.random() < 0.3),
        v_max=rng.uniform(8, 20), u_max=rng.uniform(4, 12), w_max=rng.uniform(0.3, 1.5),
        v_dot_max=rng.uniform(0.5, 4), u_dot_max=rng.uniform(0.5, 4),
        w_dot_max=rng.uniform(0.05, 0.6), from_hover=bool(rng.random() < 0.8),
        accel_literal=bool(rng.random() < 0.3))


@pytest.mark.parametrize('seed', range(60))
def test_dp_equals_brute_force(seed):
    rng = np.random.default_rng(1000 + seed)
    problem = _random_problem(rng, int(rng.integers(1, 6)), 5)
    model = _random_model(rng)
    sol = stage1.solve_chains(problem, model)
    best, chain, count = stage1.brute_force_chains(problem, model)
    assert sol.valid_chains == count
    assert sol.feasible == (count > 0)
    if count:
        assert math.isclose(sol.energy, best, rel_tol=1e-9, abs_tol=1e-9)
        # the DP's chain is valid and has the energy it claims, by the reference functions
        assert math.isclose(stage1.chain_energy(problem, model, sol.chain), sol.energy,
                            rel_tol=1e-9, abs_tol=1e-9)
        pruned = stage1.valid_chain_energies(problem, model)
        assert len(pruned[0]) == count
        assert math.isclose(pruned[0].min(), best, rel_tol=1e-9, abs_tol=1e-9)
    else:
        assert sol.dead_step is not None


def test_some_random_instances_are_constrained():
    """The equivalence above is not vacuous: limits cut chains, and some instances die."""
    cut = dead = 0
    for seed in range(60):
        rng = np.random.default_rng(1000 + seed)
        problem = _random_problem(rng, int(rng.integers(1, 6)), 5)
        sol = stage1.solve_chains(problem, _random_model(rng))
        total = int(np.prod([len(p) for p in problem.positions]))
        cut += 0 < sol.valid_chains < total
        dead += sol.valid_chains == 0
    assert cut >= 10 and dead >= 3


def test_count_exceeds_64_bits_exactly():
    """A fully connected 40-layer problem with 7 candidates per layer has exactly 7^40 chains."""
    k_steps, q = 40, 7
    pos = [np.array([[30.0 * (k + 1), 0.0, 50.0]]) + np.linspace(0, 0.6, q)[:, None]
           for k in range(k_steps)]
    yaws = [np.zeros(q) for _ in range(k_steps)]
    problem = stage1.ChainProblem(np.array([0.0, 0.0, 50.0]), 0.0, pos, yaws,
                                  np.full(k_steps, 5.0))
    model = _paper_model(v_dot_max=100, u_dot_max=100, w_dot_max=100)
    sol = stage1.solve_chains(problem, model)
    assert sol.valid_chains == q ** k_steps
    assert sol.valid_chains > 2 ** 64


def test_count_with_a_forbidden_pair_matches_closed_form():
    """Removing one pair at one step removes exactly the chains through it: q^K - q^(K-2)."""
    k_steps, q = 30, 5
    pos = [np.array([[30.0 * (k + 1), 0.0, 50.0]]) + np.linspace(0, 0.4, q)[:, None]
           for k in range(k_steps)]
    edges = [np.ones((1 if k == 0 else q, q), bool) for k in range(k_steps)]
    edges[10][2, 3] = False
    problem = stage1.ChainProblem(np.array([0.0, 0.0, 50.0]), 0.0, pos,
                                  [np.zeros(q)] * k_steps, np.full(k_steps, 5.0), edges)
    model = _paper_model(v_dot_max=100, u_dot_max=100, w_dot_max=100)
    assert stage1.solve_chains(problem, model).valid_chains == q ** k_steps - q ** (k_steps - 2)


def test_dead_step_reports_speed_and_acceleration():
    rng = np.random.default_rng(5)
    problem = _random_problem(rng, 4, 4, collide=0.0)
    fast = problem.positions[2] + np.array([500.0, 0, 0])     # nothing reachable at k = 3
    problem.positions[2] = fast
    model = _paper_model(v_dot_max=100, u_dot_max=100, w_dot_max=100, w_max=10)
    sol = stage1.solve_chains(problem, model)
    assert not sol.feasible and sol.dead_step == 3 and sol.dead_reason == 'edges'
    problem = _random_problem(rng, 4, 4, collide=0.0)
    sol = stage1.solve_chains(problem, _paper_model(v_dot_max=1e-3, w_max=10))
    assert not sol.feasible and sol.dead_reason == 'accel'


@pytest.mark.parametrize('seed', range(20))
def test_dp_equals_brute_force_with_the_energy_module(seed):
    """The DP's vectorised kernel agrees with risouav_planner.energy's (13)-(15)."""
    rng = np.random.default_rng(5000 + seed)
    lim = SimpleNamespace(v_max=rng.uniform(8, 20), u_max=rng.uniform(4, 12),
                          w_max=rng.uniform(0.3, 1.5), v_dot_max=rng.uniform(0.5, 4),
                          u_dot_max=rng.uniform(0.5, 4), w_dot_max=rng.uniform(0.05, 0.6))
    es = SimpleNamespace(alpha_1=rng.uniform(0.1, 2), alpha_2=rng.uniform(0.1, 2),
                         literal_sum=bool(seed % 3 == 0))
    scenario = SimpleNamespace(limits=lim, energy=es)
    model = stage1.energy_model(scenario)
    problem = _random_problem(rng, int(rng.integers(2, 6)), 5)
    sol = stage1.solve_chains(problem, model)
    best, _, count = stage1.brute_force_chains(problem, model)
    assert sol.valid_chains == count
    if count:
        assert math.isclose(sol.energy, best, rel_tol=1e-9, abs_tol=1e-9)


# ------------------------------------------------------------------ the planner on dense_urban


@pytest.fixture(scope='module')
def dense(maps_dir):
    scenario = load_scenario(maps_dir / 'dense_urban')
    tube = stage1.plan_tube(scenario, rng=np.random.default_rng(scenario.planner.seed),
                            retries=2)
    return scenario, tube


def test_dense_urban_tube_is_valid_by_independent_checks(dense):
    scenario, tube = dense
    w, lim = scenario.world, scenario.limits
    k_seg = len(scenario.route.segment_times)
    assert tube.centres.shape == (k_seg + 1, 3) and len(tube.inputs) == k_seg
    assert np.allclose(tube.centres[0], scenario.uav_start)
    c = tube.centres[1:]
    mt = scenario.route_points_3d[1:]
    bs = scenario.base_stations[0]
    assert w.segments_clear(np.broadcast_to(bs.position, c.shape), c).all()
    assert w.segments_clear(c, mt).all()
    assert w.points_clear(c, lim.clearance).all()
    assert ((c[:, 2] >= lim.z_min) & (c[:, 2] <= lim.z_max)).all()
    snr = channel.snr_coherent(c, mt, bs.position, bs.tx_power_dbm, scenario.channel)
    assert (10 * np.log10(snr) >= scenario.channel.snr_min_db).all()
    # the spheres of the chosen candidates do not overlap
    d = np.linalg.norm(c[:, None] - c[None], axis=2) + np.eye(len(c)) * 1e9
    assert d.min() >= 2 * tube.radius
    # flight between consecutive spheres: collision-free, inputs (13), limits (1), (14)
    a, b = tube.centres[:-1], tube.centres[1:]
    assert w.sweeps_clear(a, b, lim.clearance).all()
    times = scenario.route.segment_times
    u = energy.segment_inputs(a, tube.yaws[:-1], b, tube.yaws[1:], times)
    assert np.allclose(u, tube.inputs)
    assert energy.speed_ok(u, lim).all()
    prev = np.vstack([np.zeros((1, 4)), u[:-1]])
    assert energy.accel_ok(prev, u, times, lim).all()
    e = energy.step_energy(prev, u, times, scenario.energy).sum()
    assert math.isclose(e, tube.energy, rel_tol=1e-9)
    assert tube.energy_joules > 0 and tube.valid_chains >= 1


def test_dense_urban_dp_matches_enumeration(dense):
    """On the real candidates the DP's minimum and count equal the paper's enumeration."""
    _, tube = dense
    energies, chains = stage1.valid_chain_energies(tube.problem, tube.model)
    assert len(energies) == tube.valid_chains
    assert math.isclose(energies.min(), tube.energy, rel_tol=1e-9)
    assert (chains[np.argmin(energies)] == tube.chain).all()


def test_candidates_record_why_they_were_rejected(dense):
    scenario, tube = dense
    for c in tube.candidates:
        assert len(c.accepted) == tube.attempts[-1]['samples_per_point']
        assert set(c.reasons) <= set(REASONS)
        rej = [i for i, r in enumerate(c.reasons) if r == 'no_los_ru_mt']
        mt = scenario.route_points_3d[c.k]
        if rej:
            # with planner.los_margin = d the link must also hold from p +- d along each axis:
            # a rejected pose has at least one of those seven segments blocked
            d = scenario.planner.los_margin
            offsets = np.vstack([np.zeros((1, 3)), np.eye(3) * d, -np.eye(3) * d]) \
                if d > 0 else np.zeros((1, 3))
            clear = np.ones(len(rej), dtype=bool)
            for off in offsets:
                clear &= scenario.world.segments_clear(
                    c.positions[rej] + off, np.broadcast_to(mt, (len(rej), 3)))
            assert not clear.any()
    assert sum(c.counts().get('overlap', 0) for c in tube.candidates) > 0


def test_same_seed_same_tube(dense):
    scenario, tube = dense
    again = stage1.plan_tube(scenario, rng=np.random.default_rng(scenario.planner.seed),
                             retries=2)
    assert np.array_equal(again.centres, tube.centres) and again.energy == tube.energy
    other = stage1.plan_tube(scenario, rng=np.random.default_rng(scenario.planner.seed + 1),
                             retries=2)
    assert not np.array_equal(other.centres, tube.centres)


def test_infeasible_speed_names_the_segment(dense):
    scenario, _ = dense
    slow = replace(scenario, limits=replace(scenario.limits, v_max=1.0))
    with pytest.raises(RisouavError, match=r'segment 1 .*speed limits') as exc:
        stage1.plan_tube(slow, retries=1)
    assert 'after 2 attempts' in str(exc.value)


def test_infeasible_snr_names_the_route_point(dense):
    scenario, _ = dense
    deaf = replace(scenario, channel=replace(scenario.channel, snr_min_db=400.0),
                   planner=replace(scenario.planner, max_draws=50))
    with pytest.raises(RisouavError, match=r'route point R\[1\].*snr_below_min'):
        stage1.plan_tube(deaf)


def test_retry_with_more_samples_recovers(maps_dir):
    """Tight acceleration limits fail with Q = 2 and succeed once the retry grows Q."""
    scenario = load_scenario(maps_dir / 'dense_urban')
    tight = replace(scenario, planner=replace(scenario.planner, samples_per_point=2))
    found = None
    for seed in range(6):
        try:
            stage1.plan_tube(tight, rng=np.random.default_rng(seed))
        except RisouavError:
            found = seed
            break
    assert found is not None
    tube = stage1.plan_tube(tight, rng=np.random.default_rng(found), retries=3)
    assert len(tube.attempts) >= 2 and tube.attempts[1]['samples_per_point'] == 4
