"""
Issue 13, the mission side: signals, link cuts and the report's truth about failsafes.

The end-to-end tests run `risouav mission` as a user (or docker stop, systemd, timeout) does and
check from outside: the processes left on the machine (/proc), the recorded MCAP (read with the
mcap library, not the project's reader) and mission.json. The episode bookkeeping is checked on
hand-written mission_status sequences.
"""

import json
import os
import signal
import time

from launch_testing_risouav import stop_process_group, wait_until
from mcap.reader import make_reader
import pytest
from risouav_bridge.log.mcap_io import bag_files
from risouav_bridge.mission.runner import failsafe_episodes
from risouav_fixtures import MISSION_SPEED
from risouav_msgs.msg import MissionStatus
from test_mission_e2e import start_mission

FOLLOWING, FAILSAFE, READY = MissionStatus.FOLLOWING, MissionStatus.FAILSAFE, MissionStatus.READY


def test_failsafe_episodes_from_status_changes():
    t0 = 100.0
    statuses = [(101.0, FOLLOWING, 'following'), (110.0, FAILSAFE, 'link lost'),
                (113.5, READY, 'link back'), (115.0, FOLLOWING, 'following'),
                (130.0, FAILSAFE, 'vehicle disarmed'), (131.0, FAILSAFE, 'still'),
                (133.0, MissionStatus.ERROR, 'gave up')]
    fs = failsafe_episodes(statuses, t0, 140.0)
    assert fs['count'] == 2
    a, b = fs['episodes']
    # until FOLLOWING again: the re-engagement (READY) is part of the interruption
    assert (a['cause'], a['start'], a['end'], a['resumed']) == ('link lost', 10.0, 15.0, True)
    assert (b['cause'], b['start'], b['end'], b['resumed']) == ('vehicle disarmed; still', 30.0,
                                                                40.0, False)
    assert b['open']
    assert fs['total_s'] == pytest.approx(5.0 + 10.0)


def test_open_failsafe_ends_at_the_end_and_after_route_is_flagged():
    fs = failsafe_episodes([(5.0, FOLLOWING, ''), (60.0, FAILSAFE, 'link lost')], 0.0, 64.0,
                           route_end=53.0)
    (e,) = fs['episodes']
    assert e['end'] == 64.0 and e['open'] and e['after_route'] and not e['resumed']
    assert failsafe_episodes([], 0.0, 10.0) == {'count': 0, 'total_s': 0.0, 'episodes': []}


def _processes():
    """(pid, state, ppid, pgid, command line) of every process, from /proc."""
    for entry in os.listdir('/proc'):
        if entry.isdigit():
            try:
                with open(f'/proc/{entry}/stat') as f:
                    fields = f.read().rsplit(')', 1)[1].split()
                with open(f'/proc/{entry}/cmdline', 'rb') as f:
                    cmd = f.read().replace(b'\0', b' ').decode(errors='replace')
            except OSError:
                continue
            yield int(entry), fields[0], int(fields[1]), int(fields[2]), cmd


@pytest.mark.e2e
def test_sigterm_mid_flight_lands_stops_everything_and_reports(ros_domain, tmp_path):
    """
    SIGTERM (to the mission process only, as docker stop sends it) while following the route.

    Afterwards no process of the mission's process groups is alive, the MCAP bag is finalised
    (each file has a summary and footer that the mcap library reads), and mission.json says
    completed: false, ended_by SIGTERM, exit code 143, landing commanded.
    """
    out = tmp_path / 'mission'
    proc, lines, reader = start_mission(out, '--abort-land-timeout', '10')
    try:
        wait_until(lambda: any('following the ambulance' in x for x in lines) or
                   proc.poll() is not None, 300, 'the mission did not start following')
        assert proc.poll() is None, ''.join(lines)[-3000:]
        time.sleep(5.0 / MISSION_SPEED)  # mid-route, flying
        children = [pid for pid, _, ppid, _, _ in _processes() if ppid == proc.pid]
        pgids = {os.getpgid(c) for c in children} - {os.getpgid(proc.pid)}
        assert len(pgids) >= 8, (children, pgids)  # each launched process its own group
        proc.send_signal(signal.SIGTERM)
        proc.wait(180)
    finally:
        stop_process_group(proc)
        reader.join(5)
    output = ''.join(lines)
    assert proc.returncode == 128 + signal.SIGTERM, output[-3000:]
    left = [(pid, cmd) for pid, state, _, pgid, cmd in _processes()
            if state != 'Z' and pgid in pgids]
    assert not left, f'left behind: {left}'
    report = json.loads((out / 'mission.json').read_text())
    assert report['completed'] is False and report['ended_by'] == 'SIGTERM', report
    assert 'SIGTERM' in report['not_completed_because']
    assert report['flying_at_end'] and report['safe_end'].startswith('land accepted'), report
    assert report['exit_codes']['mcap_recorder'] == 0, report['exit_codes']
    files = bag_files(report['record'])
    for path in files:
        with open(path, 'rb') as f:
            reader_ = make_reader(f)
            summary = reader_.get_summary()
            assert summary is not None and summary.statistics.message_count > 0, path
            assert any(c.topic == '/vehicle_state' for c in summary.channels.values())
    print(f"SIGTERM: exit {proc.returncode}, {len(pgids)} process groups all gone, "
          f"{sum(1 for _ in files)} finalised MCAP file(s), {report['safe_end']}")


@pytest.mark.e2e
def test_link_cut_mid_route_resumes_and_completes(ros_domain, tmp_path):
    """
    `risouav mission --link-cut-at 25 --link-cut-for 1.5`: the route is flown to the end.

    Exit 0, >= 190 slots, LoS >= 0.95 of the flight, exactly one failsafe episode, resumed.
    """
    out = tmp_path / 'mission'
    proc, lines, reader = start_mission(out, '--link-cut-at', '25', '--link-cut-for', '1.5')
    try:
        proc.wait(480)
    finally:
        stop_process_group(proc)
        reader.join(5)
    output = ''.join(lines)
    report = json.loads((out / 'mission.json').read_text())
    fs = report['failsafe']
    print(f"link cut 1.5 s at 25 s: exit {proc.returncode}, slots {report.get('slots_flown')}, "
          f"LoS {report.get('los_fraction')}, failsafe {fs}, faults {report.get('faults')}")
    assert [f['fault'] for f in report['faults']] == ['link cut', 'link restored']
    assert abs(report['faults'][0]['at_s'] - 25.0) < 0.5
    assert proc.returncode == 0, output[-5000:]
    assert report['completed'] and report['slots_flown'] >= 190, report.get('slots_flown')
    assert report['los_fraction'] >= 0.95, report['los_fraction']
    assert fs['count'] == 1 and fs['episodes'][0]['resumed'], fs
