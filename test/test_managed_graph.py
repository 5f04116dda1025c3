"""
The mission graph with managed nodes (managed:=true): bring-up, the bond, the safe take-down.

The mission launch file starts with the lifecycle manager and the simulated vehicle; the test
checks from outside: each managed node's lifecycle state by lifecycle_msgs/GetState called
from the test's own node, the manager's report on /lifecycle_manager/status and
/diagnostics, the bridge's mission_status and the vehicle's own state on /vehicle_state. Mid
flight receding_horizon is SIGKILLed: the manager names it, the vehicle holds in OFFBOARD on
the manager's hold (not the bridge's own hold-then-land after 30 s without setpoints), then
lands on the manager's land and disarms; the other managed nodes are inactive, the bridge is
still active (the manager never deactivates it) and nothing was respawned.

The bridge is managed too (configured first, activated last). SIGKILLed mid flight, it is
named the dead node, hold and land are not asked (nobody could take them), the planners are
deactivated, and the vehicle does its own offboard-loss failsafe (risouav_sim --failsafe land:
AUTO.LAND) and lands and disarms: seen on the vehicle's ground-station MAVLink stream with
pymavlink, since /vehicle_state died with the bridge.
"""

import json
import signal
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from launch_testing_risouav import wait_until
from lifecycle_msgs.srv import GetState
from mission_graph import _pos, _speed, fly, Observer, start_graph, wait_ready
import numpy as np
from pymavlink import mavutil
import pytest
from risouav_bridge.run.launcher import free_udp_port
from risouav_msgs.msg import MissionStatus, VehicleState
from risouav_planner.ros import LATCHED_QOS
from std_msgs.msg import String

pytestmark = pytest.mark.e2e
PLANNERS = ('route_listener', 'tube_planner', 'receding_horizon', 'beamformer')
MANAGED = ('mavlink_bridge',) + PLANNERS
HOLD_BEFORE_LAND = 5.0  # the launch file's default
BRIDGE_HOLD_LAND = 30.0  # the bridge's own hold_land_timeout (config/bridge.yaml)


def lifecycle_state(test_node, name, timeout=20.0):
    """Ask a node its lifecycle state (lifecycle_msgs/GetState); None if it does not answer."""
    client = test_node.node.create_client(GetState, f'/{name}/get_state')
    try:
        if not client.wait_for_service(timeout_sec=timeout):
            return None
        future = client.call_async(GetState.Request())
        deadline = time.monotonic() + timeout
        while not future.done() and time.monotonic() < deadline:
            time.sleep(0.05)
        return future.result().current_state.label if future.done() else None
    finally:
        test_node.node.destroy_client(client)


def test_managed_graph_dead_node_holds_then_lands(launch, test_node, tmp_path):
    obs = Observer(test_node)
    reports = []
    test_node.node.create_subscription(
        String, '/lifecycle_manager/status',
        lambda m: reports.append((time.monotonic(), json.loads(m.data))), LATCHED_QOS)
    diags = test_node.collect(DiagnosticArray, '/diagnostics', 100)
    t_start = time.monotonic()
    graph = start_graph(launch, tmp_path, managed='true')
    assert 'lifecycle_manager' in graph.processes
    wait_ready(graph)
    t_active, active = obs.first(reports, 0.0, lambda r: r['state'] == 'active', 180,
                                 'the manager did not bring the graph up')
    print(f'bring-up: all managed nodes active {t_active - t_start:.1f} s after the launch '
          f"(the manager's own figure: {active['bring_up_s']:.1f} s from its first tick)")
    configured = [e for _, e in active['events'] if e.endswith(('configured', 'activated'))]
    assert configured == [f'{n}: configured' for n in MANAGED] + \
        [f'{n}: activated' for n in PLANNERS] + ['mavlink_bridge: activated'], configured
    for name in MANAGED:
        assert lifecycle_state(test_node, name) == 'active', name
    fly(test_node, obs, 8.0)
    assert obs.vehicle.armed and obs.vehicle.mode == 'OFFBOARD'
    graph['receding_horizon'].signal(signal.SIGKILL)
    t_kill = time.monotonic()
    wait_until(lambda: graph['receding_horizon'].returncode is not None, 5, 'still running')
    # the manager names the dead node (report, /diagnostics, log)
    t_dead, dead = obs.first(reports, t_kill, lambda r: r['dead_node'] is not None, 30,
                             'the manager did not report the dead node')
    assert dead['dead_node'] == 'receding_horizon', dead
    assert 'no answer to get_state' in dead['reason']
    graph.assert_wait_for('managed node receding_horizon died', 'lifecycle_manager', 5)
    wait_until(lambda: any(s.level == s.ERROR and 'receding_horizon died' in s.message and
                           s.name == '/lifecycle_manager' for d in list(diags)
                           for s in d.status), 10, 'no ERROR diagnostic naming the node')
    # the vehicle holds on the manager's hold: in OFFBOARD, armed, coming to rest
    t_hold, _ = obs.first(obs.status, t_kill, lambda s: s.state == MissionStatus.HOLDING and
                          'holding position' in s.message, 30, 'the bridge did not hold')
    t_land, land = obs.first(obs.status, t_hold, lambda s: s.state == MissionStatus.LANDING,
                             60, 'the bridge did not land')
    assert land.message == 'landing', land.message  # asked for, not the 30 s hold-then-land
    held = [s for t, s in obs.since(obs.states, t_hold) if t < t_land]
    # the bridge holds in OFFBOARD on a fixed setpoint, or in PX4's Hold (AUTO.LOITER) when
    # the hold finds it re-establishing OFFBOARD after a vehicle failsafe (a full make test
    # once stalled the machine for 1 s right after the SIGKILL: "offboard signal lost")
    modes = {s.mode for s in held}
    assert held and modes <= {'OFFBOARD', 'AUTO.LOITER'} and all(s.armed for s in held), modes
    if 'AUTO.LOITER' in modes:
        print(f'hold: in {sorted(modes)} (a vehicle failsafe came first)')
    at_hold = obs.state_at(t_hold)
    spread = max(np.linalg.norm(_pos(s) - _pos(at_hold)) for s in held)
    assert spread < 2.0 + _speed(at_hold) ** 2 / (2 * 3.0), spread  # braking at 3 m/s^2
    assert HOLD_BEFORE_LAND - 0.5 < t_land - t_hold < HOLD_BEFORE_LAND + 5.0, t_land - t_hold
    assert t_land - t_kill < BRIDGE_HOLD_LAND
    # ... then lands and disarms
    t_down, down = obs.first(obs.states, t_land, lambda s: s.landed_state ==
                             VehicleState.LANDED_STATE_ON_GROUND and not s.armed, 180,
                             'the vehicle did not land and disarm')
    assert down.position.z < 1.0, down.position.z
    print(f'take-down: dead node reported {t_dead - t_kill:.1f} s after the SIGKILL, hold '
          f'{t_hold - t_kill:.1f} s, land command {t_land - t_kill:.1f} s, on the ground and '
          f'disarmed {t_down - t_kill:.1f} s after the SIGKILL (from {_pos(at_hold)[2]:.0f} m)')
    # the rest deactivated in reverse order, nothing respawned
    final = wait_until(lambda: next((r for _, r in reversed(reports)
                                     if r['state'] == 'down'), None), 60, 'not taken down')
    assert final['take_down']['deactivated'] == ['beamformer', 'tube_planner',
                                                 'route_listener'], final['take_down']
    for name in ('route_listener', 'tube_planner', 'beamformer'):
        assert lifecycle_state(test_node, name) == 'inactive', name
    assert lifecycle_state(test_node, 'mavlink_bridge') == 'active'  # it landed the vehicle
    landed = wait_until(lambda: next((r['take_down']['landed_s'] for _, r in list(reports)
                                      if r['take_down'] and r['take_down']['landed_s']), None),
                        30, 'the manager did not report the landing')
    print(f"manager's figures: {json.dumps(final['take_down'])}; landed at {landed:.1f} s")
    assert graph.respawns == {} and graph['receding_horizon'].returncode == -signal.SIGKILL
    codes = graph.shutdown()
    assert codes.pop('receding_horizon') == -signal.SIGKILL
    assert all(code == 0 for code in codes.values()), codes


def _mode(hb):
    """PX4 (main, sub) mode of a HEARTBEAT (px4_custom_mode.h: main bits 16-23, sub 24-31)."""
    return (hb.custom_mode >> 16) & 0xFF, (hb.custom_mode >> 24) & 0xFF


AUTO_LAND = (4, 6)   # PX4_CUSTOM_MAIN_MODE_AUTO, PX4_CUSTOM_SUB_MODE_AUTO_LAND
OFFBOARD = (6, 0)


class GroundStation:
    """The vehicle's ground-station MAVLink stream, read with pymavlink in a thread."""

    def __init__(self):
        self.port = free_udp_port()
        self.link = mavutil.mavlink_connection(f'udpin:127.0.0.1:{self.port}',
                                               source_system=255)
        self.seen = []      # (monotonic time, armed, (main, sub) mode, landed_state, z up)
        self._landed = self._z = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.is_set():
            msg = self.link.recv_match(type=['HEARTBEAT', 'EXTENDED_SYS_STATE',
                                             'LOCAL_POSITION_NED'], blocking=True, timeout=0.2)
            if msg is None or msg.get_srcSystem() != 1 or msg.get_srcComponent() != 1:
                continue
            kind = msg.get_type()
            if kind == 'EXTENDED_SYS_STATE':
                self._landed = msg.landed_state
            elif kind == 'LOCAL_POSITION_NED':
                self._z = -msg.z
            else:
                armed = bool(msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                self.seen.append((time.monotonic(), armed, _mode(msg), self._landed, self._z))

    def since(self, t0):
        """What was seen from t0 on."""
        return [s for s in list(self.seen) if s[0] >= t0]

    def close(self):
        """Stop reading."""
        self._stop.set()
        self._thread.join(2)
        self.link.close()


def test_managed_graph_dead_bridge_is_named_and_the_vehicle_lands_on_its_failsafe(
        launch, test_node, tmp_path):
    obs = Observer(test_node)
    reports = []
    test_node.node.create_subscription(
        String, '/lifecycle_manager/status',
        lambda m: reports.append((time.monotonic(), json.loads(m.data))), LATCHED_QOS)
    gcs = GroundStation()
    try:
        graph = start_graph(launch, tmp_path, managed='true',
                            sim_args=f'--failsafe land --gcs-connection '
                                     f'udpout:127.0.0.1:{gcs.port}')
        wait_ready(graph)
        obs.first(reports, 0.0, lambda r: r['state'] == 'active', 180,
                  'the manager did not bring the graph up')
        fly(test_node, obs, 8.0)
        assert obs.vehicle.armed and obs.vehicle.mode == 'OFFBOARD'
        graph['mavlink_bridge'].signal(signal.SIGKILL)
        t_kill = time.monotonic()
        # the manager names the bridge, asks nothing of it, deactivates the planners
        t_dead, dead = obs.first(reports, t_kill, lambda r: r['dead_node'] is not None, 30,
                                 'the manager did not report the dead bridge')
        assert dead['dead_node'] == 'mavlink_bridge', dead
        assert 'no answer to get_state' in dead['reason']
        graph.assert_wait_for('managed node mavlink_bridge died', 'lifecycle_manager', 5)
        final = wait_until(lambda: next((r for _, r in reversed(reports)
                                         if r['state'] == 'down'), None), 60, 'not taken down')
        td = final['take_down']
        assert td['vehicle_flying'] and td['hold'] is None and td['land'] is None, td
        assert 'offboard-loss failsafe' in td['bridge_lost'], td
        assert td['deactivated'] == ['beamformer', 'receding_horizon', 'tube_planner',
                                     'route_listener'], td
        for name in PLANNERS:
            assert lifecycle_state(test_node, name) == 'inactive', name
        # the vehicle's own failsafe: OFFBOARD lost -> AUTO.LAND -> on the ground, disarmed
        on_ground = mavutil.mavlink.MAV_LANDED_STATE_ON_GROUND
        down = wait_until(lambda: next(
            (s for s in gcs.since(t_kill) if not s[1] and s[3] == on_ground), None), 180,
            f'the vehicle did not land and disarm: {gcs.seen[-3:]}')
        after = gcs.since(t_kill)
        t_land = next(t for t, _, m, _, _ in after if m == AUTO_LAND)
        assert all(armed and m == OFFBOARD for t, armed, m, _, _ in gcs.seen
                   if t_kill - 5.0 < t < t_kill), 'not flying OFFBOARD at the kill'
        assert t_land < down[0] and down[4] is not None and down[4] < 1.0, down
        flown = [z for t, _, _, _, z in gcs.seen if t_kill - 5.0 < t < t_kill and z]
        assert flown and min(flown) > 3.0, flown
        print(f'dead bridge: reported {t_dead - t_kill:.1f} s after the SIGKILL; AUTO.LAND '
              f'{t_land - t_kill:.1f} s, on the ground and disarmed {down[0] - t_kill:.1f} s '
              f'after the SIGKILL (from {min(flown):.0f} m); manager: {json.dumps(td)}')
        assert graph.respawns == {}
        codes = graph.shutdown()
        assert codes.pop('mavlink_bridge') == -signal.SIGKILL
        assert all(code == 0 for code in codes.values()), codes
    finally:
        gcs.close()
