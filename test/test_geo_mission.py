"""
End to end, georeferenced: `risouav mission` on a scenario with an origin, its MCAP read back.

The UAV's recorded NavSatFix (/uav/fix), converted to ENU through the origin by PROJ's
geocentric CRS and the ECEF -> ENU rotation written out here (not risouav_planner.geo), must
lie within 0.1 m of the recorded ENU position (/vehicle_state, interpolated on the vehicle's own
time_boot) for the whole flight; the ambulance's (/ambulance/fix) within 0.1 m of its
/ambulance/state of the same stamp. The scenario: the shipped real city, maps/helsinki, at the
test speed (--speed 4).

Each fix is the bridge's conversion of one GLOBAL_POSITION_INT of the vehicle, in order: the
fixes are paired with a run of those frames in the recorded /mavlink/raw (decoded by
pymavlink), whose time_boot_ms says when the vehicle was there. Receipt stamps would not do on
sim time: they are quantised to the 40 ms /clock period (0.5 m at 12 m/s), which is not the
geodesy this test checks.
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
from pymavlink.dialects.v20 import common as mavlink2
import pytest
from risouav_fixtures import SPEED_ARGS
from risouav_msgs.msg import MavlinkPacket
from risouav_planner.scenario import load_scenario

ROOT = pathlib.Path(__file__).resolve().parents[1]
REAL_CITY = ROOT / 'maps' / 'helsinki'   # OpenStreetMap, with an origin
# m: each fix against the position of its own frame's time; the frames carry 1e-7 deg (1.1 cm)
# and mm (measured: max 1.1-1.6 cm over 3,872 fixes). Receipt stamps needed 1 m.
TOLERANCE = 0.1
LOS_TARGET = 0.99
FIX_RATE = 10.0   # Hz: mavlink_bridge global_position_rate (its default)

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


def boot_times_of_fixes(raw, fixes):
    """
    The vehicle's time_boot (s) of each fix: that of the GLOBAL_POSITION_INT it was made from.

    The bridge makes one fix per GLOBAL_POSITION_INT it receives from the vehicle, in order,
    except for the first few, received before its clock ran; so the fixes are the frames'
    sequence from some offset on. The offset is the one at which every fix's latitude and
    longitude are its frame's (1e-7 deg integers); there must be one.
    """
    parser = mavlink2.MAVLink(None)
    frames = []
    for _, m in raw:
        if m.direction != MavlinkPacket.RX or \
                m.msgid != mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            continue
        msg = parser.decode(bytearray(m.data))
        if msg.get_srcSystem() == 1 and msg.get_srcComponent() == 1:
            frames.append((msg.lat, msg.lon, msg.time_boot_ms * 1e-3))
    ll = [(round(m.latitude * 1e7), round(m.longitude * 1e7)) for _, m in fixes]
    for k in range(len(frames) - len(ll) + 1):
        if all(f[:2] == x for f, x in zip(frames[k:], ll)):
            return [f[2] for f in frames[k:k + len(ll)]]
    raise AssertionError(f'{len(ll)} fixes are no run of the {len(frames)} '
                         'GLOBAL_POSITION_INT frames received')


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
                           '--record', str(record), *SPEED_ARGS], env=env,
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                          timeout=1500)
    wall = time.monotonic() - t0
    assert proc.returncode == 0, proc.stdout[-5000:]
    report = json.loads((out / 'mission.json').read_text())
    bag = read_bag(str(record), ['/uav/fix', '/vehicle_state', '/ambulance/fix',
                                 '/ambulance/state', '/mavlink/raw'])
    assert all(bag.values()), {t: len(v) for t, v in bag.items()}

    # the flight: from the ambulance leaving R[0] until it arrives
    moving = [t for t, m in bag['/ambulance/state'] if (m.route_time > 0 or m.speed > 0)
              and not m.finished]
    start, end = moving[0], moving[-1]
    # every fix, with the vehicle's time_boot of the GLOBAL_POSITION_INT it was made from
    boot = boot_times_of_fixes(bag['/mavlink/raw'], bag['/uav/fix'])
    st = np.array([(m.time_boot, m.position.x, m.position.y, m.position.z)
                   for _, m in bag['/vehicle_state'] if m.time_boot > 0])
    st = st[np.unique(st[:, 0], return_index=True)[1]]   # one row per estimate, in time order
    fixes = [(b, m) for b, (t, m) in zip(boot, bag['/uav/fix']) if start <= t <= end
             and st[0, 0] <= b <= st[-1, 0]]
    # a fix for each GLOBAL_POSITION_INT, which the bridge asks for at its global_position_rate
    assert len(fixes) > 0.9 * FIX_RATE * (end - start), \
        f'{len(fixes)} fixes in {end - start:.0f} s'
    f0 = fixes[0][1]
    assert f0.header.frame_id == 'uav' and f0.status.status == 0 and f0.status.service == 1
    assert f0.position_covariance_type == 0
    t = np.array([b for b, _ in fixes])
    enu = fix_enu([m.latitude for _, m in fixes], [m.longitude for _, m in fixes],
                  [m.altitude for _, m in fixes], origin)
    want = np.stack([np.interp(t, st[:, 0], st[:, k]) for k in (1, 2, 3)], axis=-1)
    err = np.linalg.norm(enu - want, axis=1)
    flown = float(np.sum(np.linalg.norm(np.diff(want[:, :2], axis=0), axis=1)))

    # the ambulance's fixes: one per report from when the bridge is up (at --speed 4 the
    # ambulance reports from its start pose for about 20 s of sim time before that)
    a_fix = bag['/ambulance/fix']
    states = {t: m for t, m in bag['/ambulance/state'] if a_fix[0][0] <= t <= a_fix[-1][0]}
    amb = [(states[t], m) for t, m in a_fix if t in states]
    assert len(amb) >= 0.9 * len(states), (len(amb), len(states))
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
