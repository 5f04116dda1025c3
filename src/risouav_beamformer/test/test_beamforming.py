"""Beamforming: eq. (17) and the exact per-element path-length optimum."""

import numpy as np
import pytest

from risouav_beamformer.beamforming import (element_positions, exact_phase_shifts,
                                            exact_reflected_gain, far_field_error, phase_shifts)


def test_phase_shifts_eq17_values_and_wrap():
    th = phase_shifts(4, 0.005, 0.01, 0.5, -0.25, varpi=0.1)
    np.testing.assert_allclose(th, np.mod(np.pi * 0.75 * np.arange(4) + 0.1, 2 * np.pi))
    assert th.shape == (4,)
    assert phase_shifts(3, 0.005, 0.01, np.zeros(5), np.ones(5)).shape == (5, 3)
    big = phase_shifts(1024, 0.005, 0.01, 1.0, -1.0)
    assert big.min() >= 0 and big.max() < 2 * np.pi


def test_exact_phases_are_coherent_and_beat_far_field():
    uav, yaw = np.array([0.0, 0.0, 80.0]), 0.4
    bs, mt = np.array([-250.0, 60.0, 45.0]), np.array([40.0, -20.0, 1.5])
    m, d, lam, rho, gamma = 256, 0.005, 0.01, 10.0, 2.5
    ex = exact_phase_shifts(uav, yaw, mt, bs, m, d, lam)
    g_ex = exact_reflected_gain(uav, yaw, mt, bs, ex, m, d, lam, rho, gamma)
    p = element_positions(uav, yaw, m, d)
    amps = rho / np.sqrt((np.linalg.norm(p - bs, axis=1) * np.linalg.norm(mt - p, axis=1))
                         ** gamma)
    assert abs(g_ex) == pytest.approx(amps.sum(), rel=1e-9)     # all paths in phase
    rep = far_field_error(uav, yaw, mt, bs, m, d, lam)
    from risouav_planner.channel import direction_cosines
    pin, pout = direction_cosines(uav[None], [yaw], bs, mt[None])
    ff = phase_shifts(m, d, lam, pin[0], pout[0])
    g_ff = exact_reflected_gain(uav, yaw, mt, bs, ff, m, d, lam, rho, gamma)
    assert abs(g_ff) < abs(g_ex)
    # efficiency reported = exact-channel gain ratio up to the small amplitude taper
    assert rep['efficiency'] == pytest.approx(abs(g_ff) / abs(g_ex), rel=1e-3)
    assert 0 < rep['efficiency'] < 1 and rep['loss_db'] > 0


def test_far_field_error_vanishes_far_away_and_grows_with_M():
    yaw = 0.0
    uav = np.array([0.0, 0.0, 100.0])
    bs, mt = np.array([-1e6, 0.0, 100.0]), np.array([1e6, 3e5, 0.0])
    assert far_field_error(uav, yaw, mt, bs, 64, 0.005, 0.01)['max_phase_error'] < 1e-3
    # the paper's geometry: ~100-300 m links, lambda 1 cm: inside the Fraunhofer distance
    bs, mt = np.array([-300.0, 0.0, 45.0]), np.array([60.0, 0.0, 1.5])
    losses = [far_field_error(uav, yaw, mt, bs, m, 0.005, 0.01)['loss_db']
              for m in (64, 256, 1024)]
    assert losses[0] < 0.01 < losses[2]
    assert losses[0] < losses[1] < losses[2]
    # the paper's heading-independent phases are not the optimum for an off-axis heading
    paper = far_field_error(uav, 1.0, mt, bs, 256, 0.005, 0.01, model='paper')
    geom = far_field_error(uav, 1.0, mt, bs, 256, 0.005, 0.01)
    assert paper['efficiency'] < geom['efficiency']
