"""
Recorder throughput and log size: messages/s recorded without loss, bytes per mission minute.

Starts a real mcap_recorder and a publisher process on their own ROS domain; the publisher
sends raw std_msgs/String CDR of the given size at a paced target rate; the recorded file is
then counted against what was published (lost = published - written). The mission-mix size is
the file the BagWriter writes for one minute of the mission's topics at their nominal rates.
"""

import os
import random
import signal
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, '..', 'src', 'risouav_bridge', 'test'))

PUBLISHER = r'''
import sys, time, rclpy
from rclpy.qos import QoSProfile
from rclpy.serialization import serialize_message
from std_msgs.msg import String
size, rate, seconds = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
rclpy.init()
node = rclpy.create_node('bench_publisher')
pub = node.create_publisher(String, '/bench', QoSProfile(depth=100000))
data = serialize_message(String(data='x' * max(size - 8, 1)))
while pub.get_subscription_count() == 0:
    time.sleep(0.05)
time.sleep(1.0)
n_total = int(rate * seconds)
t0 = time.perf_counter()
n = 0
while n < n_total:
    due = int((time.perf_counter() - t0) * rate) + 1
    while n < min(due, n_total):
        pub.publish(data)
        n += 1
    if n < due:
        continue
    time.sleep(0.0005)
elapsed = time.perf_counter() - t0
pub.wait_for_all_acked(rclpy.duration.Duration(seconds=30))
print(f'published {n} {elapsed:.6f}', flush=True)
'''


def _throughput(size, rate, seconds, executor='single'):
    from mcap_test_util import Proc, start_recorder
    from risouav_bridge.mcap_io import read_log
    env_domain = str(random.randint(1, 100))
    os.environ['ROS_DOMAIN_ID'] = env_domain
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, 'bench')
        rec = start_recorder(out, include='^/bench$', executor=executor)
        pub = None
        try:
            pub = Proc([sys.executable, '-c', PUBLISHER, str(size), str(rate), str(seconds)])
            pub.wait_for('published', 120)
            time.sleep(1.0)
            rec.stop(signal.SIGINT)
            line = [ln for ln in pub.lines if ln.startswith('published')][0].split()
            published, elapsed = int(line[1]), float(line[2])
        finally:
            rec.stop(signal.SIGKILL)
            if pub is not None:
                pub.stop(signal.SIGKILL)
        written = read_log(out).counts().get('/bench', 0)
    return published, written, elapsed, rec.output


def _mission_minute(compression):
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path
    from rclpy.serialization import serialize_message
    from risouav_bridge.mcap_io import BagWriter
    from risouav_bridge.mcap_schema import default_qos, message_definition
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
    rows = []
    for size, rate, seconds, label in ((100, 10000, 4.0, 'small'),
                                       (100_000, 300, 3.0, 'large')):
        published, written, elapsed, out = _throughput(size, rate, seconds)
        achieved = published / elapsed
        lost = published - written
        rows.append({'figure': f'recorder {label} ({size} B) msgs/s recorded, zero loss',
                     'value': achieved if lost == 0 else written / elapsed,
                     'unit': 'msg/s', 'target': '>= 10000' if label == 'small' else '',
                     'settings': {'size_bytes': size, 'target_rate': rate,
                                  'seconds': seconds, 'published': published,
                                  'written': written, 'executor': 'single',
                                  'recorder_summary': out.strip().splitlines()[-1]}})
        rows.append({'figure': f'recorder {label} ({size} B) messages lost', 'value': lost,
                     'unit': 'msg', 'target': '<= 0', 'settings': {'published': published}})
    for compression in ('none', 'zstd'):
        size, n = _mission_minute(compression)
        rows.append({'figure': f'mission log bytes per minute ({compression})',
                     'value': size, 'unit': 'B/min', 'target': '',
                     'settings': {'messages': n, 'compression': compression,
                                  'mix_hz': 'vehicle_state 50, vehicle_pose 50, setpoint 20, '
                                  'link_quality 10, ambulance/state 10, horizon 2 (25 poses),'
                                  ' mavlink/raw 250 (40 B), tube_path latched'}})
    return rows
