"""
End to end: `risouav mission` as a user runs it, checked from outside over the graph's topics.

The test subscribes to the vehicle's telemetry and the ambulance's reports in the mission's ROS
domain, samples them every 0.1 s of the vehicle's clock itself, and recomputes LoS and SNR
from the map and the channel model (risouav_planner.evaluation.metrics), independently of the
planner's own flags.
"""

import json
import os
import subprocess
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Point
import numpy as np
import pytest
from risouav_msgs.msg import AmbulanceState, MapRoute, Setpoint, TubePath, VehicleState
from risouav_planner import auth
from risouav_planner.evaluation.metrics import link_samples, motion_maxima
from risouav_planner.ros import LATCHED_QOS
from risouav_planner.scenario import load_scenario

from launch_testing_risouav import stop_process_group
from risouav_fixtures import SPEED_ARGS

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENARIO = os.path.join(ROOT, 'maps', 'dense_urban')
LOS_TARGET = 0.99
LIMIT_TOLERANCE = 1.02   # telemetry is quantised to 1 ms; finite differences over 0.5 s

pytestmark = pytest.mark.e2e


class Watcher:
    """Samples the latest telemetry and ambulance report every 0.1 s of the vehicle's clock."""

    PERIOD = 0.1   # s of time_boot: 10 Hz of the flight in real time and on sim time alike

    def __init__(self, test_node):
        self.vehicle = None
        self.ambulance = None
        self.rows = []
        self.setpoints = test_node.collect(Setpoint, 'setpoint', 50)
        self.diagnostics = test_node.collect(DiagnosticArray, '/diagnostics', 100)
        node = test_node.node
        node.create_subscription(VehicleState, 'vehicle_state', self._on_vehicle, 10)
        node.create_subscription(AmbulanceState, 'ambulance/state', self._on_mt, 10)
        self._stopped = False

    def _on_vehicle(self, v):
        self.vehicle = v
        a = self.ambulance
        # the flight under test: from the ambulance leaving R[0] until it arrives
        if self._stopped or a is None or not (a.route_time > 0 or a.speed > 0) or a.finished:
            return
        if self.rows and v.time_boot < self.rows[-1][0] + self.PERIOD:
            return
        self.rows.append((v.time_boot, v.position.x, v.position.y, v.position.z,
                          v.velocity.x, v.velocity.y, v.velocity.z, v.yaw,
                          a.position.x, a.position.y, a.route_time))

    def _on_mt(self, msg):
        self.ambulance = msg

    def stop(self):
        """Stop sampling."""
        self._stopped = True


def start_mission(out, *extra):
    """Start `risouav mission` on dense_urban at the test speed in its own session."""
    cmd = ['risouav', 'mission', SCENARIO, '--out', str(out), '--seed', '0', *SPEED_ARGS,
           *extra]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    lines = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
    reader.start()
    return proc, lines, reader


def run_mission(tmp_path, watcher, extra=(), during=None, timeout=420):
    """Run `risouav mission` to completion; call during(proc) while it flies."""
    out = tmp_path / 'mission'
    proc, lines, reader = start_mission(out, *extra)
    try:
        if during is not None:
            during(proc, lines)
        proc.wait(timeout)
    finally:
        stop_process_group(proc)
        watcher.stop()
        reader.join(5)
    output = ''.join(lines)
    assert proc.returncode == 0, output[-5000:]
    report = json.loads((out / 'mission.json').read_text())
    return report, output


def check_flight(rows, scenario):
    """Recompute LoS and the limits from the sampled telemetry; return the figures."""
    assert len(rows) > 300, f'only {len(rows)} samples of the flight'
    a = np.array(rows)
    uav, mt = a[:, 1:4], a[:, 8:10]
    link = link_samples(scenario, uav, mt)
    los = link['los_bsru'] & link['los_rumt']
    keep = np.concatenate([[True], np.diff(a[:, 0]) > 0])   # one sample per telemetry message
    m = motion_maxima(a[keep, 0], uav[keep], a[keep, 4:7], yaws=a[keep, 7])
    return {'los_fraction': float(np.mean(los)), 'snr_min_db': float(np.min(link['snr_db'])),
            'motion': m}


def assert_flight_ok(figures, report, scenario):
    lim = scenario.limits
    m = figures['motion']
    assert figures['los_fraction'] >= LOS_TARGET, figures
    assert figures['snr_min_db'] >= scenario.channel.snr_min_db, figures
    assert report['slots_below_snr_min'] == 0
    assert m['v_h'] <= lim.v_max * LIMIT_TOLERANCE, m
    assert m['u'] <= lim.u_max * LIMIT_TOLERANCE, m
    assert m['a_h'] <= lim.v_dot_max * LIMIT_TOLERANCE, m
    assert m['a_v'] <= lim.u_dot_max * LIMIT_TOLERANCE, m
    assert m['w'] <= lim.w_max * LIMIT_TOLERANCE, m
    assert report['completed'] and report['slots_flown'] >= 190
    assert all(code == 0 for code in report['exit_codes'].values()), report['exit_codes']


BAD_ROUTES = [
    MapRoute(route_id='bad-empty'),
    MapRoute(route_id='bad-one', route_points=[Point()], segment_times=[]),
    MapRoute(route_id='bad-nan', route_points=[Point(x=float('inf')), Point(x=70.0)],
             segment_times=[8.0]),
    MapRoute(route_id='bad-time', route_points=[Point(), Point(x=70.0)], segment_times=[0.0]),
    MapRoute(route_id='bad-lengths', route_points=[Point(), Point(x=70.0)],
             segment_times=[8.0, 8.0]),
    MapRoute(route_id='bad-outside', route_points=[Point(), Point(x=9000.0)],
             segment_times=[800.0]),
    MapRoute(route_id='bad-building', route_points=[Point(), Point(x=-100.0, y=-20.0)],
             segment_times=[10.0]),
    MapRoute(route_id='bad-speed', route_points=[Point(), Point(x=280.0, y=140.0)],
             segment_times=[4.0]),
    MapRoute(route_id='bad-no-chain', route_points=[Point(), Point(x=70.0),
                                                    Point(x=70.0, y=70.0)],
             segment_times=[0.5, 8.0]),
]


def test_mission_keeps_los_and_survives_bad_input(tmp_path, test_node):
    scenario = load_scenario(SCENARIO)
    watcher = Watcher(test_node)
    route_pub = test_node.node.create_publisher(MapRoute, '/ambulance/route', LATCHED_QOS)
    seen = {}
    replan_from = []
    tubes = test_node.collect(TubePath, 'tube_path', LATCHED_QOS)

    def during(proc, lines):
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and proc.poll() is None:
            a = watcher.ambulance
            if a is not None and a.route_time > 5.0:
                break
            time.sleep(0.2)
        # the dispatcher's key of this mission: the bad routes are authentic, so it is their
        # content that route_listener must refuse
        signer = auth.Signer(auth.load_key(tmp_path / 'mission' / 'keys' / 'route.key'))
        for msg in BAD_ROUTES:
            route_pub.publish(auth.sign_message(signer, msg, time.time_ns()))
            t_end = time.monotonic() + 15
            while time.monotonic() < t_end and msg.route_id not in seen:
                for d in list(watcher.diagnostics):
                    for s in d.status:
                        if s.level == s.ERROR and msg.route_id in s.message:
                            seen[msg.route_id] = s.message
                time.sleep(0.1)
        # a valid route shared mid-flight (the rest of the trip from where the ambulance is)
        # is planned from the UAV's current state; the flight goes on meanwhile
        route = scenario.route
        while proc.poll() is None:  # just after the ambulance passes a route point
            a, v = watcher.ambulance, watcher.vehicle
            k = int(np.searchsorted(route.times, a.route_time, side='right'))
            if a.route_time - route.times[k - 1] < 0.3 and k < len(route.times) - 1:
                break
            time.sleep(0.02)
        rest = route.route_points[k:]
        times = [route.times[k] - a.route_time] + list(route.segment_times[k:])
        good = MapRoute(route_id='rest-of-trip', segment_times=[float(t) for t in times],
                        route_points=[Point(x=a.position.x, y=a.position.y)] +
                        [Point(x=float(x), y=float(y)) for x, y in rest])
        replan_from.append(np.array([v.position.x, v.position.y, v.position.z]))
        route_pub.publish(auth.sign_message(signer, good, time.time_ns()))

    report, output = run_mission(tmp_path, watcher, during=during)
    missing = [m.route_id for m in BAD_ROUTES if m.route_id not in seen]
    assert not missing, f'no error diagnostic for {missing}; seen {seen}'
    replanned = [t for t in tubes if t.route_id == 'rest-of-trip']
    assert replanned, 'the route shared mid-flight was not planned'
    c = replanned[-1].spheres[0].center
    assert np.linalg.norm(np.array([c.x, c.y, c.z]) - replan_from[0]) < 5.0
    figures = check_flight(watcher.rows, scenario)
    assert_flight_ok(figures, report, scenario)
    assert (tmp_path / 'mission' / 'track.csv').exists()
    assert (tmp_path / 'mission' / 'fig6d.png').exists()
    assert watcher.vehicle is not None
    assert watcher.vehicle.landed_state == VehicleState.LANDED_STATE_ON_GROUND
    assert not watcher.vehicle.armed


def test_late_and_stopping_ambulance_still_keeps_los(tmp_path, test_node):
    scenario = load_scenario(SCENARIO)
    watcher = Watcher(test_node)
    report, output = run_mission(tmp_path, watcher, extra=[
        '--late-factor', '1.2', '--stop-at', '3', '--stop-duration', '5'])
    figures = check_flight(watcher.rows, scenario)
    assert_flight_ok(figures, report, scenario)
    assert report['duration_s'] >= 1.2 * scenario.route.duration + 5 - 1.0
    # issue 7: the recorded planner inputs, replayed into fresh planner nodes with the same
    # seed, give the recorded tube and setpoints again (each from the same ambulance report);
    # at 3x the log's rate (alone: 660 of 660 identical at rate 1 and at rate 3, 86 s and 34 s)
    out = tmp_path / 'reproduced'
    run = subprocess.run(['risouav', 'log', 'reproduce', report['record'], '--scenario',
                          SCENARIO, '--rate', '3', '--out', str(out)], capture_output=True,
                         text=True, timeout=600)
    assert run.returncode == 0, run.stdout + run.stderr[-3000:]
    r = json.loads((out / 'reproduce.json').read_text())
    assert r['seed'] == 0 and r['tube_identical'], r
    drive = 1.2 * scenario.route.duration + 5
    assert r['following_recorded'] >= 10 * drive - 20, r          # 10 Hz, departure to arrival
    assert r['following_reproduced_fraction'] >= 0.99, r
    assert r['setpoints_identical'] == r['setpoints_compared'] >= 0.99 * r['following_recorded'], r
    assert r['max_position_difference_m'] == 0.0
    assert all(code == 0 for code in r['exit_codes'].values()), r['exit_codes']
