"""Foundation: the workspace environment, messages across processes, node executables."""

import os
import signal
import subprocess
import sys
import time

import pytest
import rclpy
from risouav_msgs.msg import TubePath
import sample_messages

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

PUBLISHER = """
import sys, time, rclpy
sys.path.insert(0, {here!r})
import sample_messages
from risouav_msgs.msg import TubePath
rclpy.init()
node = rclpy.create_node('sample_publisher')
pub = node.create_publisher(TubePath, 'sample', 10)
end = time.monotonic() + 20
while time.monotonic() < end:
    pub.publish(sample_messages.tube_path())
    time.sleep(0.1)
"""


def test_env_script_makes_imports_work_in_a_new_shell():
    out = subprocess.run(
        ['bash', '-c', f'source {ROOT}/ros2_ws/env.sh && cd / && '
         'python -c "import rclpy, risouav_msgs.msg; print(rclpy.__file__)" && '
         'echo "$RMW_IMPLEMENTATION $ROS_AUTOMATIC_DISCOVERY_RANGE"'],
        env={'PATH': '/usr/bin:/bin', 'HOME': os.environ.get('HOME', '/root')},
        capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert 'ros2_ws/venv' in out.stdout
    assert 'rmw_fastrtps_cpp LOCALHOST' in out.stdout


def test_message_crosses_processes_intact(ros_context):
    proc = subprocess.Popen([sys.executable, '-c', PUBLISHER.format(here=HERE)])
    node = rclpy.create_node('sample_listener', context=ros_context)
    received = []
    node.create_subscription(TubePath, 'sample', received.append, 10)
    executor = rclpy.executors.SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    try:
        deadline = time.monotonic() + 15
        while not received and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
    finally:
        proc.kill()
        proc.wait()
        node.destroy_node()
    assert received, 'no TubePath arrived from the other process'
    assert received[0] == sample_messages.tube_path()


@pytest.mark.parametrize('executable', ['route_listener', 'beamformer', 'mavlink_bridge'])
def test_node_executable_starts_and_stops_on_sigint(executable, ros_domain, tmp_path):
    args = [executable]
    if executable == 'mavlink_bridge':
        args += ['--ros-args', '-p', 'connection:=udpin:127.0.0.1:0']
    if executable == 'beamformer':
        args += ['--ros-args', '-p', f'scenario:={ROOT}/maps/dense_urban']
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        if 'ready' in line:
            break
    assert any('ready' in ln for ln in lines), ''.join(lines)
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=10)
    assert proc.returncode == 0, ''.join(lines) + out
    assert 'Traceback' not in out
