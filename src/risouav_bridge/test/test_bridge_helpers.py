"""Shared harness of the bridge/sim process tests: free ports, processes, a ROS probe node."""

import os
import sys
import time

import pytest
from risouav_bridge.run.launcher import free_udp_port

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from mcap_test_util import Proc  # noqa: E402
from risouav_fixtures import worker_domain  # noqa: E402

_DOMAIN_BASE = 101


def unique_domain():
    """Return a ROS_DOMAIN_ID in 101..199 for this test (the conftest uses 1..100)."""
    return worker_domain(_DOMAIN_BASE, 99, os.getpid() * 7 + int(time.monotonic() * 1000))


@pytest.fixture
def procs():
    """Start processes with `procs.start(args)`; all are stopped after the test."""
    class Starter:
        def __init__(self):
            self.started = []
            self.env = dict(os.environ, ROS_DOMAIN_ID=str(unique_domain()),
                            ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')

        def start(self, args):
            p = Proc(args, self.env)
            self.started.append(p)
            return p
    starter = Starter()
    try:
        yield starter
    finally:
        for p in reversed(starter.started):
            p.stop()


PROBE_NAME = 'bridge_test_probe'   # the bridge takes setpoints from this node only


class RosProbe:
    """A test-side rclpy node: records vehicle_state/mission_status, publishes setpoints."""

    def __init__(self, domain):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from diagnostic_msgs.msg import DiagnosticArray
        from risouav_msgs.msg import MissionStatus, Setpoint, VehicleState
        from std_srvs.srv import Trigger
        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node(PROBE_NAME, context=self.context)
        self.states = []
        self.status = []
        self.node.create_subscription(VehicleState, 'vehicle_state', self.states.append, 50)
        self.node.create_subscription(MissionStatus, 'mission_status', self.status.append, 50)
        self.diagnostics = []
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self.diagnostics.append,
                                      50)
        self.setpoint_pub = self.node.create_publisher(Setpoint, 'setpoint', 10)
        self.Setpoint = Setpoint
        self.Trigger = Trigger
        self.clients = {}
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin(self, seconds):
        """Process callbacks for a while."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.02, max(0.0, end - time.monotonic())))

    def wait(self, predicate, timeout, what):
        """Spin until predicate() is true."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return
            self.executor.spin_once(timeout_sec=0.05)
        raise AssertionError(f'timed out waiting for {what}')

    def call(self, service, timeout=10.0):
        """Call a std_srvs/Trigger service; returns the response."""
        if service not in self.clients:
            self.clients[service] = self.node.create_client(self.Trigger, service)
        client = self.clients[service]
        self.wait(lambda: client.service_is_ready(), timeout, f'service {service}')
        future = client.call_async(self.Trigger.Request())
        self.wait(future.done, timeout, f'reply of {service}')
        return future.result()

    def publish(self, x, y, z, vx=0.0, vy=0.0, vz=0.0, yaw=0.0):
        """Publish one ENU setpoint."""
        msg = self.Setpoint()
        msg.header.frame_id = 'map'
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.position.x, msg.position.y, msg.position.z = float(x), float(y), float(z)
        msg.velocity.x, msg.velocity.y, msg.velocity.z = float(vx), float(vy), float(vz)
        msg.yaw = float(yaw)
        self.setpoint_pub.publish(msg)

    def bridge_counters(self):
        """Return the bridge's last diagnostics values as a dict of str."""
        for arr in reversed(self.diagnostics):
            for st in arr.status:
                if st.name.endswith('mavlink_bridge'):  # not its publisher guard's status
                    return {kv.key: kv.value for kv in st.values}
        return {}

    @property
    def step(self):
        """Return the bridge's last reported offboard step name."""
        return self.status[-1].state_name if self.status else None

    def close(self):
        """Destroy the node and shut the context down."""
        self.node.destroy_node()
        self.context.try_shutdown()


def start_pair(procs, sim_args=(), bridge_params=(), bridge_first=True):
    """Start risouav_sim and mavlink_bridge on a fresh loopback port; return (sim, bridge)."""
    port = free_udp_port()
    bridge = procs.start(['mavlink_bridge', '--ros-args', '-p',
                          f'connection:=udpin:127.0.0.1:{port}', '-p',
                          f'expected_setpoint_publisher:={PROBE_NAME}']
                         + [a for kv in bridge_params for a in ('-p', kv)])
    bridge.wait_for('ready', 30)
    sim = procs.start(['risouav_sim', '--connection', f'udpout:127.0.0.1:{port}'] + list(sim_args))
    sim.wait_for('ready', 20)
    return sim, bridge, port


def sim_counters(sim):
    """Return the counters of risouav_sim's 'stopped' line (after it was stopped)."""
    line = sim.wait_for('risouav_sim stopped:', 5)
    return {k: int(v) for k, v in (kv.split('=') for kv in line.split(':', 1)[1].split())}


def sim_port(sim):
    """Return the UDP port risouav_sim receives on (from its ready line)."""
    line = sim.wait_for('local_port=', 5)
    return int(line.split('local_port=')[1].split()[0])
