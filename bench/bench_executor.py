"""
rclpy's executor cost per message (issue 17), and the two ways around it the nodes use.

`python bench/run.py executor` (part of `make bench`; about 2 min).

/clock: rclpy's TimeSource against the ClockReceiver. A publisher process sends
/clock at RATE Hz (what each node gets at `--speed 4` with the launch's 25 Hz clock); a node
process with use_sim_time and a 0.1 s sim-time timer is spun by `run_node`, once with rclpy's
own /clock subscription on its executor and once with risouav_planner.ros.clock.ClockReceiver
(what run_node does). Each child measures its own CPU (getrusage, all threads) over MEASURE_S
s after WARMUP_S; REPEATS alternating runs of each, the median reported.

Inputs read at the node's own rate: a publisher sends VehicleState at STATE_HZ (vehicle_state
at `--speed 4`) to a node that reads it DRAIN_HZ times a second (the scene publisher's 4 Hz at
`--speed 4`), once with an executor subscription (one wake-up per message) and once as a
PolledSubscription drained by that timer. Both must receive every message.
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
STATE_HZ = 120.0
DRAIN_HZ = 16.0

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

# Both node children: after warmup s, print the CPU fraction over measure s (all threads) and
# how much count() grew meanwhile, then stop the node as SIGINT does.
MEASURE = textwrap.dedent('''
    import os, resource, signal, threading, time

    def measure_then_stop(count, warmup, measure):
        def measure_now():
            time.sleep(warmup)
            r0, k0 = resource.getrusage(resource.RUSAGE_SELF), count()
            time.sleep(measure)
            r1 = resource.getrusage(resource.RUSAGE_SELF)
            cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
            print(f'{cpu / measure} {count() - k0}', flush=True)
            os.kill(os.getpid(), signal.SIGINT)
        threading.Thread(target=measure_now, daemon=True).start()
''')

NODE = MEASURE + textwrap.dedent('''
    import sys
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
        measure_then_stop(lambda: ticks[0], warmup, measure)
        return node

    sys.exit(ros_node.run_node(factory))
''')


STATE_PUBLISHER = textwrap.dedent('''
    import sys, time
    import rclpy
    from risouav_msgs.msg import VehicleState
    rclpy.init()
    node = rclpy.create_node('bench_state_source')
    pub = node.create_publisher(VehicleState, 'vehicle_state', 100)
    rate, k, t0 = float(sys.argv[1]), 0, time.monotonic()
    try:
        while rclpy.ok():
            k += 1
            msg = VehicleState()
            msg.time_boot = float(k)
            pub.publish(msg)
            time.sleep(max(0.0, t0 + k / rate - time.monotonic()))
    except Exception:
        if rclpy.ok():
            raise
''')

READER = MEASURE + textwrap.dedent('''
    import sys
    import rclpy
    from risouav_msgs.msg import VehicleState
    from risouav_planner.ros import PolledSubscription, run_node
    kind, drain_hz = sys.argv[1], float(sys.argv[4])
    warmup, measure = float(sys.argv[2]), float(sys.argv[3])
    got = []

    def factory():
        node = rclpy.create_node('bench_state_reader')
        if kind == 'polled':
            sub = PolledSubscription(node, VehicleState, 'vehicle_state',
                                     lambda m: got.append(m.time_boot))
            node.create_timer(1.0 / drain_hz, sub.drain)
        else:
            node.create_subscription(VehicleState, 'vehicle_state',
                                     lambda m: got.append(m.time_boot), 100)
            node.create_timer(1.0 / drain_hz, lambda: None)
        measure_then_stop(lambda: len(got), warmup, measure)
        return node

    sys.exit(run_node(factory))
''')


def one(kind):
    """Run the node once beside a /clock publisher; return (CPU fraction, timer ticks)."""
    if kind in ('rclpy', 'receiver'):
        publisher, reader = [PUBLISHER, str(RATE)], [NODE, kind, str(WARMUP_S), str(MEASURE_S)]
    else:
        publisher = [STATE_PUBLISHER, str(STATE_HZ)]
        reader = [READER, kind, str(WARMUP_S), str(MEASURE_S), str(DRAIN_HZ)]
    env = dict(os.environ, ROS_DOMAIN_ID=DOMAIN, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    pub = subprocess.Popen([sys.executable, '-c', *publisher], env=env)
    try:
        time.sleep(1.0)
        out = subprocess.run([sys.executable, '-c', *reader],
                             env=env, capture_output=True, text=True, timeout=120)
    finally:
        pub.terminate()
        pub.wait(timeout=10)
    line = [ln for ln in out.stdout.splitlines() if ln and ln[0].isdigit()]
    if out.returncode != 0 or not line:
        raise RuntimeError(f'{kind} node failed ({out.returncode}): {out.stderr[-500:]}')
    cpu, ticks = line[-1].split()
    return float(cpu), int(ticks)


def _medians(kinds):
    got = {k: [] for k in kinds}
    counts = {k: [] for k in kinds}
    for _ in range(REPEATS):
        for kind in kinds:
            cpu, n = one(kind)
            got[kind].append(cpu)
            counts[kind].append(n)
    return {k: statistics.median(v) for k, v in got.items()}, got, counts


def _pair(what, names, a, b, settings):
    """Rows: the CPU of each way (a: rclpy's, b: ours) and the share b saves."""
    return [
        {'figure': f'CPU of {what}, {names[0]}', 'unit': '% core', 'value': round(100 * a, 2),
         'settings': settings},
        {'figure': f'CPU of {what}, {names[1]}', 'unit': '% core', 'value': round(100 * b, 2),
         'settings': settings},
        {'figure': f'CPU saved by the {names[1]}', 'unit': '%',
         'value': round(100 * (1 - b / a), 1), 'target': '> 0', 'settings': settings}]


def run():
    """Return the rows: CPU per node with each /clock path and each input path, the savings."""
    med, got, ticks = _medians(('rclpy', 'receiver'))
    settings = {'clock_hz': RATE, 'measure_s': MEASURE_S, 'repeats': REPEATS,
                'timer_ticks': ticks,
                'runs_percent_core': {k: [round(100 * v, 2) for v in vals]
                                      for k, vals in got.items()}}
    a, b = med['rclpy'], med['receiver']
    print(f'  /clock at {RATE:g} Hz: rclpy {100 * a:.1f} % of a core, ClockReceiver '
          f'{100 * b:.1f} %', flush=True)
    rows = _pair(f'one sim-time node at {RATE:g} Hz /clock',
                 ('rclpy TimeSource', 'ClockReceiver'), a, b, settings)
    med, got, counts = _medians(('subscribed', 'polled'))
    settings = {'state_hz': STATE_HZ, 'drain_hz': DRAIN_HZ, 'measure_s': MEASURE_S,
                'repeats': REPEATS, 'messages_received': counts,
                'runs_percent_core': {k: [round(100 * v, 2) for v in vals]
                                      for k, vals in got.items()}}
    a, b = med['subscribed'], med['polled']
    lost = min(min(c) for c in counts.values()) < 0.9 * STATE_HZ * MEASURE_S
    print(f'  VehicleState at {STATE_HZ:g} Hz read at {DRAIN_HZ:g} Hz: subscription '
          f'{100 * a:.1f} % of a core, PolledSubscription {100 * b:.1f} %; received {counts}',
          flush=True)
    rows += _pair(f'a node taking {STATE_HZ:g} Hz VehicleState',
                  ('executor subscription', 'PolledSubscription'), a, b, settings)
    rows.append({'figure': 'messages lost by either (received < 90 % of those sent)',
                 'unit': '', 'value': int(lost), 'target': '<= 0', 'settings': settings})
    return rows
