"""
The whole mission, end to end (`risouav mission SCENARIO [--record FILE.mcap] [--out DIR]`).

Starts the onboard graph and the simulated vehicle from the mission launch file (as `risouav
launch` would) and sends a FlyMission goal to the graph's mission_executive (/fly_mission),
which waits for the Stage 1 tube, starts the offboard sequence (take-off to the start pose),
starts the ambulance, follows it along its route and lands; this client prints the goal's
feedback, shuts the graph down in launch's order once the result is in, and writes
DIR/mission.json (mission_action: the goal's result summary), DIR/track.csv (the flight at
10 Hz from the vehicle's telemetry) and the paper's Fig. 6(d) and Fig. 7(b) drawn from the
flight. The monitor only subscribes to the graph's topics: it checks the flight from outside.

Faults end in a safe, honest state. SIGINT, SIGTERM and SIGHUP cancel the goal (the executive
holds, then lands a flying vehicle; waiting at most --abort-land-timeout s for touchdown; a
second signal stops the wait), stop the graph and report `ended_by` the signal. A critical
process that dies and is not back (respawned) within --dead-node-land-after s makes the mission
hold and land (the cancel; without the executive, the bridge's hold and land services). A
respawned bridge is engaged again with start_mission. `completed` is true only if at the
route's end the vehicle was in OFFBOARD with the bridge FOLLOWING and every FAILSAFE episode of
the route (from the bridge's mission_status) was resumed; else `not_completed_because` says
why. --link-cut-at S --link-cut-for D cuts the link at the fault proxy S s after the ambulance
was started (the runner signals the proxy, SIGUSR1 then SIGUSR2, on its own clock).
--speed F runs the graph on /clock (use_sim_time), published by risouav_sim from its physics
time at F times real time: the monitor samples, and schedules faults, on that clock too, and
mission.json's `clock` says the speed the machine kept. Timeouts of the runner itself (waits
for a process, a service, the result) stay wall time: they only catch a hang.
The command line is risouav_bridge.cli.mission.
"""

import csv
import json
import os
import shutil
import signal
import sys
import threading
import time
import traceback

import numpy as np
import rclpy
from rclpy.action import ActionClient
from risouav_msgs.action import FlyMission
from risouav_msgs.msg import (AmbulanceState, LinkQuality, MissionStatus, Setpoint, TubePath,
                              VehicleState)
from risouav_planner import auth
from risouav_planner.evaluation.metrics import flight_rows_metrics
from risouav_planner.ros import BackgroundNode, LATCHED_QOS, PolledSubscription
from risouav_planner.scenario import load_scenario
from std_msgs.msg import String
from std_srvs.srv import Trigger

from risouav_bridge.mavlink.signing import mission_key_file
from risouav_bridge.mission.figures import draw_mission_figures
from risouav_bridge.run.launcher import free_udp_port, launch_file_path, Launch, LaunchDescription

# Processes whose loss does not endanger the flight: the mission flies on and reports them.
NONCRITICAL = ('mcap_recorder',)
# the lifecycle manager's nodes: with --managed it, not the runner, takes the graph down
MANAGED_NODES = ('mavlink_bridge', 'route_listener', 'tube_planner', 'receding_horizon',
                 'beamformer')
BRING_UP_WAIT_S = 300.0  # wall s beyond --ready-timeout for the manager's bring-up
TRACK_COLUMNS = ['t', 'x', 'y', 'z', 'yaw', 'mt_x', 'mt_y', 'bs', 'los_bsru', 'los_rumt',
                 'los_bsmt', 'snr_db', 'snr_db_reported', 'route_time', 'segment', 'slot',
                 'vx', 'vy', 'vz', 'mode', 'setpoint_x', 'setpoint_y', 'setpoint_z', 'time_boot',
                 't_vehicle']


class MissionMonitor(BackgroundNode):
    """An rclpy node that watches the graph from outside and drives the mission's services."""

    def __init__(self, context, sample_rate=10.0, stop=None, use_sim_time=False):
        super().__init__(context, 'mission_monitor', use_sim_time)
        self.lock = threading.Lock()
        self.stop = stop or StopRequest()
        self.status = None  # the bridge's last MissionStatus
        self.statuses = []  # (monitor time, state, message) at each change of the bridge's
        self.vehicle = None
        self.ambulance = None
        self.link = None
        self.setpoint = None
        self.tube = None
        self.rows = []
        self.sampling = False
        self.t0 = None
        self.wall_t0 = None  # time.monotonic() at t0: the speed the graph kept
        n = self.node
        # the frequent inputs are taken at each sample (ros.polled), not one wake-up each
        self._inputs = [PolledSubscription(n, msg_type, topic, self._set(name))
                        for msg_type, topic, name in (
                            (VehicleState, 'vehicle_state', 'vehicle'),
                            (AmbulanceState, 'ambulance/state', 'ambulance'),
                            (LinkQuality, 'link_quality', 'link'),
                            (Setpoint, 'setpoint', 'setpoint'))]
        n.create_subscription(TubePath, 'tube_path', self._set('tube'), LATCHED_QOS)
        n.create_subscription(MissionStatus, 'mission_status', self._on_status, LATCHED_QOS)
        self.lifecycle = None  # the lifecycle manager's last report (a managed graph)
        n.create_subscription(String, '/lifecycle_manager/status', self._on_lifecycle,
                              LATCHED_QOS)
        n.create_timer(1.0 / sample_rate, self._sample)
        self.action = ActionClient(n, FlyMission, '/fly_mission')
        self.goal = None       # the accepted goal's handle
        self.result = None     # its FlyMission.Result, once it ended
        self.feedback = None   # the last FlyMission.Feedback
        self.feedback_times = []
        self._result_future = None

    def send_goal(self, ns, scenario, timeout=30.0):
        """Send the mission's FlyMission goal to the graph's executive; raise if refused."""
        if not self.action.wait_for_server(timeout_sec=timeout):
            raise MissionError('the mission executive (/fly_mission) is not available')
        goal = FlyMission.Goal(scenario=scenario.name, no_land=bool(ns.no_land),
                               route_time_limit=float(getattr(ns, 'route_time_limit', 0.0)),
                               plan_timeout=float(ns.plan_timeout),
                               takeoff_timeout=float(ns.takeoff_timeout),
                               route_timeout=float(ns.timeout),
                               land_timeout=float(ns.land_timeout))
        future = self._request(
            lambda: self.action.send_goal_async(goal, feedback_callback=self._on_feedback),
            timeout, 'the goal')
        self._await(future, timeout, 'the goal to be accepted')
        handle = future.result()
        if not handle.accepted:
            raise MissionError('the FlyMission goal was rejected by the mission executive')
        self.goal = handle
        self._result_future = self._request(handle.get_result_async, timeout,
                                            'the result request')
        self._result_future.add_done_callback(self._on_result)

    def _on_feedback(self, msg):
        with self.lock:
            self.feedback = msg.feedback
            self.feedback_times.append(self.now())

    def _on_result(self, future):
        with self.lock:
            self.result = future.result().result

    def cancel_goal(self, timeout=10.0):
        """Cancel the goal in progress (the executive holds, then lands); True if accepted."""
        if self.goal is None or self.result is not None:
            return False
        try:
            future = self._request(self.goal.cancel_goal_async, timeout, 'the cancel')
            self._await(future, timeout, 'the cancel to be answered')
        except MissionError:
            return False
        return len(future.result().goals_canceling) > 0

    def _request(self, call, timeout, what):
        """Send an action request on the executor thread (on_executor); return its future."""
        sent = self.on_executor(call)
        self._await(sent, timeout, f'{what} to be sent')
        return sent.result()

    def _await(self, future, timeout, what):
        deadline = time.monotonic() + timeout
        while not future.done() and time.monotonic() < deadline:
            time.sleep(0.02)
        if not future.done():
            raise MissionError(f'timed out after {timeout:.0f} s waiting for {what}')

    def _on_status(self, msg):
        with self.lock:
            last = self.statuses[-1] if self.statuses else None
            if last is None or (last[1], last[2]) != (msg.state, msg.message):
                self.statuses.append((self.now(), msg.state, msg.message))
            self.status = msg

    def _on_lifecycle(self, msg):
        try:
            report = json.loads(msg.data)
        except ValueError:
            return      # not the manager's JSON: keep the last good report
        with self.lock:
            self.lifecycle = report

    def _set(self, name):
        def cb(msg):
            with self.lock:
                setattr(self, name, msg)
        return cb

    def now(self):
        """Monitor clock in seconds (ROS time: sim time on /clock with --speed)."""
        return self.node.get_clock().now().nanoseconds * 1e-9

    def at(self, t, fn):
        """Run fn once (on the monitor's thread) when the monitor clock reaches t."""
        timers = []

        def fire():
            if self.now() < t:
                return
            timers[0].cancel()
            fn()
        timers.append(self.node.create_timer(max(1e-3, t - self.now()), fire))
        return timers[0]

    def _sample(self):
        for sub in self._inputs:
            sub.drain()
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
            self.check_stop()
            with self.lock:
                if predicate(self):
                    return
            time.sleep(0.05)
        raise MissionError(f'timed out after {timeout:.0f} s waiting for {what}')

    def check_stop(self):
        """Raise MissionAborted once a stop signal came in."""
        if self.stop.event.is_set():
            raise MissionAborted(f'stopped by {self.stop.signal}')


class MissionError(RuntimeError):
    """The mission could not be completed; the message says at which step."""


class MissionAborted(MissionError):
    """The mission was stopped by a signal."""


class StopRequest:
    """A stop asked for from outside (SIGINT, SIGTERM, SIGHUP): its signal, code and count."""

    def __init__(self):
        self.signal = None
        self.code = None
        self.count = 0
        self.event = threading.Event()

    def request(self, signum, frame=None):
        """Signal handler: the first signal ends the mission safely, a second one hurries it."""
        if self.signal is None:
            self.signal = signal.Signals(signum).name
            self.code = 128 + signum  # the shell's convention: 130 SIGINT, 143 SIGTERM
        self.count += 1
        self.event.set()


def _progress(monitor, scenario, started):
    with monitor.lock:
        a, v, link, sp = monitor.ambulance, monitor.vehicle, monitor.link, monitor.setpoint
        fb = monitor.feedback
    if a is None or v is None:
        return
    snr = f'{link.snr_db:6.1f} dB' if link else '   n/a'
    los = ('LoS ok' if link and link.los_bsru and link.los_rumt else 'LoS --') if link else ''
    k = sp.segment if sp else 0
    n_seg = len(scenario.route.segment_times)
    print(f'  t={time.monotonic() - started:6.1f} s  segment {k}/{n_seg}'
          f'  ambulance {a.route_time:6.1f}/{scenario.route.duration:.1f} s  UAV '
          f'({v.position.x:7.1f}, {v.position.y:7.1f}, {v.position.z:6.1f})  {v.mode:<12} '
          f'SNR {snr} {los}' + (f'  [{fb.state}, {fb.distance_to_tube_m:.1f} m outside the '
                                f'tube]' if fb is not None else ''), flush=True)


def run_mission(ns, stop=None):
    """
    Run the mission described by parsed arguments ns; return the report dict.

    Whatever ends the flight (the route's end, a signal in `stop`, a dead node, a timeout, an
    unexpected exception) the vehicle is landed if it is flying, the graph is shut down in
    launch's order and every process group is killed; the report says how it ended.
    Only errors before anything was started (bad scenario, --record exists) raise.
    """
    stop = stop or StopRequest()
    scenario = load_scenario(ns.scenario)
    os.makedirs(ns.out, exist_ok=True)
    record = os.path.abspath(ns.record or os.path.join(ns.out, 'mission.mcap'))
    if not ns.record and os.path.isdir(record):
        shutil.rmtree(record)  # the default recording is part of DIR's outputs: replaced
    elif ns.record and os.path.exists(record):
        raise MissionError(f'--record {ns.record}: already exists (choose a new name)')
    if ns.kill_node and ns.kill_at is None:
        raise MissionError('--kill-node needs --kill-at S')
    port = ns.mavlink_port or free_udp_port()
    args = {'scenario': os.path.abspath(ns.scenario), 'mavlink_port': str(port),
            'record': record, 'seed': str(ns.seed), 'late_factor': str(ns.late_factor),
            'ambulance_delay': str(ns.delay), 'stop_at': str(ns.stop_at),
            'stop_duration': str(ns.stop_duration), 'speed_noise': str(ns.speed_noise)}
    args['airframe'] = getattr(ns, 'airframe', 'heading')  # risouav_sim --airframe
    speed = _speed(ns)
    if _sim_time(ns):
        # every node on /clock, published by risouav_sim at `speed` times real time
        if ns.external_vehicle:
            raise MissionError('--speed needs the simulated vehicle (its physics time is '
                               'the /clock of the graph), not --external-vehicle')
        args.update(use_sim_time='true', speed=repr(speed))
    args['phase_mode'] = getattr(ns, 'phase_mode', 'exact')  # beamformer phase_mode
    if getattr(ns, 'managed', False):
        args['managed'] = 'true'   # lifecycle_manager: ordered bring-up, safe take-down
    if ns.estimate_fault_at is not None:
        if ns.external_vehicle:
            raise MissionError('--estimate-fault-at needs the simulated vehicle (not '
                               '--external-vehicle)')
        args['sim_args'] = (f'--estimate-fault {ns.estimate_fault} '
                            f'--estimate-fault-for {ns.estimate_fault_for:g}')
    if ns.connection:
        args['bridge_connection'] = ns.connection
    # MAVLink 2 signing: a fresh key per mission, or the user's; an external vehicle cannot
    # know a per-mission key, so without --signing-key it flies unsigned (and is told so).
    signing = not ns.no_signing and (bool(ns.signing_key) or not ns.external_vehicle)
    if signing:
        args['signing_key'] = mission_key_file(ns.out, ns.signing_key)
    elif not ns.no_signing:
        print('warning: --external-vehicle without --signing-key: MAVLink signing off',
              flush=True)
    # Off-board channels (the dispatcher's route, ground commands): HMAC keys of this mission.
    args.update(route_key_file=_fresh_key(ns.out, 'route.key'),
                command_key_file=_fresh_key(ns.out, 'command.key'))
    if ns.link_loss is not None or ns.link_latency or ns.link_jitter or \
            ns.link_cut_at is not None:
        proxy_port = free_udp_port()
        # the proxy delays in wall time: --link-latency and --link-jitter are mission (sim) s
        args.update(fault_proxy='true', proxy_port=str(proxy_port),
                    link_loss=str(ns.link_loss or 0.0), link_latency=repr(ns.link_latency / speed),
                    link_jitter=repr(ns.link_jitter / speed),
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
    if ns.kill_node and ns.kill_node not in [p.name for p in desc.processes]:
        raise MissionError(f'--kill-node {ns.kill_node}: no such process in the mission '
                           f'({", ".join(p.name for p in desc.processes)})')
    launch = Launch(desc, echo=False, sink=sink)
    context = rclpy.Context()
    rclpy.init(context=context)
    monitor = None
    report = {'scenario': scenario.name, 'seed': ns.seed, 'completed': False,
              'ended_by': 'route_end', 'landed': False, 'processes_lost': [],
              'processes_died': [], 'processes_respawned': {}}
    report['mavlink_signing'] = signing
    timers = []
    started = time.monotonic()
    try:
        print(f'mission on {scenario.name}: starting {len(desc.processes)} processes '
              f'(log: {log.name})', flush=True)
        launch.start()
        monitor = MissionMonitor(context, stop=stop, use_sim_time=_sim_time(ns))
        deadline = time.monotonic() + ns.ready_timeout
        for name, proc in launch.processes.items():
            while proc.wait_for_output('ready', 0.5) is None:
                monitor.check_stop()
                if proc.returncode is not None or time.monotonic() > deadline:
                    raise MissionError(f'{name} did not become ready (exit code '
                                       f'{proc.returncode}); see {log.name}')
        if getattr(ns, 'managed', False):
            _wait_managed_bring_up(ns, launch, monitor, report)
        print('graph ready; sending the FlyMission goal (waiting for the Stage 1 tube path)',
              flush=True)
        monitor.send_goal(ns, scenario)
        _fly(ns, launch, monitor, scenario, report, started, timers)
        result = monitor.result
        summary = json.loads(result.summary_json) if result.summary_json else {}
        report['mission_action'] = summary
        report['route_end'] = summary.get('route_end', {
            'mode': result.route_end_mode, 'armed': result.route_end_armed,
            'bridge': result.route_end_bridge})
        report['route_flown_in_offboard'] = bool(result.route_flown_in_offboard)
        report['landed'] = bool(result.landed)
        if result.ended_by not in ('route_end', 'route_time_limit', 'route_end_no_land') or \
                not (result.landed or ns.no_land):
            raise MissionError(result.not_completed_because or
                               f'the mission ended {result.ended_by}')
        report['ended_by'] = result.ended_by  # route_end, route_time_limit, route_end_no_land
    except MissionError as exc:
        report['not_completed_because'] = str(exc)
        if isinstance(exc, MissionAborted):
            report['ended_by'] = stop.signal
        elif report['ended_by'] == 'route_end':
            report['ended_by'] = 'error'
        print(f'risouav mission: {exc}', file=sys.stderr, flush=True)
        _end_safely(ns, launch, monitor, stop, report)
    except Exception as exc:  # a bug must not leave the vehicle flying nor the graph running
        traceback.print_exc()
        report['ended_by'] = 'exception'
        report['not_completed_because'] = f'internal error: {exc!r}'
        _end_safely(ns, launch, monitor, stop, report)
    finally:
        for timer in timers:
            timer.cancel()
        try:
            codes = launch.shutdown()
        except BaseException:
            launch.kill()
            raise
        if monitor is not None:
            with monitor.lock:
                rows, tube = monitor.rows, monitor.tube
                statuses, t0, t_end = list(monitor.statuses), monitor.t0, monitor.now()
            monitor.destroy()
        else:
            rows, tube, statuses, t0, t_end = [], None, [], None, 0.0
        context.try_shutdown()
        log.close()
        report['exit_codes'] = codes
        report['processes_respawned'] = dict(launch.respawns)
        report['record'] = record
        report['runtime_s'] = time.monotonic() - started
    report['failsafe'] = failsafe_episodes(statuses, t0 if t0 is not None else t_end, t_end,
                                           report.get('route_end_t'))
    unresumed = [e for e in report['failsafe']['episodes']
                 if not e['resumed'] and not e.get('after_route')]
    if 'not_completed_because' not in report:
        if not report.get('route_flown_in_offboard'):
            report['not_completed_because'] = (
                f"at the route's end the vehicle was in {report['route_end']['mode']} and the "
                f"bridge in {report['route_end']['bridge']}, not OFFBOARD and FOLLOWING")
        elif unresumed:
            report['not_completed_because'] = f"failsafe not resumed: {unresumed[0]['cause']}"
        else:
            report['completed'] = True
    report.update(evaluate_flight(scenario, rows, tube, ns.out))
    return report


def _speed(ns):
    """Return the --speed factor (1.0 without it)."""
    speed = getattr(ns, 'speed', None)
    return 1.0 if speed is None else float(speed)


def _sim_time(ns):
    """Tell whether the graph runs on /clock (--speed given, 1 included)."""
    return getattr(ns, 'speed', None) is not None


def _clock_report(ns, mission_s, wall_s):
    """Return mission.json's `clock`: the time base and the speed kept over the route."""
    kept = mission_s / wall_s if wall_s > 0 else float('nan')
    out = {'use_sim_time': _sim_time(ns), 'speed': _speed(ns), 'route_s': round(mission_s, 3),
           'route_wall_s': round(wall_s, 3), 'speed_kept': round(kept, 3)}
    if _sim_time(ns) and kept < 0.9 * _speed(ns):
        out['note'] = (f'the machine kept {kept:.2f}x of the {_speed(ns):g}x asked: the whole '
                       'graph ran slower alike (one clock), not the vehicle alone')
    return out


def _fresh_key(out_dir, name):
    """Write a new private key file DIR/keys/NAME for one mission (the last one replaced)."""
    keys = os.path.join(os.path.abspath(out_dir), 'keys')
    os.makedirs(keys, mode=0o700, exist_ok=True)
    path = os.path.join(keys, name)
    if os.path.exists(path):
        os.unlink(path)
    auth.new_key_file(path)
    return path


def _on_ground(m):
    return m.vehicle.landed_state == VehicleState.LANDED_STATE_ON_GROUND and not m.vehicle.armed


def _schedule_faults(ns, launch, monitor, report):
    """Timers for --link-cut-at/-for, --estimate-fault-at and --kill-node/--kill-at, from t0."""
    def act(what, fn):
        def run():
            fn()
            with monitor.lock:
                at = monitor.now() - monitor.t0
            report.setdefault('faults', []).append({'fault': what, 'at_s': at})
            print(f'fault injected at {at:.2f} s: {what}', flush=True)
        return run
    plan = []
    if ns.link_cut_at is not None:
        proxy = launch['fault_proxy']
        plan.append((ns.link_cut_at, act('link cut', lambda: proxy.signal(signal.SIGUSR1))))
        plan.append((ns.link_cut_at + ns.link_cut_for,
                     act('link restored', lambda: proxy.signal(signal.SIGUSR2))))
    if ns.estimate_fault_at is not None:
        sim = launch['risouav_sim']
        plan.append((ns.estimate_fault_at, act(
            f'estimate {ns.estimate_fault} for {ns.estimate_fault_for:g} s',
            lambda: sim.signal(signal.SIGUSR1))))
    if ns.kill_node:
        plan.append((ns.kill_at, act(f'SIGKILL {ns.kill_node}',
                                     lambda: launch[ns.kill_node].signal(signal.SIGKILL))))
    # on the monitor clock: with --speed, S s after the ambulance start are sim seconds
    return [monitor.at(monitor.t0 + at, fn) for at, fn in plan]


def _fly(ns, launch, monitor, scenario, report, started, timers):
    """
    Wait for the goal's result: print its progress, watch the processes; raise MissionError.

    The ambulance start (seen in the executive's feedback) is t0: sampling and the injected
    faults run from it. Sampling stops 1 s after the ambulance arrives, as it always did.
    """
    last = 0.0
    lost, died = report['processes_lost'], report['processes_died']
    dead_since = {}
    respawns_seen = dict(launch.respawns)
    bridge_back = False
    shown = set()
    settle = None
    deadline = time.monotonic() + ns.plan_timeout + ns.takeoff_timeout + ns.timeout + \
        ns.land_timeout + 120.0  # the executive times its steps; this only catches a hang
    while True:
        monitor.check_stop()
        now = monitor.now()  # mission time (sim time with --speed); deadlines are wall time
        with monitor.lock:
            fb, result, amb = monitor.feedback, monitor.result, monitor.ambulance
            state = fb.state if fb is not None else ''
            if state in ('START_AMBULANCE', 'FOLLOW') and monitor.t0 is None:
                monitor.t0, monitor.wall_t0 = now, time.monotonic()
                monitor.sampling = True
                timers.extend(_schedule_faults(ns, launch, monitor, report))
            if monitor.t0 is not None and settle is None and amb is not None and amb.finished:
                report['route_end_t'] = now - monitor.t0
                report['clock'] = _clock_report(ns, now - monitor.t0,
                                                time.monotonic() - monitor.wall_t0)
                settle = now + 1.0
            if (settle is not None and now >= settle) or result is not None:
                monitor.sampling = False
        if state not in ('', 'WAIT_TUBE') and 'tube' not in shown and monitor.tube is not None:
            shown.add('tube')
            t = monitor.tube
            print(f'tube path: {len(t.spheres)} spheres, energy {t.energy:.1f}, '
                  f'{t.valid_chains} valid chains', flush=True)
        if state and state not in shown:
            shown.add(state)
            _announce(state, ns, monitor, scenario)
        if getattr(ns, 'managed', False):
            _managed_take_down(ns, monitor, report)   # raises once the manager took it down
        if result is not None:
            if result.landed:
                print('landed and disarmed', flush=True)
            return
        for name, proc in list(launch.processes.items()):
            if proc.returncode is None:
                dead_since.pop(name, None)
                continue
            if name in NONCRITICAL:
                if name not in lost:
                    lost.append(name)
                    print(f'warning: {name} exited (code {proc.returncode}); the mission '
                          f'flies on', flush=True)
                continue
            if name not in dead_since:
                dead_since[name] = now
                with monitor.lock:
                    at = monitor.now() - (monitor.t0 if monitor.t0 is not None else
                                          monitor.now())
                died.append({'name': name, 'code': proc.returncode, 'at_s': at})
                if name == 'mavlink_bridge':  # the vehicle's own offboard-loss failsafe now
                    with monitor.lock:
                        monitor.statuses.append((monitor.now(), MissionStatus.FAILSAFE,
                                                 'mavlink_bridge died'))
                print(f'warning: {name} exited (code {proc.returncode}) at {at:.1f} s'
                      + ('; waiting for its respawn' if proc.spec.respawn else ''), flush=True)
            if getattr(ns, 'managed', False) and name in MANAGED_NODES:
                continue    # the lifecycle manager takes the graph down (see above)
            if name == 'risouav_sim' and _sim_time(ns):
                report['dead_node'] = name
                raise MissionError(f'risouav_sim died (exit code {proc.returncode}): it was '
                                   'the clock of the graph (--speed), time stopped with it')
            if now - dead_since[name] > ns.dead_node_land_after or \
                    (name == 'mission_executive' and not proc.spec.respawn):
                report['dead_node'] = name
                raise MissionError(f'{name} died (exit code {proc.returncode}) and was not '
                                   f'back within {ns.dead_node_land_after:g} s')
        if launch.respawns.get('mavlink_bridge', 0) != respawns_seen.get('mavlink_bridge', 0):
            respawns_seen = dict(launch.respawns)
            bridge_back = True  # a new bridge: engage it again once it is up
        if bridge_back and launch['mavlink_bridge'].wait_for_output('ready', 0) is not None:
            ok, why = monitor.call('/mavlink_bridge/start_mission')
            print(f'respawned mavlink_bridge: start_mission {"accepted" if ok else "refused"}'
                  f' ({why})', flush=True)
            report.setdefault('bridge_reengaged', []).append(ok)
            bridge_back = not ok
        if time.monotonic() > deadline:
            raise MissionError('the mission executive did not end the mission in time')
        if monitor.t0 is not None and time.monotonic() - last >= ns.progress_interval:
            _progress(monitor, scenario, started)
            last = time.monotonic()
        time.sleep(0.05)


def _wait_managed_bring_up(ns, launch, monitor, report):
    """
    With --managed: wait until the lifecycle manager has brought the graph up; raise if not.

    Every managed node prints `ready` unconfigured; the bridge's services and vehicle_state
    exist only once the manager has activated it (last), so the goal's timeouts start from
    an active graph, not from a bring-up still loading scenarios. The manager times each
    transition itself (startup_timeout, transition_timeout); the bound here only catches a
    manager that is gone.
    """
    print('waiting for the lifecycle manager to bring the graph up', flush=True)
    manager = launch.processes.get('lifecycle_manager')
    deadline = time.monotonic() + ns.ready_timeout + BRING_UP_WAIT_S
    while True:
        monitor.check_stop()
        with monitor.lock:
            lc = monitor.lifecycle
        state = (lc or {}).get('state')
        if state == 'active':
            report['lifecycle'] = lc
            print(f"lifecycle manager: all managed nodes active in {lc['bring_up_s']:.1f} s",
                  flush=True)
            return
        if state in ('taking_down', 'down', 'bring_up_failed'):
            _managed_take_down(ns, monitor, report)     # raises
        if manager is None or manager.returncode is not None or time.monotonic() > deadline:
            raise MissionError('the lifecycle manager did not bring the graph up (state '
                               f'{state or "unknown"}); see launch.log')
        time.sleep(0.1)


def _managed_take_down(ns, monitor, report):
    """After the lifecycle manager took the graph down: wait for touchdown, then raise."""
    with monitor.lock:
        lc = monitor.lifecycle
    if lc is None:
        return
    report['lifecycle'] = lc
    if lc.get('state') not in ('taking_down', 'down', 'bring_up_failed'):
        return
    dead, reason = lc.get('dead_node'), lc.get('reason') or ''
    failed = lc.get('failed') or {}
    if dead:
        report['dead_node'] = dead
    report['ended_by'] = 'managed_take_down'
    bridge_lost = (lc.get('take_down') or {}).get('bridge_lost')
    then = bridge_lost or ('the bridge holds, then lands' if dead else
                           'whatever was brought up is taken down again')
    print(f"lifecycle manager: {lc['state'].replace('_', ' ')}: "
          f"{dead or failed.get('node')} ({reason or failed.get('reason', '')}); {then}",
          flush=True)
    what = f'{dead} died' if dead else f"bring-up failed at {failed.get('node')}"
    if bridge_lost:
        # nobody reports the vehicle any more (vehicle_state was the bridge's): no touchdown
        # to wait for, no land to send
        report['safe_end'] = 'bridge dead: the vehicle is left to its own offboard-loss failsafe'
        raise MissionError(f'lifecycle manager took the graph down: {what} ({reason}); '
                           f'{bridge_lost}')
    with monitor.lock:
        never_flew = monitor.vehicle is None
    if never_flew:  # no vehicle_state ever: the bridge was never activated (it is last)
        report['safe_end'] = 'managed take-down before the bridge was active: never flew'
        raise MissionError(f'lifecycle manager took the graph down: {what}'
                           + (f' ({reason})' if reason else ''))
    deadline = time.monotonic() + ns.abort_land_timeout
    while time.monotonic() < deadline:
        monitor.check_stop()
        with monitor.lock:
            down = _on_ground(monitor) or not monitor.vehicle.armed
            report['lifecycle'] = monitor.lifecycle
        if down:
            report['landed'] = True
            report['safe_end'] = 'managed take-down: the manager held, then landed'
            print('landed and disarmed', flush=True)
            break
        time.sleep(0.1)
    else:
        report['safe_end'] = (f'managed take-down: not on the ground within '
                              f'{ns.abort_land_timeout:g} s')
    raise MissionError(f'lifecycle manager took the graph down: {what}'
                       + (f' ({reason})' if reason else ''))


def _announce(state, ns, monitor, scenario):
    """Print a step of the executive's mission (the lines `risouav mission` always printed)."""
    if state == 'TAKEOFF':
        print(f'taking off to the start pose {np.round(scenario.uav_start, 1).tolist()}',
              flush=True)
    elif state == 'FOLLOW':
        print('following the ambulance', flush=True)
    elif state == 'ROUTE_END':
        print('route finished; --no-land: stopping with the vehicle in the air' if ns.no_land
              else 'route finished; landing', flush=True)


def _end_safely(ns, launch, monitor, stop, report):
    """Land a flying vehicle (bounded wait; a second signal cuts it short), else just stop."""
    if monitor is None:
        return
    with monitor.lock:
        v = monitor.vehicle
    flying = v is not None and v.armed and \
        v.landed_state != VehicleState.LANDED_STATE_ON_GROUND
    report['flying_at_end'] = bool(flying)
    if report.get('ended_by') == 'managed_take_down':
        # the manager held and landed: no cancel (the executive would hold a landing vehicle);
        # a landing that did not finish is commanded again, directly (not to a dead bridge)
        if flying and not report.get('landed') and \
                not report.get('safe_end', '').startswith('bridge dead'):
            _land_directly(ns, monitor, stop, report, stop.count,
                           time.monotonic() + ns.abort_land_timeout, hold=False)
        return
    executive = launch.processes.get('mission_executive')
    goal_running = monitor.goal is not None and monitor.result is None and \
        executive is not None and executive.returncode is None
    if not flying and not goal_running:
        report['landed'] = v is not None and not v.armed
        return
    bridge = launch.processes.get('mavlink_bridge')
    if bridge is None or bridge.returncode is not None:
        report['safe_end'] = 'bridge dead: the vehicle is left to its own offboard-loss failsafe'
        print(f"risouav mission: {report['safe_end']}", file=sys.stderr, flush=True)
        monitor.cancel_goal(timeout=5.0)
        return
    first = stop.count
    deadline = time.monotonic() + ns.abort_land_timeout
    if goal_running and monitor.cancel_goal(timeout=5.0):
        # the executive holds, then lands: the FlyMission cancel
        print('mission canceled: holding, then landing where the vehicle is', flush=True)
        report['safe_end'] = 'cancel accepted: holding, then landing'
        _wait_canceled(monitor, report, stop, first, deadline)
        if report.get('landed') or not flying:
            return
        if not report['safe_end'].startswith('land accepted'):
            _land_directly(ns, monitor, stop, report, first, deadline, hold=False)
        else:
            _note_wait(report, stop, first, ns)
        return
    _land_directly(ns, monitor, stop, report, first, deadline, hold='dead_node' in report)


def _wait_canceled(monitor, report, stop, first, deadline):
    """Wait for the canceled goal's landing (its result); note the land once it was taken."""
    while time.monotonic() < deadline and stop.count <= first:
        with monitor.lock:
            fb, result = monitor.feedback, monitor.result
        if not report['safe_end'].startswith('land accepted') and fb is not None and \
                (fb.state == 'WAIT_LANDED' or (result is not None and result.landed)):
            report['safe_end'] = 'land accepted: the canceled mission held, then landed'
        if result is not None:
            if result.summary_json:
                report['mission_action'] = json.loads(result.summary_json)
            report['landed'] = bool(result.landed)
            if result.landed:
                print('landed and disarmed', flush=True)
            return
        time.sleep(0.1)


def _note_wait(report, stop, first, ns):
    report['safe_end'] += ('; a second signal stopped the wait for touchdown'
                           if stop.count > first else
                           f'; not on the ground within {ns.abort_land_timeout:g} s')


def _land_directly(ns, monitor, stop, report, first, deadline, hold):
    """Hold (after a dead node) and land through the bridge's services, without the action."""
    if hold:
        ok, why = monitor.call('/mavlink_bridge/hold', timeout=5.0)
        print(f'holding ({why})', flush=True)
    print('landing where the vehicle is', flush=True)
    ok, why = monitor.call('/mavlink_bridge/land', timeout=5.0)
    report['safe_end'] = f'land {"accepted" if ok else "refused"}: {why}'
    if not ok:
        return
    while time.monotonic() < deadline and stop.count <= first:
        with monitor.lock:
            if _on_ground(monitor):
                report['landed'] = True
                print('landed and disarmed', flush=True)
                return
        time.sleep(0.1)
    _note_wait(report, stop, first, ns)


def failsafe_episodes(statuses, t0, t_end, route_end=None):
    """
    FAILSAFE episodes from the bridge's mission_status changes [(t, state, message)].

    An episode starts when the state becomes FAILSAFE (cause: its message) and lasts until the
    bridge is FOLLOWING again (resumed: the re-engagement steps in between count as part of
    the interruption, as the vehicle did not fly the plan then), or until t_end (not resumed).
    Times are s from t0 (the ambulance start). Episodes that began after route_end (s, if
    given) are listed but flagged after_route.
    """
    episodes = []
    current = None
    for t, state, message in statuses:
        if state == MissionStatus.FAILSAFE:
            if current is None:
                current = {'cause': message, 'start': t - t0, 'end': None, 'resumed': False}
                episodes.append(current)
            elif message not in current['cause'].split('; '):
                current['cause'] += '; ' + message
        elif state == MissionStatus.FOLLOWING and current is not None:
            current['end'] = t - t0
            current['resumed'] = True
            current = None
    for e in episodes:
        if e['end'] is None:
            e['end'] = t_end - t0
            e['open'] = True
        if route_end is not None and e['start'] > route_end:
            e['after_route'] = True
    return {'count': len(episodes),
            'total_s': float(sum(e['end'] - e['start'] for e in episodes)),
            'episodes': episodes}


def evaluate_flight(scenario, rows, tube, out):
    """
    Metrics of the flight from its 10 Hz samples (evaluation.metrics); writes track.csv, figures.

    Motion, energy and durations use the vehicle's own time of each state (t_vehicle, from
    VehicleState.time_boot), not the monitor's sampling time t: a state sampled late reads as
    a fast one on the sampling clock.
    """
    if not rows:
        return {'slots_flown': 0}
    result, links, t_vehicle = flight_rows_metrics(scenario, rows)
    ids = [bs.id for bs in scenario.base_stations]
    for i, r in enumerate(rows):
        r['bs'] = ids[links['bs'][i]] if links['bs'][i] >= 0 else ''
        r['los_bsru'] = int(links['los_bsru'][i])
        r['los_rumt'] = int(links['los_rumt'][i])
        r['los_bsmt'] = int(links['los_bsmt'][i])
        r['snr_db'] = float(links['snr_db'][i])
        r['t_vehicle'] = float(t_vehicle[i])
    with open(os.path.join(out, 'track.csv'), 'w', newline='') as f:
        w = csv.DictWriter(f, fieldnames=TRACK_COLUMNS, extrasaction='ignore')
        w.writeheader()
        for r in rows:
            w.writerow({k: (f'{v:.4f}' if isinstance(v, float) else v) for k, v in r.items()})
    try:
        result['figures'] = draw_mission_figures(scenario, rows, tube, result['slot_snr'], out)
    except ImportError:  # no matplotlib: the figures are left out, the metrics stand
        pass
    return result
