"""The simulated vehicle's model (eq. (1)) and controller, without sockets."""

import math

from hypothesis import given, settings, strategies as st
import numpy as np
from pymavlink.dialects.v20 import common as mavlink2
import pytest
from risouav_bridge.mavlink.link import MavlinkLink
from risouav_bridge.sim import airframe as sv
from risouav_bridge.sim.config import SimConfig, sim_limits
from risouav_bridge.sim.main import build_parser, config_from_args, scenario_defaults
from risouav_bridge.sim.vehicle import SimVehicle
from risouav_planner.energy import propulsion_power
from risouav_planner.scenario import load_scenario


@settings(max_examples=30, deadline=None)
@given(st.floats(-50, 50), st.floats(-50, 50), st.floats(3, 30), st.floats(-3, 3))
def test_limits_of_eq1_and_eq14_hold_along_any_flight(x, y, z, yaw):
    lim = sim_limits(v_max=5.0, u_max=2.0, w_max=1.0, v_dot_max=2.0, u_dot_max=1.0,
                     w_dot_max=2.0)
    dyn = sv.Dynamics(lim, [0.0, 0.0, 0.0])
    ctrl = sv.PositionController()
    target = sv.Target([x, y, z], yaw=yaw)
    dt = 0.01
    prev = (dyn.v, dyn.u, dyn.omega)
    for _ in range(400):
        dyn.step(dt, *ctrl.command(dyn, target, dt))
        assert 0.0 <= dyn.v <= lim.v_max + 1e-9
        assert abs(dyn.u) <= lim.u_max + 1e-9 and abs(dyn.omega) <= lim.w_max + 1e-9
        assert abs(dyn.v - prev[0]) <= lim.v_dot_max * dt + 1e-9
        assert abs(dyn.u - prev[1]) <= lim.u_dot_max * dt + 1e-9
        assert abs(dyn.omega - prev[2]) <= lim.w_dot_max * dt + 1e-9
        assert dyn.p[2] >= 0.0
        prev = (dyn.v, dyn.u, dyn.omega)


def test_motion_is_along_the_heading():
    dyn = sv.Dynamics(sim_limits(), [0.0, 0.0, 5.0], yaw=0.3, ground_z=0.0)
    for _ in range(100):
        dyn.step(0.01, 2.0, 0.0, 0.0)
    d = dyn.p[:2]
    assert abs(math.atan2(d[1], d[0]) - 0.3) < 1e-9


def test_controller_reaches_a_point_and_yaw():
    dyn = sv.Dynamics(sim_limits(), [0.0, 0.0, 5.0], ground_z=0.0)
    ctrl = sv.PositionController()
    target = sv.Target([10.0, -5.0, 8.0], yaw=1.0)
    for _ in range(3000):
        dyn.step(0.01, *ctrl.command(dyn, target, 0.01))
    assert np.linalg.norm(dyn.p - target.position) < 0.3
    assert abs(dyn.theta - 1.0) < 0.05


def test_controller_lags_a_step_realistically():
    """A 10 m step is not reached in 1 s (accel limits), but within 10 s."""
    dyn = sv.Dynamics(sim_limits(), [0.0, 0.0, 5.0], ground_z=0.0)
    ctrl = sv.PositionController()
    target = sv.Target([10.0, 0.0, 5.0])
    for k in range(1000):
        dyn.step(0.01, *ctrl.command(dyn, target, 0.01))
        if k == 99:
            assert dyn.p[0] < 3.0
    assert abs(dyn.p[0] - 10.0) < 0.3


def test_wind_is_rejected_by_the_integrator():
    dyn = sv.Dynamics(sim_limits(), [0.0, 0.0, 5.0], ground_z=0.0)
    ctrl = sv.PositionController()
    target = sv.Target([0.0, 0.0, 5.0])
    wind = np.array([1.0, 0.5, 0.0])
    for _ in range(6000):
        dyn.step(0.01, *ctrl.command(dyn, target, 0.01), wind=wind)
    assert np.linalg.norm(dyn.p - target.position) < 0.6


def test_battery_drains_with_the_propulsion_power_model():
    bat = sv.Battery(10.0, propulsion_power)
    bat.step(60.0, 0.0, 0.0, armed=True, in_air=True)
    assert math.isclose(bat.consumed_j, 60.0 * float(propulsion_power(0.0, 0.0)))
    assert 0.0 < bat.remaining < 1.0 and bat.voltage < 16.8
    bat.step(60.0, 0.0, 0.0, armed=False, in_air=False)
    assert math.isclose(bat.consumed_j, 60.0 * float(propulsion_power(0.0, 0.0)))


def test_noise_is_seeded():
    a = sv.GaussMarkov(np.random.default_rng(4), 1.0, 2.0)
    b = sv.GaussMarkov(np.random.default_rng(4), 1.0, 2.0)
    assert np.array_equal([a.step(0.01) for _ in range(5)], [b.step(0.01) for _ in range(5)])


def test_settings_the_sim_cannot_run_with_are_refused():
    with pytest.raises(ValueError, match='v_dot_max'):
        sim_limits(v_dot_max=0.0)
    with pytest.raises(ValueError, match='failsafe'):
        SimConfig(failsafe='crash')
    with pytest.raises(ValueError, match='100 Hz'):
        SimConfig(rate=50.0)


def test_scenario_gives_its_limits_and_start_and_options_still_win(maps_dir):
    path = str(maps_dir / 'dense_urban')
    parser = build_parser()
    parser.set_defaults(**scenario_defaults(path))
    cfg = config_from_args(parser.parse_args(['--v-max', '4.5']))
    lim = load_scenario(path).limits
    assert cfg.limits.v_max == 4.5
    assert (cfg.limits.u_max, cfg.limits.w_max, cfg.limits.w_dot_max) == \
        (lim.u_max, lim.w_max, lim.w_dot_max)
    assert cfg.start[2] == 0.0 and cfg.start[:2] == tuple(load_scenario(path).uav_start[:2])


def test_estimate_fault_nan_then_frozen_then_back():
    """An estimate fault as the bridge sees it on the wire, decoded by pymavlink."""
    link = MavlinkLink('udpout:127.0.0.1:9', 1, 1)
    sim = SimVehicle(link, log=lambda s: None)
    parser = mavlink2.MAVLink(None)

    def wire(t):
        buf = sim.streams._msg_local_position_ned(t).pack(link.mav)
        return parser.decode(bytearray(buf))
    try:
        good = wire(1.0)
        sim.streams.fail_estimate('nan', 1.0, 2.0)
        bad = wire(2.9)
        assert bad.time_boot_ms == 2900 and all(math.isnan(v) for v in (bad.x, bad.y, bad.z))
        back = wire(3.0)
        assert back.time_boot_ms == 3000 and math.isfinite(back.x)
        sim.streams.fail_estimate('frozen', 3.0, 1.0)
        frozen = wire(3.5)
        assert (frozen.time_boot_ms, frozen.x, frozen.y, frozen.z) == \
            (back.time_boot_ms, back.x, back.y, back.z)
        assert wire(4.1).time_boot_ms == 4100 and good.time_boot_ms == 1000
    finally:
        link.close()
