"""
End to end, georeferenced: `risouav mission` on a scenario with an origin, its MCAP read back.

The UAV's recorded NavSatFix (/uav/fix), converted to ENU through the origin by PROJ's
geocentric CRS and the ECEF -> ENU rotation written out here (not risouav_planner.geo), must
lie within 1 m of the recorded ENU position (/vehicle_state, interpolated to the fix's stamp)
for the whole flight; the ambulance's (/ambulance/fix) within 1 m of its /ambulance/state of
the same stamp. The scenario: the shipped real city, maps/helsinki.
"""

import glob
import json
import os
import pathlib
import subprocess
import time

from geo_oracle import to_enu
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import pytest
from risouav_planner.scenario import load_scenario

ROOT = pathlib.Path(__file__).resolve().parents[1]
REAL_CITY = ROOT / 'maps' / 'helsinki'   # OpenStreetMap, with an origin
TOLERANCE = 1.0   # m
# In real time (no --speed): both topics are stamped on receipt, and on sim time receipt
# stamps are quantised to the /clock period (40 ms of sim time: 0.5 m at 12 m/s), which is
# not the geodesy this test checks (measured at --speed 4: p95 within it, max 1.9 m).
LOS_TARGET = 0.99

pytestmark = pytest.mark.e2e


def fix_enu(lat, lon, h, origin):
    """ENU (m) of WGS84 fixes (geo_oracle: not risouav_planner.geo)."""
    return to_enu(lat, lon, h, (origin.lat, origin.lon, origin.alt))


def read_bag(record, topics):
    """Return {topic: [(stamp s, msg)]} of the recording's MCAP files (mcap / mcap_ros2)."""
    out = {t: [] for t in topics}
    files = sorted(glob.glob(os.path.join(record, '*.mcap'))) or [record]
    for path in files:
        with open(path, 'rb') as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            for _, channel, _, msg in reader.iter_decoded_messages(topics=topics):
                s = msg.header.stamp
                out[channel.topic].append((s.sec + s.nanosec * 1e-9, msg))
    for series in out.values():
        series.sort(key=lambda item: item[0])
    return out


def test_georeferenced_mission_fixes_match_the_enu_flight(tmp_path):
    scen = REAL_CITY
    scenario = load_scenario(scen)
    origin = scenario.origin
    assert origin is not None, f'{scen} has no origin'
    out = tmp_path / 'mission'
    record = tmp_path / 'bag'
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1',
               ROS_DOMAIN_ID=str(150 + (os.getpid() + int(time.time())) % 40))
    t0 = time.monotonic()
    proc = subprocess.run(['risouav', 'mission', str(scen), '--out', str(out), '--seed', '0',
                           '--record', str(record)], env=env, stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, text=True, timeout=1500)
    wall = time.monotonic() - t0
    assert proc.returncode == 0, proc.stdout[-5000:]
    report = json.loads((out / 'mission.json').read_text())
    bag = read_bag(str(record), ['/uav/fix', '/vehicle_state', '/ambulance/fix',
                                 '/ambulance/state'])
    assert all(bag.values()), {t: len(v) for t, v in bag.items()}

    # the flight: from the ambulance leaving R[0] until it arrives
    moving = [t for t, m in bag['/ambulance/state'] if (m.route_time > 0 or m.speed > 0)
              and not m.finished]
    start, end = moving[0], moving[-1]
    st = np.array([(t, m.position.x, m.position.y, m.position.z)
                   for t, m in bag['/vehicle_state']])
    fixes = [(t, m) for t, m in bag['/uav/fix'] if start <= t <= end
             and st[0, 0] <= t <= st[-1, 0]]
    assert len(fixes) > 30 * (end - start), f'{len(fixes)} fixes in {end - start:.0f} s'
    f0 = fixes[0][1]
    assert f0.header.frame_id == 'uav' and f0.status.status == 0 and f0.status.service == 1
    assert f0.position_covariance_type == 0
    t = np.array([s for s, _ in fixes])
    enu = fix_enu([m.latitude for _, m in fixes], [m.longitude for _, m in fixes],
                  [m.altitude for _, m in fixes], origin)
    want = np.stack([np.interp(t, st[:, 0], st[:, k]) for k in (1, 2, 3)], axis=-1)
    err = np.linalg.norm(enu - want, axis=1)
    flown = float(np.sum(np.linalg.norm(np.diff(want[:, :2], axis=0), axis=1)))

    states = {t: m for t, m in bag['/ambulance/state']}
    amb = [(states[t], m) for t, m in bag['/ambulance/fix'] if t in states]
    assert len(amb) >= 0.9 * len(bag['/ambulance/state']), (len(amb), len(states))
    a_enu = fix_enu([m.latitude for _, m in amb], [m.longitude for _, m in amb],
                    [m.altitude for _, m in amb], origin)
    a_want = np.array([[s.position.x, s.position.y, s.position.z] for s, _ in amb])
    a_err = np.linalg.norm(a_enu - a_want, axis=1)

    figures = {'scenario': scenario.name, 'origin': [origin.lat, origin.lon, origin.alt],
               'fixes': len(fixes), 'flight_s': round(end - start, 1),
               'flown_m': round(flown, 1), 'max_range_m': round(float(
                   np.linalg.norm(want[:, :2], axis=1).max()), 1),
               'uav_fix_err_max_m': round(float(err.max()), 3),
               'uav_fix_err_p95_m': round(float(np.percentile(err, 95)), 3),
               'uav_fix_err_p50_m': round(float(np.percentile(err, 50)), 3),
               'ambulance_fix_err_max_m': round(float(a_err.max()), 6),
               'los_fraction': report['los_fraction'], 'slots_flown': report['slots_flown'],
               'completed': report['completed'], 'wall_s': round(wall)}
    print('georeferenced mission:', json.dumps(figures))
    (tmp_path / 'geo_figures.json').write_text(json.dumps(figures))
    assert err.max() < TOLERANCE, figures
    assert a_err.max() < TOLERANCE, figures
    assert report['completed'], figures
    assert report['los_fraction'] >= LOS_TARGET, figures
    assert report['slots_flown'] > 0, figures
