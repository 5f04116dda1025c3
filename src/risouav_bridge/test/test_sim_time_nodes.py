"""
Nodes on sim time (issue 17): the executive, the lifecycle manager and the recorder on /clock.

The test is the clock: a plain rclpy publisher of rosgraph_msgs/Clock, SPEED times faster than
the wall from EPOCH (not 0, which is ROS's "no time yet", and far from the date, so a wall
stamp cannot pass for it). Each node runs as its own process with use_sim_time; what it
reports or stamps is compared with the sim time the test computes from its own monotonic clock
(EPOCH + SPEED * wall time since the clock started), never with the node's code. At SPEED 5 a
node still on the wall clock is off by a factor of 5, far outside every window here, which are
wide enough for a busy 2-core machine (LAG: 1 s of wall time between a node's act and the
test's callback).
"""

import json
import os
import signal
import statistics
import sys
import threading
import time

from action_msgs.msg import GoalStatus
from launch_testing_risouav import wait_until
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from mcap.reader import make_reader
import pytest
from rclpy.action import ActionClient
from rclpy.serialization import deserialize_message
from risouav_msgs.action import FlyMission
from risouav_msgs.msg import Setpoint, TubePath, TubeSphere, VehicleState
from risouav_planner.ros import BackgroundNode, LATCHED_QOS
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
from std_srvs.srv import Trigger

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from mcap_test_util import Proc, start_recorder  # noqa: E402

pytestmark = pytest.mark.e2e

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(
    os.path.abspath(__file__)))))
SCENARIO = os.path.join(ROOT, 'maps', 'dense_urban')
SPEED = 5.0
EPOCH_NS = 1_000 * 1_000_000_000   # 1970-01-01 00:16:40: no wall stamp is near it
CLOCK_HZ = 50.0                    # /clock messages per wall second (0.1 s of sim time apart)
LAG = 1.0 * SPEED                  # sim s: 1 s of wall time for a message to get across


class SimClock:
    """The test's /clock: EPOCH_NS + SPEED x the wall time since start(), at CLOCK_HZ."""

    def __init__(self, node):
        self._pub = node.create_publisher(Clock, '/clock', 10)
        self._m0 = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self):
        """Start publishing (ROS time reads 0 in the nodes until the first message)."""
        self._m0 = time.monotonic_ns()
        self._thread.start()

    def now_ns(self):
        """Sim time now, ns: what the clock says at this instant (None before start)."""
        if self._m0 is None:
            return None
        return EPOCH_NS + int(SPEED * (time.monotonic_ns() - self._m0))

    def now(self):
        """Sim time now, s."""
        return self.now_ns() * 1e-9

    def _run(self):
        msg = Clock()
        while not self._stop.wait(1.0 / CLOCK_HZ):
            msg.clock.sec, msg.clock.nanosec = divmod(self.now_ns(), 1_000_000_000)
            self._pub.publish(msg)

    def stop(self):
        """Stop publishing."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2)


@pytest.fixture
def sim_clock(test_node):
    """Give the test a SimClock on its test node, not started yet."""
    clock = SimClock(test_node.node)
    yield clock
    clock.stop()


def _start(args, ready='ready'):
    proc = Proc(args)
    try:
        proc.wait_for(ready, 60)
    except BaseException:
        proc.stop(signal.SIGKILL)
        raise
    return proc


def _stop(proc):
    code = proc.stop(signal.SIGINT)
    assert code == 0, (code, proc.output[-3000:])


# ---- mission_executive ------------------------------------------------------------------------

def test_executive_feedback_elapsed_and_call_timeout_follow_the_clock(test_node, sim_clock):
    # the executive's peers are the test's: tube, vehicle and setpoint publishers, and a
    # start_mission service that takes the request and never answers (its own node and thread)
    node = test_node.node
    stub = BackgroundNode(node.context, 'mavlink_bridge')
    asked, release = [], threading.Event()

    def start_mission(request, response):
        asked.append(sim_clock.now())
        release.wait(60)
        response.success = False
        return response
    stub.node.create_service(Trigger, '/mavlink_bridge/start_mission', start_mission)
    tube_pub = node.create_publisher(TubePath, 'tube_path', LATCHED_QOS)
    vehicle_pub = node.create_publisher(VehicleState, 'vehicle_state', 10)
    setpoint_pub = node.create_publisher(Setpoint, 'setpoint', 10)
    feedback, results = [], []
    client = ActionClient(node, FlyMission, '/fly_mission')
    proc = _start(['mission_executive', '--ros-args', '-p', f'scenario:={SCENARIO}',
                   '-p', 'use_sim_time:=true'])
    try:
        assert client.wait_for_server(timeout_sec=30), 'no /fly_mission action server'
        # requests on the executor's thread (BackgroundNode.on_executor: rclpy's race)
        sent = test_node.on_executor(lambda: client.send_goal_async(
            FlyMission.Goal(), feedback_callback=lambda m: feedback.append(
                (sim_clock.now(), m.feedback))))
        future = wait_until(lambda: sent.done() and sent.result(), 30, 'goal not sent')
        handle = wait_until(lambda: future.done() and future.result(), 30, 'no goal answer')
        assert handle.accepted
        requested = test_node.on_executor(handle.get_result_async)
        result = wait_until(lambda: requested.done() and requested.result(), 30,
                            'result not requested')
        result.add_done_callback(lambda f: results.append((sim_clock.now(), f.result())))
        time.sleep(1.5)
        assert not feedback, 'the mission started before the first /clock message'

        sim_clock.start()
        wait_until(lambda: sim_clock.now() >= EPOCH_NS * 1e-9 + 10.0, 30)
        # 10 s of sim time waiting for the tube; then the tube, the link and a setpoint
        tube_pub.publish(TubePath(spheres=[TubeSphere(radius=5.0)]))
        stop = threading.Event()

        def graph():
            while not stop.wait(0.05):
                vehicle_pub.publish(VehicleState(link_alive=True, landed_state=1))
                setpoint_pub.publish(Setpoint())
        threading.Thread(target=graph, daemon=True).start()
        try:
            wait_until(lambda: results, 60, 'the goal did not end')
        finally:
            stop.set()
    finally:
        release.set()
        client.destroy()
        stub.destroy()
        _stop(proc)

    t_result, done = results[0]
    result = done.result
    assert done.status == GoalStatus.STATUS_ABORTED, done.status
    assert 'start_mission' in result.not_completed_because and \
        'did not answer' in result.not_completed_because, result.not_completed_because
    # the call timed out after CALL_TIMEOUT_S = 10 s of sim time (50 s if on the wall clock)
    assert len(asked) == 1, asked
    steps = json.loads(result.summary_json)['steps']
    assert 10.0 - LAG <= t_result - asked[0] <= 10.0 + 2 * LAG, (t_result - asked[0], steps)
    # elapsed_s counts sim time from the machine's start, which was at the first tick:
    # arrival (test clock) minus elapsed_s is that start, give or take the lag
    epoch = EPOCH_NS * 1e-9
    starts = [t - f.elapsed_s for t, f in feedback]
    assert epoch - 0.1 <= min(starts) and max(starts) <= epoch + LAG, (min(starts) - epoch,
                                                                       max(starts) - epoch)
    assert epoch <= t_result - result.duration_s <= epoch + LAG
    span = feedback[-1][1].elapsed_s - feedback[0][1].elapsed_s
    assert span >= 18.0, span
    # 2 Hz of sim time (10 Hz of wall time; 0.4 Hz if paced on the wall clock), plus one per
    # state change (at most 4 here); the median gap, as a loop stalled for over 0.4 s of wall
    # time (2 s of sim time, seen on a loaded machine) skips what it missed
    elapsed = [round(f.elapsed_s, 2) for _, f in feedback]
    assert len(feedback) <= 2.0 * span + 6, (len(feedback), span, elapsed)
    gaps = [b.elapsed_s - a.elapsed_s for (_, a), (_, b) in zip(feedback, feedback[1:])]
    assert 0.4 <= statistics.median(gaps) <= 0.6, (statistics.median(gaps), elapsed)
    assert [f.state for _, f in feedback][0] == 'WAIT_TUBE' and feedback[-1][1].state == 'DONE'
    print(f'executive: {len(feedback)} feedback in {span:.1f} s of sim time; call timed out '
          f'after {t_result - asked[0]:.2f} s of sim time')


# ---- lifecycle_manager ------------------------------------------------------------------------

class StubLifecycleNode:
    """A managed node's lifecycle services only, on its own node: destroy() is its death."""

    LABELS = {Transition.TRANSITION_CONFIGURE: 'inactive',
              Transition.TRANSITION_ACTIVATE: 'active',
              Transition.TRANSITION_DEACTIVATE: 'inactive'}

    def __init__(self, context, name, clock):
        self._bg = BackgroundNode(context, name)
        self.label = 'unconfigured'
        self.asked = []    # test-clock time of each get_state
        self._clock = clock
        self._bg.node.create_service(GetState, f'/{name}/get_state', self._get)
        self._bg.node.create_service(ChangeState, f'/{name}/change_state', self._change)

    def _get(self, request, response):
        self.asked.append(self._clock.now())
        response.current_state = State(label=self.label)
        return response

    def _change(self, request, response):
        self.label = self.LABELS[request.transition.id]
        response.success = True
        return response

    def destroy(self):
        """Stop answering: the node's services go away, as a killed process's do."""
        if self._bg is not None:
            self._bg.destroy()
            self._bg = None


def test_lifecycle_manager_bond_and_hold_before_land_in_sim_time(test_node, sim_clock):
    node = test_node.node
    calls = {'hold': [], 'land': []}

    def trigger(name):
        def answer(request, response):
            calls[name].append(sim_clock.now())
            response.success, response.message = True, name
            return response
        return answer
    for name in calls:
        node.create_service(Trigger, f'/mavlink_bridge/{name}', trigger(name))
    statuses = []
    node.create_subscription(String, '/lifecycle_manager/status',
                             lambda m: statuses.append(json.loads(m.data)), LATCHED_QOS)
    vehicle_pub = node.create_publisher(VehicleState, 'vehicle_state', 10)
    stop = threading.Event()

    def flying():
        while not stop.wait(0.05):
            vehicle_pub.publish(VehicleState(armed=True, mode='OFFBOARD',
                                             landed_state=VehicleState.LANDED_STATE_IN_AIR))
    threading.Thread(target=flying, daemon=True).start()
    stub = StubLifecycleNode(node.context, 'lc_stub', sim_clock)
    sim_clock.start()
    proc = _start(['lifecycle_manager', '--ros-args', '-p', 'use_sim_time:=true',
                   '-p', 'node_names:=[lc_stub]', '-p', 'heartbeat_period:=0.5',
                   '-p', 'bond_timeout:=4.0', '-p', 'hold_before_land:=5.0'])
    try:
        wait_until(lambda: stub.label == 'active', 30, 'the manager did not activate lc_stub')
        t_active = sim_clock.now()
        wait_until(lambda: sim_clock.now() >= t_active + 5.0, 30)
        beats = [t for t in stub.asked if t >= t_active]
        stub.destroy()
        t_last = stub.asked[-1]   # its last answer
        wait_until(lambda: calls['land'], 60, 'the manager did not land the vehicle')
        wait_until(lambda: statuses and statuses[-1]['state'] == 'down', 30,
                   'the manager did not report the take-down')
    finally:
        stop.set()
        stub.destroy()
        _stop(proc)
    # heartbeats every heartbeat_period = 0.5 s of sim time (2.5 s if on the wall clock)
    assert len(beats) >= 5, beats
    period = statistics.median(b - a for a, b in zip(beats, beats[1:]))
    assert 0.4 <= period <= 0.8, period
    # dead once silent for bond_timeout = 4 s of sim time and of wall time (a live node
    # starved of CPU is not dead): the wall's 4 s are 4 x SPEED s of this test's sim time
    assert len(calls['hold']) == 1 and len(calls['land']) == 1, calls
    detected = calls['hold'][0] - t_last
    bond = max(4.0, 4.0 * SPEED)
    assert bond - 1.0 <= detected <= bond + LAG, detected
    # held hold_before_land = 5 s of sim time, then told to land
    held = calls['land'][0] - calls['hold'][0]
    assert 5.0 - LAG <= held <= 5.0 + LAG, held
    status = statuses[-1]
    assert status['dead_node'] == 'lc_stub', status
    assert 'wall' in status['reason'], status['reason']
    assert 5.0 <= status['take_down']['land']['sent_s'] <= 5.0 + 0.5, status['take_down']
    print(f'lifecycle_manager: heartbeat {period:.2f} s, dead after {detected:.2f} s, held '
          f'{held:.2f} s (sim time)')


# ---- mcap_recorder ----------------------------------------------------------------------------

@pytest.mark.parametrize('executor', ['single', 'events'])
def test_recorder_logs_messages_at_the_node_clock(test_node, sim_clock, tmp_path, executor):
    node = test_node.node
    pub = node.create_publisher(String, '/chatter', 100)
    out = tmp_path / 'bag'
    rec = start_recorder(out, use_sim_time='true', topics='[/chatter,/clock]',
                         executor=executor)
    sent = []   # (text, test-clock ns, wall ns) at publish
    try:
        for i in range(10):  # before the first /clock: not recorded (rosbag2's --use-sim-time)
            pub.publish(String(data=f'pre {i}'))
            time.sleep(0.1)
        sim_clock.start()
        wait_until(lambda: pub.get_subscription_count() >= 1, 30,
                   'the recorder did not subscribe to /chatter')
        time.sleep(0.5)
        for i in range(20):
            text = f'post {i}'
            sent.append((text, sim_clock.now_ns(), time.time_ns()))
            pub.publish(String(data=text))
            time.sleep(0.1)
        time.sleep(1.0)
    finally:
        code = rec.stop(signal.SIGINT)
        rec.stop(signal.SIGKILL)
    assert code == 0, rec.output
    got = {}
    clocks = []
    files = sorted(p for p in os.listdir(out) if p.endswith('.mcap'))
    for name in files:
        with open(out / name, 'rb') as f:
            for _, channel, message in make_reader(f).iter_messages():
                if channel.topic == '/chatter':
                    text = deserialize_message(message.data, String).data
                    got[text] = (message.log_time, message.publish_time)
                elif channel.topic == '/clock':
                    c = deserialize_message(message.data, Clock).clock
                    clocks.append((message.log_time, c.sec * 1_000_000_000 + c.nanosec))
    assert not [t for t in got if t.startswith('pre')], sorted(got)
    assert [t for t, _, _ in sent if t not in got] == [], sorted(got)
    lag_ns = int(LAG * 1e9)
    for text, sim_ns, wall_ns in sent:
        log_time, publish_time = got[text]
        # log time: the node's /clock time at receipt (a stale tick at worst), not the wall
        assert sim_ns - lag_ns <= log_time <= sim_ns + lag_ns, (text, log_time - sim_ns)
        if executor == 'single':  # publish time: the publisher's own (wall) source timestamp
            assert abs(publish_time - wall_ns) < 1_000_000_000, (text, publish_time - wall_ns)
        else:  # the EventsExecutor gives no message info: publish time = receive time
            assert publish_time == log_time
    logs = [got[t][0] for t, _, _ in sent]
    spacing = statistics.median(b - a for a, b in zip(logs, logs[1:])) * 1e-9
    assert 0.35 <= spacing <= 0.65, spacing   # 0.1 s of wall time apart: 0.5 s of sim time
    # the recorded /clock messages: each logged at about the time it carries
    assert len(clocks) > 50, len(clocks)
    for log_time, value in clocks:
        assert value - lag_ns <= log_time <= value + lag_ns, (log_time - value)
    print(f'recorder: {len(sent)} messages spaced {spacing:.2f} s of sim time, '
          f'{len(clocks)} /clock messages')
