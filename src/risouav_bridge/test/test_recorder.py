"""The recorder end to end: known publishers -> mcap_recorder -> rosbags and recovery."""

import collections
import os
import signal
import subprocess
import sys

from geometry_msgs.msg import PoseStamped
from rclpy.serialization import deserialize_message
from risouav_bridge.log.mcap_io import McapCorrupt, read_log
from risouav_bridge.log.recorder_node import SequenceGaps
from rosbags.rosbag2 import Reader
from rosbags.typesys import get_types_from_msg, get_typestore, Stores

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from mcap_test_publisher import latched_messages, VOLATILE, volatile_message  # noqa: E402
from mcap_test_util import Proc, start_publisher, start_recorder  # noqa: E402

COUNT = 300


def _rosbags_read(path):
    """Every message of a bag deserialised by rosbags with the schemas stored in it."""
    store = get_typestore(Stores.EMPTY)
    counts = collections.Counter()
    decoded = collections.defaultdict(list)
    with Reader(path) as reader:
        for conn in reader.connections:
            store.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
        types = {c.topic: c.msgtype for c in reader.connections}
        for conn, _, raw in reader.messages():
            decoded[conn.topic].append(store.deserialize_cdr(raw, conn.msgtype))
            counts[conn.topic] += 1
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
    return counts, decoded, types, qos


def _record(tmp_path, stop_signal, **params):
    out = tmp_path / 'flight'
    pub = start_publisher(COUNT)
    rec = None
    try:
        pub.wait_for('latched published', 30)
        rec = start_recorder(out, **params)
        pub.wait_for('all published', 60)
        if stop_signal == signal.SIGKILL:
            import time
            time.sleep(2.5 * float(params.get('flush_interval', 1.0)))
        code = rec.stop(stop_signal)
    finally:
        if rec is not None:
            rec.stop(signal.SIGKILL)
        pub.stop(signal.SIGKILL)
    return out, code, rec.output


def test_recorded_topics_open_in_rosbags_with_exact_counts(ros_domain, tmp_path):
    out, code, output = _record(tmp_path, signal.SIGINT)
    assert code == 0, output
    assert 'dropped 0 seq_gaps 0' in output, output
    counts, decoded, types, qos = _rosbags_read(out)
    for topic in VOLATILE:
        assert counts['/' + topic] == COUNT, (topic, counts)
    for topic in latched_messages():
        assert counts['/' + topic] == 1, (topic, counts)
        assert qos['/' + topic][0].durability.name == 'TRANSIENT_LOCAL'
    assert types['/mavlink/raw'] == 'risouav_msgs/msg/MavlinkPacket'
    assert types['/vehicle_pose'] == 'geometry_msgs/msg/PoseStamped'
    assert types['/tube_path'] == 'risouav_msgs/msg/TubePath'
    assert [m.data for m in decoded['/chatter']] == [f'message {i}' for i in range(COUNT)]
    assert decoded['/tube_path'][0].valid_chains == '2196'
    pkt = decoded['/mavlink/raw'][7]
    assert pkt.direction == 1 and pkt.msgid == 84 and bytes(pkt.data) == bytes(
        [0xFD, 7, 1, 2, 3])
    # also a single .mcap file opens on its own in rosbags
    single = sorted(p for p in os.listdir(out) if p.endswith('.mcap'))[0]
    c2, _, _, _ = _rosbags_read(out / single)
    assert c2['/vehicle_state'] == COUNT


def test_sigterm_finalises_and_zstd_split_repeats_latched(ros_domain, tmp_path):
    out, code, output = _record(tmp_path, signal.SIGTERM, compression='zstd',
                                max_bag_size=20000, chunk_size=8192)
    assert code == 0, output
    files = sorted(p for p in os.listdir(out) if p.endswith('.mcap'))
    assert len(files) >= 2, files
    for name in files:
        log = read_log(out / name)
        assert not log.problems, log.problems
        assert log.counts().get('/tube_path') == 1, (name, log.counts())
    counts, _, _, _ = _rosbags_read(out)
    assert counts['/chatter'] == COUNT


def test_sigkill_leaves_a_file_recover_makes_valid(ros_domain, tmp_path):
    out, code, output = _record(tmp_path, signal.SIGKILL, flush_interval=0.5)
    assert code == -signal.SIGKILL
    mcap = out / 'flight_0.mcap'
    log = read_log(mcap)
    assert log.problems and isinstance(log.problems[0], McapCorrupt)
    assert 'without footer' in str(log.problems[0])
    fixed = tmp_path / 'fixed'
    run = subprocess.run(['risouav', 'log', 'recover', str(mcap), '-o', str(fixed)],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    counts, decoded, _, _ = _rosbags_read(fixed)
    # everything published more than two flush intervals before the kill is there
    for topic in VOLATILE:
        assert counts['/' + topic] == COUNT, counts
    assert counts['/tube_path'] == 1
    # the CDR bytes as delivered (DDS may pad them) decode to exactly what was sent
    sent = [volatile_message('vehicle_pose', i) for i in range(COUNT)]
    got = [deserialize_message(r.data, PoseStamped) for r in read_log(fixed).records
           if r.channel.topic == '/vehicle_pose']
    assert got == sent
    assert not read_log(fixed).problems


def test_events_executor_sigint_finalises_and_exits_0(ros_domain, tmp_path):
    out, code, output = _record(tmp_path, signal.SIGINT, executor='events')
    assert code == 0, output
    assert 'dropped 0' in output, output
    counts, decoded, _, _ = _rosbags_read(out)
    for topic in VOLATILE:
        assert counts['/' + topic] == COUNT, (topic, counts)
    assert counts['/tube_path'] == 1
    assert [m.data for m in decoded['/chatter']] == [f'message {i}' for i in range(COUNT)]


BURST = 4000  # per topic; Fast DDS keeps at most 5000 samples per reader by default
BURST_TOPICS = 4
BURST_PUBLISHER = r'''
import sys, time, rclpy
from rclpy.qos import QoSProfile
from rclpy.serialization import serialize_message
from std_msgs.msg import String
count, topics = int(sys.argv[1]), int(sys.argv[2])
rclpy.init()
node = rclpy.create_node('burst_publisher')
pubs = [node.create_publisher(String, f'/burst{k}', QoSProfile(depth=count))
        for k in range(topics)]
while not all(p.get_subscription_count() for p in pubs):
    time.sleep(0.05)
time.sleep(0.5)
burst = [serialize_message(String(data=f'burst {i}')) for i in range(count)]
for data in burst:  # pre-serialised: as fast as rclpy publishes
    for pub in pubs:
        pub.publish(data)
for pub in pubs:
    pub.wait_for_all_acked(rclpy.duration.Duration(seconds=30))
print('acked', flush=True)
while True:
    time.sleep(1.0)
'''


def test_stop_right_after_a_burst_keeps_every_acknowledged_message(ros_domain, tmp_path):
    # take_batch 1: one message per executor wait, so most of a 16,000-message burst is still
    # in the DDS reader histories (acknowledged) when SIGINT comes; the recorder must take it
    # before finalising the bag.
    out = tmp_path / 'burst'
    rec = start_recorder(out, include='^/burst', take_batch=1, subscription_depth=BURST)
    pub = None
    try:
        pub = Proc([sys.executable, '-u', '-c', BURST_PUBLISHER, str(BURST), str(BURST_TOPICS)])
        pub.wait_for('acked', 60)
        code = rec.stop(signal.SIGINT)
    finally:
        rec.stop(signal.SIGKILL)
        if pub is not None:
            pub.stop(signal.SIGKILL)
    assert code == 0, rec.output
    total = BURST * BURST_TOPICS
    assert f'received {total} written {total} dropped 0 seq_gaps 0' in rec.output, rec.output
    counts, decoded, _, _ = _rosbags_read(out)
    for k in range(BURST_TOPICS):
        assert [m.data for m in decoded[f'/burst{k}']] == [f'burst {i}' for i in range(BURST)]


def test_sequence_gaps_count_missing_numbers_of_single_publishers():
    gaps = SequenceGaps()
    for seq in (5, 6, 7, 10, 11, 15):  # first number seen is the reference: no gap before 5
        gaps.see(0, seq)
    assert gaps.missing == 2 + 3 and gaps.per_key[0] == 5
    gaps.see(0, 1)  # publisher restarted: new reference, nothing counted
    gaps.see(0, 2)
    assert gaps.missing == 5
    gaps.set_single(1, False)  # two publishers interleave on topic 1: not counted
    for seq in (1, 1, 2, 9, 3, 10):
        gaps.see(1, seq)
    assert gaps.missing == 5 and gaps.per_key[1] == 0
    gaps.set_single(1, True)
    gaps.see(1, 20)
    gaps.see(1, 23)
    assert gaps.missing == 7 and gaps.per_key[1] == 2
