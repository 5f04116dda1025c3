"""
Issue 14 on real nodes: only authentic routes, and /route only from route_listener.

route_listener (with a key) takes a signed, fresh, new route and refuses the others;
tube_planner takes /route only while route_listener alone publishes it.
"""

import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from risouav_msgs.msg import MapRoute, MissionStatus
from risouav_planner import auth
from risouav_planner.auth import sign_message
from risouav_planner.ros import BackgroundNode, LATCHED_QOS, point
from risouav_planner.scenario import load_scenario

from launch_testing_risouav import wait_until

ROUTE_LISTENER = """
launch:
- node:
    pkg: risouav_planner
    exec: ambulance
    name: ambulance
    param:
    - {{name: scenario, value: "{scenario}"}}
    - {{name: route_key_file, value: "{key}"}}
- node:
    pkg: risouav_planner
    exec: route_listener
    name: route_listener
    param:
    - {{name: scenario, value: "{scenario}"}}
    - {{name: route_key_file, value: "{key}"}}
    remap:
    - {{from: route_in, to: /ambulance/route}}
- node:
    pkg: risouav_planner
    exec: route_listener
    name: open_listener
    param:
    - {{name: scenario, value: "{scenario}"}}
    remap:
    - {{from: route_in, to: /open/route_in}}
    - {{from: route, to: /open/route}}
"""

TUBE_PLANNER = """
launch:
- node:
    pkg: risouav_planner
    exec: tube_planner
    name: tube_planner
    param:
    - {{name: scenario, value: "{scenario}"}}
"""


def route_msg(route, route_id):
    msg = MapRoute(route_id=route_id, route_points=[point(p) for p in route.route_points],
                   segment_times=[float(t) for t in route.segment_times])
    msg.header.frame_id = 'map'
    return msg


def statuses_of(diagnostics, name):
    return [(s.level, s.message, {v.key: v.value for v in s.values})
            for d in list(diagnostics) for s in d.status if s.name == name]


def test_only_authentic_fresh_new_routes_pass(tmp_path, maps_dir, launch, test_node):
    scenario = maps_dir / 'dense_urban'
    route = load_scenario(str(scenario)).route
    key_file = tmp_path / 'route.key'
    key = auth.new_key_file(key_file)
    other = bytes(range(32))
    desc = tmp_path / 'route_auth.launch.yaml'
    desc.write_text(ROUTE_LISTENER.format(scenario=scenario, key=key_file))
    node = test_node.node
    routes = test_node.collect(MapRoute, '/route', LATCHED_QOS)
    open_routes = test_node.collect(MapRoute, '/open/route', LATCHED_QOS)
    diags = test_node.collect(DiagnosticArray, '/diagnostics')
    graph = launch(str(desc))
    for name in ('ambulance', 'route_listener', 'open_listener'):
        graph.assert_wait_for('ready', name, timeout=60)
    # the ambulance, playing the dispatcher, signs its route: it passes
    wait_until(lambda: [r for r in routes if r.route_id == route.route_id], 30,
               'the ambulance\'s signed route did not pass')
    assert not any(r.auth.hmac for r in routes)    # onboard /route carries no signature

    pub = node.create_publisher(MapRoute, '/ambulance/route', LATCHED_QOS)
    wait_until(lambda: pub.get_subscription_count() >= 1, 30, 'route_listener not matched')

    def rejected(route_id, why):
        pub.publish(msgs[route_id])
        return wait_until(
            lambda: [m for lvl, m, _ in statuses_of(diags, '/route_listener')
                     if lvl == DiagnosticStatus.ERROR and repr(route_id) in m and why in m], 20,
            f'route {route_id!r}: no ERROR diagnostic saying {why!r}')

    good = auth.Signer(key)
    msgs = {'unsigned': route_msg(route, 'unsigned'),
            'other-key': sign_message(auth.Signer(other), route_msg(route, 'other-key'),
                                      time.time_ns()),
            'good-1': sign_message(good, route_msg(route, 'good-1'), time.time_ns()),
            'stale': sign_message(good, route_msg(route, 'stale'), time.time_ns() - 60 * 10**9)}
    tampered = sign_message(good, route_msg(route, 'tampered'), time.time_ns())
    tampered.segment_times[0] += 1.0              # changed after signing
    msgs['tampered'] = tampered
    spoofed = sign_message(auth.Signer(other), route_msg(route, 'spoofed'), time.time_ns())
    spoofed.auth.key_id = good.key_id             # claims the configured key
    msgs['spoofed'] = spoofed

    rejected('unsigned', 'unsigned')
    rejected('other-key', 'unknown key')
    rejected('tampered', 'wrong signature')
    rejected('spoofed', 'wrong signature')
    rejected('stale', 'stale')
    pub.publish(msgs['good-1'])
    wait_until(lambda: [r for r in routes if r.route_id == 'good-1'], 20, 'good-1 not taken')
    rejected('good-1', 'replayed')                # the very same message once more
    later = sign_message(good, route_msg(route, 'good-2'), time.time_ns())
    pub.publish(later)
    wait_until(lambda: [r for r in routes if r.route_id == 'good-2'], 20, 'good-2 not taken')
    time.sleep(0.5)   # let a wrongly forwarded route arrive before the check below
    assert [r.route_id for r in routes] == [route.route_id, 'good-1', 'good-2']
    last = statuses_of(diags, '/route_listener')[-1][2]
    assert last['accepted'] == '3' and last['replayed'] == '1' and last['stale'] == '1'

    # without a key: an unsigned route is taken, and the diagnostics warn about it
    open_pub = node.create_publisher(MapRoute, '/open/route_in', LATCHED_QOS)
    wait_until(lambda: open_pub.get_subscription_count() >= 1, 30, 'open_listener not matched')
    open_pub.publish(route_msg(route, 'open-1'))
    wait_until(lambda: [r for r in open_routes if r.route_id == 'open-1'], 20, 'open-1 lost')
    assert wait_until(lambda: [m for lvl, m, _ in statuses_of(diags, '/open_listener')
                               if lvl == DiagnosticStatus.WARN and 'unauthenticated' in m
                               and 'route accepted' in m], 10, 'no WARN: unauthenticated')


def test_route_only_from_route_listener(tmp_path, maps_dir, launch, ros_context):
    scenario = maps_dir / 'dense_urban'
    route = load_scenario(str(scenario)).route
    desc = tmp_path / 'guard.launch.yaml'
    desc.write_text(TUBE_PLANNER.format(scenario=scenario))
    # the expected publisher (a node named route_listener) and an intruder, both real nodes
    listener = BackgroundNode(ros_context, 'route_listener')
    evil = BackgroundNode(ros_context, 'evil_node')
    try:
        statuses, diags = [], []
        listener.node.create_subscription(MissionStatus, '/tube_planner/status',
                                          statuses.append, 10)
        listener.node.create_subscription(DiagnosticArray, '/diagnostics', diags.append, 10)
        graph = launch(str(desc))
        graph.assert_wait_for('ready', 'tube_planner', timeout=60)

        def planned(route_id):
            return [s for s in list(statuses)
                    if s.state == MissionStatus.PLANNING and s.route_id == route_id]
        guard = '/tube_planner: publishers of /route'
        pub = listener.node.create_publisher(MapRoute, '/route', LATCHED_QOS)
        pub.publish(route_msg(route, 'legit-1'))
        wait_until(lambda: planned('legit-1'), 30, 'the expected publisher\'s route not taken')

        # an intruder: the ERROR comes at once (graph check), before it has sent anything
        evil_pub = evil.node.create_publisher(MapRoute, '/route', LATCHED_QOS)
        wait_until(lambda: [m for lvl, m, _ in statuses_of(diags, guard)
                            if lvl == DiagnosticStatus.ERROR
                            and 'refusing /route from /evil_node' in m], 10,
                   'no ERROR naming the intruder')
        for k in range(20):
            evil_pub.publish(route_msg(route, f'evil-{k}'))
            time.sleep(0.05)
        pub.publish(route_msg(route, 'legit-2'))  # fails closed: refused while it is there
        wait_until(lambda: [v for _, _, v in statuses_of(diags, guard)
                            if int(v['refused']) >= 21], 20, 'messages not counted as refused')

        # the intruder leaves: after the quarantine the expected publisher's latched route,
        # refused meanwhile, is taken again
        evil.node.destroy_publisher(evil_pub)
        wait_until(lambda: planned('legit-2'), 30, 'legit-2 not taken after the intruder left')
        time.sleep(1.0)
        taken = {s.route_id for s in statuses}
        assert not any(r.startswith('evil') for r in taken), taken
        assert statuses_of(diags, guard)[-1][0] == DiagnosticStatus.OK
    finally:
        evil.destroy()
        listener.destroy()
