"""
The lifecycle manager's logic, pure (no rclpy): ordered bring-up, the bond, the safe take-down.

As nav2's lifecycle manager: every managed node is configured in order, then activated in
order. The MAVLink bridge (`bridge`, when it is one of the nodes) is configured first and
activated last: configured first so that the link is up and the vehicle's state known before
anything else is brought up (a bad connection stops the bring-up before a planner spends its
configure); activated last so that the vehicle hears nothing from the companion (no HEARTBEAT,
no setpoint stream, no start_mission service) until the whole chain that feeds the setpoints
is active, so a bring-up stopped at a planner never streamed to the vehicle and leaves the
bridge only configured. The default order is thus configure mavlink_bridge, route_listener,
tube_planner, receding_horizon, beamformer, then activate route_listener, tube_planner,
receding_horizon, beamformer, mavlink_bridge. A transition that fails, or does not answer
within `transition_timeout`, or a node that does not answer get_state within `startup_timeout`
of the start, stops the bring-up; the report names the node, the transition and the node's own
reason (its last ERROR on /diagnostics), and whatever was already active is deactivated again
(never the bridge).

The bond: nav2 uses the bond package (not in the PyPI wheels); here every active node is asked
its lifecycle state (lifecycle_msgs/GetState) every `heartbeat_period` s. A node that has not
answered for `bond_timeout` s is dead (a SIGKILLed process answers nothing; its DDS endpoints
linger for the participant lease, 20 s, so the graph alone would see it late), and so is a node
that answers with a state other than active (it was shut down or failed under us). Given a
steady `wall` clock, the silence must also last bond_timeout of wall time: on sim time at F
times real time, a live node starved of CPU for 4/F s is not dead.

The take-down when a managed node dies: if the vehicle is flying (armed, or in the air) the
bridge is told to hold at once, then to land `hold_before_land` s later; the other nodes are
deactivated in reverse order (one at a time, each within `transition_timeout`); the report
names the dead node and why, and says when each step happened. The bridge is bonded like the
others but never deactivated: it is the node that lands the vehicle (and refuses to stop
while it flies). If the bridge itself dies, hold and land cannot be asked: the report says so
(take_down.bridge_lost) and the vehicle's own offboard-loss failsafe acts (PX4's
COM_OF_LOSS_T, as risouav_sim does); the other nodes are deactivated as usual.

The core is driven by `tick(now)`, which returns the Actions to run now, and by the answers
fed back (`on_state`, `on_transition`, `on_bridge`, `on_vehicle`, `on_node_error`). At most one
request per node is outstanding; one not answered within `bond_timeout` (get_state) or
`transition_timeout` (change_state) is given up.
"""

from collections import namedtuple

BRINGING_UP = 'bringing_up'
ACTIVE = 'active'
TAKING_DOWN = 'taking_down'
DOWN = 'down'                       # taken down after a node died
FAILED = 'bring_up_failed'          # taken down after a failed bring-up
BRIDGE = 'mavlink_bridge'
NODES = (BRIDGE, 'route_listener', 'tube_planner', 'receding_horizon', 'beamformer')
BRIDGE_LOST = ("{} died: hold and land cannot be asked; the vehicle's own offboard-loss "
               'failsafe acts (COM_OF_LOSS_T)')
GOAL = {'configure': 'inactive', 'activate': 'active', 'deactivate': 'inactive'}

Action = namedtuple('Action', 'kind node transition')  # kind: get_state, change_state, hold, land


class LifecycleManagerCore:
    """The manager's state machine; times are seconds on the node's clock (sim or steady)."""

    def __init__(self, nodes=NODES, heartbeat_period=0.5, bond_timeout=4.0,
                 transition_timeout=120.0, startup_timeout=120.0, hold_before_land=5.0,
                 bridge=BRIDGE, wall=None):
        if len(set(nodes)) != len(nodes) or not nodes:
            raise ValueError(f'node names must be distinct and not empty: {list(nodes)}')
        self.bridge = bridge if bridge in nodes else None   # None: the bridge is not managed
        others = [n for n in nodes if n != self.bridge]
        first = [self.bridge] if self.bridge else []
        self.nodes = first + others                         # the configure order
        self.activation_order = others + first
        self.heartbeat_period = float(heartbeat_period)
        self.bond_timeout = float(bond_timeout)
        # wall(): seconds of a steady clock, or None. With it a node is dead only once silent
        # for bond_timeout of wall time too: at --speed F a live node starved of CPU for
        # 4/F s wall was taken for dead (how late a process answers is wall time)
        self._wall = wall
        self._answered_wall = {}
        self.transition_timeout = float(transition_timeout)
        self.startup_timeout = float(startup_timeout)
        self.hold_before_land = float(hold_before_land)
        self.phase = BRINGING_UP
        self.states = {n: 'unknown' for n in self.nodes}
        self.errors = {}                 # node -> its last ERROR diagnostic
        self.events = []                 # (t since start, text): the log and the report
        self.changes = 0                 # counts report changes (the node publishes on change)
        self._pending = {}               # node -> (kind, transition, sent at)
        self._asked = {}                 # node -> when get_state was last sent
        self._answered = {}              # node -> when it last answered get_state
        self._plan = [(n, 'configure') for n in self.nodes] + \
            [(n, 'activate') for n in self.activation_order]
        self._step = 0
        self._t0 = None
        self._flying = False
        self._landed = None
        self._down = []                  # nodes still to deactivate, in order
        self._hold_pending = False
        self._final = DOWN
        self._t_dead = 0.0
        self.report = {'state': self.phase, 'order': list(self.nodes),
                       'activation_order': list(self.activation_order), 'bring_up_s': None,
                       'failed': None, 'dead_node': None, 'reason': None, 'take_down': None,
                       'nodes': self.states}

    # ---- inputs ------------------------------------------------------------------------------

    def on_state(self, node, label, now):
        """Feed a get_state answer (label None: no answer possible, e.g. no service yet)."""
        if self._pending.get(node, ('',))[0] == 'get_state':
            del self._pending[node]
        if label is None:
            return
        self._answered_at(node, now)
        if self.phase == ACTIVE and label != 'active':
            self._take_down(now, node, f'found {label}, not active')
        elif self.phase == BRINGING_UP or self.states[node] == 'unknown':
            self._set_state(node, label)

    def on_transition(self, node, transition, ok, now):
        """Feed a change_state answer."""
        if self._pending.get(node, ('', ''))[:2] != ('change_state', transition):
            return
        del self._pending[node]
        self._answered_at(node, now)
        if ok:
            self._set_state(node, GOAL[transition])
            self._event(now, f'{node}: {transition}d' if transition != 'configure' else
                        f'{node}: configured')
            if self.phase == BRINGING_UP:
                self._step += 1
            elif node in self._down:
                self._down.remove(node)
            return
        if self.phase == BRINGING_UP:
            self._fail(now, node, transition, f'{transition} refused' + self._why(node))
        else:
            self._event(now, f'{node}: {transition} refused' + self._why(node))
            if node in self._down:
                self._down.remove(node)

    def on_bridge(self, call, ok, message, now):
        """Feed the bridge's answer to hold or land."""
        td = self.report['take_down']
        if td is not None and call in td:
            td[call].update(ok=bool(ok), message=str(message),
                            answered_s=round(now - self._t_dead, 3))
            self._event(now, f'bridge {call}: {"ok" if ok else "refused"}: {message}')

    def on_vehicle(self, armed, in_air, on_ground, now):
        """Feed the vehicle's state (from /vehicle_state)."""
        self._flying = bool(armed or in_air)
        td = self.report['take_down']
        if td is not None and td.get('land') is not None and td['landed_s'] is None and \
                on_ground and not armed:
            td['landed_s'] = round(now - self._t_dead, 3)
            self._event(now, 'vehicle landed and disarmed')

    def on_node_error(self, node, message):
        """Keep a managed node's last ERROR diagnostic (the reason its transition failed)."""
        if node in self.states:
            self.errors[node] = message

    # ---- the machine -------------------------------------------------------------------------

    def tick(self, now):
        """Return the actions to run now."""
        if self._t0 is None:
            self._t0 = now
            self._event(now, 'bringing up ' + ', '.join(self.nodes))
        out = []
        self._expire(now)
        if self.phase == BRINGING_UP:
            out += self._bring_up(now)
        elif self.phase == ACTIVE:
            out += self._heartbeat(now)
        if self.phase == TAKING_DOWN:
            out += self._taking_down(now)
        return out

    def _expire(self, now):
        for node, (kind, transition, sent) in list(self._pending.items()):
            limit = self.bond_timeout if kind == 'get_state' else self.transition_timeout
            if now - sent <= limit:
                continue
            del self._pending[node]
            if kind == 'change_state':
                why = f'no answer to {transition} within {self.transition_timeout:g} s'
                if self.phase == BRINGING_UP:
                    self._fail(now, node, transition, why)
                else:
                    self._event(now, f'{node}: {why}')
                    if node in self._down:
                        self._down.remove(node)

    def _ask(self, now, node):
        """Ask node its state unless a request is outstanding or the last is this recent."""
        if node in self._pending or now - self._asked.get(node, -1e18) < self.heartbeat_period:
            return []
        self._asked[node] = now
        self._pending[node] = ('get_state', '', now)
        return [Action('get_state', node, '')]

    def _change(self, now, node, transition):
        self._pending[node] = ('change_state', transition, now)
        return [Action('change_state', node, transition)]

    def _bring_up(self, now):
        out = []
        while self._step < len(self._plan) and self.phase == BRINGING_UP:
            node, transition = self._plan[self._step]
            state = self.states[node]
            if node in self._pending:
                return out
            if state == 'unknown':
                if now - self._t0 > self.startup_timeout:
                    self._fail(now, node, transition, 'no answer to get_state within '
                               f'{self.startup_timeout:g} s of the start')
                    return out
                return out + self._ask(now, node)
            want = {'configure': 'unconfigured', 'activate': 'inactive'}[transition]
            if state == GOAL[transition] or (transition == 'configure' and state == 'active'):
                self._step += 1          # already there (a node started configured)
                continue
            if state != want:
                self._fail(now, node, transition, f'cannot {transition} from {state}')
                return out
            return out + self._change(now, node, transition)
        if self.phase == BRINGING_UP:
            self.phase = ACTIVE
            self.report['bring_up_s'] = round(now - self._t0, 3)
            for node in self.nodes:
                self._answered_at(node, now)
            self._event(now, f'all {len(self.nodes)} nodes active in '
                        f'{self.report["bring_up_s"]:.1f} s')
        return out

    def _answered_at(self, node, now):
        self._answered[node] = now
        if self._wall is not None:
            self._answered_wall[node] = self._wall()

    def _heartbeat(self, now):
        out = []
        for node in self.nodes:
            silent = now - self._answered[node]
            silent_wall = self._wall() - self._answered_wall[node] \
                if self._wall is not None else silent
            if silent > self.bond_timeout and silent_wall > self.bond_timeout:
                wall = f', {silent_wall:.1f} s wall' if self._wall is not None else ''
                self._take_down(now, node, f'no answer to get_state for {silent:.1f} s{wall} '
                                f'(bond_timeout {self.bond_timeout:g} s)')
                return []
            out += self._ask(now, node)
        return out

    def _why(self, node):
        return f': {self.errors[node]}' if node in self.errors else ''

    def _fail(self, now, node, transition, why):
        self.report['failed'] = {'node': node, 'transition': transition, 'reason': why}
        self._event(now, f'bring-up stopped: {node} {transition}: {why}')
        self._take_down(now, node, f'{transition} failed: {why}', bring_up=True)

    def _take_down(self, now, node, why, bring_up=False):
        if self.phase in (TAKING_DOWN, DOWN, FAILED):
            return
        self.phase = TAKING_DOWN
        self._final = FAILED if bring_up else DOWN
        self._t_dead = now
        bridge_lost = BRIDGE_LOST.format(node) if not bring_up and node == self.bridge else None
        hold = self._flying and not bridge_lost   # nobody to ask when the bridge is gone
        if not bring_up:
            self.report.update(dead_node=node, reason=why)
            self._set_state(node, 'dead')
            self._event(now, f'managed node {node} died ({why}): ' +
                        ('holding, then landing; ' if hold else '') +
                        (bridge_lost + '; ' if bridge_lost else '') + 'deactivating the others')
        # reverse activation order; the bridge is never deactivated: it lands the vehicle
        self._down = [n for n in reversed(self.activation_order)
                      if n not in (node, self.bridge) and self.states[n] == 'active']
        self.report['take_down'] = {
            'detected_s': round(now - self._t0, 3), 'vehicle_flying': self._flying,
            'hold': {} if hold else None, 'land': None, 'landed_s': None,
            'bridge_lost': bridge_lost, 'deactivated': []}
        self._hold_pending = hold
        self._pending = {n: p for n, p in self._pending.items() if p[0] == 'change_state'}

    def _taking_down(self, now):
        out = []
        td = self.report['take_down']
        if self._hold_pending:
            self._hold_pending = False
            td['hold']['sent_s'] = round(now - self._t_dead, 3)
            out.append(Action('hold', '', ''))
        if td['hold'] is not None and td['land'] is None and \
                now - self._t_dead >= self.hold_before_land:
            td['land'] = {'sent_s': round(now - self._t_dead, 3)}
            out.append(Action('land', '', ''))
        if self._down and self._down[0] not in self._pending:
            node = self._down[0]
            if self.states[node] == 'active':
                td['deactivated'].append(node)
                out += self._change(now, node, 'deactivate')
            else:
                self._down.pop(0)
        if not self._down and not any(p[0] == 'change_state' for p in self._pending.values()) \
                and (td['hold'] is None or td['land'] is not None):
            self.phase = self._final
            self._event(now, 'taken down' if self.phase == DOWN else 'bring-up failed')
        return out

    # ---- report ------------------------------------------------------------------------------

    def _set_state(self, node, label):
        if self.states[node] != label:
            self.states[node] = label
            self.changes += 1

    def _event(self, now, text):
        t = 0.0 if self._t0 is None else round(now - self._t0, 3)
        self.events.append((t, text))
        self.changes += 1

    def status(self):
        """Return the report as plain data (the node publishes it as JSON)."""
        out = dict(self.report, state=self.phase, nodes=dict(self.states))
        failed = out['failed']
        if failed is not None:  # the node's own reason, which may come after its answer
            out['failed'] = dict(failed, node_error=self.errors.get(failed['node'], ''))
        out['events'] = [list(e) for e in self.events[-50:]]
        return out
