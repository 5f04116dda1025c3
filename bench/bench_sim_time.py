"""
Faster than real time (issue 17): the same mission in real time and at `--speed 4`.

`python bench/run.py sim_time` (part of `make bench`; two missions, about 4 min). Each flies
`risouav mission maps/dense_urban --seed 0` under the e2e lock (/tmp/risouav_e2e.lock: do not
run this bench under it), once without --speed (real time, no /clock) and once with --speed 4
(every node on the /clock of risouav_sim, which steps in lockstep with the bridge). Rows: the
flown LoS fraction and slots of each (the issue: LoS >= 0.99 and all slots at --speed 4), the
wall time of each mission, and the speed the machine kept over the route (mission.json
clock.speed_kept: below 4 when the lockstep held the sim for a graph that fell behind).
"""

import fcntl
import json
import pathlib
import subprocess
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent
SCENARIO = ROOT / 'maps' / 'dense_urban'
LOCK = '/tmp/risouav_e2e.lock'
SPEED = 4.0


def fly(out, extra):
    """Fly one mission under the e2e lock; return (mission.json, exit code, wall s)."""
    with open(LOCK, 'w') as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        t0 = time.monotonic()
        proc = subprocess.run(['risouav', 'mission', str(SCENARIO), '--seed', '0', '--out',
                               str(out), *extra], capture_output=True, text=True, timeout=1800)
        wall = time.monotonic() - t0
    report = json.loads((out / 'mission.json').read_text())
    return report, proc.returncode, wall


def run():
    """Return the rows: LoS, slots and wall time in real time and at --speed 4."""
    rows = []
    with tempfile.TemporaryDirectory(prefix='bench_sim_time_') as tmp:
        for name, extra in (('real time', []), (f'--speed {SPEED:g}', ['--speed', str(SPEED)])):
            report, code, wall = fly(pathlib.Path(tmp) / name.replace(' ', '_'), extra)
            settings = {'args': extra, 'exit_code': code, 'completed': report['completed'],
                        'clock': report.get('clock', {}),
                        'tracking_error_m': report.get('tracking_error', {})}
            fast = bool(extra)
            rows += [
                {'figure': f'flown LoS fraction, dense_urban ({name})', 'unit': '',
                 'value': float(report.get('los_fraction', 0.0)),
                 'target': '>= 0.99' if fast else '', 'settings': settings},
                {'figure': f'slots flown of 200, dense_urban ({name})', 'unit': '',
                 'value': int(report.get('slots_flown', 0)),
                 'target': '>= 190' if fast else '', 'settings': settings},
                {'figure': f'mission wall time, dense_urban ({name})', 'unit': 's',
                 'value': round(wall, 1), 'target': '', 'settings': settings}]
            if fast:
                rows.append({'figure': f'speed kept over the route ({name})', 'unit': 'x',
                             'value': float(report.get('clock', {}).get('speed_kept', 0.0)),
                             'target': '', 'settings': settings})
            print(f"  {name}: exit {code}, LoS {report.get('los_fraction')}, slots "
                  f"{report.get('slots_flown')}, {wall:.0f} s, clock {report.get('clock')}",
                  flush=True)
    return rows
