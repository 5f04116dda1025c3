"""
The whole mission, end to end (`risouav mission SCENARIO [--record FILE.mcap] [--out DIR]`).

Starts the onboard graph and the simulated vehicle from the mission launch file (as `risouav
launch` would), waits for the Stage 1 tube, starts the offboard sequence (take-off to the start
pose), starts the ambulance, follows it along its route, lands, shuts the graph down in launch's
order, and writes DIR/mission.json, DIR/track.csv (the flight at 10 Hz from the vehicle's
telemetry) and the paper's Fig. 6(d) and Fig. 7(b) drawn from the flight. The monitor only
subscribes to the graph's topics and calls its services: it checks the flight from outside.
The command line is risouav_bridge.cli.mission.
"""

import csv
import math
import os
import shutil
import threading
import time

import numpy as np
import rclpy
from risouav_msgs.msg import AmbulanceState, LinkQuality, Setpoint, TubePath, VehicleState
from risouav_planner import energy as energy_model
from risouav_planner.flight_check import link_samples, motion_maxima, percentile_summary
from risouav_planner.ros import BackgroundNode, LATCHED_QOS
from risouav_planner.scenario import load_scenario
from risouav_planner.stage2 import slot_schedule
from std_srvs.srv import Trigger

from risouav_bridge.mission.figures import draw_mission_figures
from risouav_bridge.run.launcher import free_udp_port, launch_file_path, Launch, LaunchDescription

# Processes whose loss does not endanger the flight: the mission flies on and reports them.
NONCRITICAL = ('mcap_recorder',)
TRACK_COLUMNS = ['t', 'x', 'y', 'z', 'yaw', 'mt_x', 'mt_y', 'bs', 'los_bsru', 'los_rumt',
                 'los_bsmt', 'snr_db', 'snr_db_reported', 'route_time', 'segment', 'slot',
                 'vx', 'vy', 'vz', 'mode', 'setpoint_x', 'setpoint_y', 'setpoint_z', 'time_boot']


class MissionMonitor(BackgroundNode):
    """An rclpy node that watches the graph from outside and drives the mission's services."""

    def __init__(self, context, sample_rate=10.0):
        super().__init__(context, 'mission_monitor')
        self.lock = threading.Lock()
        self.vehicle = None
        self.ambulance = None
        self.link = None
        self.setpoint = None
        self.tube = None
        self.rows = []
        self.sampling = False
        self.t0 = None
        n = self.node
        n.create_subscription(VehicleState, 'vehicle_state', self._set('vehicle'), 10)
        n.create_subscription(AmbulanceState, 'ambulance/state', self._set('ambulance'), 10)
        n.create_subscription(LinkQuality, 'link_quality', self._set('link'), 10)
        n.create_subscription(Setpoint, 'setpoint', self._set('setpoint'), 50)
        n.create_subscription(TubePath, 'tube_path', self._set('tube'), LATCHED_QOS)
        n.create_timer(1.0 / sample_rate, self._sample)

    def _set(self, name):
        def cb(msg):
            with self.lock:
                setattr(self, name, msg)
        return cb

    def now(self):
        """Monitor clock in seconds."""
        return self.node.get_clock().now().nanoseconds * 1e-9

    def _sample(self):
        with self.lock:
            if not self.sampling or self.vehicle is None or self.ambulance is None:
                return
            v, a, sp = self.vehicle, self.ambulance, self.setpoint
            link = self.link
            self.rows.append({
                't': self.now() - self.t0, 'x': v.position.x, 'y': v.position.y,
                'z': v.position.z, 'yaw': v.yaw, 'mt_x': a.position.x, 'mt_y': a.position.y,
                'route_time': a.route_time, 'vx': v.velocity.x, 'vy': v.velocity.y,
                'vz': v.velocity.z, 'mode': v.mode, 'time_boot': v.time_boot,
                'snr_db_reported': link.snr_db if link else float('nan'),
                'segment': sp.segment if sp else 0, 'slot': sp.slot if sp else 0,
                'setpoint_x': sp.position.x if sp else float('nan'),
                'setpoint_y': sp.position.y if sp else float('nan'),
                'setpoint_z': sp.position.z if sp else float('nan'),
            })

    def call(self, service, timeout=10.0):
        """Call a std_srvs/Trigger service; return (success, message)."""
        client = self.node.create_client(Trigger, service)
        try:
            if not client.wait_for_service(timeout_sec=timeout):
                return False, f'service {service} not available'
            future = client.call_async(Trigger.Request())
            deadline = time.monotonic() + timeout
            while not future.done() and time.monotonic() < deadline:
                time.sleep(0.02)
            if not future.done():
                return False, f'service {service} did not answer'
            result = future.result()
            return result.success, result.message
        finally:
            self.node.destroy_client(client)

    def wait(self, predicate, timeout, what):
        """Wait until predicate(self) holds (under the lock); raise MissionError on timeout."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                if predicate(self):
                    return
            time.sleep(0.05)
        raise MissionError(f'timed out after {timeout:.0f} s waiting for {what}')


class MissionError(RuntimeError):
    """The mission could not be completed; the message says at which step."""


def _progress(monitor, scenario, started):
    with monitor.lock:
        a, v, link, sp = monitor.ambulance, monitor.vehicle, monitor.link, monitor.setpoint
    if a is None or v is None:
        return
    snr = f'{link.snr_db:6.1f} dB' if link else '   n/a'
    los = ('LoS ok' if link and link.los_bsru and link.los_rumt else 'LoS --') if link else ''
    k = sp.segment if sp else 0
    n_seg = len(scenario.route.segment_times)
    print(f'  t={time.monotonic() - started:6.1f} s  segment {k}/{n_seg}'
          f'  ambulance {a.route_time:6.1f}/{scenario.route.duration:.1f} s  UAV '
          f'({v.position.x:7.1f}, {v.position.y:7.1f}, {v.position.z:6.1f})  {v.mode:<12} '
          f'SNR {snr} {los}', flush=True)


def run_mission(ns):
    """Run the mission described by parsed arguments ns; return the report dict."""
    scenario = load_scenario(ns.scenario)
    os.makedirs(ns.out, exist_ok=True)
    record = os.path.abspath(ns.record or os.path.join(ns.out, 'mission.mcap'))
    if not ns.record and os.path.isdir(record):
        shutil.rmtree(record)  # the default recording is part of DIR's outputs: replaced
    elif ns.record and os.path.exists(record):
        raise MissionError(f'--record {ns.record}: already exists (choose a new name)')
    port = ns.mavlink_port or free_udp_port()
    args = {'scenario': os.path.abspath(ns.scenario), 'mavlink_port': str(port),
            'record': record, 'seed': str(ns.seed), 'late_factor': str(ns.late_factor),
            'ambulance_delay': str(ns.delay), 'stop_at': str(ns.stop_at),
            'stop_duration': str(ns.stop_duration), 'speed_noise': str(ns.speed_noise)}
    if ns.connection:
        args['bridge_connection'] = ns.connection
    if ns.link_loss is not None or ns.link_latency or ns.link_jitter:
        proxy_port = free_udp_port()
        args.update(fault_proxy='true', proxy_port=str(proxy_port),
                    link_loss=str(ns.link_loss or 0.0), link_latency=str(ns.link_latency),
                    link_jitter=str(ns.link_jitter),
                    vehicle_connection=f'udpout:127.0.0.1:{proxy_port}')
    log = open(os.path.join(ns.out, 'launch.log'), 'w')
    log_lock = threading.Lock()

    def sink(name, line):
        with log_lock:
            log.write(f'[{name}] {line}\n')
            log.flush()
        if ns.verbose:
            print(f'[{name}] {line}', flush=True)

    desc = LaunchDescription(launch_file_path(), args)
    if ns.external_vehicle:
        desc.processes = [p for p in desc.processes if p.name != 'risouav_sim']
    launch = Launch(desc, echo=False, sink=sink)
    context = rclpy.Context()
    rclpy.init(context=context)
    monitor = None
    report = {'scenario': scenario.name, 'seed': ns.seed, 'completed': False}
    started = time.monotonic()
    try:
        print(f'mission on {scenario.name}: starting {len(desc.processes)} processes '
              f'(log: {log.name})', flush=True)
        launch.start()
        monitor = MissionMonitor(context)
        for name, proc in launch.processes.items():
            if proc.wait_for_output('ready', ns.ready_timeout) is None:
                raise MissionError(f'{name} did not become ready (exit code '
                                   f'{proc.returncode}); see {log.name}')
        print('graph ready; waiting for the Stage 1 tube path', flush=True)
        monitor.wait(lambda m: m.tube is not None, ns.plan_timeout, 'the tube path')
        print(f'tube path: {len(monitor.tube.spheres)} spheres, energy '
              f'{monitor.tube.energy:.1f}, {monitor.tube.valid_chains} valid chains', flush=True)
        monitor.wait(lambda m: m.vehicle is not None and m.vehicle.link_alive, 30,
                     'the vehicle link')
        ok, why = monitor.call('/mavlink_bridge/start_mission')
        if not ok:
            raise MissionError(f'start_mission refused: {why}')
        start = scenario.uav_start
        print(f'taking off to the start pose {np.round(start, 1).tolist()}', flush=True)
        monitor.wait(lambda m: m.vehicle.armed and m.vehicle.mode == 'OFFBOARD' and math.dist(
            (m.vehicle.position.x, m.vehicle.position.y, m.vehicle.position.z), start) < 3.0,
            ns.takeoff_timeout, 'the UAV at its start pose in OFFBOARD')
        with monitor.lock:
            monitor.t0 = monitor.now()
            monitor.sampling = True
        ok, why = monitor.call('/ambulance/start')
        if not ok:
            raise MissionError(f'ambulance did not start: {why}')
        print('following the ambulance', flush=True)
        last = 0.0
        lost = report.setdefault('processes_lost', [])
        deadline = time.monotonic() + ns.timeout
        while True:
            with monitor.lock:
                done = monitor.ambulance is not None and monitor.ambulance.finished
            if done:
                break
            dead = [n for n in launch.exited() if n not in NONCRITICAL]
            if dead:
                raise MissionError(f'process exited mid-mission: {dead}')
            for name in launch.exited():
                if name in NONCRITICAL and name not in lost:
                    lost.append(name)
                    print(f'warning: {name} exited (code {launch[name].returncode}); the '
                          f'mission flies on', flush=True)
            if time.monotonic() > deadline:
                raise MissionError('the ambulance did not finish its route in time')
            if time.monotonic() - last >= ns.progress_interval:
                _progress(monitor, scenario, started)
                last = time.monotonic()
            time.sleep(0.05)
        time.sleep(1.0)
        with monitor.lock:
            monitor.sampling = False
        print('route finished; landing', flush=True)
        ok, why = monitor.call('/mavlink_bridge/land')
        if not ok:
            raise MissionError(f'land refused: {why}')
        monitor.wait(lambda m: (m.vehicle.landed_state == VehicleState.LANDED_STATE_ON_GROUND
                                and not m.vehicle.armed),
                     ns.land_timeout, 'landing and disarm')
        report['completed'] = True
        print('landed and disarmed', flush=True)
    finally:
        codes = launch.shutdown()
        if monitor is not None:
            rows, tube = monitor.rows, monitor.tube
            monitor.destroy()
        else:
            rows, tube = [], None
        context.try_shutdown()
        log.close()
        report['exit_codes'] = codes
        report['record'] = record
        report['runtime_s'] = time.monotonic() - started
    report.update(evaluate_flight(scenario, rows, tube, ns.out))
    return report


def evaluate_flight(scenario, rows, tube, out):
    """Metrics of the flight from its 10 Hz samples; writes track.csv and the figures."""
    result = {}
    if not rows:
        return {'slots_flown': 0}
    t = np.array([r['t'] for r in rows])
    uav = np.array([[r['x'], r['y'], r['z']] for r in rows])
    mt = np.array([[r['mt_x'], r['mt_y']] for r in rows])
    vel = np.array([[r['vx'], r['vy'], r['vz']] for r in rows])
    tb = np.array([r['time_boot'] for r in rows])
    links = link_samples(scenario, uav, mt)
    both = links['los_bsru'] & links['los_rumt']
    ids = [bs.id for bs in scenario.base_stations]
    for i, r in enumerate(rows):
        r['bs'] = ids[links['bs'][i]] if links['bs'][i] >= 0 else ''
        r['los_bsru'] = int(links['los_bsru'][i])
        r['los_rumt'] = int(links['los_rumt'][i])
        r['los_bsmt'] = int(links['los_bsmt'][i])
        r['snr_db'] = float(links['snr_db'][i])
    with open(os.path.join(out, 'track.csv'), 'w', newline='') as f:
        w = csv.DictWriter(f, fieldnames=TRACK_COLUMNS, extrasaction='ignore')
        w.writeheader()
        for r in rows:
            w.writerow({k: (f'{v:.4f}' if isinstance(v, float) else v) for k, v in r.items()})
    # Slots: Stage 2's grid of E slots per segment on the route's schedule; a flight sample
    # belongs to the slot whose window (t[g-1], t[g]] holds the ambulance's route time then,
    # so that a slot counts as flown from the telemetry, whatever labels the setpoints carried.
    ks, eps, grid = slot_schedule(scenario.route.times, scenario.planner.slots_per_segment)
    rt = np.array([r['route_time'] for r in rows])
    g = np.searchsorted(grid, rt, side='left')
    slot_snr = []
    for gi in sorted(set(int(x) for x in g[(rt > 0) & (g < len(grid))])):
        sel = g == gi
        slot_snr.append({'k': int(ks[gi]), 'slot': int(eps[gi]),
                         'snr_db_min': float(np.min(links['snr_db'][sel])),
                         'los': bool(np.all(both[sel]))})
    # Motion on the autopilot's own clock (time_boot), where it is reported.
    clock = tb if np.all(np.diff(tb) > 0) else t
    maxima = motion_maxima(clock, uav, vel, yaws=[r['yaw'] for r in rows])
    err = np.linalg.norm(uav - np.array([[r['setpoint_x'], r['setpoint_y'], r['setpoint_z']]
                                         for r in rows]), axis=1)
    snr_min = scenario.channel.snr_min_db
    lim = scenario.limits
    joules = float(energy_model.propulsion_energy(uav, clock))
    result.update({
        'slots_flown': len(slot_snr),
        'samples': len(rows),
        'duration_s': float(t[-1] - t[0]),
        'los_fraction': float(np.mean(both)),
        'los_bsru_fraction': float(np.mean(links['los_bsru'])),
        'los_rumt_fraction': float(np.mean(links['los_rumt'])),
        'snr_db': {'min': float(np.min(links['snr_db'])),
                   'mean': float(np.mean(links['snr_db']))},
        'snr_min_db': snr_min,
        'slots_below_snr_min': int(sum(s['snr_db_min'] < snr_min for s in slot_snr)),
        'max_speed': {'horizontal': maxima['v_h'], 'vertical': maxima['u'],
                      'v_max': lim.v_max, 'u_max': lim.u_max},
        'max_acceleration': {'horizontal': maxima['a_h'], 'vertical': maxima['a_v'],
                             'horizontal_vector': maxima['a_h_vector'],
                             'v_dot_max': lim.v_dot_max, 'u_dot_max': lim.u_dot_max},
        'max_yaw_rate': {'w': maxima['w'], 'w_dot': maxima['w_dot'], 'w_max': lim.w_max,
                         'w_dot_max': lim.w_dot_max},
        'tracking_error': percentile_summary(err),
        'energy': _paper_energy(scenario, rows),
        'energy_joules': joules,
        'handovers': int(np.sum(np.diff(links['bs'][links['bs'] >= 0]) != 0)),
        'slot_snr': slot_snr,
    })
    try:
        result['figures'] = draw_mission_figures(scenario, rows, tube, slot_snr, out)
    except ImportError:  # no matplotlib: the figures are left out, the metrics stand
        pass
    return result


def _paper_energy(scenario, rows):
    """Eq. (15) of the flown path, taken at the instants the ambulance passed each R[k]."""
    times = scenario.route.times
    rt = np.array([r['route_time'] for r in rows])
    idx = [int(np.argmin(np.abs(rt - tk))) for tk in times]
    p = np.array([[rows[i]['x'], rows[i]['y'], rows[i]['z']] for i in idx])
    yaw = np.array([rows[i]['yaw'] for i in idx])
    T = scenario.route.segment_times
    u = energy_model.segment_inputs(p[:-1], yaw[:-1], p[1:], yaw[1:], T)
    prev = np.vstack([np.zeros((1, 4)), u[:-1]])
    return float(np.sum(energy_model.step_energy(prev, u, T, scenario.energy)))
