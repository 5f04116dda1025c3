"""Energy and limits: eqs. (1), (13)-(15) and the Zeng et al. 2019 propulsion model."""

import numpy as np
import pytest

from risouav_planner.energy import (accel_ok, propulsion_energy, propulsion_power,
                                    segment_inputs, speed_ok, step_energy, wrap_angle)
from risouav_planner.errors import RisouavError
from risouav_planner.scenario import EnergySettings, UavLimits

LIM = UavLimits(v_max=12, u_max=8, w_max=2.0, v_dot_max=3, u_dot_max=2, w_dot_max=1,
                z_min=35, z_max=130, clearance=3)


def test_segment_inputs_eq13_and_wrapped_heading():
    U = segment_inputs([0, 0, 50], 3.0, [40, -30, 58], -3.0, 4.0)
    np.testing.assert_allclose(U[:3], [10, -7.5, 2])
    # heading 3 -> -3 rad is a 0.283 rad left turn, not a 6 rad right turn
    assert U[3] == pytest.approx((2 * np.pi - 6.0) / 4.0)
    with pytest.raises(RisouavError):
        segment_inputs([0, 0, 0], 0, [1, 1, 1], 0, 0.0)


def test_segment_inputs_vectorised():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(5, 7, 3)), rng.normal(size=(5, 7, 3))
    ya, yb = rng.uniform(-4, 4, (5, 7)), rng.uniform(-4, 4, (5, 7))
    U = segment_inputs(a, ya, b, yb, np.full((5, 7), 2.0))
    assert U.shape == (5, 7, 4)
    np.testing.assert_allclose(U[2, 3, :3], (b[2, 3] - a[2, 3]) / 2)
    assert np.all(np.abs(U[..., 3]) <= np.pi / 2 + 1e-12)


def test_speed_limits_eq1():
    assert speed_ok([12 / np.sqrt(2), 12 / np.sqrt(2) - 1e-9, 8, -2.0], LIM)
    assert not speed_ok([9, 8, 0, 0], LIM)            # horizontal speed 12.04 > 12
    assert not speed_ok([0, 0, -8.1, 0], LIM)
    assert not speed_ok([0, 0, 0, 2.1], LIM)


def test_accel_limits_eq14_vector_vs_literal():
    # a U-turn at constant speed: the paper's speed-magnitude form accepts it
    up, un = np.array([10.0, 0, 0, 0]), np.array([-10.0, 0, 0, 0])
    assert accel_ok(up, un, 4.0, LIM, literal=True)
    assert not accel_ok(up, un, 4.0, LIM)
    assert accel_ok([0, 0, 0, 0], [12, 0, 8, 0], 6.0, LIM)      # 2 <= 3 and 1.33 <= 2
    assert not accel_ok([0, 0, 0, 0], [12, 0, 0, 0], 3.0, LIM)  # 4 m/s^2 > 3
    assert not accel_ok([0, 0, 0, 0], [0, 0, 8, 0], 3.0, LIM)   # 2.67 m/s^2 > 2
    assert not accel_ok([0, 0, 0, 0], [0, 0, 0, 1.5], 1.0, LIM)  # 1.5 rad/s^2 > 1
    assert accel_ok([0, 0, 0, 0], [12, 0, 4, 0], 4.0, LIM)      # dv/T = 3: boundary holds


def test_step_energy_eq15_abs_vs_literal():
    s = EnergySettings(alpha_1=2.0, alpha_2=0.5)
    lit = EnergySettings(alpha_1=2.0, alpha_2=0.5, literal_sum=True)
    U0 = np.zeros(4)
    U1 = np.array([-3.0, -4.0, 1.0, -0.5])
    e = step_energy(U0, U1, 2.0, s)
    assert e == pytest.approx(2 * (3 + 4 + 1 + 0.5) + 0.5 * (3 + 4 + 1 + 0.5) / 2)
    # the literal form rewards flying towards -x, -y: lower than flying +x, +y
    e_lit = step_energy(U0, U1, 2.0, lit)
    assert e_lit < step_energy(U0, -U1 * [1, 1, -1, -1], 2.0, lit)
    assert e == step_energy(U0, -U1 * [1, 1, -1, -1], 2.0, s)   # abs form is symmetric


def test_propulsion_power_zeng():
    # hover power P0 + Pi (Zeng et al. 2019)
    assert propulsion_power(0.0) == pytest.approx(79.86 + 88.63)
    v = np.linspace(0, 30, 301)
    p = propulsion_power(v)
    # the classic bathtub: minimum-power speed about 10 m/s, below hover power
    assert 8 < v[np.argmin(p)] < 12
    assert p.min() < p[0] < p[-1]
    # climbing at 2 m/s adds W u = 40 W; descending adds nothing
    assert propulsion_power(5.0, 2.0) - propulsion_power(5.0) == pytest.approx(40.0)
    assert propulsion_power(5.0, -2.0) == pytest.approx(propulsion_power(5.0))


def test_propulsion_energy_joules():
    # hover 10 s: (P0 + Pi) * 10
    e = propulsion_energy([[0, 0, 50], [0, 0, 50]], [0.0, 10.0])
    assert e == pytest.approx(10 * (79.86 + 88.63))
    # 100 m straight at 10 m/s, in one step or ten: the same energy
    p = np.column_stack([np.linspace(0, 100, 11), np.zeros(11), np.full(11, 50)])
    t = np.linspace(0, 10, 11)
    assert propulsion_energy(p, t) == pytest.approx(10 * float(propulsion_power(10.0)))
    with pytest.raises(RisouavError):
        propulsion_energy(p, t[::-1])


def test_wrap_angle():
    np.testing.assert_allclose(wrap_angle([np.pi, -np.pi, 3 * np.pi / 2, 0.1]),
                               [-np.pi, -np.pi, -np.pi / 2, 0.1])
