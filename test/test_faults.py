"""
Fault injection on the mission graph (issue 8): each fault, and what the user sees of it.

Every test starts the mission launch file on maps/dense_urban with the `launch` fixture (the
lossy-link test runs `risouav mission` for the whole route), drives it as `risouav mission`
does (tube, start_mission, OFFBOARD at the start pose, ambulance start), injects the fault
mid-flight, and checks from outside: the vehicle's mode and position on vehicle_state, the
bridge's state on mission_status and /diagnostics, the setpoints the bridge put on the wire
(TX SET_POSITION_TARGET_LOCAL_NED on mavlink/raw) and the recorded log. Flights stop once the
fault and the recovery are shown.
"""

import csv
import json
import os
import re
import signal
import subprocess
import time

from diagnostic_msgs.msg import DiagnosticStatus
from launch_testing_risouav import assert_exit_codes, stop_process_group, TestNode, wait_until
from mission_graph import (_pos, _speed, assert_follows, call, fly, Observer, SCENARIO,
                           start_graph, wait_planner, wait_ready)
import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from risouav_bridge.log.mcap_io import read_log
from risouav_bridge.run.launcher import free_udp_port
from risouav_fixtures import allocate_domain_id, LAUNCH_SPEED_ARGS
from risouav_msgs.msg import MissionStatus, VehicleState
SETPOINT_TIMEOUT = 1.0  # the bridge's setpoint_timeout (config/bridge.yaml)
STREAM_PERIOD = 0.05  # the bridge streams at setpoint_rate = 20 Hz
CUT_S = 4.5  # s of link cut: link_timeout (3 s) plus the proxy's and the tick's delays
LOS_TARGET = 0.99  # issue 6: LoS on both links for >= 99 % of the sampled flight time

pytestmark = pytest.mark.e2e


def test_planner_killed_bridge_holds_then_resumes(launch, test_node, tmp_path):
    """
    Kill receding_horizon (SIGKILL) mid-flight, then restart it.

    Criterion for "holds within 1 s": the bridge reports HOLDING ('setpoints stale'), stamped
    between setpoint_timeout - 0.2 s and setpoint_timeout + 0.25 s after the test node received
    the planner's last setpoint (the guard runs at every 20 Hz stream tick; a late delivery of
    that setpoint to the test node shortens it), and from then on every setpoint it
    streams is one fixed point: where the vehicle was when the hold began.
    """
    obs = Observer(test_node, raw=True)
    graph = start_graph(launch, tmp_path)
    wait_ready(graph)
    fly(test_node, obs, 8.0)
    graph['receding_horizon'].signal(signal.SIGKILL)
    t_kill = time.monotonic()
    wait_until(lambda: graph['receding_horizon'].returncode is not None, 5, 'still running')
    t_hold, hold = obs.first(obs.status, t_kill, lambda s: s.state == MissionStatus.HOLDING
                             and 'stale' in s.message, 5, 'the bridge did not hold')
    # the hold's own stamp (the bridge's clock, real time here) against the wall time the test
    # node received the last setpoint: the status's delivery to a busy test node is not counted
    t_last = max(t for t, _ in obs.setpoints)
    wall_of = time.time() - time.monotonic()
    stamp = hold.header.stamp.sec + 1e-9 * hold.header.stamp.nanosec
    after = stamp - (t_last + wall_of)
    print(f'planner killed: hold {after:.3f} s after the last setpoint by the status stamp, '
          f'{t_hold - t_last:.3f} s as received (setpoint_timeout {SETPOINT_TIMEOUT} s)')
    assert SETPOINT_TIMEOUT - 0.2 <= after <= SETPOINT_TIMEOUT + 0.25, after
    at_hold = obs.state_at(t_hold)
    wait_until(lambda: len(obs.since(obs.tx, t_hold + 2 * STREAM_PERIOD)) > 5, 5, 'no hold TX')
    hold_point = obs.since(obs.tx, t_hold + 2 * STREAM_PERIOD)[0][1]
    assert np.linalg.norm(hold_point - _pos(at_hold)) < 0.5 + 0.2 * _speed(at_hold)
    # the vehicle brakes from its speed, turns round (eq. (1)) and comes back to rest there
    t_rest, _ = obs.first(obs.states, t_hold, lambda s: np.linalg.norm(_pos(s) - hold_point) <
                          1.0 and _speed(s) < 0.5, 20, 'the UAV did not come to rest')
    time.sleep(max(1.0, t_hold + 3.0 - time.monotonic()))
    targets = np.array([p for _, p in obs.since(obs.tx, t_hold + 2 * STREAM_PERIOD)])
    assert len(targets) > 40 and np.ptp(targets, axis=0).max() < 1e-3, 'hold target moved'
    during = [s for _, s in obs.since(obs.states, t_hold)]
    assert all(s.mode == 'OFFBOARD' and s.armed for s in during), 'left OFFBOARD while holding'
    excursion = max(np.linalg.norm(_pos(s) - hold_point) for s in during)
    print(f'hold: speed at hold {_speed(at_hold):.1f} m/s, max excursion {excursion:.1f} m, '
          f'at rest within 1 m {t_rest - t_hold:.1f} s after the hold began')
    assert excursion < 2.0 + _speed(at_hold) ** 2 / (2 * 3.0)  # braking at v_dot_max 3 m/s^2
    assert np.linalg.norm(_pos(obs.vehicle) - hold_point) < 1.0
    # restart: setpoints flow again, planned from where the ambulance is now
    t_restart = time.monotonic()
    graph.restart('receding_horizon')
    graph.assert_wait_for('ready', 'receding_horizon', timeout=60)
    t_sp, sp = obs.first(obs.setpoints, t_restart, lambda m: True, 60, 'no setpoint after restart')
    mt_time = [r for t, r in obs.ambulance_times if t <= t_sp][-1]
    print(f'restarted planner: first setpoint {t_sp - t_restart:.1f} s after the restart, for '
          f'route time {sp.route_time:.1f} s (segment {sp.segment}); the ambulance was at '
          f'{mt_time:.1f} s; ' + graph.assert_wait_for('following tube', 'receding_horizon', 1))
    assert abs(sp.route_time - mt_time) < 2.0, (sp.route_time, mt_time)
    # the UAV held where the planner died while the ambulance drove on: the restart's own
    # latency (10-25 s on a loaded machine) sets how far behind it is, closed at V_max minus
    # the ambulance's speed (about 5 m/s) within (14)
    assert_follows(obs, t_restart, 'planner restarted', timeout=90.0)
    assert_exit_codes(graph.shutdown())


def test_link_cut_failsafe_then_offboard_again(launch, test_node, tmp_path):
    """
    Cut the MAVLink link for CUT_S at the fault proxy (SIGUSR1, SIGUSR2 CUT_S later).

    The bridge reports the link lost (vehicle_state.link_alive false, mission_status FAILSAFE,
    a /diagnostics warning) 2-3 s into the cut (link_timeout 3 s after the last HEARTBEAT,
    which came 0-1 s before the cut); the cut lasts longer than that (a 3 s cut raced the
    report when the last HEARTBEAT passed just before it); the vehicle, without setpoints for
    COM_OF_LOSS_T, holds in AUTO.LOITER; once the link is back the bridge switches it to
    OFFBOARD again and the UAV follows the ambulance on.
    """
    obs = Observer(test_node)
    proxy_port = free_udp_port()
    graph = start_graph(launch, tmp_path, fault_proxy='true', proxy_port=proxy_port,
                        vehicle_connection=f'udpout:127.0.0.1:{proxy_port}')
    wait_ready(graph)
    fly(test_node, obs, 12.0)  # flying along the route, not waiting at its start
    at_cut = obs.vehicle
    graph['fault_proxy'].signal(signal.SIGUSR1)
    t_cut = time.monotonic()
    graph.assert_wait_for('link cut', 'fault_proxy', timeout=2)
    time.sleep(max(0.0, t_cut + CUT_S - time.monotonic()))
    graph['fault_proxy'].signal(signal.SIGUSR2)
    t_restore = time.monotonic()
    graph.assert_wait_for('link restored', 'fault_proxy', timeout=2)
    lost = obs.since(obs.states, t_cut, lambda s: not s.link_alive)
    assert lost, 'vehicle_state never showed link_alive false during the cut'
    t_lost = lost[0][0]
    print(f'link cut: reported lost {t_lost - t_cut:.2f} s into the {CUT_S} s cut')
    assert 1.9 < t_lost - t_cut < 3.4, t_lost - t_cut
    assert obs.since(obs.status, t_cut, lambda s: s.state == MissionStatus.FAILSAFE and
                     'link to the vehicle lost' in s.message), 'no FAILSAFE on mission_status'
    assert obs.bridge_diagnostics(t_cut, lambda s: s.level >= DiagnosticStatus.WARN and
                                  'link lost' in s.message), 'no link-lost diagnostic'
    # the vehicle applied its offboard-loss failsafe: AUTO.LOITER, holding where it was
    t_back, back = obs.first(obs.states, t_restore, lambda s: s.link_alive, 5, 'link not back')
    assert back.mode == 'AUTO.LOITER' and back.armed, (back.mode, back.armed)
    graph.assert_wait_for('Failsafe: offboard signal lost', 'risouav_sim', timeout=1)
    # the bridge re-establishes OFFBOARD (from AUTO.LOITER) and the mission continues
    t_re, _ = obs.first(obs.status, t_restore, lambda s: 're-establishing OFFBOARD' in
                        s.message, 5, 'the bridge did not re-establish OFFBOARD')
    t_off, _ = obs.first(obs.states, t_back, lambda s: s.mode == 'OFFBOARD' and s.armed and
                         s.link_alive, 15, 'not back in OFFBOARD')
    loiter = [s for t, s in obs.since(obs.states, t_back - 0.01) if t < t_off]
    assert all(s.mode == 'AUTO.LOITER' and s.armed for s in loiter)
    # holding: from the cut the vehicle flew on to its last setpoint for COM_OF_LOSS_T (1 s),
    # then braked (v_dot_max 3 m/s^2) and held; it never flies on faster than at the cut
    v_cut = _speed(at_cut)
    reach = v_cut * 1.0 + v_cut ** 2 / (2 * 3.0) + 2.0
    away = max(np.linalg.norm(_pos(s) - _pos(at_cut)) for s in loiter)
    fastest = max(_speed(s) for s in loiter)
    print(f'link back {t_back - t_restore:.2f} s after the restore; AUTO.LOITER for '
          f'{t_off - t_back:.1f} s until OFFBOARD again: at most {away:.1f} m from the cut '
          f'position (braking bound {reach:.1f} m), at most {fastest:.1f} m/s (cut at '
          f'{v_cut:.1f} m/s)')
    assert away < reach and fastest < max(v_cut, 3.0) + 1.0, (away, reach, fastest, v_cut)
    assert_follows(obs, t_restore, 'link restored')
    steps = [s.state_name for _, s in obs.since(obs.status, t_re - 0.01)]
    steps = [n for i, n in enumerate(steps) if i == 0 or n != steps[i - 1]]
    assert steps[:4] == ['STREAMING', 'SET_OFFBOARD', 'ARMING', 'FOLLOWING'], steps  # no take-off
    assert_exit_codes(graph.shutdown())


def test_vehicle_restart_new_boot_no_stale_setpoints(launch, test_node, tmp_path):
    """
    Kill risouav_sim (SIGKILL) mid-flight and start it again: a vehicle rebooted on the ground.

    The bridge reports the link lost, sees the new boot (time_boot goes back), streams nothing
    planned for the old boot: the first setpoints on the wire are the new vehicle's own
    position (on the ground), not the planner's target in the air; then it runs the offboard
    sequence again (OFFBOARD, arm, take-off) and the UAV follows the ambulance.
    """
    obs = Observer(test_node, raw=True)
    graph = start_graph(launch, tmp_path)
    wait_ready(graph)
    fly(test_node, obs, 5.0)
    old_boot = obs.vehicle.time_boot
    graph['risouav_sim'].signal(signal.SIGKILL)
    t_kill = time.monotonic()
    old_target = obs.tx[-1][1]
    wait_until(lambda: graph['risouav_sim'].returncode is not None, 5, 'sim still running')
    obs.first(obs.states, t_kill, lambda s: not s.link_alive, 6, 'link loss not reported')
    t_restart = time.monotonic()
    graph.restart('risouav_sim')
    graph.assert_wait_for('ready', 'risouav_sim', timeout=60)
    t_boot, _ = obs.first(obs.states, t_restart, lambda s: s.link_alive and
                          s.time_boot < old_boot - 1.0, 30, 'new boot not seen')
    on_ground = VehicleState.LANDED_STATE_ON_GROUND
    _, new = obs.first(obs.states, t_boot - 0.01, lambda s: s.landed_state == on_ground, 2,
                       'the new boot not reported on the ground')
    assert not new.armed and new.position.z < 0.5
    obs.first(obs.status, t_restart, lambda s: 'rebooted' in s.message, 5,
              'the bridge did not report the reboot')
    wait_until(lambda: len(obs.since(obs.tx, t_boot)) >= 20, 10, 'no setpoints after reboot')
    blind = obs.since(obs.tx, t_kill + 0.6)
    first = np.array([p for _, p in blind[:20]])
    off = np.linalg.norm(first[:, :2] - _pos(new)[:2], axis=1)
    assert np.all(first[:, 2] <= 2.0 + 1e-6), first  # the ground, raised to altitude_min 2 m
    print(f'vehicle restart: boot {old_boot:.1f} s -> {new.time_boot:.2f} s; first 20 '
          f'setpoints after it within {off.max():.2f} m (horizontally) of the new position; '
          f'the stale target was {np.linalg.norm(old_target - _pos(new)):.0f} m away')
    assert blind[0][0] >= t_boot - 0.2, 'setpoints sent before the new vehicle was heard'
    assert off.max() < 1.0 and np.linalg.norm(old_target - _pos(new)) > 20.0
    steps = []
    for name in ('SET_OFFBOARD', 'ARMING', 'TAKEOFF'):
        steps.append(obs.first(obs.status, t_boot, lambda s: s.state_name == name, 30,
                               f'no {name} after the reboot')[0])
    assert steps == sorted(steps), steps
    obs.first(obs.states, t_boot, lambda s: s.mode == 'OFFBOARD' and s.armed and
              s.position.z > 20.0, 40, 'the UAV did not take off again')
    assert_follows(obs, t_boot, 'vehicle restarted')
    assert_exit_codes(graph.shutdown())


def _recover(bag, out):
    """Run `risouav log recover` on a bag; return the recovered log's records and counts."""
    run = subprocess.run(['risouav', 'log', 'recover', str(bag), '-o', str(out)],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    info = subprocess.run(['risouav', 'log', 'info', str(out), '--json'], capture_output=True,
                          text=True, timeout=120)
    assert info.returncode == 0, info.stderr  # the recovered bag is a valid, complete bag
    log = read_log(out)
    assert not log.problems, log.problems
    return log, run.stderr


def _assert_complete_until(log, end_ns, what):
    """Telemetry in the log runs from the link up without a gap to within 1 s of end_ns."""
    states = [r.log_time for r in log.records if r.channel.topic == '/vehicle_state' and
              deserialize_message(r.data, VehicleState).link_alive]
    assert states, f'{what}: no vehicle_state recorded'
    assert {'/tube_path', '/mission_status', '/mavlink/raw'} <= set(log.channels), what
    gaps = np.diff(states) / 1e9
    short = (end_ns - states[-1]) / 1e9
    print(f'{what}: {len(log.records)} messages recovered, vehicle_state to {short:.2f} s '
          f'before the end, largest gap {gaps.max():.2f} s')
    assert short < 1.0 + 0.6, f'{what}: the last {short:.1f} s before the end are missing'
    assert gaps.max() < 0.5, f'{what}: a {gaps.max():.1f} s hole in the telemetry'


def test_recorder_killed_and_disk_full_flight_goes_on(launch, test_node, tmp_path):
    """
    Kill the graph's mcap_recorder (SIGKILL) mid-flight; a second recorder fills a 1 MiB tmpfs.

    Neither stops the flight or another process; the full disk is reported (an ERROR on
    /diagnostics, a `writing failed` line, exit code 3) and the recorder keeps running without
    growing; both bags are recovered by `risouav log recover` into valid bags holding the
    telemetry without gaps up to the last flush (flush_interval 1 s) before the kill / the
    disk filling up.
    """
    full = tmp_path / 'full'
    full.mkdir()
    mount = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=1m', 'tmpfs', str(full)],
                           capture_output=True, text=True)
    if mount.returncode != 0:
        pytest.skip(f'cannot mount a 1 MiB tmpfs for the disk-full case: {mount.stderr}')
    graph = second = None
    try:
        extra = tmp_path / 'recorder_full.launch.yaml'
        extra.write_text(json.dumps({'launch': [{'node': {
            'pkg': 'risouav_bridge', 'exec': 'mcap_recorder', 'name': 'mcap_recorder_full',
            'param': [{'name': 'output', 'value': str(full / 'bag')}]}}]}))
        obs = Observer(test_node)
        graph = start_graph(launch, tmp_path)
        second = launch(str(extra))
        wait_ready(graph, second)
        fly(test_node, obs, 4.0)
        graph['mcap_recorder'].signal(signal.SIGKILL)
        t_kill, kill_ns = time.monotonic(), time.time_ns()
        wait_until(lambda: graph['mcap_recorder'].returncode is not None, 5, 'recorder alive')
        line = second.assert_wait_for('writing failed', 'mcap_recorder_full', timeout=60)
        errors = [(t, s) for t, d in list(obs.diag) for s in d.status
                  if s.level == DiagnosticStatus.ERROR and 'writing failed' in s.message]
        assert errors, 'no ERROR diagnostic for the full disk'
        full_ns = min(int(d.header.stamp.sec * 1e9 + d.header.stamp.nanosec)
                      for _, d in list(obs.diag) for s in d.status
                      if 'writing failed' in s.message) - 1_000_000_000  # at most 1 s before
        print(f'disk full: {line.strip()!r}; diagnostic {errors[0][1].message!r}')
        assert 'No space left on device' in line
        time.sleep(3.0)  # the flight goes on without the recorders
        alive = [n for n, p in graph.processes.items() if n != 'mcap_recorder' and
                 p.returncode is not None]
        assert not alive and second['mcap_recorder_full'].returncode is None, alive
        flown = obs.since(obs.states, t_kill)
        assert all(s.mode == 'OFFBOARD' and s.armed for _, s in flown)
        assert obs.status[-1][1].state == MissionStatus.FOLLOWING, obs.status[-1][1]
        assert np.linalg.norm(_pos(flown[-1][1]) - _pos(flown[0][1])) > 10.0
        codes = graph.shutdown()
        assert codes.pop('mcap_recorder') == -signal.SIGKILL
        assert_exit_codes(codes)
        full_code = second.shutdown()['mcap_recorder_full']
        assert full_code == 3, full_code  # an error exit, after finishing its run
        killed, _ = _recover(tmp_path / 'bag', tmp_path / 'killed_recovered')
        _assert_complete_until(killed, kill_ns, 'recorder killed')
        filled, _ = _recover(full / 'bag', tmp_path / 'full_recovered')
        _assert_complete_until(filled, full_ns, 'disk full')
    finally:
        for started in (second, graph):  # the tmpfs cannot be unmounted while written to
            if started is not None:
                started.shutdown()
        subprocess.run(['umount', str(full)], check=False)


def test_two_graphs_on_two_domains_do_not_interfere(launch, test_node, ros_domain,
                                                    monkeypatch, tmp_path):
    """
    Two mission graphs at once: ROS domains, MAVLink ports, seeds and vehicle starts differ.

    Each domain's test node sees only its own graph: the tube of its own seed (and energy),
    a vehicle only where its own vehicle stands, one bridge's mission_status; and both
    vehicles take off under their own bridge. Each graph runs on its own sim's /clock at the
    test speed: /clock is a topic of its domain too.
    """
    import rclpy
    other = ros_domain
    while other == ros_domain:
        other = allocate_domain_id()
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=other)
    node_b = TestNode(context, f'test_node_b_{os.getpid()}')
    try:
        sides = {'a': (test_node, Observer(test_node), 0, -20.0),
                 'b': (node_b, Observer(node_b), 1, -40.0)}
        graphs = {}
        for name, (_, _, seed, y) in sides.items():
            monkeypatch.setenv('ROS_DOMAIN_ID', str(ros_domain if name == 'a' else other))
            graphs[name] = start_graph(launch, tmp_path / name, seed=seed,
                                       sim_args=f'--start 0 {y} 0', **LAUNCH_SPEED_ARGS)
        monkeypatch.setenv('ROS_DOMAIN_ID', str(ros_domain))
        wait_ready(*graphs.values())
        for node, obs, _, _ in sides.values():
            wait_until(lambda: obs.tubes and obs.vehicle is not None and obs.vehicle.link_alive,
                       120, 'no tube or no vehicle')
            wait_planner(obs)
            call(node, '/mavlink_bridge/start_mission')
        for name, (_, obs, seed, y) in sides.items():
            obs.first(obs.states, 0.0, lambda s: s.armed and s.mode == 'OFFBOARD' and
                      s.position.z > 10.0, 90, f'vehicle {name} did not take off')
        energies = {}
        for name, (_, obs, seed, y) in sides.items():
            seeds = {m.seed for _, m in list(obs.tubes)}
            energies[name] = {round(m.energy, 6) for _, m in list(obs.tubes)}
            assert seeds == {seed}, f'{name} saw tubes of seeds {seeds}'
            on_ground = [s for _, s in list(obs.states) if not s.armed and s.link_alive]
            assert on_ground and all(abs(s.position.y - y) < 1.0 and abs(s.position.x) < 1.0
                                     for s in on_ground), f'{name} saw another vehicle'
            assert all(s.node == '/mavlink_bridge' for _, s in list(obs.status))
            print(f'domain {name}: {len(obs.states)} vehicle states, all of the vehicle at '
                  f'y = {y}; tube seed {seed}, energy {energies[name]}')
        assert not energies['a'] & energies['b'], energies
        for graph in graphs.values():
            assert_exit_codes(graph.shutdown())
    finally:
        node_b.destroy()
        context.try_shutdown()


def test_lossy_link_mission_completes_within_los_target(ros_domain, tmp_path):
    """
    The whole mission over the fault proxy: 20 % loss, 50 ms latency, +-20 ms jitter each way.

    `risouav mission` completes (route flown, landed, every process exit 0), the vehicle stays
    in OFFBOARD along the whole sampled flight, the proxy really dropped about 20 % of the
    datagrams, and the flight keeps LoS on both links for >= 99 % of its 10 Hz samples (the
    node-graph target of issue 6).
    """
    out = tmp_path / 'mission'
    cmd = ['risouav', 'mission', SCENARIO, '--out', str(out), '--seed', '0', '--link-loss',
           '0.2', '--link-latency', '0.05', '--link-jitter', '0.02']
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    try:
        output, _ = proc.communicate(timeout=480)
    finally:
        stop_process_group(proc)
    assert proc.returncode == 0, output[-5000:]
    report = json.loads((out / 'mission.json').read_text())
    assert report['completed'] and report['slots_flown'] >= 190, report.get('slots_flown')
    assert all(code == 0 for code in report['exit_codes'].values()), report['exit_codes']
    counts = re.findall(r'\[fault_proxy\] fault proxy counts (\{.*\})',
                        (out / 'launch.log').read_text())
    assert counts, 'the fault proxy did not run'
    c = json.loads(counts[-1].replace("'", '"'))
    loss = c['dropped'] / (c['up'] + c['down'] + c['dropped'])
    with open(out / 'track.csv', newline='') as f:
        modes = {row['mode'] for row in csv.DictReader(f)}
    print(f"lossy link: {c['dropped']} of {c['up'] + c['down'] + c['dropped']} datagrams "
          f"dropped ({100 * loss:.1f} %); LoS {100 * report['los_fraction']:.1f} % of "
          f"{report['samples']} samples; modes {modes}; tracking p95 "
          f"{report['tracking_error']['p95']:.2f} m")
    assert 0.17 < loss < 0.23, c
    assert modes == {'OFFBOARD'}, modes
    assert report['los_fraction'] >= LOS_TARGET, report['los_fraction']
