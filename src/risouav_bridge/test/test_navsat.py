"""
Georeferenced flight: PX4's map projection, the sim's global position and the bridge's fixes.

Every expected value comes from outside the code under test: PROJ's spherical azimuthal
equidistant projection (+proj=aeqd +R=6371000, PX4's model), PROJ's geocentric CRS with the
ECEF -> ENU rotation written out in test/geo_oracle (the exact frame), closed forms (radii
of curvature) and sensor_msgs' own constants. The node tests run the real risouav_sim and
mavlink_bridge processes (hold `flock /tmp/risouav_e2e.lock`).
"""

import math
import os
import pathlib
import shutil
import sys
import types

from geo_oracle import to_enu, to_geodetic
import numpy as np
from pymavlink.dialects.v20 import common as mavlink2
from pyproj import Transformer
import pytest
from risouav_bridge.mavlink import navsat, px4
from risouav_bridge.sim.main import build_parser, config_from_args, scenario_defaults
from risouav_bridge.sim.telemetry import TelemetryStreams

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from test_bridge_helpers import procs, RosProbe, start_pair  # noqa: E402, F401, I100

ROOT = pathlib.Path(__file__).resolve().parents[3]
ORIGIN = (60.1699, 24.9384, 25.0)    # Helsinki: lat, lon (deg), ellipsoidal height (m)
A, F = 6378137.0, 1 / 298.257223563
E2 = F * (2 - F)


def enu_independent(lat, lon, h, origin=ORIGIN):
    """ENU (m) of WGS84 points through PROJ's ECEF and the rotation (test/geo_oracle)."""
    return to_enu(lat, lon, h, origin)


def geodetic_independent(enu, origin=ORIGIN):
    """WGS84 (lat, lon, h) of ENU points (the inverse of enu_independent)."""
    return to_geodetic(enu, origin)


def scenario_with_origin(directory, origin=ORIGIN):
    """Copy maps/dense_urban to directory with `origin` added; return its path."""
    dst = pathlib.Path(directory) / 'dense_urban_geo'
    shutil.copytree(ROOT / 'maps' / 'dense_urban', dst)
    with open(dst / 'scenario.yaml', 'a') as f:
        f.write(f'\norigin: {{lat: {origin[0]}, lon: {origin[1]}, alt: {origin[2]}}}\n')
    return dst


PATCH = [(n, e) for n in np.linspace(-1000, 1000, 9) for e in np.linspace(-1000, 1000, 9)]


# ---- PX4's map projection ----------------------------------------------------------------

def test_px4_projection_is_projs_spherical_aeqd():
    aeqd = Transformer.from_pipeline(
        f'+proj=pipeline +step +inv +proj=aeqd +R=6371000 +lat_0={ORIGIN[0]} '
        f'+lon_0={ORIGIN[1]}')   # east, north (m) -> lon, lat (deg)
    proj = px4.MapProjection(ORIGIN[0], ORIGIN[1])
    for n, e in PATCH:
        lon, lat = aeqd.transform(e, n)
        got = proj.reproject(n, e)
        assert got == pytest.approx((lat, lon), abs=1e-11)   # ~1 micrometre
        assert proj.project(lat, lon) == pytest.approx((n, e), abs=1e-6)
    # hand value: along the meridian the arc is x / R
    assert proj.reproject(1000.0, 0.0) == pytest.approx(
        (ORIGIN[0] + math.degrees(1000.0 / 6371000.0), ORIGIN[1]), abs=1e-12)
    lat, lon, alt = px4.local_to_global(1000.0, 0.0, -10.0, *ORIGIN)
    assert (lat, lon, alt) == pytest.approx(proj.reproject(1000.0, 0.0) + (ORIGIN[2] + 10,))


def test_px4_projection_against_the_exact_enu_frame():
    """PX4's sphere is off the ellipsoid by R_curvature / R - 1: measured, not < 0.1 m."""
    proj = px4.MapProjection(ORIGIN[0], ORIGIN[1])
    s2 = math.sin(math.radians(ORIGIN[0])) ** 2
    m = A * (1 - E2) / (1 - E2 * s2) ** 1.5   # meridian radius of curvature
    nr = A / math.sqrt(1 - E2 * s2)            # prime vertical
    errors = []
    for n, e in PATCH:
        lat, lon = proj.reproject(n, e)
        east, north, _ = enu_independent(lat, lon, ORIGIN[2])
        errors.append(math.hypot(east - e, north - n))
        # first-order: distances scale by the radii of curvature over PX4's R
        assert north - n == pytest.approx(n * (m / 6371000.0 - 1), abs=0.05)
        assert east - e == pytest.approx(e * (nr / 6371000.0 - 1), abs=0.05)
    # at 60.17 N: +2.0 m north and +3.7 m east per km; 4.2 m at the patch corners
    assert 4.0 < max(errors) < 4.4


# ---- the sim's global position -----------------------------------------------------------

class FakeLink:
    """What TelemetryStreams needs of a link: an encoder and send()."""

    def __init__(self):
        self.mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        self.sent = []

    def send(self, msg):
        self.sent.append(msg)


def fake_vehicle(p, home_local, home_geo=ORIGIN):
    """Make the fields of a sim vehicle that the global position messages read."""
    dyn = types.SimpleNamespace(p=np.asarray(p, float), velocity=np.zeros(3), theta=0.3)
    return types.SimpleNamespace(dyn=dyn, gps=types.SimpleNamespace(value=np.zeros(3)),
                                 home_geo=home_geo, home_local=np.asarray(home_local, float))


@pytest.mark.parametrize('p', [(0.0, 0.0, 0.0), (350.0, 210.0, 80.0), (-1000.0, 1000.0, 5.0)])
def test_sim_global_position_is_the_exact_geodetic_position(p):
    veh = fake_vehicle(p, (10.0, -8.0, 0.0))
    streams = TelemetryStreams(veh, FakeLink())
    g = streams._msg_global_position_int(1.0)
    lat, lon, h = geodetic_independent(p)
    assert abs(g.lat - lat * 1e7) <= 0.5 + 1e-3 and abs(g.lon - lon * 1e7) <= 0.5 + 1e-3
    assert abs(g.alt - h * 1000) <= 0.5 + 1e-3             # mm; geoid separation 0
    assert g.relative_alt == round(p[2] * 1000)
    hp = streams._msg_home_position(1.0)
    lat, lon, h = geodetic_independent((10.0, -8.0, 0.0))
    assert (hp.latitude, hp.longitude, hp.altitude) == (round(lat * 1e7), round(lon * 1e7),
                                                        round(h * 1000))
    assert (hp.x, hp.y, hp.z) == (-8.0, 10.0, 0.0)          # NED


def test_sim_home_follows_the_scenario_origin(tmp_path):
    parser = build_parser()
    parser.set_defaults(**scenario_defaults(scenario_with_origin(tmp_path)))
    assert config_from_args(parser.parse_args([])).home == ORIGIN
    plain = build_parser()
    plain.set_defaults(**scenario_defaults(ROOT / 'maps' / 'dense_urban'))
    assert config_from_args(plain.parse_args([])).home == (47.397742, 8.545594, 488.0)
    parser.set_defaults(**scenario_defaults(scenario_with_origin(tmp_path / 'b')))
    assert config_from_args(parser.parse_args(['--home-alt', '3'])).home[2] == 3.0


# ---- navsat -------------------------------------------------------------------------------

def test_navsat_constants_are_the_messages():
    from sensor_msgs.msg import NavSatFix, NavSatStatus
    assert (navsat.STATUS_NO_FIX, navsat.STATUS_FIX) == (NavSatStatus.STATUS_NO_FIX,
                                                         NavSatStatus.STATUS_FIX)
    assert navsat.SERVICE_GPS == NavSatStatus.SERVICE_GPS
    assert navsat.COVARIANCE_TYPE_UNKNOWN == NavSatFix.COVARIANCE_TYPE_UNKNOWN


def test_fix_from_global_position_int_hand_values():
    fix = navsat.fix_from_global_position_int(601699000, 249384000, 25500, 17.75)
    assert (fix.latitude, fix.longitude) == pytest.approx((60.1699, 24.9384), abs=1e-12)
    assert fix.altitude == pytest.approx(25.5 + 17.75)      # AMSL + N = ellipsoidal
    assert fix.status == 0 and fix.service == 1 and fix.position_covariance_type == 0
    assert fix.position_covariance == (0.0,) * 9
    assert navsat.fix_from_global_position_int(-337000000, -1800000000, 0).longitude == -180.0
    for bad in ((0, 0, 0), (900000001, 0, 0), (0, 1800000001, 0)):
        assert navsat.fix_from_global_position_int(*bad) is None


def test_fix_from_enu_is_the_exact_geodetic_position():
    from risouav_planner.geo import EnuFrame, GeoOrigin
    frame = EnuFrame(GeoOrigin(*ORIGIN))
    for p in ((0.0, 0.0, 1.5), (280.0, 140.0, 1.5), (-900.0, 700.0, 1.5)):
        fix = navsat.fix_from_enu(frame, p)
        lat, lon, h = geodetic_independent(p)
        assert (fix.latitude, fix.longitude) == pytest.approx((lat, lon), abs=1e-10)
        assert fix.altitude == pytest.approx(h, abs=1e-6)
        assert fix.service == navsat.SERVICE_NONE and fix.status == navsat.STATUS_FIX
    assert navsat.fix_from_enu(frame, (math.nan, 0.0, 0.0)) is None


# ---- the real processes ------------------------------------------------------------------

def _fix_probe(probe):
    from sensor_msgs.msg import NavSatFix
    from risouav_msgs.msg import AmbulanceState
    fixes = {'uav': [], 'ambulance': []}
    probe.node.create_subscription(NavSatFix, 'uav/fix', fixes['uav'].append, 50)
    probe.node.create_subscription(NavSatFix, 'ambulance/fix', fixes['ambulance'].append, 50)
    amb = probe.node.create_publisher(AmbulanceState, 'ambulance/state', 10)
    return fixes, amb, AmbulanceState


def test_bridge_publishes_the_fixes_of_the_uav_and_the_ambulance(procs, tmp_path):  # noqa
    scen = scenario_with_origin(tmp_path)
    sim, bridge, _ = start_pair(procs, ['--scenario', str(scen), '--gps-noise', '0.2'],
                                [f'scenario:={scen}'])
    bridge.wait_for('NavSatFix on /uav/fix and /ambulance/fix', 10)
    assert 'home=60.1699000,24.9384000,25.00' in sim.wait_for('risouav_sim ready', 5)
    probe = RosProbe(int(procs.env['ROS_DOMAIN_ID']))
    try:
        fixes, amb, AmbulanceState = _fix_probe(probe)
        probe.wait(lambda: len(fixes['uav']) >= 100 and len(probe.states) >= 60, 60,
                   'uav/fix and vehicle_state')
        f = fixes['uav'][-1]
        assert f.header.frame_id == 'uav' and f.status.status == 0 and f.status.service == 1
        assert f.position_covariance_type == 0 and list(f.position_covariance) == [0.0] * 9
        # stamps are the bridge's receipt times: increasing, near the state's
        stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in fixes['uav']]
        assert all(b >= a for a, b in zip(stamps, stamps[1:]))
        st = [(s.header.stamp.sec + s.header.stamp.nanosec * 1e-9,
               s.position.x, s.position.y, s.position.z) for s in probe.states]
        st = np.array(st)
        errs = []
        for m, t in zip(fixes['uav'], stamps):
            if st[0, 0] <= t <= st[-1, 0]:
                enu = enu_independent(m.latitude, m.longitude, m.altitude)
                want = [np.interp(t, st[:, 0], st[:, k]) for k in (1, 2, 3)]
                errs.append(np.linalg.norm(enu - want))
        # on the ground at the start, with 0.2 m of GPS noise moving both estimates alike
        assert len(errs) > 50 and max(errs) < 0.15, max(errs)
        assert np.abs(st[-1, 1:3] - [0.0, -8.0]).max() < 3.0   # dense_urban's start
        msg = AmbulanceState(route_id='A-B')
        msg.header.stamp.sec, msg.header.stamp.nanosec = 1234, 500
        msg.header.frame_id = 'map'
        msg.position.x, msg.position.y, msg.position.z = 280.0, 140.0, 1.5
        probe.wait(lambda: amb.get_subscription_count() > 0, 10, 'the bridge on ambulance/state')
        amb.publish(msg)
        probe.wait(lambda: fixes['ambulance'], 10, 'ambulance/fix')
        a = fixes['ambulance'][-1]
        lat, lon, h = geodetic_independent((280.0, 140.0, 1.5))
        assert (a.latitude, a.longitude) == pytest.approx((lat, lon), abs=1e-10)
        assert a.altitude == pytest.approx(h, abs=1e-6)
        assert (a.header.stamp.sec, a.header.stamp.nanosec) == (1234, 500)
        assert a.header.frame_id == 'ambulance' and a.status.status == 0
        assert a.status.service == 0 and a.position_covariance_type == 0
    finally:
        probe.close()


def test_no_origin_no_fix(procs):  # noqa: F811
    scen = ROOT / 'maps' / 'dense_urban'
    sim, bridge, _ = start_pair(procs, ['--scenario', str(scen)], [f'scenario:={scen}'])
    bridge.wait_for('no scenario origin: no NavSatFix published', 10)
    probe = RosProbe(int(procs.env['ROS_DOMAIN_ID']))
    try:
        fixes, _, _ = _fix_probe(probe)
        probe.wait(lambda: len(probe.states) >= 30, 30, 'vehicle_state')
        probe.spin(1.0)
        assert fixes == {'uav': [], 'ambulance': []}
        assert probe.node.count_publishers('/uav/fix') == 0
    finally:
        probe.close()
    assert bridge.output.count('no scenario origin') == 1
