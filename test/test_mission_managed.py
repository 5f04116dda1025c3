"""
`risouav mission --managed` as a user runs it: a managed node killed mid-flight ends safely.

The mission's graph runs under the lifecycle manager; receding_horizon is SIGKILLed 12 s after
the ambulance starts. The mission must report the manager's take-down (which node died, the
hold, then the land), not respawn the node, and end on the ground: mission.json says so, the
track the runner sampled from /vehicle_state shows the vehicle stopped after the kill (the
hold) before it came down, and the exit code is 1 (not completed), with the reason.

The bridge is managed too: SIGKILLed, it is the dead node, nothing is asked of it (hold and
land have nobody to take them) and the runner, which saw the vehicle through the bridge only,
ends at once with the vehicle left to its own offboard-loss failsafe (said in mission.json).
"""

import csv
import json
import subprocess

from launch_testing_risouav import stop_process_group
from mission_graph import SCENARIO
import numpy as np
import pytest
from risouav_fixtures import SPEED_ARGS

pytestmark = pytest.mark.e2e
KILL_AT = 12.0


def fly_managed_and_kill(out, node):
    """Run `risouav mission --managed --kill-node NODE` to its end; (output, mission.json)."""
    cmd = ['risouav', 'mission', SCENARIO, '--out', str(out), '--seed', '0', *SPEED_ARGS,
           '--managed', '--kill-node', node, '--kill-at', str(KILL_AT)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    try:
        output, _ = proc.communicate(timeout=600)
    finally:
        stop_process_group(proc)
    assert proc.returncode == 1, output[-5000:]
    return output, json.loads((out / 'mission.json').read_text())


def test_managed_mission_takes_the_graph_down_when_a_node_dies(tmp_path, ros_domain):
    out = tmp_path / 'mission'
    output, report = fly_managed_and_kill(out, 'receding_horizon')
    assert report['ended_by'] == 'managed_take_down', report.get('not_completed_because')
    assert not report['completed'] and report['landed'], report.get('safe_end')
    assert report['dead_node'] == 'receding_horizon'
    assert 'receding_horizon died' in report['not_completed_because']
    assert 'receding_horizon' not in report['processes_respawned'], \
        report['processes_respawned']
    lc = report['lifecycle']
    assert lc['state'] == 'down' and lc['dead_node'] == 'receding_horizon', lc
    td = lc['take_down']
    assert td['vehicle_flying'] and td['hold']['sent_s'] < 1.0 and td['land']['sent_s'] >= 4.9
    assert set(td['deactivated']) == {'route_listener', 'tube_planner', 'beamformer'}, td
    assert 'lifecycle manager: taking down: receding_horizon' in output, output[-3000:]

    # the runner's own samples of /vehicle_state (t from the ambulance start): the vehicle
    # stopped after the kill (held: < 1 m/s within 15 s) and was lower at the end
    with open(out / 'track.csv', newline='') as f:
        rows = [{k: float(r[k]) for k in ('t', 'z', 'vx', 'vy')} for r in csv.DictReader(f)]
    t = np.array([r['t'] for r in rows])
    speed = np.hypot([r['vx'] for r in rows], [r['vy'] for r in rows])
    after = t > KILL_AT
    assert after.any(), 'no sample after the kill'
    held = after & (t < KILL_AT + 15.0) & (speed < 1.0)
    assert held.any(), f'never held after the kill: speeds {speed[after][:50]}'
    z = np.array([r['z'] for r in rows])
    assert z[-1] < z[after][0] - 5.0 or report['landed'], (z[after][0], z[-1])
    print(f"managed take-down: detected {td['detected_s']:.1f} s after bring-up start, hold "
          f"{td['hold']['sent_s']:.2f} s and land {td['land']['sent_s']:.2f} s after the "
          f"death was seen; landed; track {len(rows)} samples")


def test_managed_mission_names_a_dead_bridge_and_leaves_the_vehicle_to_its_failsafe(
        tmp_path, ros_domain):
    output, report = fly_managed_and_kill(tmp_path / 'mission', 'mavlink_bridge')
    assert report['ended_by'] == 'managed_take_down', report.get('not_completed_because')
    assert report['dead_node'] == 'mavlink_bridge' and not report['completed']
    assert 'mavlink_bridge died' in report['not_completed_because']
    assert report['safe_end'].startswith('bridge dead'), report['safe_end']
    assert 'mavlink_bridge' not in report['processes_respawned']
    lc = report['lifecycle']
    assert lc['dead_node'] == 'mavlink_bridge', lc
    td = lc['take_down']
    assert td['vehicle_flying'] and td['hold'] is None and td['land'] is None, td
    assert 'offboard-loss failsafe' in td['bridge_lost'], td
    assert 'hold and land cannot be asked' in output, output[-3000:]
    print(f"dead bridge: detected {td['detected_s']:.1f} s after bring-up start; "
          f"{td['bridge_lost']}; deactivated {td['deactivated']}")
