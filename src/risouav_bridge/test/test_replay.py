"""Replay: a recorded log replayed into a fresh recorder gives the same counts and payloads."""

import collections
import os
import signal
import subprocess
import sys

from rclpy.serialization import serialize_message
from risouav_bridge.log.mcap_io import BagWriter, read_log, Record
from risouav_bridge.log.mcap_schema import default_qos, message_definition
from risouav_bridge.log.replay import parse_remaps, replay_qos, select

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from mcap_test_publisher import latched_messages, VOLATILE, volatile_message  # noqa: E402
from mcap_test_util import Proc, start_recorder  # noqa: E402

COUNT = 150
TOPICS = ['/' + t for t in list(VOLATILE) + list(latched_messages())]


def _source_bag(path):
    """Write a log like the recorder writes: 5 volatile topics at 100 Hz and 2 latched ones."""
    w = BagWriter(path)
    keys = {}
    for topic, (msg_type, msg) in latched_messages().items():
        tn = f'{msg_type.__module__.split(".")[0]}/msg/{msg_type.__name__}'
        keys[topic] = w.add_topic('/' + topic, tn, *message_definition(tn),
                                  [default_qos(durability='transient_local', depth=1)],
                                  latched_depth=1)
        w.write(keys[topic], 1_000_000_000, 1_000_000_000, serialize_message(msg))
    for topic, msg_type in VOLATILE.items():
        tn = f'{msg_type.__module__.split(".")[0]}/msg/{msg_type.__name__}'
        keys[topic] = w.add_topic('/' + topic, tn, *message_definition(tn), [default_qos()])
    for i in range(COUNT):
        for topic in VOLATILE:
            t = 1_100_000_000 + i * 10_000_000
            w.write(keys[topic], t, t, serialize_message(volatile_message(topic, i)), i)
        if i % 30 == 29:
            w.flush()  # several chunks, as a recorder flushing every interval writes
    w.close()


def _payloads(log):
    out = collections.defaultdict(list)
    for rec in log.records:
        out[rec.channel.topic].append(rec.data)
    return out


def test_replay_into_fresh_recorder_same_counts_and_payloads(ros_domain, tmp_path):
    _source_bag(tmp_path / 'src')
    rec = start_recorder(tmp_path / 'again', include='^/(chatter|vehicle|link|mavlink|tube|'
                         'mission)')
    try:
        run = subprocess.run(
            ['risouav', 'replay', str(tmp_path / 'src'), '--rate', '4',
             '--wait-for-subscribers', '15', '--delay', '0.5'],
            capture_output=True, text=True, timeout=60)
        assert run.returncode == 0, run.stdout + run.stderr
        import time
        time.sleep(1.0)
        code = rec.stop(signal.SIGINT)
    finally:
        rec.stop(signal.SIGKILL)
    assert code == 0, rec.output
    src, again = read_log(tmp_path / 'src'), read_log(tmp_path / 'again')
    assert not again.problems
    assert again.counts() == src.counts(), rec.output
    a, b = _payloads(src), _payloads(again)
    for topic in TOPICS:
        # DDS may append CDR alignment padding; the recorded bytes start with the original
        assert len(a[topic]) == len(b[topic])
        for x, y in zip(a[topic], b[topic]):
            assert y[:len(x)] == x and set(y[len(x):]) <= {0}
    qos = {t: again.channels[t].offered_qos[0]['durability'] for t in TOPICS}
    assert qos['/tube_path'] == 'transient_local' and qos['/chatter'] == 'volatile'


def test_replay_of_truncated_file_replays_prefix_and_names_offset(ros_domain, tmp_path):
    _source_bag(tmp_path / 'src')
    data = open(tmp_path / 'src' / 'src_0.mcap', 'rb').read()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[:len(data) // 2])
    proc = Proc(['risouav', 'replay', str(cut), '--rate', '20', '--clock', '50'])
    try:
        code = proc.proc.wait(timeout=60)
        proc.stop()
    finally:
        proc.stop(signal.SIGKILL)
    out = proc.output
    assert code == 2, out
    assert 'at byte offset' in out and 'truncated' in out, out
    assert 'replaying what precedes it' in out
    n = len(read_log(cut).records)
    assert n > 0 and f'published {n} messages' in out, out


def test_selection_remap_and_qos_rules(tmp_path):
    _source_bag(tmp_path / 'src')
    log = read_log(tmp_path / 'src')
    part, t0 = select(log.records, 0.5, 0.5)
    assert t0 == 1_500_000_000
    assert all(1_500_000_000 <= r.log_time < 2_000_000_000 for r in part)
    assert len(part) == 5 * 50
    # at publish time: the order and spacing the publishers had, without the recorder's delay
    late = Record(log.records[0].channel, 3_000_000_000, 1_000_000_000, 0, b'')
    early = Record(log.records[0].channel, 2_000_000_000, 2_000_000_000, 1, b'')
    assert select([late, early], 0.0, 0.0)[0] == [early, late]
    assert select([late, early], 0.0, 0.0, 'publish') == ([late, early], 1_000_000_000)
    remaps = parse_remaps(['chatter:=/other', '/a/b:=c'])
    assert remaps == {'/chatter': '/other', '/a/b': '/c'}
    latched = replay_qos([default_qos(durability='transient_local', depth=1)])
    assert latched['depth'] == 1 and latched['durability'] == 'transient_local'
    mixed = replay_qos([default_qos(), default_qos(reliability='best_effort')])
    assert mixed['reliability'] == 'reliable' and mixed['depth'] == 1000


def test_publish_times_of_a_sim_time_mission_go_onto_its_recorded_clock():
    """A --speed 4 recording: wall publish times map to the /clock value of that instant."""
    from rosgraph_msgs.msg import Clock
    from risouav_bridge.log.mcap_io import ChannelInfo
    from risouav_bridge.log.replay import on_recorded_clock

    def channel(topic):
        return ChannelInfo(1, topic, '', 'cdr', 'ros2msg', '', {})
    wall0, sim0, speed = 1_700_000_000_000_000_000, 1_600_000_000_000_000_000, 4
    clock = []
    for k in range(200):   # /clock every 2.5 ms of wall time: 10 ms of sim time
        wall = wall0 + k * 2_500_000
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(sim0 + (wall - wall0) * speed, 10 ** 9)
        clock.append(Record(channel('/clock'), wall, wall, k, serialize_message(msg)))
    walls = [wall0 + 1_234_567, wall0 + 250_000_000, wall0 + 497_000_001]
    records = [Record(channel('/vehicle_state'), w + 10 ** 6, w, i, b'')
               for i, w in enumerate(walls)]
    mapped = on_recorded_clock(records, clock)
    # the closed form of a clock that runs 4x from (wall0, sim0)
    assert [r.publish_time for r in mapped] == [sim0 + (w - wall0) * speed for w in walls]
    assert [r.log_time for r in mapped] == [r.log_time for r in records]   # untouched
    assert on_recorded_clock(records, []) is records    # a real-time recording: as it was
