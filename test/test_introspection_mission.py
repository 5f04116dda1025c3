"""
`risouav topic|param` against a running mission graph, as a user looks inside a flight.

The graph is the mission launch file on maps/dense_urban with the simulated vehicle, flying
along the route; the commands are real `risouav` subprocesses on the graph's ROS domain. What
they print is checked against what a test node of its own sees of the same graph (the latched
mission_status, the setpoint stream it receives) and against the bridge's configuration file.
The graph runs at the test speed (sim time); `topic hz` counts wall seconds, as ros2's does.
"""

import os
import re
from concurrent.futures import ThreadPoolExecutor
import time

from launch_testing_risouav import assert_exit_codes
from mission_graph import fly, Observer, start_graph, wait_ready
import pytest
from risouav_fixtures import LAUNCH_SPEED_ARGS, MISSION_SPEED, run_risouav
from risouav_msgs.msg import Setpoint
import yaml

pytestmark = pytest.mark.e2e

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BRIDGE_YAML = os.path.join(ROOT, 'src', 'risouav_bridge', 'config', 'bridge.yaml')
HZ_WINDOW_S = 6.0


def risouav(*args, timeout=90):
    """Run `risouav ARGS` on the test's ROS domain; return its stdout."""
    p = run_risouav(*args, timeout=timeout)
    assert p.returncode == 0, f'{args}: rc {p.returncode}\n{p.stdout}\n{p.stderr}'
    return p.stdout


def test_echo_hz_and_param_get_on_a_flying_mission(launch, test_node, tmp_path):
    obs = Observer(test_node)
    setpoints = []
    test_node.node.create_subscription(
        Setpoint, 'setpoint', lambda m: setpoints.append(time.monotonic()), 50)
    graph = start_graph(launch, tmp_path, **LAUNCH_SPEED_ARGS)
    wait_ready(graph)
    fly(test_node, obs, 0.5)

    def staggered(item):   # participants created in one instant can race for an id
        i, command = item
        time.sleep(1.5 * i)
        return risouav(*command), time.monotonic()

    # hz first: at --speed the route lasts 53/MISSION_SPEED s of wall time, and a loaded
    # machine takes seconds to start a process; its window must fall within the route
    with ThreadPoolExecutor(max_workers=3) as pool:
        (hz, t_hz), (echo, _), (param, _) = pool.map(staggered, enumerate([
            ('topic', 'hz', '/setpoint', '--duration', HZ_WINDOW_S, '--spin-time', 20),
            ('topic', 'echo', '/mission_status', '--once', '--spin-time', 20),
            ('param', 'get', '/mavlink_bridge', 'setpoint_rate', '--spin-time', 20)]))

    # echo: one YAML document, the latched status the test node holds too
    docs = [yaml.safe_load(d) for d in echo.split('---\n')[:-1]]
    assert len(docs) == 1 and echo.endswith('---\n'), echo
    seen = {(m.state, m.state_name, m.node) for _, m in obs.status}
    status = docs[0]
    assert (status['state'], status['state_name'], status['node']) in seen, (status, seen)
    assert status['node'] == '/mavlink_bridge'

    # hz: the rate of the stream the test node received over hz's window, which ended when
    # the command did (the ambulance's 10 Hz of the graph's time: at --speed up to
    # MISSION_SPEED times that per wall second, varying with what the machine keeps)
    rates = [float(r) for r in re.findall(r'average rate: ([\d.]+)', hz)]
    assert rates, hz
    mine = [t for t in setpoints if t_hz - HZ_WINDOW_S <= t <= t_hz]
    own_rate = (len(mine) - 1) / (mine[-1] - mine[0])
    print(f'risouav topic hz /setpoint: {rates[-1]:.2f} Hz; the test node received '
          f'{own_rate:.2f} Hz over the same {HZ_WINDOW_S:.0f} s')
    assert 0.6 * 10.0 < rates[-1] < 1.4 * 10.0 * MISSION_SPEED, hz
    assert abs(rates[-1] - own_rate) < 0.3 * own_rate, (rates[-1], own_rate)

    # param get: ros2param's format, the value of the bridge's configuration file
    with open(BRIDGE_YAML) as f:
        configured = yaml.safe_load(f)['mavlink_bridge']['ros__parameters']['setpoint_rate']
    assert param.strip() == f'Double value is: {float(configured)}', param
    assert_exit_codes(graph.shutdown())
