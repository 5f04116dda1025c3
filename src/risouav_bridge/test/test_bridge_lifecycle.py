"""
mavlink_bridge as a managed node, driven over lifecycle_msgs as a lifecycle manager would.

Real processes: risouav_sim is the vehicle and mavlink_bridge runs with autostart false. The
MAVLink between them passes through a UDP relay in this test, which parses what the bridge
sends with pymavlink's own parser (independent of the bridge's code) and stamps each message.
The test's rclpy node calls /mavlink_bridge/change_state and get_state (ChangeState by id and
by label, as a client would) and checks on the wire: nothing from the bridge while it is
unconfigured or inactive (no HEARTBEAT, no SET_POSITION_TARGET_LOCAL_NED), HEARTBEAT at 1 Hz
once active, the setpoint stream once the mission runs; deactivate on the ground succeeds and
the wire goes silent again; deactivate and shutdown while the vehicle flies are refused (the
node stays active, the reason is on /diagnostics) and the stream goes on.
"""

import os
import select
import socket
import sys
import threading
import time

from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from pymavlink.dialects.v20 import common as mavlink2
import pytest
from risouav_bridge.run.launcher import free_udp_port

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from test_bridge_helpers import PROBE_NAME, procs, RosProbe  # noqa: E402, F401, I100

BRIDGE_COMPONENT = 191        # the bridge's MAVLink component id (its default)
STREAMED = ('HEARTBEAT', 'SET_POSITION_TARGET_LOCAL_NED')
SETPOINT_RATE = 20.0          # Hz, the bridge's default setpoint_rate


class WireTap:
    """A UDP relay sim <-> bridge that parses and stamps what the bridge sends (pymavlink)."""

    def __init__(self, bridge_port):
        self.listen = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)   # the sim sends here
        self.listen.bind(('127.0.0.1', 0))
        self.port = self.listen.getsockname()[1]
        self.upstream = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # to the bridge
        self.upstream.bind(('127.0.0.1', 0))
        self.bridge = ('127.0.0.1', bridge_port)
        self.sim = None
        self.parser = mavlink2.MAVLink(None)
        self.parser.robust_parsing = True
        self.sent = []            # (monotonic time, message type) the bridge sent
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.is_set():
            ready, _, _ = select.select([self.listen, self.upstream], [], [], 0.05)
            for sock in ready:
                try:
                    data, addr = sock.recvfrom(65535)
                except OSError:     # e.g. ICMP unreachable while the bridge has no socket
                    continue
                if sock is self.listen:
                    self.sim = addr
                    try:
                        self.upstream.sendto(data, self.bridge)
                    except OSError:
                        pass
                    continue
                t = time.monotonic()
                for msg in self.parser.parse_buffer(data) or []:
                    if msg.get_srcComponent() == BRIDGE_COMPONENT:
                        with self.lock:
                            self.sent.append((t, msg.get_type()))
                if self.sim is not None:
                    self.listen.sendto(data, self.sim)

    def count(self, kind, since, until=None):
        """Messages of type `kind` the bridge sent in [since, until)."""
        until = until if until is not None else float('inf')
        with self.lock:
            return sum(1 for t, k in self.sent if k == kind and since <= t < until)

    def close(self):
        """Stop relaying."""
        self._stop.set()
        self._thread.join(2)
        self.listen.close()
        self.upstream.close()


class Lifecycle:
    """The lifecycle_msgs client side, on the probe's node."""

    def __init__(self, probe, name='/mavlink_bridge'):
        self.probe = probe
        self.get = probe.node.create_client(GetState, f'{name}/get_state')
        self.change = probe.node.create_client(ChangeState, f'{name}/change_state')

    def _call(self, client, request, timeout=20.0):
        self.probe.wait(client.service_is_ready, timeout, client.srv_name)
        future = client.call_async(request)
        self.probe.wait(future.done, timeout, f'answer of {client.srv_name}')
        return future.result()

    def state(self):
        """Return the node's lifecycle state label."""
        return self._call(self.get, GetState.Request()).current_state.label

    def transition(self, id=0, label=''):
        """Ask for a transition by id or label; return success."""
        request = ChangeState.Request(transition=Transition(id=id, label=label))
        return self._call(self.change, request).success


@pytest.fixture
def managed_bridge(procs):  # noqa: F811
    """risouav_sim -> WireTap -> mavlink_bridge (autostart false); yields (tap, probe, lc)."""
    bridge_port = free_udp_port()
    tap = WireTap(bridge_port)
    bridge = procs.start(['mavlink_bridge', '--ros-args', '-p', 'autostart:=false',
                          '-p', f'connection:=udpin:127.0.0.1:{bridge_port}',
                          '-p', f'expected_setpoint_publisher:={PROBE_NAME}',
                          '-p', 'takeoff_altitude:=3.0', '-p', 'hold_land_timeout:=0.0'])
    bridge.wait_for('ready', 30)
    sim = procs.start(['risouav_sim', '--connection', f'udpout:127.0.0.1:{tap.port}',
                       '--seed', '1'])
    sim.wait_for('ready', 20)
    probe = RosProbe(int(procs.env['ROS_DOMAIN_ID']))
    try:
        yield tap, probe, Lifecycle(probe), bridge
    finally:
        probe.close()
        tap.close()


def _services(probe):
    return {name for name, _ in probe.node.get_service_names_and_types()}


def _silent_while(tap, probe, seconds):
    """Spin for `seconds`; return what the bridge streamed meanwhile."""
    t0 = time.monotonic()
    probe.spin(seconds)
    return {kind: tap.count(kind, t0) for kind in STREAMED}


def test_an_inactive_bridge_is_silent_until_activated_and_deactivates_on_the_ground(
        managed_bridge):
    tap, probe, lc, _ = managed_bridge
    assert lc.state() == 'unconfigured'
    probe.wait(lambda: tap.sim is not None, 20, 'the vehicle sending')
    assert _silent_while(tap, probe, 2.0) == {k: 0 for k in STREAMED}

    # configure (by id): the link is open and receiving, but nothing goes out, nothing is
    # published and the mission services do not exist yet
    assert lc.transition(id=Transition.TRANSITION_CONFIGURE)
    assert lc.state() == 'inactive'
    assert _silent_while(tap, probe, 3.0) == {k: 0 for k in STREAMED}
    assert probe.states == [] and probe.status == []
    assert '/mavlink_bridge/start_mission' not in _services(probe)

    # activate (by label): HEARTBEAT at 1 Hz at once, the vehicle's state known already
    t_active = time.monotonic()
    assert lc.transition(label='activate')
    assert lc.state() == 'active'
    probe.wait(lambda: probe.states and probe.states[-1].link_alive, 5, 'vehicle_state')
    probe.spin(max(0.0, t_active + 4.0 - time.monotonic()))
    beats = tap.count('HEARTBEAT', t_active)
    assert 3 <= beats <= 6, beats           # 4 s at 1 Hz (+ the one at activation)
    assert tap.count('HEARTBEAT', t_active, t_active + 1.5) >= 1
    assert tap.count('SET_POSITION_TARGET_LOCAL_NED', t_active) == 0  # IDLE: nothing to fly
    assert probe.status and probe.step == 'IDLE'
    probe.wait(lambda: '/mavlink_bridge/start_mission' in _services(probe), 10, 'services')

    # deactivate on the ground: allowed; the wire goes silent (a message in flight allowed)
    assert lc.transition(id=Transition.TRANSITION_DEACTIVATE)
    t_off = time.monotonic()
    assert lc.state() == 'inactive'
    probe.spin(3.0)
    assert {k: tap.count(k, t_off + 0.3) for k in STREAMED} == {k: 0 for k in STREAMED}

    # and back: activate again streams again; cleanup closes the link
    t_again = time.monotonic()
    assert lc.transition(label='activate')
    probe.spin(2.5)
    assert tap.count('HEARTBEAT', t_again) >= 2
    assert lc.transition(label='deactivate') and lc.transition(label='cleanup')
    assert lc.state() == 'unconfigured'
    t_clean = time.monotonic()
    probe.spin(2.0)
    assert {k: tap.count(k, t_clean) for k in STREAMED} == {k: 0 for k in STREAMED}


def test_deactivate_and_shutdown_are_refused_while_the_vehicle_flies(managed_bridge):
    tap, probe, lc, bridge = managed_bridge
    assert lc.transition(label='configure') and lc.transition(label='activate')
    probe.wait(lambda: probe.states and probe.states[-1].link_alive, 20, 'link alive')
    t_start = time.monotonic()
    reply = probe.call('/mavlink_bridge/start_mission')
    assert reply.success, reply.message
    probe.wait(lambda: probe.step in ('FOLLOWING', 'HOLDING'), 40, 'in the air')
    assert probe.states[-1].armed and probe.states[-1].position.z > 2.0
    assert tap.count('SET_POSITION_TARGET_LOCAL_NED', t_start) > 0

    # flying: deactivate (by id and by label) and shutdown are refused, the node stays active
    t_refused = time.monotonic()
    assert not lc.transition(id=Transition.TRANSITION_DEACTIVATE)
    assert not lc.transition(label='deactivate')
    assert not lc.transition(id=Transition.TRANSITION_ACTIVE_SHUTDOWN)
    assert not lc.transition(label='shutdown')
    assert lc.state() == 'active'
    probe.wait(lambda: any(s.level == s.ERROR and s.name == '/mavlink_bridge' and
                           'deactivate refused' in s.message and 'flying' in s.message
                           for d in probe.diagnostics for s in d.status), 10,
               'the refusal on /diagnostics')
    bridge.wait_for('shutdown refused: the vehicle is flying', 5)
    # ... and the stream goes on: 3 s at 20 Hz, and HEARTBEAT
    t0 = time.monotonic()
    probe.spin(3.0)
    streamed = tap.count('SET_POSITION_TARGET_LOCAL_NED', t0, t0 + 3.0)
    assert streamed >= 0.8 * 3.0 * SETPOINT_RATE, streamed
    assert tap.count('HEARTBEAT', t_refused) >= 3
    assert probe.states[-1].armed and probe.states[-1].mode == 'OFFBOARD'

    # landed and disarmed, the bridge may stop
    assert probe.call('/mavlink_bridge/land').success
    probe.wait(lambda: probe.step == 'LANDED' and not probe.states[-1].armed, 90, 'LANDED')
    assert lc.transition(label='deactivate')
    t_off = time.monotonic()
    assert lc.state() == 'inactive'
    probe.spin(2.0)
    assert {k: tap.count(k, t_off + 0.3) for k in STREAMED} == {k: 0 for k in STREAMED}
