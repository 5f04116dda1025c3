"""
Fault matrix (issue 13): each fault injected into a real `risouav mission`, and what it did.

`python bench/run.py faults` (part of `make bench`; about 30 missions of ~2 min each, flown
with --no-land). RISOUAV_FAULTS=quick runs 3 rows (a 2 s link cut mid-route, SIGKILL of
receding_horizon and of mavlink_bridge); RISOUAV_FAULTS=mid the cuts at 25 s only, the
estimate faults and the kills. Rows: link cuts of 0.5-10 s at 10, 25 and 40 s after
the ambulance starts (through the fault proxy, cut and restored by the runner), and SIGKILL of
each onboard node at 25 s. For each: the vehicle's modes through the flight, whether the
mission resumed (completed), the LoS fraction, slots flown, failsafe seconds, respawns, and
what the bridge put on the wire: every TX SET_POSITION_TARGET_LOCAL_NED of the recorded
/mavlink/raw, decoded with pymavlink, must be finite and, once the ambulance has started,
inside the bridge's geofence box and altitude band (the map's bounds, altitude_min of
config/bridge.yaml up to the scenario's Z_max). Each mission takes
the e2e lock (/tmp/risouav_e2e.lock) itself: do not run this bench under that lock.
Estimate rows: the simulated vehicle's position and attitude NaN, or frozen (the last message
repeated), for 2 s (`risouav mission --estimate-fault-at`).
"""

import csv
import fcntl
import json
import math
import os
import pathlib
import subprocess
import tempfile

from pymavlink.dialects.v20 import common as mavlink2
from rclpy.serialization import deserialize_message
from risouav_bridge.log.mcap_io import read_log
from risouav_msgs.msg import AmbulanceState, MavlinkPacket
from risouav_planner.scenario import load_scenario
import yaml

ROOT = pathlib.Path(__file__).resolve().parent.parent
SCENARIO = ROOT / 'maps' / 'dense_urban'
LOCK = '/tmp/risouav_e2e.lock'
CUTS = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 5.0, 10.0)
CUT_AT = (10.0, 25.0, 40.0)
KILLED = ('tube_planner', 'receding_horizon', 'beamformer', 'mavlink_bridge', 'mcap_recorder')
KILL_AT = 25.0


def _fields(m):
    """(value, POSITION_TARGET_TYPEMASK ignore bit) of the velocity and yaw fields."""
    return ((m.vx, 8), (m.vy, 16), (m.vz, 32), (m.yaw, 1024), (m.yaw_rate, 2048))


def cases():
    """(name, extra mission arguments) of the matrix, or of its quick subset."""
    if os.environ.get('RISOUAV_FAULTS', '') == 'quick':
        return [('link cut 2 s at 25 s', ['--link-cut-at', '25', '--link-cut-for', '2']),
                ('SIGKILL receding_horizon at 25 s', ['--kill-node', 'receding_horizon',
                                                      '--kill-at', '25']),
                ('SIGKILL mavlink_bridge at 25 s', ['--kill-node', 'mavlink_bridge',
                                                    '--kill-at', '25'])]
    cut_at = (25.0,) if os.environ.get('RISOUAV_FAULTS', '') == 'mid' else CUT_AT
    out = [(f'link cut {d:g} s at {t:g} s', ['--link-cut-at', f'{t:g}', '--link-cut-for',
                                             f'{d:g}']) for t in cut_at for d in CUTS]
    out += [(f'estimate {kind} for 2 s at {KILL_AT:g} s',
             ['--estimate-fault-at', f'{KILL_AT:g}', '--estimate-fault', kind,
              '--estimate-fault-for', '2']) for kind in ('nan', 'frozen')]
    return out + [(f'SIGKILL {n} at {KILL_AT:g} s', ['--kill-node', n, '--kill-at',
                                                     f'{KILL_AT:g}']) for n in KILLED]


def fly(name, extra, out):
    """Run one mission under the e2e lock; return its report (mission.json) and exit code."""
    cmd = ['risouav', 'mission', str(SCENARIO), '--out', str(out), '--seed', '0', '--no-land',
           *extra]
    with open(LOCK, 'a') as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        run = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    path = out / 'mission.json'
    if not path.exists():
        raise RuntimeError(f'{name}: no mission.json (exit {run.returncode}): '
                           f'{run.stdout[-2000:]}{run.stderr[-2000:]}')
    return json.loads(path.read_text()), run.returncode


def modes(out):
    """List the vehicle's modes along the sampled flight, each run once (track.csv)."""
    with open(out / 'track.csv', newline='') as f:
        seq = [row['mode'] for row in csv.DictReader(f)]
    return [m for i, m in enumerate(seq) if i == 0 or m != seq[i - 1]]


def wire_check(record):
    """TX setpoints on the recorded wire: (count, non-finite, outside the box/band in flight)."""
    # the mission's bridge runs with `scenario` set: its box is the map's bounds and its
    # altitude band [altitude_min, Z_max] (mavlink_bridge's `scenario` parameter)
    cfg = yaml.safe_load((ROOT / 'src' / 'risouav_bridge' / 'config' / 'bridge.yaml')
                         .read_text())['mavlink_bridge']['ros__parameters']
    scenario = load_scenario(str(SCENARIO))
    (x0, y0), (x1, y1) = scenario.world.bounds[0][:2], scenario.world.bounds[1][:2]
    z0, z1 = cfg['altitude_min'], scenario.limits.z_max
    log = read_log(record, topics=['/mavlink/raw', '/ambulance/state'])
    started = min((r.log_time for r in log.records if r.channel.topic == '/ambulance/state' and
                   deserialize_message(r.data, AmbulanceState).route_time > 0), default=None)
    mav = mavlink2.MAVLink(None)
    count = bad = outside = 0
    for r in log.records:
        if r.channel.topic != '/mavlink/raw':
            continue
        pkt = deserialize_message(r.data, MavlinkPacket)
        if pkt.direction != MavlinkPacket.TX or \
                pkt.msgid != mavlink2.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
            continue
        m = mav.decode(bytearray(pkt.data))
        count += 1
        used = [v for v, bit in _fields(m) if not m.type_mask & bit]
        if not all(math.isfinite(v) for v in (m.x, m.y, m.z) + tuple(used)):
            bad += 1
            continue
        east, north, up = m.y, m.x, -m.z  # NED on the wire, the fence is ENU
        if started is not None and r.log_time >= started and \
                not (x0 <= east <= x1 and y0 <= north <= y1 and z0 - 1e-6 <= up <= z1 + 1e-6):
            outside += 1
    return count, bad, outside


def run():
    """Return the benchmark rows: one per fault, then the issue's goals over the matrix."""
    rows = []
    resumed_cuts = []
    los_2s = []
    unsafe = 0
    with tempfile.TemporaryDirectory(prefix='bench_faults_') as tmp:
        for i, (name, extra) in enumerate(cases()):
            out = pathlib.Path(tmp) / f'm{i}'
            report, code = fly(name, extra, out)
            sent, bad, outside = wire_check(report['record'])
            unsafe += bad + outside
            fs = report.get('failsafe', {})
            settings = {
                'args': extra, 'exit_code': code, 'completed': report['completed'],
                'not_completed_because': report.get('not_completed_because', ''),
                'modes': modes(out) if (out / 'track.csv').exists() else [],
                'slots_flown': report.get('slots_flown', 0),
                'failsafe_count': fs.get('count', 0),
                'failsafe_s': round(fs.get('total_s', 0.0), 2),
                'failsafe_episodes': fs.get('episodes', []),
                'respawned': report.get('processes_respawned', {}),
                'processes_died': report.get('processes_died', []),
                'setpoints_on_wire': sent, 'non_finite': bad, 'outside_fence_or_band': outside}
            los = float(report.get('los_fraction', 0.0))
            rows.append({'figure': f'flown LoS fraction ({name})', 'value': los, 'unit': '',
                         'target': '', 'settings': settings})
            if name.startswith('link cut'):
                resumed_cuts.append(bool(report['completed']))
                if '--link-cut-for' in extra and extra[extra.index('--link-cut-for') + 1] == '2':
                    los_2s.append(los)
            print(f'  {name}: completed={report["completed"]} LoS {los:.3f} slots '
                  f'{settings["slots_flown"]} failsafe {settings["failsafe_s"]} s modes '
                  f'{settings["modes"]} wire {sent} sent, {bad} non-finite, {outside} outside',
                  flush=True)
    if resumed_cuts:
        rows.append({'figure': 'link cuts (<= 10 s) the mission resumed from', 'unit': '',
                     'value': sum(resumed_cuts) / len(resumed_cuts), 'target': '>= 1',
                     'settings': {'cuts': len(resumed_cuts)}})
    if los_2s:
        rows.append({'figure': 'flown LoS fraction with a 2 s link cut (min)', 'unit': '',
                     'value': min(los_2s), 'target': '>= 0.97', 'settings': {'los': los_2s}})
    rows.append({'figure': 'setpoints on the wire non-finite or outside fence/band', 'unit': '',
                 'value': unsafe, 'target': '<= 0', 'settings': {'missions': len(cases())}})
    return rows
