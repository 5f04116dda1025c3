"""The beamformer node with real rclpy: coherent phases for the flown pose, garbage survived."""

import math
import subprocess
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
import numpy as np
import pytest
from rclpy.qos import qos_profile_sensor_data
from risouav_msgs.msg import AmbulanceState, LinkQuality, PhaseShifts
from risouav_planner import channel
from risouav_planner.ros import yaw_quaternion
from risouav_planner.scenario import load_scenario

from launch_testing_risouav import wait_until


@pytest.fixture
def scenario_dir(maps_dir):
    return maps_dir / 'dense_urban'


@pytest.fixture
def beamformer(ros_domain, scenario_dir):
    proc = subprocess.Popen(['beamformer', '--ros-args', '-p', f'scenario:={scenario_dir}'],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    yield proc
    proc.terminate()
    proc.wait(10)


def pose(x, y, z, yaw):
    msg = PoseStamped()
    msg.header.frame_id = 'map'
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = x, y, z
    msg.pose.orientation = yaw_quaternion(yaw)
    return msg


def test_phase_shifts_focus_the_flown_geometry_and_garbage_is_survived(
        beamformer, test_node, scenario_dir):
    sc = load_scenario(scenario_dir)
    node = test_node.node
    mt_pub = node.create_publisher(AmbulanceState, 'ambulance/state', 10)
    pose_pub = node.create_publisher(PoseStamped, 'vehicle_pose', qos_profile_sensor_data)
    phases = test_node.collect(PhaseShifts, 'phase_shifts')
    links = test_node.collect(LinkQuality, 'link_quality')
    diags = test_node.collect(DiagnosticArray, '/diagnostics')
    mt = AmbulanceState()
    mt.position.x, mt.position.y = 35.0, 0.0
    uav = (30.0, -10.0, 60.0)
    yaw = 0.7
    deadline = 30
    wait_until(lambda: node.count_subscribers('vehicle_pose') > 0, deadline, 'no beamformer')
    for _ in range(50):
        mt_pub.publish(mt)
        pose_pub.publish(pose(*uav, yaw))
        if phases:
            break
        time.sleep(0.1)
    wait_until(lambda: phases and links, deadline, 'no phase shifts published')
    ps = phases[-1]
    bs = next(b for b in sc.base_stations if b.id == ps.bs_id)
    theta = np.array(ps.phase_shifts)
    assert len(theta) == sc.channel.num_elements
    gain = channel.reflected_gain(np.array(uav), np.array([yaw]), np.array([35.0, 0.0, 0.0]),
                                  bs.position, theta, sc.channel)[0]
    full = channel.coherent_amplitude(np.array(uav), np.array([35.0, 0.0, 0.0]), bs.position,
                                      sc.channel)[0]
    assert abs(gain) == pytest.approx(full, rel=1e-9)
    assert ps.yaw == pytest.approx(yaw)
    # Garbage: a NaN pose is rejected with a diagnostic, and the node keeps beamforming.
    n_before = len(phases)
    pose_pub.publish(pose(math.nan, 0.0, 60.0, 0.0))
    wait_until(lambda: any(s.level == s.ERROR and 'non-finite' in s.message
                           for d in diags for s in d.status), deadline, 'no error diagnostic')
    pose_pub.publish(pose(*uav, yaw))
    wait_until(lambda: len(phases) > n_before, deadline, 'beamformer stopped after garbage')
    assert beamformer.poll() is None
