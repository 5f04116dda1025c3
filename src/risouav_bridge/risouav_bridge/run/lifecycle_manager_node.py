"""
lifecycle_manager: brings the managed nodes up in order, bonds with them, takes the graph down.

A thin rclpy layer on risouav_bridge.run.lifecycle_manager (the logic and the policy are
documented there): lifecycle_msgs ChangeState/GetState clients per managed node, std_srvs
Trigger clients for the bridge's `hold` and `land` (the onboard services the mission runner
uses; no new command path; the bridge is a managed node too, bonded, never deactivated),
/vehicle_state to know whether the vehicle is flying, and
/diagnostics to keep each managed node's last ERROR (the reason a transition failed).

It reports on `~/status` (std_msgs/String, latched: the core's report as JSON: state, nodes,
bring_up_s, failed, dead_node, reason, take_down {detected_s, hold, land, landed_s,
bridge_lost, deactivated}, events), on /diagnostics (ERROR naming the dead node) and in its log.

Every time it feeds the core is the node's time (NodeTime), as its tick timer is: /clock with
use_sim_time, so that bond_timeout, hold_before_land and the other periods are sim time in a
graph run faster than real time (nav2's bond is on the node clock too), else the steady clock.
A node is declared dead only once silent for bond_timeout of the steady clock as well.
"""

import json
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from risouav_msgs.msg import VehicleState
from risouav_planner.ros import Diagnostics, LATCHED_QOS, run_node
from risouav_planner.ros.clock import NodeTime
from std_msgs.msg import String
from std_srvs.srv import Trigger

from risouav_bridge.run.lifecycle_manager import (ACTIVE, BRINGING_UP, FAILED,
                                                  LifecycleManagerCore, NODES)

TRANSITIONS = {'configure': Transition.TRANSITION_CONFIGURE,
               'activate': Transition.TRANSITION_ACTIVATE,
               'deactivate': Transition.TRANSITION_DEACTIVATE}
FLYING = (VehicleState.LANDED_STATE_IN_AIR, VehicleState.LANDED_STATE_TAKEOFF,
          VehicleState.LANDED_STATE_LANDING)
TICK_S = 0.1


class LifecycleManager(Node):
    """Runs LifecycleManagerCore's actions over lifecycle_msgs and the bridge's services."""

    def __init__(self):
        super().__init__('lifecycle_manager')
        d = ParameterDescriptor
        values = {
            'node_names': (list(NODES), 'managed nodes, in bring-up order (the bridge, if one '
                           'of them, is configured first and activated last)'),
            'heartbeat_period': (0.5, 's between two get_state calls to a node'),
            'bond_timeout': (4.0, 's without an answer to get_state before a node is dead'),
            'transition_timeout': (120.0, 's a configure/activate/deactivate may take'),
            'startup_timeout': (120.0, 's for each node to answer its first get_state'),
            'hold_before_land': (5.0, 's the vehicle holds before the land command'),
            'bridge': ('/mavlink_bridge', 'node whose ~/hold and ~/land take the vehicle down '
                       '(managed too when its name is in node_names: never deactivated)'),
        }
        p = {}
        for name, (value, text) in values.items():
            self.declare_parameter(name, value, d(description=text, read_only=True))
            p[name] = self.get_parameter(name).value
        self._time = NodeTime(self)
        self._core = LifecycleManagerCore(
            list(p['node_names']), p['heartbeat_period'], p['bond_timeout'],
            p['transition_timeout'], p['startup_timeout'], p['hold_before_land'],
            bridge=p['bridge'].rstrip('/').rsplit('/', 1)[-1], wall=time.monotonic)
        ns = self.get_namespace().rstrip('/')
        self._get = {n: self.create_client(GetState, f'{ns}/{n}/get_state')
                     for n in self._core.nodes}
        self._change = {n: self.create_client(ChangeState, f'{ns}/{n}/change_state')
                        for n in self._core.nodes}
        bridge = p['bridge']
        self._bridge = {call: self.create_client(Trigger, f'{bridge}/{call}')
                        for call in ('hold', 'land')}
        self._status_pub = self.create_publisher(String, '~/status', LATCHED_QOS)
        self._diag = Diagnostics(self)
        self._names = {f'{ns}/{n}': n for n in self._core.nodes}
        self.create_subscription(VehicleState, 'vehicle_state', self._on_vehicle, 10)
        self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 50)
        self._logged = 0
        self._deferred = []     # change_state requests waiting for their service
        self._published = -1
        self._last_publish = 0.0
        self.create_timer(TICK_S, self._tick)

    # ---- inputs ------------------------------------------------------------------------------

    def _on_vehicle(self, msg):
        if not self._time.started():
            return
        self._core.on_vehicle(msg.armed, msg.landed_state in FLYING,
                              msg.landed_state == VehicleState.LANDED_STATE_ON_GROUND,
                              self._time.now())

    def _on_diagnostics(self, msg):
        for s in msg.status:
            node = self._names.get(s.name)
            if node is not None and s.level >= DiagnosticStatus.ERROR:
                self._core.on_node_error(node, s.message)

    # ---- actions -----------------------------------------------------------------------------

    def _tick(self):
        if not self._time.started():
            return  # no /clock yet: ROS time 0 would start the core's clocks in 1970
        now = self._time.now()
        deferred, self._deferred = self._deferred, []
        for action in deferred + self._core.tick(now):
            getattr(self, f'_do_{action.kind}')(action)
        self._log_events()
        self._publish(now)

    def _do_get_state(self, action):
        node, client = action.node, self._get[action.node]
        if not client.service_is_ready():
            self._core.on_state(node, None, self._time.now())
            return
        future = client.call_async(GetState.Request())
        future.add_done_callback(lambda f: self._core.on_state(
            node, f.result().current_state.label if f.result() else None, self._time.now()))

    def _do_change_state(self, action):
        node, transition = action.node, action.transition
        if not self._change[node].service_is_ready():
            # a request written before the server is matched is lost: send it once it is
            self._deferred.append(action)
            return
        request = ChangeState.Request(transition=Transition(id=TRANSITIONS[transition]))
        future = self._change[node].call_async(request)
        future.add_done_callback(lambda f: self._core.on_transition(
            node, transition, bool(f.result() and f.result().success), self._time.now()))

    def _do_hold(self, action):
        self._call_bridge('hold')

    def _do_land(self, action):
        self._call_bridge('land')

    def _call_bridge(self, call):
        client = self._bridge[call]
        if not client.service_is_ready():
            self._core.on_bridge(call, False, f'{client.srv_name} not available',
                                 self._time.now())
            return
        future = client.call_async(Trigger.Request())
        future.add_done_callback(lambda f: self._core.on_bridge(
            call, bool(f.result() and f.result().success),
            f.result().message if f.result() else 'no answer', self._time.now()))

    # ---- report ------------------------------------------------------------------------------

    def _log_events(self):
        log = self.get_logger()
        for _, text in self._core.events[self._logged:]:
            # one call site per severity: rclpy refuses two severities at one call site
            if 'died' in text or 'stopped' in text or 'refused' in text:
                log.error(text)
            else:
                log.info(text)
        self._logged = len(self._core.events)

    def _publish(self, now):
        core = self._core
        if core.changes == self._published and now - self._last_publish < 2.0:
            return
        self._published, self._last_publish = core.changes, now
        status = core.status()
        self._status_pub.publish(String(data=json.dumps(status, sort_keys=True)))
        nodes = ', '.join(f'{n} {s}' for n, s in status['nodes'].items())
        if status['dead_node']:
            self._diag.report('error', f"managed node {status['dead_node']} died: "
                              f"{status['reason']}", state=status['state'], nodes=nodes)
        elif core.phase == FAILED or status['failed']:
            f = status['failed']
            self._diag.report('error', f"bring-up failed: {f['node']} {f['transition']}: "
                              f"{f['reason']}", state=status['state'], nodes=nodes)
        else:
            level = 'ok' if core.phase == ACTIVE else 'warn' if core.phase == BRINGING_UP \
                else 'error'
            self._diag.report(level, core.phase.replace('_', ' '), state=status['state'],
                              nodes=nodes)

    def destroy_node(self):
        """Drop the /clock callback, then the node."""
        self._time.close()
        super().destroy_node()


def main(args=None):
    """Entry point of the lifecycle_manager executable."""
    return run_node(LifecycleManager, args)
