"""
Recorder throughput and log size: messages/s recorded without loss, bytes per mission minute.

Starts a real mcap_recorder and a publisher process on their own ROS domain; the publisher
sends raw std_msgs/String CDR of the given size at a paced target rate, each payload carrying
its index, so that loss is measured from the recorded file (indices missing), not guessed
from counts. At the target rate the run is repeated (median, worst loss); the rate is then
raised until a message is lost or the publisher itself cannot offer the rate. The recorder's
own counts (seq_gaps: DDS sequence numbers missing; drained: messages still waiting in its
readers at stop; peak_queued: writer lag) and its CPU time are reported with each run; two
more runs stop the recorder (SIGSTOP) for 0.1 and 0.3 s, the stalls a loaded machine causes,
to show what DDS then loses before the recorder can take it. The mission-mix size is the
file the BagWriter writes for one minute of the mission's topics at their nominal rates.
"""

import os
import random
import re
import signal
import statistics
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, '..', 'src', 'risouav_bridge', 'test'))

INDEX_DIGITS = 10
PUBLISHER = r'''
import sys, time, rclpy
from rclpy.qos import QoSProfile
from rclpy.serialization import serialize_message
from std_msgs.msg import String
size, rate, seconds = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
digits = int(sys.argv[4])
rclpy.init()
node = rclpy.create_node('bench_publisher')
pub = node.create_publisher(String, '/bench', QoSProfile(depth=100000))
buf = bytearray(serialize_message(String(data='0' * digits + 'x' * max(size - 8 - digits, 1))))
fmt = b'%0' + str(digits).encode() + b'd'
while pub.get_subscription_count() == 0:
    time.sleep(0.05)
time.sleep(1.0)
print('publishing', flush=True)
n_total = int(rate * seconds)
t0 = time.perf_counter()
n = 0
while n < n_total:
    due = int((time.perf_counter() - t0) * rate) + 1
    while n < min(due, n_total):
        buf[8:8 + digits] = fmt % n  # the index, after the CDR header and string length
        pub.publish(bytes(buf))
        n += 1
    if n < due:
        continue
    time.sleep(0.0005)
elapsed = time.perf_counter() - t0
pub.wait_for_all_acked(rclpy.duration.Duration(seconds=30))
print(f'published {n} {elapsed:.6f}', flush=True)
'''
SUMMARY = re.compile(r'received (\d+) written (\d+) dropped (\d+) seq_gaps (\d+) drained (\d+) '
                     r'peak_queued (\d+)')


def _cpu_seconds(pid):
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _throughput(size, rate, seconds, executor='single', stall=0.0):
    """
    Run one recording; return a dict of what was offered, recorded and lost.

    stall > 0: the recorder is stopped (SIGSTOP) for that long 1.5 s into the publishing, as a
    scheduler stall on a loaded machine would.
    """
    from mcap_test_util import Proc, start_recorder
    from risouav_bridge.log.mcap_io import read_log
    os.environ['ROS_DOMAIN_ID'] = str(random.randint(1, 100))
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, 'bench')
        rec = start_recorder(out, include='^/bench$', executor=executor)
        pub = None
        try:
            pub = Proc([sys.executable, '-c', PUBLISHER, str(size), str(rate), str(seconds),
                        str(INDEX_DIGITS)])
            cpu0 = _cpu_seconds(rec.proc.pid)
            if stall:
                pub.wait_for('publishing', 60)
                time.sleep(1.5)
                os.kill(rec.proc.pid, signal.SIGSTOP)
                time.sleep(stall)
                os.kill(rec.proc.pid, signal.SIGCONT)
            pub.wait_for('published', 120 + 2 * seconds)
            cpu1 = _cpu_seconds(rec.proc.pid)
            code = rec.stop(signal.SIGINT)
            line = [ln for ln in pub.lines if ln.startswith('published')][0].split()
            published, elapsed = int(line[1]), float(line[2])
        finally:
            rec.stop(signal.SIGKILL)
            if pub is not None:
                pub.stop(signal.SIGKILL)
        log = read_log(out, topics=['/bench'])
        indices = [int(r.data[8:8 + INDEX_DIGITS]) for r in log.records]
    got = set(indices)
    summary = SUMMARY.search(rec.output)
    counts = [int(g) for g in summary.groups()] if summary else [-1] * 6
    return {'offered': rate, 'achieved': round(published / elapsed, 1), 'seconds': seconds,
            'published': published, 'written': len(indices),
            'missing': published - len(got & set(range(published))),
            'duplicates': len(indices) - len(got), 'exit_code': code,
            'received': counts[0], 'dropped': counts[2], 'seq_gaps': counts[3],
            'drained_at_stop': counts[4], 'peak_queued': counts[5],
            # CPU from before the publisher starts to its last publish: includes discovery
            'recorder_cpu_s': round(cpu1 - cpu0, 2), 'executor': executor, 'stall_s': stall}


def _figures(label, size, target_rate, repeats, seconds, sweep, sweep_seconds, stalls=()):
    """Repeat at target_rate, then raise the rate until loss or a publisher shortfall."""
    runs = [_throughput(size, target_rate, seconds) for _ in range(repeats)]
    levels = [(target_rate, runs)]
    limit = ''
    if statistics.median(r['missing'] for r in runs):
        limit = f'lost messages at the target rate {target_rate}/s (median of {repeats})'
    for rate in sweep:
        if limit:
            break
        run = _throughput(size, rate, sweep_seconds)
        levels.append((rate, [run]))
        if run['missing']:
            limit = (f"lost {run['missing']} of {run['published']} at {rate}/s offered "
                     f"({run['achieved']:.0f}/s achieved; seq_gaps {run['seq_gaps']}: the "
                     'rest never arrived before the stop)')
        elif run['achieved'] < 0.95 * rate:
            limit = (f"the publisher offered only {run['achieved']:.0f}/s of {rate}/s "
                     '(2 shared cores); nothing lost')
    if not limit:
        limit = f'nothing lost up to {levels[-1][0]}/s offered (sweep end)'
    best = None
    for rate, level_runs in levels:
        if statistics.median(r['missing'] for r in level_runs):
            break
        best = (rate, statistics.median(r['achieved'] for r in level_runs))
    missing = [r['missing'] for r in runs]
    rows = [{'figure': f'recorder {label} ({size} B) msgs/s recorded, zero loss',
             'value': best[1] if best else 0.0, 'unit': 'msg/s',
             'target': '>= 10000' if label == 'small' else '',
             'settings': {'size_bytes': size, 'method': 'highest offered rate whose median '
                          'run lost nothing; value = median achieved publish rate there',
                          'offered_rate': best[0] if best else None, 'limit': limit,
                          'runs': [r for _, level_runs in levels for r in level_runs]}},
            {'figure': f'recorder {label} ({size} B) messages lost at {target_rate}/s '
                       f'(median of {repeats})', 'value': statistics.median(missing),
             'unit': 'msg', 'target': '<= 0',
             'settings': {'published': [r['published'] for r in runs], 'missing': missing,
                          'worst': max(missing),
                          'seq_gaps': [r['seq_gaps'] for r in runs]}},
            {'figure': f'recorder {label} ({size} B) loss-free runs at {target_rate}/s',
             'value': sum(1 for m in missing if m == 0), 'unit': f'of {repeats}',
             'target': ''},
            {'figure': f'recorder {label} ({size} B) CPU at {target_rate}/s (median)',
             'value': 100 * statistics.median(r['recorder_cpu_s'] / r['seconds'] for r in runs),
             'unit': '% core', 'target': '',
             'settings': {'note': 'recorder process CPU time while publishing (plus ~1 s '
                          'of discovery) / publishing time'}}]
    for stall in stalls:
        run = _throughput(size, target_rate, seconds, stall=stall)
        rows.append({'figure': f'recorder {label} ({size} B) lost after a {stall} s stall '
                               f'at {target_rate}/s', 'value': run['missing'], 'unit': 'msg',
                     'target': '', 'settings': run})
    return rows


def _mission_minute(compression):
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path
    from rclpy.serialization import serialize_message
    from risouav_bridge.log.mcap_io import BagWriter
    from risouav_bridge.log.mcap_schema import default_qos, message_definition
    from risouav_msgs.msg import (AmbulanceState, LinkQuality, MavlinkPacket, Setpoint,
                                  TubePath, VehicleState)
    import mcap_test_publisher
    mix = [('vehicle_state', VehicleState(mode='OFFBOARD'), 50),
           ('vehicle_pose', PoseStamped(), 50), ('setpoint', Setpoint(bs_id='bs0'), 20),
           ('link_quality', LinkQuality(bs_id='bs0'), 10),
           ('ambulance/state', AmbulanceState(route_id='A-B'), 10),
           ('horizon', Path(poses=[PoseStamped()] * 25), 2),
           ('mavlink/raw', MavlinkPacket(data=bytes(40)), 250)]
    del mcap_test_publisher
    with tempfile.TemporaryDirectory() as tmp:
        w = BagWriter(os.path.join(tmp, 'm'), compression=compression, fsync=False)
        keys = {}
        for topic, msg, _ in mix:
            tn = f'{type(msg).__module__.split(".")[0]}/msg/{type(msg).__name__}'
            keys[topic] = w.add_topic('/' + topic, tn, *message_definition(tn),
                                      [default_qos()])
        tn = 'risouav_msgs/msg/TubePath'
        tk = w.add_topic('/tube_path', tn, *message_definition(tn),
                         [default_qos(durability='transient_local', depth=1)], latched_depth=1)
        w.write(tk, 0, 0, serialize_message(TubePath(route_id='A-B')))
        rng = random.Random(1)
        events = []
        for topic, msg, hz in mix:
            for i in range(60 * hz):
                events.append((int(i * 1e9 / hz), topic, msg))
        events.sort(key=lambda e: e[0])
        for t, topic, msg in events:
            if hasattr(msg, 'header'):
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t, 1_000_000_000)
            if topic == 'vehicle_state':
                msg.position.x = rng.uniform(0, 500)
                msg.velocity.x = rng.uniform(0, 12)
            if topic == 'link_quality':
                msg.snr_db = rng.uniform(1, 20)
            w.write(keys[topic], t, t, serialize_message(msg))
            w.maybe_flush(t / 1e9)
        w.close()
        path = os.path.join(tmp, 'm', 'm_0.mcap')
        return os.path.getsize(path), len(events) + 1


def run():
    """Measure and return the benchmark rows."""
    rows = _figures('small', 100, 10000, 3, 6.0, (15000, 20000, 30000, 40000), 4.0,
                    stalls=(0.1, 0.3))
    rows += _figures('large', 100_000, 300, 3, 3.0, (600, 1000, 2000), 3.0)
    for compression in ('none', 'zstd'):
        size, n = _mission_minute(compression)
        rows.append({'figure': f'mission log bytes per minute ({compression})',
                     'value': size, 'unit': 'B/min', 'target': '',
                     'settings': {'messages': n, 'compression': compression,
                                  'mix_hz': 'vehicle_state 50, vehicle_pose 50, setpoint 20, '
                                  'link_quality 10, ambulance/state 10, horizon 2 (25 poses),'
                                  ' mavlink/raw 250 (40 B), tube_path latched'}})
    return rows
