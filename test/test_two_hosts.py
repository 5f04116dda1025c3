"""
Two hosts: the onboard graph in one network namespace, the vehicle and a ground station in another.

The namespaces are joined by a veth pair made by the test (iproute2), as the onboard computer and
the autopilot are separate hosts on a real UAV. MAVLink crosses the link over UDP and the ground
station on the vehicle side receives the graph's status over DDS. Nothing but configuration
differs from a single-host run: the bridge listens on the link's address, the vehicle sends to
it, and ROS discovery is widened from LOCALHOST to SUBNET.
"""

import json
import os
import shutil
import subprocess
import sys
import textwrap
import threading
import uuid

import pytest

from launch_testing_risouav import stop_process_group

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

pytestmark = [
    pytest.mark.e2e,
    pytest.mark.skipif(os.geteuid() != 0 or shutil.which('ip') is None,
                       reason='network namespaces need root and iproute2'),
]

GROUND_STATION = textwrap.dedent("""
    import sys, time
    import rclpy
    from risouav_msgs.msg import MissionStatus, VehicleState
    from risouav_planner.ros import LATCHED_QOS
    rclpy.init()
    node = rclpy.create_node('ground_station')
    def status(msg):
        print(f'status {msg.node} {msg.state_name}', flush=True)
    def state(msg):
        if state.n % 30 == 0:
            print(f'vehicle {msg.mode} z={msg.position.z:.1f}', flush=True)
        state.n += 1
    state.n = 0
    node.create_subscription(MissionStatus, 'mission_status', status, LATCHED_QOS)
    node.create_subscription(VehicleState, 'vehicle_state', state, 10)
    print('ground station ready', flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
""")


def sh(*cmd):
    subprocess.run(cmd, check=True, capture_output=True)


@pytest.fixture
def hosts():
    tag = uuid.uuid4().hex[:6]
    onboard, vehicle = f'ris_ob_{tag}', f'ris_vh_{tag}'
    va, vb = f'vob{tag}', f'vvh{tag}'
    try:
        sh('ip', 'netns', 'add', onboard)
        sh('ip', 'netns', 'add', vehicle)
        sh('ip', 'link', 'add', va, 'type', 'veth', 'peer', 'name', vb)
        sh('ip', 'link', 'set', va, 'netns', onboard)
        sh('ip', 'link', 'set', vb, 'netns', vehicle)
        for ns, dev, addr in ((onboard, va, '10.233.7.1/24'), (vehicle, vb, '10.233.7.2/24')):
            sh('ip', '-n', ns, 'addr', 'add', addr, 'dev', dev)
            sh('ip', '-n', ns, 'link', 'set', dev, 'up', 'multicast', 'on')
            sh('ip', '-n', ns, 'link', 'set', 'lo', 'up')
            # DDS discovery is multicast: route it over the link
            sh('ip', '-n', ns, 'route', 'add', '224.0.0.0/4', 'dev', dev)
        yield onboard, vehicle, '10.233.7.1', '10.233.7.2'
    finally:
        for ns in (onboard, vehicle):
            subprocess.run(['ip', 'netns', 'del', ns], capture_output=True)


def start(ns, cmd, env):
    proc = subprocess.Popen(['ip', 'netns', 'exec', ns, *cmd], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=env,
                            start_new_session=True)
    lines = []
    threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()
    return proc, lines


def test_graph_and_vehicle_on_two_hosts(hosts, tmp_path, ros_domain):
    onboard, vehicle, onboard_ip, _ = hosts
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET')
    port = 14540
    sim, sim_lines = start(vehicle, ['risouav_sim', '--connection',
                                     f'udpout:{onboard_ip}:{port}', '--scenario',
                                     os.path.join(ROOT, 'maps', 'dense_urban')], env)
    gcs, gcs_lines = start(vehicle, [sys.executable, '-c', GROUND_STATION], env)
    out = tmp_path / 'mission'
    try:
        mission = subprocess.run(
            ['ip', 'netns', 'exec', onboard, 'risouav', 'mission',
             os.path.join(ROOT, 'maps', 'dense_urban'), '--external-vehicle',
             '--connection', f'udpin:{onboard_ip}:{port}', '--mavlink-port', str(port),
             '--out', str(out)], capture_output=True, text=True, env=env, timeout=600)
    finally:
        stop_process_group(gcs)
        stop_process_group(sim)
    assert mission.returncode == 0, mission.stdout[-3000:] + mission.stderr[-3000:]
    report = json.loads((out / 'mission.json').read_text())
    assert report['completed'] and report['slots_flown'] >= 190
    assert any('risouav_sim ready' in ln for ln in sim_lines)
    # the ground station on the vehicle's host followed the mission over DDS
    seen = ''.join(gcs_lines)
    for step in ('TAKEOFF', 'FOLLOWING', 'LANDING'):
        assert f'status /mavlink_bridge {step}' in seen, seen[-3000:]
    assert 'vehicle OFFBOARD' in seen, seen[-3000:]
