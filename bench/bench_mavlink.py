"""
Setpoint stream of mavlink_bridge on the wire: achieved rate, inter-send jitter, latency.

Real processes: risouav_sim <-> a UDP relay in this process <-> mavlink_bridge. The relay
timestamps every datagram from the bridge as it arrives (time.monotonic, the same clock in
every process) and decodes the SET_POSITION_TARGET_LOCAL_NED packets. With no planner
setpoints the bridge streams its hold target at `setpoint_rate` (20 and 50 Hz): rate and
|interval - 1/rate| percentiles. Then setpoints with unique positions are published on ROS
at 20 Hz: latency = wire arrival - publish time, matched by position.
"""

import os
import socket
import subprocess
import threading
import time

import numpy as np

os.environ.setdefault('MAVLINK20', '1')
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402
from risouav_bridge.run.launcher import free_udp_port  # noqa: E402

MEASURE_S = 5.0
LATENCY_SAMPLES = 150


class Relay:
    """UDP relay between the sim and the bridge that timestamps the bridge's setpoints."""

    def __init__(self, bridge_port):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(('127.0.0.1', 0))
        self.sock.settimeout(0.1)
        self.port = self.sock.getsockname()[1]
        self.bridge = ('127.0.0.1', bridge_port)
        self.sim = None
        self.setpoints = []  # (t_arrival, ned_x, ned_y)
        self.mav = mavlink2.MAVLink(None)
        self.mav.robust_parsing = True
        self.running = True
        self.thread = threading.Thread(target=self._loop, daemon=True)
        self.thread.start()

    def _loop(self):
        while self.running:
            try:
                data, addr = self.sock.recvfrom(65535)
            except socket.timeout:
                continue
            except OSError:
                return
            now = time.monotonic()
            if addr[1] == self.bridge[1]:
                if self.sim is not None:
                    self.sock.sendto(data, self.sim)
                for m in self.mav.parse_buffer(data) or []:
                    if m.get_type() == 'SET_POSITION_TARGET_LOCAL_NED':
                        self.setpoints.append((now, m.x, m.y))
            else:
                self.sim = addr
                self.sock.sendto(data, self.bridge)

    def close(self):
        self.running = False
        self.thread.join(timeout=1)
        self.sock.close()


def _wait_line(proc, text, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        line = proc.stdout.readline()
        if text in line:
            return
    raise RuntimeError(f'{proc.args[0]} never printed {text!r}')


def _drain(proc):
    threading.Thread(target=lambda: [None for _ in proc.stdout], daemon=True).start()


def measure(rate, with_latency):
    """Fly the sequence at one setpoint rate; return the figures."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from risouav_msgs.msg import MissionStatus, Setpoint
    domain = 150 + (os.getpid() + int(rate)) % 50
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    bridge_port = free_udp_port()
    relay = Relay(bridge_port)
    procs = []
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('bench_mavlink', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    status = []
    node.create_subscription(MissionStatus, 'mission_status', status.append, 10)
    pub = node.create_publisher(Setpoint, 'setpoint', 10)
    try:
        bridge = subprocess.Popen(
            ['mavlink_bridge', '--ros-args', '-p', f'connection:=udpin:127.0.0.1:{bridge_port}',
             '-p', f'setpoint_rate:={float(rate)}', '-p', 'auto_start:=true',
             '-p', 'takeoff_altitude:=3.0', '-p', 'publish_raw:=false',
             '-p', 'setpoint_timeout:=0.5',
             '-p', 'expected_setpoint_publisher:=bench_mavlink'],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
        procs.append(bridge)
        _wait_line(bridge, 'ready', 30)
        _drain(bridge)
        sim = subprocess.Popen(['risouav_sim', '--connection', f'udpout:127.0.0.1:{relay.port}'],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                               env=env)
        procs.append(sim)
        _wait_line(sim, 'ready', 20)
        _drain(sim)
        end = time.monotonic() + 40
        while time.monotonic() < end and not (status and status[-1].state_name == 'FOLLOWING'):
            ex.spin_once(timeout_sec=0.05)
        if not status or status[-1].state_name != 'FOLLOWING':
            raise RuntimeError('bridge never reached FOLLOWING')
        ex.spin_once(timeout_sec=1.0)
        t0 = time.monotonic()
        time.sleep(MEASURE_S)
        arrivals = np.array([s[0] for s in list(relay.setpoints) if t0 <= s[0] <= t0 + MEASURE_S])
        gaps = np.diff(arrivals)
        rows = [
            dict(figure=f'setpoint stream rate at {rate} Hz', unit='Hz',
                 target=f'>= {0.98 * rate}',
                 value=float((len(arrivals) - 1) / (arrivals[-1] - arrivals[0]))),
            dict(figure=f'setpoint jitter p50 at {rate} Hz', unit='ms', target='',
                 value=float(np.percentile(np.abs(gaps - 1.0 / rate), 50) * 1e3)),
            dict(figure=f'setpoint jitter p99 at {rate} Hz', unit='ms', target='',
                 value=float(np.percentile(np.abs(gaps - 1.0 / rate), 99) * 1e3)),
        ]
        if with_latency:
            published = {}
            for i in range(LATENCY_SAMPLES):
                msg = Setpoint()
                msg.header.frame_id = 'map'
                msg.position.x = 0.001 * (i + 1)
                msg.position.z = 3.0
                published[i] = time.monotonic()
                pub.publish(msg)
                ex.spin_once(timeout_sec=0.0)
                time.sleep(0.05)
            time.sleep(0.2)
            lat = []
            sps = list(relay.setpoints)
            for i, t_pub in published.items():
                east = np.float32(0.001 * (i + 1))
                hits = [t for t, _, y in sps if t >= t_pub and y == east]
                if hits:
                    lat.append(hits[0] - t_pub)
            lat = np.array(lat)
            rows += [
                dict(figure='ROS setpoint to wire latency p50', unit='ms', target='',
                     value=float(np.percentile(lat, 50) * 1e3)),
                dict(figure='ROS setpoint to wire latency p99', unit='ms', target='< 5',
                     value=float(np.percentile(lat, 99) * 1e3)),
                dict(figure='setpoints matched on the wire', unit='%', target='>= 99',
                     value=100.0 * len(lat) / LATENCY_SAMPLES),
            ]
        for r in rows:
            r['settings'] = {'setpoint_rate': rate, 'measure_s': MEASURE_S,
                             'transport': 'UDP loopback via relay', 'rmw': 'rmw_fastrtps_cpp'}
        return rows
    finally:
        for p in reversed(procs):
            p.send_signal(2)
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        node.destroy_node()
        ctx.try_shutdown()
        relay.close()


def run():
    """Benchmark rows for bench/run.py."""
    return measure(20, True) + measure(50, False)


if __name__ == '__main__':
    for row in run():
        print(row)
