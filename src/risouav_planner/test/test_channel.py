"""Channel: eqs. (5)-(9), (17), (18); coherent gain, heading dependence, 20 log10 M growth."""

from dataclasses import replace

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from risouav_beamformer.beamforming import phase_shifts
from risouav_planner.channel import (achievable_rate, coherent_amplitude, db, direction_cosines,
                                     from_db, link_gains, rayleigh_direct_gain, reflected_gain,
                                     snr, snr_coherent, steering_vector)
from risouav_planner.errors import RisouavError
from risouav_planner.scenario import ChannelSettings

CS = ChannelSettings(p_bs_dbm=30, noise_dbm=-80, rho_db=10, gamma=2.5, wavelength=0.01,
                     element_spacing=0.005, num_elements=256, snr_min_db=0)

xyz = st.tuples(st.floats(-300, 300), st.floats(-300, 300), st.floats(0, 150))


def _theta(uav, yaw, mt, bs, cs, model='geometric'):
    phi_in, phi_out = direction_cosines(uav, yaw, bs, mt, model)
    return phase_shifts(cs.num_elements, cs.element_spacing, cs.wavelength, phi_in, phi_out)


@settings(max_examples=80, deadline=None)
@given(xyz, xyz, xyz, st.floats(-np.pi, np.pi), st.integers(1, 1024),
       st.sampled_from(['geometric', 'paper']))
def test_phases_17_add_coherently(uav, mt, bs, yaw, m, model):
    uav, mt, bs = np.array([uav]), np.array([mt]), np.array(bs)
    if min(np.linalg.norm(uav - bs), np.linalg.norm(uav - mt)) < 1.0:
        return
    cs = replace(CS, num_elements=m, heading_model=model)
    g = reflected_gain(uav, [yaw], mt, bs, _theta(uav, [yaw], mt, bs, cs, model), cs)
    d1, d2 = np.linalg.norm(uav - bs), np.linalg.norm(mt - uav)
    expected = m * np.sqrt(from_db(10) * d1 ** -2.5) * np.sqrt(from_db(10) * d2 ** -2.5)
    assert abs(g[0]) == pytest.approx(expected, rel=1e-9)
    assert coherent_amplitude(uav, mt, bs, cs)[0] == pytest.approx(expected, rel=1e-12)


@settings(max_examples=60, deadline=None)
@given(xyz, xyz, xyz, st.floats(-np.pi, np.pi))
def test_wrong_sign_or_heading_loses_the_gain(uav, mt, bs, yaw):
    uav, mt, bs = np.array([uav]), np.array([mt]), np.array(bs)
    if min(np.linalg.norm(uav - bs), np.linalg.norm(uav - mt)) < 1.0:
        return
    cs = replace(CS, num_elements=512)
    full = coherent_amplitude(uav, mt, bs, cs)[0]
    phi_in, phi_out = direction_cosines(uav, [yaw], bs, mt)
    dphi = float(phi_in[0] - phi_out[0])
    # a wrong sign turns the per-element phase 2 pi d dphi / lambda = pi dphi into -pi dphi:
    # still coherent only when dphi is an integer (no phase at all, or a grating lobe)
    if abs(dphi - round(dphi)) > 0.01:
        wrong = phase_shifts(512, 0.005, 0.01, phi_out, phi_in)
        assert abs(reflected_gain(uav, [yaw], mt, bs, wrong, cs)[0]) < 0.5 * full
    # phases computed for a heading off by 0.3 rad: the geometry-correct model loses the gain
    # unless both links are (nearly) vertical or symmetric about the axis change
    off = _theta(uav, [yaw + 0.3], mt, bs, cs)
    phi_in2, phi_out2 = direction_cosines(uav, [yaw + 0.3], bs, mt)
    change = (phi_in2 - phi_out2)[0] - dphi      # per-element error pi * change
    if abs(change / 2 - round(change / 2)) > 0.005:
        assert abs(reflected_gain(uav, [yaw], mt, bs, off, cs)[0]) < 0.5 * full


def test_geometric_vs_paper_model():
    uav = np.array([[0.0, 0, 100]])
    bs = np.array([-200.0, 0, 30])
    mt = np.array([[60.0, 0, 1.5]])
    # heading along x: the in-plane geometry gives phi = the x component of the unit vectors
    pin, pout = direction_cosines(uav, [0.0], bs, mt)
    u_in = (uav[0] - bs) / np.linalg.norm(uav[0] - bs)
    u_out = (mt[0] - uav[0]) / np.linalg.norm(mt[0] - uav[0])
    assert (pin[0], pout[0]) == pytest.approx((u_in[0], u_out[0]))
    # heading along y: both links perpendicular to the array, phi = 0
    pin, pout = direction_cosines(uav, [np.pi / 2], bs, mt)
    assert (pin[0], pout[0]) == pytest.approx((0.0, 0.0), abs=1e-12)
    # the paper's form: horizontal / full distance, heading-independent
    p1 = direction_cosines(uav, [0.0], bs, mt, 'paper')
    p2 = direction_cosines(uav, [1.0], bs, mt, 'paper')
    assert p1[0][0] == p2[0][0] == pytest.approx(200 / np.linalg.norm(uav[0] - bs))
    with pytest.raises(RisouavError):
        direction_cosines(uav, [0.0], bs, mt, 'bogus')


def test_snr_grows_20log10_M():
    rng = np.random.default_rng(3)
    uav = rng.uniform([-100, -100, 40], [100, 100, 120], (20, 3))
    yaw = rng.uniform(-np.pi, np.pi, 20)
    mt = np.column_stack([rng.uniform(-100, 100, (20, 2)), np.full(20, 1.5)])
    bs = np.array([-150.0, 20, 50])
    prev = None
    for m in (16, 64, 256, 1024):
        cs = replace(CS, num_elements=m)
        s = snr(uav, yaw, mt, bs, _theta(uav, yaw, mt, bs, cs), 30.0, cs)
        np.testing.assert_allclose(s, snr_coherent(uav, mt, bs, 30.0, cs), rtol=1e-9)
        if prev is not None:
            np.testing.assert_allclose(db(s) - db(prev), 20 * np.log10(4), atol=1e-8)
        prev = s


def test_snr_numbers_at_paper_settings():
    # 30 dBm, -80 dBm noise, rho 10 dB, gamma 2.5, M 256 at d1 = 300 m, d2 = 100 m:
    # SNR = 1 W * (256 * 10)^2 / (3e4)^2.5 / 1e-11 W
    uav = np.array([[0.0, 0.0, 100.0]])
    bs = np.array([-300.0, 0.0, 100.0])
    mt = np.array([[0.0, 0.0, 0.0]])
    expected = (256 * 10) ** 2 / (3e4) ** 2.5 / 1e-11
    assert snr_coherent(uav, mt, bs, 30.0, CS)[0] == pytest.approx(expected, rel=1e-12)
    assert db(expected) > 60          # far above SNR_min = 1 (0 dB)
    assert achievable_rate(np.array([0.0, 1.0, 3.0])).tolist() == [0.0, 1.0, 2.0]


def test_direct_link_adds_to_the_reflected_path():
    rng = np.random.default_rng(5)
    g = rayleigh_direct_gain(np.full(200000, 10.0), 10.0, 2.0, rng)
    # E|g|^2 = rho d^-gamma for a unit-variance CSCG draw
    assert np.mean(np.abs(g) ** 2) == pytest.approx(0.1, rel=0.02)
    g2 = rayleigh_direct_gain(np.full(5, 10.0), 10.0, 2.0, np.random.default_rng(5))
    np.testing.assert_array_equal(g2, g[:5])      # reproducible from the seed
    uav, mt, bs = np.array([[0.0, 0, 80]]), np.array([[30.0, 0, 1.5]]), np.array([-100.0, 0, 40])
    th = _theta(uav, [0.0], mt, bs, CS)
    h = reflected_gain(uav, [0.0], mt, bs, th, CS)[0]
    s = snr(uav, [0.0], mt, bs, th, 30.0, CS, g_direct=h)     # in phase: 4x the power
    assert s[0] == pytest.approx(4 * snr_coherent(uav, mt, bs, 30.0, CS)[0], rel=1e-9)


def test_link_gains_shapes_and_steering_vector():
    sv = steering_vector(8, 0.005, 0.01, np.array([0.5, -1.0]))
    assert sv.shape == (2, 8)
    np.testing.assert_allclose(sv[0, 1], np.exp(-1j * np.pi * 0.5))
    g_in, g_out = link_gains(np.zeros((3, 3)) + [0, 0, 50], np.zeros(3), np.ones((3, 3)),
                             np.array([10.0, 0, 10]), CS)
    assert g_in.shape == g_out.shape == (3, 256)
    with pytest.raises(RisouavError, match='coincides'):
        direction_cosines(np.array([[1.0, 1, 1]]), [0.0], np.array([1.0, 1, 1]),
                          np.array([[0.0, 0, 0]]))
