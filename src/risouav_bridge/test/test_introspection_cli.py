"""
`risouav topic|node|param|service` against a real rclpy node with known topics and values.

The target node runs in this process (its own context and executor thread, on a ROS domain of
its own, allocated per session) and publishes std_msgs/String, geometry_msgs/PoseStamped and
std_msgs/Float64MultiArray at 10 Hz, declares parameters of several types and offers a
std_srvs/SetBool service; the commands run as real `risouav` subprocesses, and their output is
checked against what the node publishes, declares and answers. Run under the e2e lock (flock
/tmp/risouav_e2e.lock).
"""

import os
import re
from concurrent.futures import ThreadPoolExecutor
import time

import pytest
from risouav_fixtures import allocate_domain_id, run_risouav
import yaml

pytestmark = pytest.mark.e2e

# a domain of this session's own (not a fixed one another run on the machine might use)
DOMAIN = int(os.environ.get('RISOUAV_INTROSPECT_TEST_DOMAIN', allocate_domain_id()))
NODE = '/introspect_target'
RATE_HZ = 10.0
POSITION = {'x': 1.5, 'y': -2.25, 'z': 3.0}
ARRAY = [0.5, -1.0, 2.75]
PARAMS = {'rate': 10.0, 'count': 5, 'label': 'uav one', 'flag': True, 'gains': [1.0, 2.5],
          'names': ['a', 'b'], 'ids': [3, 4, 5], 'nested.depth': 3, 'gain': 0.5}


class Target:
    """The node under inspection, spun in a background thread of this process."""

    def __init__(self):
        import rclpy
        from geometry_msgs.msg import PoseStamped
        from rcl_interfaces.msg import SetParametersResult
        from risouav_planner.ros import BackgroundNode
        from std_msgs.msg import Float64MultiArray, String
        from std_srvs.srv import SetBool

        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=DOMAIN)
        self.bg = BackgroundNode(self.context, NODE.lstrip('/'))
        node = self.node = self.bg.node
        # a hidden node: `node list` shows it with -a only
        self.hidden = rclpy.create_node('_introspect_hidden', context=self.context)
        for name, value in PARAMS.items():
            node.declare_parameter(name, value)
        self.seen = []  # parameters the node's own callback accepted

        def on_set(params):
            for p in params:
                if p.name == 'count' and p.value < 0:
                    return SetParametersResult(successful=False, reason='count must be >= 0')
            self.seen.extend((p.name, p.value) for p in params)
            return SetParametersResult(successful=True)

        node.add_on_set_parameters_callback(on_set)
        self.n = 0
        chatter = node.create_publisher(String, '/itest/chatter', 10)
        pose = node.create_publisher(PoseStamped, '/itest/pose', 10)
        array = node.create_publisher(Float64MultiArray, '/itest/array', 10)
        hidden = node.create_publisher(String, '/itest/_hidden', 10)
        node.create_subscription(String, '/itest/cmd', lambda m: None, 10)

        def tick():
            self.n += 1
            chatter.publish(String(data=f'msg {self.n}'))
            m = PoseStamped()
            m.header.frame_id = 'map'
            m.header.stamp.sec = self.n
            m.pose.position.x, m.pose.position.y, m.pose.position.z = POSITION.values()
            m.pose.orientation.w = 1.0
            pose.publish(m)
            array.publish(Float64MultiArray(data=ARRAY))
            hidden.publish(String(data='hidden'))

        node.create_timer(1.0 / RATE_HZ, tick)

        def toggle(request, response):
            response.success = request.data
            response.message = f'got {request.data}'
            return response

        node.create_service(SetBool, '/itest/toggle', toggle)

    def close(self):
        self.hidden.destroy_node()
        self.bg.destroy()
        self.context.try_shutdown()


@pytest.fixture(scope='module')
def target():
    t = Target()
    yield t
    t.close()


def risouav(*args, timeout=60):
    """Run `risouav ARGS` on the test's domain; return the CompletedProcess."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    return run_risouav(*args, timeout=timeout, env=env)


# commands about one name stop waiting as soon as it is seen: a long wait costs nothing when
# discovery is quick and holds when a loaded machine makes it slow
ONE_NAME = {('topic', 'info'), ('topic', 'echo'), ('topic', 'hz'), ('node', 'info'),
            ('param', 'get'), ('param', 'set'), ('param', 'dump')}


def ok(*args, **kw):
    """Run a command that must succeed; return its stdout."""
    if tuple(args[:2]) in ONE_NAME and '--spin-time' not in args:
        args = args + ('--spin-time', 20)
    p = risouav(*args, **kw)
    if p.returncode == 1 and 'Could not determine the type' in p.stderr:
        # one fresh process more: in full-suite runs one CLI participant of a test (always
        # the same one, never when the file runs alone) did not discover the target in 20 s
        # while its siblings did; a broken command fails again
        print(f'{args}: not discovered, once more: {p.stderr.strip()}')
        p = risouav(*args, **kw)
    assert p.returncode == 0, f'{args}: rc {p.returncode}\n{p.stdout}\n{p.stderr}'
    return p.stdout


def fails(*args, **kw):
    """Run a command that must fail cleanly (exit 1, a message, no traceback); return stderr."""
    p = risouav(*args, **kw)
    assert p.returncode == 1, f'{args}: rc {p.returncode}\n{p.stdout}\n{p.stderr}'
    assert p.stderr.strip() and 'Traceback' not in p.stderr, p.stderr
    return p.stderr


# Commands run side by side start STAGGER_S apart: DDS participants created in the same
# instant on one host can race for one participant id, and the loser may then never be
# discovered (seen twice in CI: one of three simultaneous `topic echo` saw no topic in 20 s)
STAGGER_S = 1.5


def _staggered(run, commands):
    def one(item):
        i, command = item
        time.sleep(STAGGER_S * i)
        return run(*command)
    with ThreadPoolExecutor(max_workers=4) as pool:
        return list(pool.map(one, enumerate(commands)))


def ok_all(*commands):
    """Run several succeeding commands side by side (each mostly waits for discovery)."""
    return _staggered(ok, commands)


def fails_all(*commands):
    """Run several failing commands side by side; return their stderr."""
    return _staggered(fails, commands)


def documents(out):
    """Split echo's output at its `---` lines into the YAML documents."""
    assert out.endswith('---\n'), out
    return [yaml.safe_load(d) for d in out.split('---\n')[:-1]]


# --------------------------------------------------------------------------------- topic

def test_topic_list_types_hidden_and_count(target):
    typed, names, count = ok_all(('topic', 'list', '-t'),
                                 ('topic', 'list', '--include-hidden-topics'),
                                 ('topic', 'list', '-c'))
    lines = typed.splitlines()
    assert '/itest/chatter [std_msgs/msg/String]' in lines
    assert '/itest/pose [geometry_msgs/msg/PoseStamped]' in lines
    assert '/itest/array [std_msgs/msg/Float64MultiArray]' in lines
    assert not any('_hidden' in line for line in lines)
    names = names.splitlines()
    assert '/itest/_hidden' in names and '/itest/chatter' in names
    assert names == sorted(names)
    assert int(count) == len(names) - 1


def test_topic_info_counts_and_endpoints(target):
    out = ok('topic', 'info', '/itest/chatter')
    assert out.splitlines() == ['Type: std_msgs/msg/String', 'Publisher count: 1',
                                'Subscription count: 0']
    out = ok('topic', 'info', 'itest/cmd', '-v')  # relative name, made absolute
    assert out.startswith('Type: std_msgs/msg/String\n\nPublisher count: 0\n\n'
                          'Subscription count: 1\n\n')
    assert f'Node name: {NODE.lstrip("/")}' in out and 'Endpoint type: SUBSCRIPTION' in out
    assert 'Reliability: RELIABLE' in out


def test_topic_echo_yaml_parses_back_to_what_was_published(target):
    (pose,) = documents(ok('topic', 'echo', '/itest/pose', '--once'))
    assert pose['header']['frame_id'] == 'map' and pose['header']['stamp']['nanosec'] == 0
    assert pose['pose'] == {'position': POSITION,
                            'orientation': {'x': 0.0, 'y': 0.0, 'z': 0.0, 'w': 1.0}}
    msgs = documents(ok('topic', 'echo', '/itest/chatter', 'std_msgs/msg/String',
                        '--times', 3, '--qos-reliability', 'best_effort'))
    assert [list(m) for m in msgs] == [['data']] * 3
    numbers = [int(m['data'].split()[1]) for m in msgs]
    assert numbers == list(range(numbers[0], numbers[0] + 3)), numbers
    assert numbers[0] <= target.n


def test_topic_echo_field_and_no_arr(target):
    outs = [ok('topic', 'echo', '/itest/pose', '--once', '--field', 'pose.position'),
            ok('topic', 'echo', '/itest/array', '--once', '--field', 'data'),
            ok('topic', 'echo', '/itest/array', '--once', '--no-arr')]
    (position,), (data,), (msg,) = map(documents, outs)
    assert position == POSITION
    assert data == ARRAY
    assert msg['data'] == f'<sequence type: double, length: {len(ARRAY)}>'
    assert msg['layout'] == {'dim': '<sequence type: std_msgs/MultiArrayDimension, length: 0>',
                             'data_offset': 0}
    assert 'Invalid field' in fails('topic', 'echo', '/itest/pose', '--field', 'pose.nope')


def test_topic_hz_measures_the_publish_rate(target):
    out, windowed = ok_all(('topic', 'hz', '/itest/chatter', '--duration', 5),
                           # 5 s as the other: the duration counts from the subscription,
                           # and discovery once took 2.7 s of a 3 s run in a full make test
                           ('topic', 'hz', '/itest/chatter', '--duration', 5, '--window', 4))
    reports = re.findall(r'average rate: ([\d.]+)\n\tmin: ([\d.]+)s max: ([\d.]+)s '
                         r'std dev: ([\d.]+)s window: (\d+)', out)
    assert len(reports) >= 2, out
    rate, lo, hi, std, window = map(float, reports[-1])
    assert 0.6 * RATE_HZ < rate < 1.4 * RATE_HZ, out
    assert lo <= 1 / rate <= hi and window >= 10
    assert windowed.rstrip().endswith('window: 5'), windowed


def test_unknown_topic_is_a_clean_error(target):
    info, echo, bad_type = fails_all(
        ('topic', 'info', '/itest/nope', '--spin-time', 2),
        ('topic', 'echo', '/itest/nope', '--spin-time', 2),
        ('topic', 'echo', '/itest/chatter', 'std_msgs/msg/Nope'))
    # after those: its subscription puts /itest/nope in the graph
    timeout = fails('topic', 'echo', '/itest/nope', 'std_msgs/msg/String', '--timeout', 1,
                    '--spin-time', 1)
    assert "Unknown topic '/itest/nope'" in info
    assert 'Could not determine the type' in echo
    assert "no message on '/itest/nope' within 1.0 s" in timeout
    assert "'std_msgs/msg/Nope' is invalid" in bad_type


# --------------------------------------------------------------------------------- node

def test_node_list_hides_hidden_nodes(target):
    names, every, count = ok_all(('node', 'list'), ('node', 'list', '-a'),
                                 ('node', 'list', '-c'))
    names, every = names.splitlines(), every.splitlines()
    assert NODE in names and not any('/_' in n for n in names)
    assert NODE in every and '/_introspect_hidden' in every
    assert int(count) == len(names)


def test_node_info_block(target):
    lines = ok('node', 'info', NODE).splitlines()
    assert lines[0] == NODE
    titles = ['Subscribers', 'Publishers', 'Service Servers', 'Service Clients',
              'Action Servers', 'Action Clients']
    starts = [lines.index(f'  {t}:') for t in titles]
    assert starts == sorted(starts)
    sections = {t: lines[a + 1:b] for t, a, b in zip(titles, starts, starts[1:] + [None])}
    assert sections['Subscribers'] == ['    /itest/cmd: std_msgs/msg/String']
    pubs = sections['Publishers']
    assert '    /itest/chatter: std_msgs/msg/String' in pubs
    assert '    /itest/pose: geometry_msgs/msg/PoseStamped' in pubs
    assert not any('_hidden' in p for p in pubs)
    assert '    /itest/toggle: std_srvs/srv/SetBool' in sections['Service Servers']
    assert f'    {NODE}/set_parameters: rcl_interfaces/srv/SetParameters' in \
        sections['Service Servers']
    assert sections['Action Servers'] == [''] and sections['Action Clients'] == ['']
    assert "Unable to find node '/no_such_node'" in fails('node', 'info', '/no_such_node',
                                                          '--spin-time', 2)


# --------------------------------------------------------------------------------- param

def test_param_list_and_types(target):
    names, typed, everyone = ok_all(('param', 'list', NODE),
                                    ('param', 'list', NODE, '--param-type'), ('param', 'list'))
    names = [n.strip() for n in names.splitlines()]
    assert set(PARAMS) | {'use_sim_time'} <= set(names) and names == sorted(names)
    typed = typed.splitlines()
    for line in ('  rate (type: double)', '  count (type: integer)', '  label (type: string)',
                 '  flag (type: boolean)', '  gains (type: double array)',
                 '  names (type: string array)', '  ids (type: integer array)'):
        assert line in typed
    everyone = everyone.splitlines()
    assert f'{NODE}:' in everyone and '  nested.depth' in everyone


def test_param_get_formats(target):
    expected = {'rate': 'Double value is: 10.0', 'count': 'Integer value is: 5',
                'label': 'String value is: uav one', 'flag': 'Boolean value is: True',
                'gains': 'Double values are: [1.0, 2.5]',
                'names': "String values are: ['a', 'b']",
                'ids': 'Integer values are: [3, 4, 5]'}
    outs = ok_all(*[('param', 'get', NODE, name) for name in expected],
                  ('param', 'get', NODE, 'count', '--hide-type'))
    assert [o.strip() for o in outs] == list(expected.values()) + ['5']
    assert 'Parameter not set' in fails('param', 'get', NODE, 'no_such_param')


def test_param_set_then_get_and_the_node_saw_it(target):
    assert ok('param', 'set', NODE, 'gain', '0.75').strip() == 'Set parameter successful'
    assert ('gain', 0.75) in target.seen
    assert target.node.get_parameter('gain').value == 0.75
    assert ok('param', 'get', NODE, 'gain').strip() == 'Double value is: 0.75'
    p = risouav('param', 'set', NODE, 'count', '-1')
    assert p.returncode == 1
    assert p.stderr.strip() == 'Setting parameter failed: count must be >= 0'
    assert target.node.get_parameter('count').value == 5
    p = risouav('param', 'set', NODE, 'gain', 'not a number')
    assert p.returncode == 1 and p.stderr.startswith('Setting parameter failed')
    assert target.node.get_parameter('gain').value == 0.75


def test_param_dump_is_a_params_file(target):
    doc = yaml.safe_load(ok('param', 'dump', NODE))
    params = doc[NODE]['ros__parameters']
    assert params['nested'] == {'depth': 3}
    for name, value in PARAMS.items():
        if '.' not in name and name != 'gain':
            assert params[name] == value, name
    assert 'use_sim_time' in params


# --------------------------------------------------------------------------------- service

def test_service_list(target):
    typed, count = ok_all(('service', 'list', '-t'), ('service', 'list', '-c'))
    lines = typed.splitlines()
    assert '/itest/toggle [std_srvs/srv/SetBool]' in lines
    assert f'{NODE}/get_parameters [rcl_interfaces/srv/GetParameters]' in lines
    assert int(count) == len(lines)


@pytest.mark.parametrize('data', [True, False])
def test_service_call_response(target, data):
    out = ok('service', 'call', '/itest/toggle', 'std_srvs/srv/SetBool',
             f'{{data: {str(data).lower()}}}')
    assert out == (f'requester: making request: std_srvs.srv.SetBool_Request(data={data})\n\n'
                   f'response:\nstd_srvs.srv.SetBool_Response(success={data}, '
                   f"message='got {data}')\n\n")


def test_service_errors(target):
    assert 'not available' in fails('service', 'call', '/itest/nope', 'std_srvs/srv/SetBool',
                                    '--timeout', 1)
    assert "no field 'dat'" in fails('service', 'call', '/itest/toggle',
                                     'std_srvs/srv/SetBool', '{dat: true}')


# --------------------------------------------------------------------------------- no graph

def test_message_fields_from_yaml_values():
    from geometry_msgs.msg import Polygon, PoseStamped
    from risouav_bridge.run.introspect import IntrospectError, set_message_fields
    msg = set_message_fields(PoseStamped(), {'header': {'frame_id': 'odom'},
                                             'pose': {'position': {'x': 2, 'y': 0.5}}})
    assert msg.header.frame_id == 'odom' and msg.pose.position.x == 2.0
    assert isinstance(msg.pose.position.x, float) and msg.pose.position.y == 0.5
    poly = set_message_fields(Polygon(), {'points': [{'x': 1.0}, {'y': 2.0}]})
    assert [(p.x, p.y) for p in poly.points] == [(1.0, 0.0), (0.0, 2.0)]
    with pytest.raises(IntrospectError, match='no field'):
        set_message_fields(PoseStamped(), {'pos': {}})
    with pytest.raises(IntrospectError, match='not a valid double'):
        set_message_fields(PoseStamped(), {'pose': {'position': {'x': 'far'}}})


def test_parser_refuses_abbreviations():
    from risouav_bridge.cli.main import build_parser
    parser = build_parser()
    args = parser.parse_args(['topic', 'list', '--show-types'])
    assert args.show_types
    for argv in (['topic', 'list', '--show'], ['param', 'list', '/n', '--param-t'],
                 ['node', 'list', '--count']):
        with pytest.raises(SystemExit):
            parser.parse_args(argv)


def test_commands_start_fast_enough(target):
    # discovery-bound: a listing waits its --spin-time, a lookup returns once the name is seen
    t0 = time.monotonic()
    ok('topic', 'info', '/itest/chatter', '--spin-time', 20)
    assert time.monotonic() - t0 < 15
