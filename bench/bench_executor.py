"""
CPU per received message of rclpy's executors (issue 17: the graph's CPU at --speed).

`python bench/run.py executor` (part of `make bench`; about 30 s). A publisher process sends
VehicleState at RATE_HZ (what vehicle_state carries at --speed 4: LOCAL_POSITION_NED's 28.5 Hz
of sim time, four times over); a subscriber process spins one executor for WINDOW_S and
reports its own CPU time (getrusage) over the messages it took. Rows: microseconds of CPU per
message with the SingleThreadedExecutor and with the EventsExecutor that run_node uses for
the nodes that need no message info.
"""

import os
import subprocess
import sys
import time

RATE_HZ = 200.0
WINDOW_S = 10.0

CHILD = r'''
import resource, sys, time
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from risouav_msgs.msg import VehicleState
role, rate, window = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
rclpy.init()
node = rclpy.create_node(f'bench_executor_{role}')
if role == 'pub':
    pub = node.create_publisher(VehicleState, 'bench_vehicle_state', 10)
    msg = VehicleState(mode='OFFBOARD', armed=True)
    end, due = time.monotonic() + window, time.monotonic()
    while time.monotonic() < end:
        pub.publish(msg)
        due += 1.0 / rate
        time.sleep(max(0.0, due - time.monotonic()))
else:
    got = [0]
    node.create_subscription(VehicleState, 'bench_vehicle_state',
                             lambda m: got.__setitem__(0, got[0] + 1), 10)
    ex = EventsExecutor() if role == 'events' else SingleThreadedExecutor()
    ex.add_node(node)
    deadline = time.monotonic() + 30.0
    while got[0] < 10 and time.monotonic() < deadline:  # discovery, then a steady stream
        ex.spin_once(timeout_sec=0.1)
    r0, n0, t0 = resource.getrusage(resource.RUSAGE_SELF), got[0], time.monotonic()
    while time.monotonic() < t0 + window:
        ex.spin_once(timeout_sec=0.1)
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    cpu = r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime
    print(got[0] - n0, cpu, time.monotonic() - t0)
'''


def measure(kind):
    """Return (messages, CPU s, wall s) of a subscriber spinning `kind` for WINDOW_S."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(150 + os.getpid() % 50),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    pub = subprocess.Popen([sys.executable, '-c', CHILD, 'pub', str(RATE_HZ),
                            str(WINDOW_S + 25.0)], env=env)
    try:
        out = subprocess.run([sys.executable, '-c', CHILD, kind, str(RATE_HZ), str(WINDOW_S)],
                             env=env, capture_output=True, text=True, timeout=120)
    finally:
        pub.kill()
        pub.wait()
    if out.returncode != 0:
        raise RuntimeError(f'{kind} subscriber failed: {out.stderr.strip()}')
    n, cpu, wall = out.stdout.split()
    if int(n) < RATE_HZ * WINDOW_S / 2:
        raise RuntimeError(f'{kind} subscriber took only {n} messages in {wall} s')
    return int(n), float(cpu), float(wall)


def run():
    """Return one row per executor: CPU microseconds per received message."""
    rows = []
    for kind, name in (('single', 'SingleThreadedExecutor'), ('events', 'EventsExecutor')):
        n, cpu, wall = measure(kind)
        rows.append({'figure': f'CPU per received message, rclpy {name}', 'unit': 'us',
                     'value': round(cpu / n * 1e6, 1), 'target': '',
                     'settings': {'rate_hz': RATE_HZ, 'window_s': WINDOW_S, 'messages': n,
                                  'cpu_s': round(cpu, 3), 'wall_s': round(wall, 2),
                                  'message': 'risouav_msgs/VehicleState'}})
    return rows


if __name__ == '__main__':
    for row in run():
        print(row)
