"""
mission_executive: serves the FlyMission action (/fly_mission) inside the mission graph.

A thin rclpy layer over mission.executive: it subscribes to what the graph reports (tube_path,
vehicle_state, mission_status, ambulance/state, link_quality, setpoint), makes the Trigger
calls the state machine asks for (/mavlink_bridge/start_mission, hold, land, /ambulance/start)
and publishes feedback at 2 Hz. Its loop, feedback period, call timeout and every time the
machine sees are the node's time (NodeTime): /clock with use_sim_time, so that a graph run at F
times real time keeps its timeouts in sim time, else the steady clock. One goal at a time: a
goal sent while another runs is rejected, as is a goal naming another scenario than the one the
graph was launched with. A cancel holds the vehicle, then lands it; the goal ends canceled once
it is on the ground.
"""

import json
import math
import os
import threading

from geometry_msgs.msg import Point
from rcl_interfaces.msg import ParameterDescriptor
import rclpy
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.node import Node
from rclpy.task import Future
from risouav_msgs.action import FlyMission
from risouav_msgs.msg import (AmbulanceState, LinkQuality, MissionStatus, Setpoint, TubePath,
                              VehicleState)
from risouav_planner.ros import LATCHED_QOS, PolledSubscription, run_node
from risouav_planner.ros.clock import NodeTime
from risouav_planner.scenario import load_scenario
from std_srvs.srv import Trigger

from risouav_bridge.mission import executive as ex

SERVICES = {ex.START_MISSION: '/mavlink_bridge/start_mission',
            ex.AMBULANCE_START: '/ambulance/start', ex.AMBULANCE_RESET: '/ambulance/reset',
            ex.BRIDGE_HOLD: '/mavlink_bridge/hold', ex.BRIDGE_LAND: '/mavlink_bridge/land'}
# seconds of the node's time (sim time under use_sim_time)
CALL_TIMEOUT_S = 10.0
LOOP_PERIOD_S = 0.1
FEEDBACK_PERIOD_S = 0.5
FEEDBACK_STALL_S = 2.0
SERVICE_WAIT_S = 2.0  # wall: DDS discovery of a service, not a mission time


class MissionExecutive(Node):
    """The FlyMission action server of one mission graph."""

    def __init__(self):
        super().__init__('mission_executive')
        self.declare_parameter('scenario', '', ParameterDescriptor(
            description='scenario directory the graph was launched with', read_only=True))
        path = self.get_parameter('scenario').value
        if not path:
            raise ValueError('parameter `scenario` is required (a scenario directory)')
        self._scenario = load_scenario(path)
        self._scenario_dir = os.path.abspath(path)
        self._lock = threading.Lock()
        self._active = False
        self._latest = {}
        self._tube_arrays = None
        self._time = NodeTime(self)
        # the frequent inputs are taken by the mission loop when it looks (ros.polled)
        self._inputs = [PolledSubscription(self, msg_type, topic, self._keep(topic))
                        for msg_type, topic in (
                            (VehicleState, 'vehicle_state'), (AmbulanceState, 'ambulance/state'),
                            (LinkQuality, 'link_quality'), (Setpoint, 'setpoint'))]
        for msg_type, topic in ((MissionStatus, 'mission_status'), (TubePath, 'tube_path')):
            self.create_subscription(msg_type, topic, self._keep(topic), LATCHED_QOS)
        self._triggers = {name: self.create_client(Trigger, srv)
                          for name, srv in SERVICES.items()}
        self._server = ActionServer(
            self, FlyMission, 'fly_mission', execute_callback=self._execute,
            goal_callback=self._on_goal, cancel_callback=self._on_cancel)

    # ---- inputs ----------------------------------------------------------------------------

    def _keep(self, topic):
        def cb(msg):
            with self._lock:
                if topic == 'mission_status' and 'mavlink_bridge' not in msg.node:
                    return
                self._latest[topic] = msg
                if topic == 'tube_path':
                    self._tube_arrays = (
                        [(s.center.x, s.center.y, s.center.z) for s in msg.spheres],
                        [s.radius for s in msg.spheres])
        return cb

    def _observe(self):
        for sub in self._inputs:
            sub.drain()
        with self._lock:
            v = self._latest.get('vehicle_state')
            a = self._latest.get('ambulance/state')
            st = self._latest.get('mission_status')
            sp = self._latest.get('setpoint')
            obs = ex.Observation(tube=self._latest.get('tube_path'))
        if v is not None:
            obs.link_alive, obs.armed, obs.mode = v.link_alive, v.armed, v.mode
            obs.landed_state = v.landed_state
            obs.position = (v.position.x, v.position.y, v.position.z)
        if a is not None:
            obs.ambulance_seen = True
            obs.route_time, obs.ambulance_finished = a.route_time, a.finished
        if st is not None:
            obs.bridge_state = st.state_name
        if sp is not None:
            obs.setpoint_seen = True
            obs.segment, obs.slot = sp.segment, sp.slot
        return obs

    # ---- the action ------------------------------------------------------------------------

    def _on_goal(self, goal):
        name = goal.scenario.strip()
        if name and name != self._scenario.name and \
                os.path.abspath(name) != self._scenario_dir:
            self.get_logger().warn(f'goal for scenario {name!r} rejected: this graph flies '
                                   f'{self._scenario.name!r}')
            return GoalResponse.REJECT
        with self._lock:
            if self._active:
                self.get_logger().warn('goal rejected: a mission is in progress')
                return GoalResponse.REJECT
            self._active = True
        return GoalResponse.ACCEPT

    def _on_cancel(self, goal_handle):
        self.get_logger().info('cancel requested: holding, then landing')
        return CancelResponse.ACCEPT

    async def _execute(self, goal_handle):
        # The mission loop runs on a thread of its own and the executor's one thread serves
        # every topic, answer, goal and cancel meanwhile: rclpy's MultiThreadedExecutor cost
        # this node 28 % of a core in a real-time mission.
        done = Future(executor=self.executor)
        done.add_done_callback(lambda _: None)  # a done callback wakes the executor at once

        def work():
            try:
                result, error = self._run(goal_handle), None
            except BaseException as exc:  # noqa: B036 - handed to the awaiting task
                result, error = None, exc
            with self._lock:
                self._active = False
            if error is None:
                done.set_result(result)
            else:
                done.set_exception(error)
        threading.Thread(target=work, name='fly_mission', daemon=True).start()
        return await done

    def _running(self):
        return rclpy.ok(context=self.context)

    def _run(self, goal_handle):
        options = ex.Options.from_goal(goal_handle.request)
        clock = self._time
        if not clock.started():
            # ROS time is 0 until the first /clock: a machine started then would date every
            # step and timeout from 1970
            self.get_logger().info('goal waits for the first /clock message')
            clock.wait_started(lambda: self._running() and not goal_handle.is_cancel_requested)
        t0 = clock.now()
        machine = ex.Executive(options, tuple(float(c) for c in self._scenario.uav_start), t0)
        self.get_logger().info(f'mission started: {options}')
        future, service, asked = None, None, 0.0
        # loop and feedback on fixed grids of node time: feedback at 2 Hz on average whatever
        # the loop's own cost or the /clock resolution
        next_loop = next_feedback = t0
        state = machine.state
        while self._running():
            now = clock.now()
            if goal_handle.is_cancel_requested:
                machine.cancel(now)
            if future is not None and (future.done() or now - asked > CALL_TIMEOUT_S):
                ok, why = self._answer(future, service)
                self.get_logger().info(f'{SERVICES[service]}: {"ok" if ok else "refused"} '
                                       f'({why})')
                future = None
                machine.on_call_result(service, ok, why, now)
            obs = self._observe()
            call = machine.step(now, obs)
            if call is not None:
                service = call.service
                future = self._call(service)
                asked = clock.now()  # sent now: the wait for the service took wall time
                if future is None:
                    machine.on_call_result(service, False, f'service {SERVICES[service]} not '
                                           'available', now)
            changed = machine.state != state
            if changed:
                state = machine.state
                self.get_logger().info(f'mission {state}: {machine.message}')
            due = now >= next_feedback
            if due:
                next_feedback += FEEDBACK_PERIOD_S
                # a late loop catches up (one per loop); after a long stall the grid restarts
                if next_feedback < now - FEEDBACK_STALL_S:
                    next_feedback = now + FEEDBACK_PERIOD_S
            if due or changed or machine.done:
                goal_handle.publish_feedback(self._feedback(machine, obs, now))
            if machine.done:
                break
            next_loop = max(next_loop + LOOP_PERIOD_S, now)
            clock.sleep_until(next_loop, self._running)
        summary = machine.summary(clock.now())
        result = _result(summary)
        try:
            if not machine.done:  # shut down under us: the goal ends aborted
                result.not_completed_because = 'mission executive shut down'
                goal_handle.abort()
            elif machine.canceled:
                goal_handle.canceled()
            elif machine.success:
                goal_handle.succeed()
            else:
                goal_handle.abort()
        except Exception as exc:  # the context went at shutdown: nobody to tell
            if rclpy.ok(context=self.context):
                raise
            self.get_logger().warn(f'goal not ended at shutdown: {exc}')
        self.get_logger().info(f'mission ended: success {result.success}, canceled '
                               f'{result.canceled}: {result.not_completed_because}')
        return result

    def _call(self, service):
        client = self._triggers[service]
        if not client.wait_for_service(timeout_sec=SERVICE_WAIT_S):
            return None
        return client.call_async(Trigger.Request())

    @staticmethod
    def _answer(future, service):
        if not future.done():
            future.cancel()
            return False, f'service {SERVICES[service]} did not answer'
        result = future.result()
        return bool(result.success), result.message

    def _feedback(self, machine, obs, now):
        with self._lock:
            link = self._latest.get('link_quality')
            tube = self._tube_arrays
        fb = FlyMission.Feedback(state=machine.state, message=machine.message,
                                 segment=int(obs.segment), slot=int(obs.slot),
                                 route_time=float(obs.route_time),
                                 route_duration=float(self._scenario.route.duration),
                                 vehicle_mode=obs.mode, armed=obs.armed,
                                 landed=obs.on_ground, bridge_state=obs.bridge_state,
                                 elapsed_s=now - machine.t0)
        fb.snr_db = float(link.snr_db) if link is not None else math.nan
        fb.los_bsru = bool(link.los_bsru) if link is not None else False
        fb.los_rumt = bool(link.los_rumt) if link is not None else False
        fb.distance_to_tube_m = math.nan
        if obs.position is not None:
            fb.position = Point(x=obs.position[0], y=obs.position[1], z=obs.position[2])
            if tube is not None:
                fb.distance_to_tube_m = ex.distance_to_tube(obs.position, *tube)
        return fb

    def destroy_node(self):
        """Drop the /clock callback, then the node."""
        self._time.close()
        super().destroy_node()


def _result(summary):
    """Build the FlyMission.Result of the executive's summary dict."""
    r = summary['route_end']
    return FlyMission.Result(
        success=summary['success'], canceled=summary['canceled'],
        not_completed_because=summary['not_completed_because'], ended_by=summary['ended_by'],
        landed=summary['landed'], route_flown_in_offboard=summary['route_flown_in_offboard'],
        route_end_mode=r['mode'], route_end_armed=bool(r['armed']),
        route_end_bridge=r['bridge'], route_time=float(summary['route_time']),
        segment=int(summary['segment']), slot=int(summary['slot']),
        tube_spheres=int(summary['tube_spheres']), tube_energy=summary['tube_energy'],
        duration_s=float(summary['duration_s']), summary_json=json.dumps(summary))


def main(args=None):
    """Entry point of the mission_executive executable."""
    return run_node(MissionExecutive, args)
