"""
The lifecycle manager's core against a scripted graph: ordering, a failed bring-up, a dead node.

A fake graph plays the managed nodes: each has a lifecycle state that changes only as the
lifecycle_msgs state machine allows (unconfigured -configure-> inactive -activate-> active
-deactivate-> inactive), answers after a delay, and can refuse a transition or die (answer
nothing from then on). The expected orders and times are written out here, not derived from
the core. The bridge (mavlink_bridge) is one of the managed nodes: configured first, activated
last, bonded, never deactivated; the fake graph counts its hold and land calls apart.
"""

import pathlib

import pytest
from risouav_bridge.run.launcher import LaunchDescription
from risouav_bridge.run.lifecycle_manager import (ACTIVE, DOWN, FAILED, LifecycleManagerCore,
                                                  NODES)
from risouav_planner.errors import RisouavError

PLANNERS = ('route_listener', 'tube_planner', 'receding_horizon', 'beamformer')

LAUNCH = pathlib.Path(__file__).resolve().parents[1] / 'launch' / 'mission.launch.yaml'

ALLOWED = {('unconfigured', 'configure'): 'inactive', ('inactive', 'activate'): 'active',
           ('active', 'deactivate'): 'inactive'}


class FakeGraph:
    """Managed nodes and a bridge that answer the core's actions after `delay` s."""

    def __init__(self, core, delay=0.2, refuse=(), up_at=None):
        self.core = core
        self.delay = delay
        self.state = {n: 'unconfigured' for n in core.nodes}
        self.refuse = set(refuse)          # (node, transition) refused
        self.dead = set()
        self.up_at = up_at or {}           # node -> time its services appear
        self.log = []                      # (t, node, transition) of each change_state
        self.bridge = []                   # (t, call)
        self.queue = []                    # (due, fn)

    def run(self, until, t=0.0, dt=0.1, vehicle=None):
        """Tick the core every dt s until `until`; feed answers when due."""
        while t < until:
            for action in self.core.tick(t):
                self._act(t, action)
            for item in sorted([q for q in self.queue if q[0] <= t], key=lambda q: q[0]):
                self.queue.remove(item)
                item[1](t)
            if vehicle is not None:
                self.core.on_vehicle(*vehicle(t), t)
            t = round(t + dt, 6)
        return t

    def _act(self, t, a):
        if a.kind in ('hold', 'land'):
            self.bridge.append((t, a.kind))
            self.queue.append((t + self.delay, lambda now, k=a.kind:
                               self.core.on_bridge(k, True, f'{k}ing', now)))
            return
        node = a.node
        if node in self.dead:
            return                          # a dead process answers nothing
        if t < self.up_at.get(node, 0.0):   # no service yet: the node layer says so at once
            self.core.on_state(node, None, t)
            return
        if a.kind == 'get_state':
            self.queue.append((t + self.delay, lambda now, n=node:
                               self.core.on_state(n, self.state[n], now)))
            return
        self.log.append((t, node, a.transition))

        def answer(now, n=node, tr=a.transition):
            goal = ALLOWED.get((self.state[n], tr))
            ok = goal is not None and (n, tr) not in self.refuse
            if ok:
                self.state[n] = goal
            self.core.on_transition(n, tr, ok, now)
        self.queue.append((t + self.delay, answer))


def test_bring_up_configures_the_bridge_first_and_activates_it_last():
    core = LifecycleManagerCore()
    graph = FakeGraph(core, up_at={'beamformer': 3.0})  # the last node's process is slow
    graph.run(10.0)
    order = [(n, tr) for _, n, tr in graph.log]
    assert order == [('mavlink_bridge', 'configure'), ('route_listener', 'configure'),
                     ('tube_planner', 'configure'), ('receding_horizon', 'configure'),
                     ('beamformer', 'configure'),
                     ('route_listener', 'activate'), ('tube_planner', 'activate'),
                     ('receding_horizon', 'activate'), ('beamformer', 'activate'),
                     ('mavlink_bridge', 'activate')]
    assert NODES == ('mavlink_bridge',) + PLANNERS
    # one transition at a time: each starts after the previous one was answered (0.2 s)
    times = [t for t, _, _ in graph.log]
    assert all(b - a >= 0.2 - 1e-9 for a, b in zip(times, times[1:]))
    assert times[4] >= 3.0  # beamformer configured only once its services were there
    assert core.phase == ACTIVE and set(graph.state.values()) == {'active'}
    status = core.status()
    assert status['state'] == 'active' and status['dead_node'] is None
    assert status['activation_order'] == list(PLANNERS) + ['mavlink_bridge']
    # services at 3 s, the next get_state within a heartbeat (0.5 s), its answer and each of
    # the 6 transitions left take 0.3 s (0.2 s delay, seen at the next 0.1 s tick)
    assert 3.0 + 0.3 + 6 * 0.3 - 0.05 <= status['bring_up_s'] <= 3.0 + 0.5 + 0.3 + 6 * 0.3 + 0.15
    assert graph.bridge == []


def test_an_unmanaged_bridge_keeps_the_old_order_and_is_still_told_to_hold_and_land():
    core = LifecycleManagerCore(nodes=PLANNERS)
    assert core.bridge is None
    graph = FakeGraph(core)
    t = graph.run(10.0, vehicle=lambda t: (True, True, False))
    assert [(n, tr) for _, n, tr in graph.log] == \
        [(n, 'configure') for n in PLANNERS] + [(n, 'activate') for n in PLANNERS]
    graph.dead.add('tube_planner')
    graph.run(t + 12.0, t=t, vehicle=lambda t: (True, True, False))
    assert [k for _, k in graph.bridge] == ['hold', 'land']
    assert core.status()['take_down']['deactivated'] == ['beamformer', 'receding_horizon',
                                                         'route_listener']


def test_a_refused_configure_stops_the_bring_up_with_the_nodes_reason():
    core = LifecycleManagerCore()
    graph = FakeGraph(core, refuse={('tube_planner', 'configure')})
    core.on_node_error('tube_planner', 'configure failed: scenario: no such directory')
    graph.run(10.0)
    order = [(n, tr) for _, n, tr in graph.log]
    assert order == [('mavlink_bridge', 'configure'), ('route_listener', 'configure'),
                     ('tube_planner', 'configure')]
    assert core.phase == FAILED
    failed = core.status()['failed']
    assert failed['node'] == 'tube_planner' and failed['transition'] == 'configure'
    assert 'scenario: no such directory' in failed['reason']
    assert graph.state == {'mavlink_bridge': 'inactive', 'route_listener': 'inactive',
                           'tube_planner': 'unconfigured', 'receding_horizon': 'unconfigured',
                           'beamformer': 'unconfigured'}
    assert graph.bridge == []  # on the ground: nothing to hold or land
    assert any('bring-up stopped: tube_planner configure' in e for _, e in core.events)


def test_a_node_that_never_comes_up_stops_the_bring_up():
    core = LifecycleManagerCore(startup_timeout=5.0)
    graph = FakeGraph(core)
    graph.dead.add('receding_horizon')
    graph.run(12.0)
    failed = core.status()['failed']
    assert core.phase == FAILED and failed['node'] == 'receding_horizon'
    assert 'no answer to get_state within 5 s' in failed['reason']
    assert [tr for _, n, tr in graph.log if n == 'beamformer'] == []


def test_a_dead_node_makes_the_bridge_hold_then_land_and_the_rest_deactivate_in_reverse():
    core = LifecycleManagerCore(heartbeat_period=0.5, bond_timeout=4.0, hold_before_land=5.0)
    graph = FakeGraph(core)

    def vehicle(t):  # (armed, in_air, on_ground): lands 20 s after the land command
        land = [s for s, k in graph.bridge if k == 'land']
        down = bool(land) and t >= land[0] + 20.0
        return (not down, not down, down)
    t = graph.run(10.0, vehicle=vehicle)
    assert core.phase == ACTIVE
    graph.dead.add('receding_horizon')
    t_kill = t
    graph.run(60.0, t=t, vehicle=vehicle)
    status = core.status()
    assert status['state'] == DOWN and status['dead_node'] == 'receding_horizon'
    assert 'no answer to get_state' in status['reason']
    td = status['take_down']
    hold = [s for s, k in graph.bridge if k == 'hold']
    land = [s for s, k in graph.bridge if k == 'land']
    assert len(hold) == 1 and len(land) == 1
    # detected within bond_timeout + one heartbeat period (+ a tick) of the last answer
    assert 4.0 <= hold[0] - t_kill <= 4.0 + 0.5 + 0.2 + 0.2, hold[0] - t_kill
    assert abs(land[0] - hold[0] - 5.0) < 0.11
    deact = [(n, tr) for s, n, tr in graph.log if s >= t_kill]
    assert deact == [('beamformer', 'deactivate'), ('tube_planner', 'deactivate'),
                     ('route_listener', 'deactivate')]
    # the bridge stays active (it lands the vehicle); the dead node answers nothing
    assert graph.state == {'mavlink_bridge': 'active', 'route_listener': 'inactive',
                           'tube_planner': 'inactive', 'receding_horizon': 'active',
                           'beamformer': 'inactive'}
    assert td['hold']['ok'] and td['land']['ok'] and td['vehicle_flying']
    assert td['bridge_lost'] is None
    assert td['deactivated'] == ['beamformer', 'tube_planner', 'route_listener']
    assert abs(td['landed_s'] - (land[0] - hold[0] + 20.0)) < 0.2, td
    assert any('managed node receding_horizon died' in e for _, e in core.events)


def test_on_sim_time_a_node_is_dead_only_after_bond_timeout_of_wall_time_too():
    """
    Node time runs at 4x the wall clock.

    A node silent for 8 s of node time (2 s of wall time: a process starved of CPU) answers
    again and stays; one silent for good is dead once 4 s of wall time have passed, 16 s of
    node time.
    """
    for starved_for, dead in ((8.0, False), (None, True)):
        clock = {'t': 0.0}
        core = LifecycleManagerCore(heartbeat_period=0.5, bond_timeout=4.0,
                                    hold_before_land=5.0, wall=lambda: clock['t'] / 4.0)
        graph = FakeGraph(core)

        def flying(t):
            clock['t'] = t
            return (True, True, False)
        t = graph.run(10.0, vehicle=flying)
        assert core.phase == ACTIVE
        graph.dead.add('receding_horizon')
        t_kill = t
        if starved_for is not None:
            t = graph.run(t_kill + starved_for, t=t, vehicle=flying)
            graph.dead.discard('receding_horizon')
        graph.run(t_kill + 40.0, t=t, vehicle=flying)
        status = core.status()
        hold = [s for s, k in graph.bridge if k == 'hold']
        if not dead:
            assert core.phase == ACTIVE and status['dead_node'] is None, status
            assert hold == []
            continue
        assert status['dead_node'] == 'receding_horizon', status
        assert 'wall' in status['reason'], status['reason']
        # 4 s of wall time (16 s of node time) + a heartbeat period and two ticks
        assert 16.0 <= hold[0] - t_kill <= 16.0 + 0.5 + 0.2 + 0.4, hold[0] - t_kill


def test_a_node_found_not_active_is_a_failure_too_and_on_the_ground_nothing_is_commanded():
    core = LifecycleManagerCore()
    graph = FakeGraph(core)
    t = graph.run(10.0, vehicle=lambda t: (False, False, True))
    graph.state['beamformer'] = 'finalized'   # shut down under the manager
    graph.run(t + 3.0, t=t, vehicle=lambda t: (False, False, True))
    status = core.status()
    assert status['dead_node'] == 'beamformer' and 'found finalized' in status['reason']
    assert status['state'] == DOWN and graph.bridge == []
    deactivated = status['take_down']['deactivated']
    assert deactivated == ['receding_horizon', 'tube_planner', 'route_listener']
    assert graph.state['mavlink_bridge'] == 'active'  # on the ground too: not the manager's


def test_a_dead_bridge_is_named_nothing_is_asked_of_it_and_the_others_are_deactivated():
    core = LifecycleManagerCore(heartbeat_period=0.5, bond_timeout=4.0, hold_before_land=5.0)
    graph = FakeGraph(core)
    flying = (True, True, False)
    t = graph.run(10.0, vehicle=lambda t: flying)
    assert core.phase == ACTIVE
    graph.dead.add('mavlink_bridge')  # SIGKILLed: no get_state answer, no vehicle_state
    t_kill = t
    graph.run(40.0, t=t)
    status = core.status()
    assert status['state'] == DOWN and status['dead_node'] == 'mavlink_bridge'
    assert 'no answer to get_state' in status['reason']
    assert graph.bridge == []       # no hold, no land: there is no bridge to take them
    td = status['take_down']
    assert td['vehicle_flying'] and td['hold'] is None and td['land'] is None
    assert 'hold and land cannot be asked' in td['bridge_lost']
    assert 'offboard-loss failsafe' in td['bridge_lost']
    assert 4.0 <= td['detected_s'] - t_kill <= 4.0 + 0.5 + 0.2 + 0.2, td
    deact = [(n, tr) for s, n, tr in graph.log if s >= t_kill]
    assert deact == [('beamformer', 'deactivate'), ('receding_horizon', 'deactivate'),
                     ('tube_planner', 'deactivate'), ('route_listener', 'deactivate')]
    assert td['deactivated'] == ['beamformer', 'receding_horizon', 'tube_planner',
                                 'route_listener']
    assert status['nodes']['mavlink_bridge'] == 'dead'
    assert any('managed node mavlink_bridge died' in e and 'failsafe' in e
               for _, e in core.events)


def test_a_refused_planner_activate_leaves_the_bridge_configured_and_silent():
    core = LifecycleManagerCore()
    graph = FakeGraph(core, refuse={('receding_horizon', 'activate')})
    graph.run(15.0)
    order = [(n, tr) for _, n, tr in graph.log]
    assert order == [('mavlink_bridge', 'configure'), ('route_listener', 'configure'),
                     ('tube_planner', 'configure'), ('receding_horizon', 'configure'),
                     ('beamformer', 'configure'), ('route_listener', 'activate'),
                     ('tube_planner', 'activate'), ('receding_horizon', 'activate'),
                     ('tube_planner', 'deactivate'), ('route_listener', 'deactivate')]
    assert core.phase == FAILED and core.status()['failed']['node'] == 'receding_horizon'
    assert graph.state == {n: 'inactive' for n in NODES}
    assert graph.bridge == []


def test_a_refused_bridge_activate_takes_the_active_planners_down_again():
    core = LifecycleManagerCore()
    graph = FakeGraph(core, refuse={('mavlink_bridge', 'activate')})
    graph.run(15.0)
    after = [(n, tr) for _, n, tr in graph.log][10:]  # after 5 configures, 5 activates
    assert after == [('beamformer', 'deactivate'), ('receding_horizon', 'deactivate'),
                     ('tube_planner', 'deactivate'), ('route_listener', 'deactivate')]
    failed = core.status()['failed']
    assert core.phase == FAILED and failed == dict(failed, node='mavlink_bridge',
                                                   transition='activate')
    assert graph.state == {n: 'inactive' for n in NODES}


def _processes(**arguments):
    desc = LaunchDescription(str(LAUNCH), {k: str(v) for k, v in arguments.items()})
    return {p.name: p for p in desc.processes}


def test_the_mission_launch_file_unmanaged_by_default_managed_on_request():
    default = _processes()
    assert 'lifecycle_manager' not in default
    for name in NODES:
        assert default[name].respawn and 'autostart:=true' in default[name].cmd, name
    managed = _processes(managed='true')
    assert 'lifecycle_manager' in managed
    for name in NODES:  # the manager takes the graph down instead of respawning
        assert not managed[name].respawn and 'autostart:=false' in managed[name].cmd, name
    assert managed['mission_executive'].cmd.count('autostart') == 0  # not a managed node
    assert not _processes(respawn='false')['tube_planner'].respawn


@pytest.mark.parametrize('text, value', [
    ('$(not true)', 'false'), ('$(not 0)', 'true'), ('$(and true $(not false))', 'true'),
    ('$(and $(var a) $(not $(var a)))', 'false'), ('$(or false $(var a))', 'true'),
    ('x$(var a)y', 'xtruey')])
def test_boolean_substitutions_nest_inside_out(tmp_path, text, value):
    path = tmp_path / 'l.launch.yaml'
    path.write_text('launch:\n- arg: {name: a, default: "true"}\n')
    assert LaunchDescription(str(path)).substitute(text, 'here') == value


@pytest.mark.parametrize('text', ['$(not maybe)', '$(and true)', '$(or a b c)'])
def test_bad_boolean_substitutions_say_so(tmp_path, text):
    path = tmp_path / 'l.launch.yaml'
    path.write_text('launch: []\n')
    with pytest.raises(RisouavError, match=r'\$\((not|and|or)\)'):
        LaunchDescription(str(path)).substitute(text, 'here')
