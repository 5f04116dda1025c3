"""Stage 2 (Table II): the reachability-constrained horizon DP, and the receding horizon."""

import math

import numpy as np
import pytest

from risouav_planner import stage2


def _random_horizon(rng, h, b):
    centre = np.array([0.0, 0.0, 50.0])
    step = rng.uniform(1.0, 3.0, size=3) * np.array([1, 1, 0.3])
    positions, costs = [], []
    for s in range(h):
        c = centre + (s + 1) * step
        positions.append(stage2.sample_ball(rng, c, 6.0, int(rng.integers(1, b + 1))))
        costs.append(rng.uniform(1.0, 10.0, size=len(positions[-1])))
    dts = rng.uniform(0.3, 1.2, size=h)
    return centre, positions, costs, dts


@pytest.mark.parametrize('seed', range(60))
def test_horizon_dp_equals_brute_force(seed):
    rng = np.random.default_rng(seed)
    start, positions, costs, dts = _random_horizon(rng, int(rng.integers(1, 5)), 6)
    v_max, u_max = rng.uniform(4, 12), rng.uniform(2, 8)
    idx, reached = stage2.horizon_dp(start, positions, costs, dts, v_max, u_max)
    best, best_idx = stage2.brute_force_horizon(start, positions, costs, dts, v_max, u_max)
    if best_idx is None:
        assert not reached.all()
    else:
        assert reached.all()
        total = sum(costs[s][j] for s, j in enumerate(idx))
        assert math.isclose(total, best, rel_tol=1e-12)
        path = np.array([positions[s][j] for s, j in enumerate(idx)])
        assert not stage2.speed_violations(start, path, dts, v_max, u_max).any()


def test_horizon_dp_is_sometimes_binding():
    """The independent choice violates the limits on some instances, and the DP then pays."""
    binding = 0
    for seed in range(60):
        rng = np.random.default_rng(seed)
        start, positions, costs, dts = _random_horizon(rng, int(rng.integers(1, 5)), 6)
        v_max, u_max = rng.uniform(4, 12), rng.uniform(2, 8)
        ind = stage2.independent_choice(costs)
        path = np.array([positions[s][j] for s, j in enumerate(ind)])
        if stage2.speed_violations(start, path, dts, v_max, u_max).any():
            idx, reached = stage2.horizon_dp(start, positions, costs, dts, v_max, u_max)
            if reached.all():
                binding += sum(costs[s][j] for s, j in enumerate(idx)) > sum(
                    costs[s][j] for s, j in enumerate(ind))
    assert binding >= 5


def test_dead_end_catches_up_and_flags():
    start = np.zeros(3)
    positions = [np.array([[1.0, 0, 0]]), np.array([[100.0, 0, 0], [50.0, 0, 0]]),
                 np.array([[51.0, 0, 0]])]
    costs = [np.ones(1), np.array([1.0, 5.0]), np.ones(1)]
    idx, reached = stage2.horizon_dp(start, positions, costs, np.ones(3), 2.0, 2.0)
    assert idx.tolist() == [0, 1, 0]           # quickest to reach after the dead end
    assert reached.tolist() == [True, False, True]


def test_headings_follow_motion():
    path = np.array([[1.0, 0, 0], [1.0, 1.0, 0], [1.0, 1.0, 3.0]])
    yaw = stage2.headings(np.zeros(3), path, 0.3)
    assert np.allclose(yaw, [0.0, np.pi / 2, np.pi / 2])
