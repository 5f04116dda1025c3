"""
CPU of /clock per sim-time node (issue 17): rclpy's TimeSource against the ClockReceiver.

`python bench/run.py clock` (part of `make bench`; about 1 min). A publisher process sends
/clock at RATE Hz (what each node gets at `--speed 4` with the launch's 25 Hz clock); a node
process with use_sim_time and a 0.1 s sim-time timer is spun by `run_node`, once with rclpy's
own /clock subscription on its executor and once with risouav_planner.ros.clock.ClockReceiver
(what run_node does). Each child measures its own CPU (getrusage, all threads) over MEASURE_S
s after WARMUP_S; REPEATS alternating runs of each, the median reported.
"""

import os
import statistics
import subprocess
import sys
import textwrap
import time

RATE = 100.0
WARMUP_S = 3.0
MEASURE_S = 8.0
REPEATS = 3
DOMAIN = '97'

PUBLISHER = textwrap.dedent('''
    import sys, time
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    rclpy.init()
    node = rclpy.create_node('bench_clock_source')
    pub = node.create_publisher(Clock, '/clock',
                                QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
    rate, k, t0 = float(sys.argv[1]), 0, time.monotonic()
    try:
        while rclpy.ok():
            k += 1
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = divmod(k * 10_000_000, 1_000_000_000)
            pub.publish(msg)
            time.sleep(max(0.0, t0 + k / rate - time.monotonic()))
    except Exception:  # SIGTERM shut the context down mid-publish: the end, not a failure
        if rclpy.ok():
            raise
''')

NODE = textwrap.dedent('''
    import os, resource, signal, sys, threading, time
    import rclpy
    from rclpy.parameter import Parameter
    import risouav_planner.ros.node as ros_node

    class RclpyTimeSource:  # leaves rclpy's own /clock subscription where it is
        def __init__(self, node):
            pass

        def close(self):
            pass

    if sys.argv[1] == 'rclpy':
        ros_node.ClockReceiver = RclpyTimeSource
    warmup, measure = float(sys.argv[2]), float(sys.argv[3])
    ticks = [0]

    def factory():
        node = rclpy.create_node('bench_clock_node', parameter_overrides=[
            Parameter('use_sim_time', value=True)])
        node.create_timer(0.1, lambda: ticks.__setitem__(0, ticks[0] + 1))

        def measure_then_stop():
            time.sleep(warmup)
            r0, k0 = resource.getrusage(resource.RUSAGE_SELF), ticks[0]
            time.sleep(measure)
            r1 = resource.getrusage(resource.RUSAGE_SELF)
            cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
            print(f'{cpu / measure} {ticks[0] - k0}', flush=True)
            os.kill(os.getpid(), signal.SIGINT)
        threading.Thread(target=measure_then_stop, daemon=True).start()
        return node

    sys.exit(ros_node.run_node(factory))
''')


def one(kind):
    """Run the node once beside a /clock publisher; return (CPU fraction, timer ticks)."""
    env = dict(os.environ, ROS_DOMAIN_ID=DOMAIN, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    pub = subprocess.Popen([sys.executable, '-c', PUBLISHER, str(RATE)], env=env)
    try:
        time.sleep(1.0)
        out = subprocess.run([sys.executable, '-c', NODE, kind, str(WARMUP_S), str(MEASURE_S)],
                             env=env, capture_output=True, text=True, timeout=120)
    finally:
        pub.terminate()
        pub.wait(timeout=10)
    line = [ln for ln in out.stdout.splitlines() if ln and ln[0].isdigit()]
    if out.returncode != 0 or not line:
        raise RuntimeError(f'{kind} node failed ({out.returncode}): {out.stderr[-500:]}')
    cpu, ticks = line[-1].split()
    return float(cpu), int(ticks)


def run():
    """Return the rows: CPU per node with each /clock path, and the saving."""
    got = {'rclpy': [], 'receiver': []}
    ticks = {'rclpy': [], 'receiver': []}
    for _ in range(REPEATS):
        for kind in got:
            cpu, n = one(kind)
            got[kind].append(cpu)
            ticks[kind].append(n)
    settings = {'clock_hz': RATE, 'measure_s': MEASURE_S, 'repeats': REPEATS,
                'timer_ticks': ticks, 'runs_percent_core': {
                    k: [round(100 * v, 2) for v in vals] for k, vals in got.items()}}
    a = statistics.median(got['rclpy'])
    b = statistics.median(got['receiver'])
    print(f'  /clock at {RATE:g} Hz: rclpy {100 * a:.1f} % of a core, ClockReceiver '
          f'{100 * b:.1f} %', flush=True)
    return [
        {'figure': f'CPU of one sim-time node at {RATE:g} Hz /clock, rclpy TimeSource',
         'unit': '% core', 'value': round(100 * a, 2), 'settings': settings},
        {'figure': f'CPU of one sim-time node at {RATE:g} Hz /clock, ClockReceiver',
         'unit': '% core', 'value': round(100 * b, 2), 'settings': settings},
        {'figure': 'CPU saved per sim-time node by the ClockReceiver', 'unit': '%',
         'value': round(100 * (1 - b / a), 1), 'target': '> 0', 'settings': settings}]
