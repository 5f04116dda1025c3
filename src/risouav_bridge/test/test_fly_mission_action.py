"""
FlyMission end to end (issue 17): the mission graph's /fly_mission action, from a plain client.

The test starts the mission launch file on dense_urban with the `launch` fixture and talks to
the graph only as any ROS 2 user would: an rclpy ActionClient of risouav_msgs/action/FlyMission
and subscriptions to vehicle_state, mission_status and ambulance/state, which are what the
checks compare the feedback and the result against (not the executive's own code).

One graph, two goals: the first is canceled mid-route, and the vehicle must hold (bridge
HOLDING, or AUTO.LOITER) and then land (AUTO.LAND, landed and disarmed) before the result says
canceled; the second takes off again from the ground and completes. To keep the suite short
the second goal ends after 8 s of route time (its `route_time_limit` option), then lands.
The graph runs at the test speed (--speed 4 on /clock unless RISOUAV_TEST_SPEED=real): how
long the vehicle held is read from the stamps of the graph's messages, on its own clock.
"""

import math
import os
import time

from action_msgs.msg import GoalStatus
from launch_testing_risouav import wait_until
import pytest
from rclpy.action import ActionClient
from risouav_bridge.run.launcher import free_udp_port, launch_file_path
from risouav_fixtures import LAUNCH_SPEED_ARGS
from risouav_msgs.action import FlyMission
from risouav_msgs.msg import AmbulanceState, MissionStatus, VehicleState
from risouav_planner.ros import LATCHED_QOS
from risouav_planner.scenario import load_scenario

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(
    os.path.abspath(__file__)))))
SCENARIO = os.path.join(ROOT, 'maps', 'dense_urban')
CANCEL_AT_ROUTE_TIME = 12.0
SECOND_GOAL_ROUTE_TIME = 8.0

pytestmark = pytest.mark.e2e


class Seen:
    """Every message the test's node receives, with its arrival time."""

    def __init__(self, node):
        self.vehicle, self.status, self.ambulance, self.feedback = [], [], [], []

        def keep(into):
            return lambda msg: into.append((time.monotonic(), msg))
        node.create_subscription(VehicleState, 'vehicle_state', keep(self.vehicle), 100)
        node.create_subscription(MissionStatus, 'mission_status', keep(self.status),
                                 LATCHED_QOS)
        node.create_subscription(AmbulanceState, 'ambulance/state', keep(self.ambulance), 10)
        self.on_feedback = lambda msg: self.feedback.append((time.monotonic(), msg.feedback))

    @staticmethod
    def after(series, t0, predicate=lambda m: True):
        """Return the (time, msg) items after t0 that match predicate."""
        return [(t, m) for t, m in list(series) if t > t0 and predicate(m)]

    def first(self, series, t0, predicate, timeout, what):
        """Wait for the earliest item after t0 matching predicate; return (time, msg)."""
        return wait_until(lambda: next(iter(self.after(series, t0, predicate)), None),
                          timeout, f'{what} (within {timeout} s)')

    def last(self, series):
        """Return the newest message of a series (None before the first)."""
        return series[-1][1] if series else None


def stamp(msg):
    """Return a message's header time in seconds (on the clock of the node that sent it)."""
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def await_future(future, timeout, what):
    """Wait for an rclpy future (spun by the test node's thread); return its result."""
    wait_until(future.done, timeout, f'{what} within {timeout} s')
    return future.result()


def request(test_node, call, timeout, what):
    """Make an action request on the test node's executor thread; return its future."""
    return await_future(test_node.on_executor(call), timeout, f'{what} was not sent')


def send(test_node, client, seen, goal, timeout=30.0):
    """Send a goal; return its handle (accepted or not)."""
    return await_future(request(test_node, lambda: client.send_goal_async(
        goal, feedback_callback=seen.on_feedback), timeout, 'the goal'), timeout,
        'no answer to the goal')


def on_ground_disarmed(seen):
    """
    Wait until the test node's own vehicle_state is on the ground and disarmed, as the result said.

    The result can reach the test node before the vehicle_state that the executive saw: the
    topic's newest message is awaited briefly, not read at once.
    """
    def done():
        v = seen.last(seen.vehicle)
        return v.landed_state == VehicleState.LANDED_STATE_ON_GROUND and not v.armed
    wait_until(done, 10, 'the result said landed, but vehicle_state is not on the ground '
               'and disarmed')


def check_feedback(seen, t0, t1, vehicle_around, ambulance_around):
    """
    Feedback in [t0, t1]: >= 1 Hz, no gap over 1.5 s, values matching the graph's topics.

    A feedback message is matched with the vehicle and ambulance messages the test node
    received around it: on a busy machine the topics reach the test node with delays of their
    own, and at --speed the vehicle flies several metres in a tenth of a wall second.
    """
    items = [(t, f) for t, f in list(seen.feedback) if t0 <= t <= t1]
    span = t1 - t0
    assert len(items) >= span, f'{len(items)} feedback messages in {span:.1f} s'
    times = [t for t, _ in items]
    gaps = [b - a for a, b in zip([t0] + times, times + [t1])]
    assert max(gaps) <= 1.5, f'feedback gap of {max(gaps):.2f} s'
    duration = load_scenario(SCENARIO).route.duration
    for t, f in items:
        assert f.state == 'FOLLOW', f.state
        assert 0.0 <= f.route_time <= duration and f.route_duration == pytest.approx(duration)
        lag = min(abs(f.route_time - a.route_time) for a in ambulance_around(t))
        assert lag < 1.5, (f.route_time, t, lag)
        around = vehicle_around(t)
        assert f.vehicle_mode == 'OFFBOARD' and f.armed and not f.landed
        assert all(v.mode == 'OFFBOARD' for v in around), {v.mode for v in around}
        off = min(math.dist((f.position.x, f.position.y, f.position.z),
                            (v.position.x, v.position.y, v.position.z)) for v in around)
        assert off < 10.0, (f.position, t, off)
        assert f.bridge_state in ('FOLLOWING', 'HOLDING'), f.bridge_state
        assert math.isfinite(f.snr_db) and f.snr_db > 0.0, f.snr_db
        assert 0.0 <= f.distance_to_tube_m < 20.0, f.distance_to_tube_m
        assert 0 <= f.segment <= 8 and f.slot >= 0
    assert any(f.los_bsru and f.los_rumt for _, f in items), 'never LoS on both links'
    return len(items) / span, max(gaps)


def test_fly_mission_cancel_holds_then_lands_and_a_second_goal_completes(launch, test_node,
                                                                         tmp_path):
    scenario = load_scenario(SCENARIO)
    seen = Seen(test_node.node)
    graph = launch(launch_file_path(), scenario=SCENARIO, mavlink_port=free_udp_port(),
                   record=tmp_path / 'bag', seed=0, respawn='false', **LAUNCH_SPEED_ARGS)
    for name in graph.processes:
        graph.assert_wait_for('ready', name, timeout=90)
    client = ActionClient(test_node.node, FlyMission, '/fly_mission')
    assert client.wait_for_server(timeout_sec=60), 'no /fly_mission action server'

    # a goal for another scenario than the graph's is refused
    assert not send(test_node, client, seen, FlyMission.Goal(scenario='open_field')).accepted

    # ---- goal 1: flown, then canceled mid-route -------------------------------------------
    t_goal = time.monotonic()
    first = send(test_node, client, seen, FlyMission.Goal(scenario=scenario.name))
    assert first.accepted
    result_1 = request(test_node, first.get_result_async, 30, 'the result request')
    # one goal at a time
    assert not send(test_node, client, seen, FlyMission.Goal()).accepted
    t_mid, _ = seen.first(seen.ambulance, t_goal,
                          lambda a: a.route_time >= CANCEL_AT_ROUTE_TIME, 400,
                          'the ambulance did not get mid-route')
    t_follow = next(t for t, f in list(seen.feedback) if f.state == 'FOLLOW')

    def around(series):  # what the test node received within 2 s of t (at least the nearest)
        def near(t):
            items = list(series)
            return [m for u, m in items if abs(u - t) <= 2.0] or \
                [min(items, key=lambda item: abs(item[0] - t))[1]]
        return near
    rate, gap = check_feedback(seen, max(t_follow + 1.0, t_mid - 10.0), t_mid,
                               around(seen.vehicle), around(seen.ambulance))
    at_cancel = seen.last(seen.vehicle)
    t_cancel = time.monotonic()
    answer = await_future(request(test_node, first.cancel_goal_async, 30, 'the cancel'), 30,
                          'no answer to the cancel')
    assert len(answer.goals_canceling) == 1

    def held_since():
        times = [(t, m) for t, m in seen.after(seen.status, t_cancel)
                 if m.state == MissionStatus.HOLDING] + \
            [(t, v) for t, v in seen.after(seen.vehicle, t_cancel) if v.mode == 'AUTO.LOITER']
        return min(times, key=lambda item: item[0]) if times else None
    t_hold, hold_msg = wait_until(held_since, 30, 'the vehicle did not hold after the cancel')
    t_land, land_msg = seen.first(seen.vehicle, t_hold, lambda v: v.mode == 'AUTO.LAND', 60,
                                  'the vehicle did not land after holding')
    held_s = stamp(land_msg) - stamp(hold_msg)  # the graph's time (sim time at --speed)
    # held: from the hold until the landing it stays near where it was canceled
    held = [v for t, v in seen.after(seen.vehicle, t_hold) if t < t_land]
    assert held and all(v.armed and v.landed_state != VehicleState.LANDED_STATE_ON_GROUND
                        for v in held), {(v.armed, v.landed_state, v.mode) for v in held}
    drift = max(math.dist((v.position.x, v.position.y, v.position.z),
                          (at_cancel.position.x, at_cancel.position.y, at_cancel.position.z))
                for v in held)
    # flown on at its speed until the hold began (on the graph's clock), then braked at 3 m/s^2
    v_cancel = math.hypot(at_cancel.velocity.x, at_cancel.velocity.y)
    reach = 10.0 + v_cancel * (stamp(hold_msg) - stamp(at_cancel)) + v_cancel ** 2 / (2 * 3.0)
    assert drift < reach, f'the held vehicle moved {drift:.1f} m (bound {reach:.1f} m)'
    assert held_s >= 1.0, f'landed {held_s:.2f} s after the hold began: without holding'
    done_1 = await_future(result_1, 400, 'no result of the canceled goal')
    assert done_1.status == GoalStatus.STATUS_CANCELED, done_1.status
    r1 = done_1.result
    assert r1.canceled and not r1.success and r1.landed and r1.ended_by == 'canceled'
    assert r1.not_completed_because == 'canceled'
    on_ground_disarmed(seen)
    print(f'goal 1: feedback {rate:.1f} Hz (max gap {gap:.2f} s); canceled at route time '
          f'{CANCEL_AT_ROUTE_TIME} s; held {held_s:.1f} s within {drift:.1f} m; '
          f'on the ground {time.monotonic() - t_land:.0f} s after AUTO.LAND')

    # ---- goal 2, same graph: takes off from the ground again and completes ----------------
    t_goal2 = time.monotonic()
    second = send(test_node, client, seen,
                  FlyMission.Goal(route_time_limit=SECOND_GOAL_ROUTE_TIME))
    assert second.accepted
    done_2 = await_future(request(test_node, second.get_result_async, 30,
                                  'the result request'), 600, 'no result of the second goal')
    r2 = done_2.result
    assert done_2.status == GoalStatus.STATUS_SUCCEEDED, (done_2.status,
                                                          r2.not_completed_because)
    assert r2.success and r2.landed and r2.route_flown_in_offboard and not r2.canceled
    assert r2.ended_by == 'route_time_limit' and r2.not_completed_because == ''
    assert r2.route_end_mode == 'OFFBOARD' and r2.route_end_bridge == 'FOLLOWING'
    assert SECOND_GOAL_ROUTE_TIME <= r2.route_time < SECOND_GOAL_ROUTE_TIME + 1.0
    # checked on the graph's own topics: the ambulance started again from R[0] and drove,
    # the vehicle took off from the ground, flew in OFFBOARD, and is on the ground again
    seen.first(seen.ambulance, t_goal2, lambda a: a.route_time == 0.0, 5,
               'the ambulance was not back at R[0]')
    seen.first(seen.ambulance, t_goal2, lambda a: a.route_time >= SECOND_GOAL_ROUTE_TIME, 5,
               'the ambulance did not drive again')
    seen.first(seen.vehicle, t_goal2, lambda v: v.armed and v.mode == 'OFFBOARD' and
               v.position.z > 20.0, 5, 'the vehicle did not take off again')
    on_ground_disarmed(seen)
    fb2 = [f for t, f in seen.after(seen.feedback, t_goal2)]
    assert fb2[-1].state == 'DONE' and any(f.state == 'FOLLOW' for f in fb2)
    print(f'goal 2: succeeded after {r2.duration_s:.0f} s, route time {r2.route_time:.1f} s, '
          f'landed')
