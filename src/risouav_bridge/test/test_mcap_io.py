"""MCAP core without ROS graph: schema text, QoS metadata, writer, linear scan, recovery."""

import os

from geometry_msgs.msg import Point, Twist, Vector3
from mcap.reader import make_reader
import pytest
from rclpy.serialization import serialize_message
from risouav_bridge.log.mcap_io import BagWriter, iter_file, McapCorrupt, read_log, recover
from risouav_bridge.log.mcap_schema import (default_qos, message_definition,
                                            qos_profiles_from_yaml, qos_profiles_to_yaml,
                                            SchemaNotFound)
from risouav_msgs.msg import TubePath, TubeSphere
from rosbags.rosbag2 import Reader
from rosbags.typesys import get_types_from_msg, get_typestore, Stores
from std_msgs.msg import String


def _tube_path():
    """Build a TubePath with its nested types filled in: the stored schema must hold them."""
    msg = TubePath(route_id='dense_urban/A-B', energy=123.25, seed=42, segment_times=[8.0, 5.2],
                   valid_chains='340282366920938463463374607431768211457')
    msg.header.stamp.sec = 17
    msg.spheres.append(TubeSphere(k=1, center=Point(x=1.5, y=-2.0, z=41.0), radius=15.0,
                                  yaw=0.1, bs_id='bs1', snr_db=4.5))
    msg.inputs.append(Twist(linear=Vector3(x=0.5, y=-0.25, z=0.125), angular=Vector3(z=0.01)))
    return msg


def test_schema_text_is_rosbag2s_concatenation():
    encoding, text = message_definition('risouav_msgs/msg/TubePath')
    assert encoding == 'ros2msg'
    lines = text.split('\n')
    msg_lines = [ln for ln in lines if ln.startswith('MSG: ')]
    assert msg_lines == ['MSG: geometry_msgs/Twist', 'MSG: geometry_msgs/Vector3',
                         'MSG: risouav_msgs/TubeSphere', 'MSG: geometry_msgs/Point',
                         'MSG: std_msgs/Header', 'MSG: builtin_interfaces/Time']
    for i, ln in enumerate(lines):
        if ln.startswith('MSG: '):
            assert lines[i - 1] == '=' * 80
    assert text.startswith(open(_share('risouav_msgs', 'TubePath')).read())
    # an independent parser accepts it and builds the same type
    types = get_types_from_msg(text, 'risouav_msgs/msg/TubePath')
    assert 'risouav_msgs/msg/TubeSphere' in types
    with pytest.raises(SchemaNotFound):
        message_definition('no_such_pkg/msg/Nothing')


def _share(pkg, name):
    for prefix in os.environ['AMENT_PREFIX_PATH'].split(os.pathsep):
        path = os.path.join(prefix, 'share', pkg, 'msg', name + '.msg')
        if os.path.isfile(path):
            return path
    raise FileNotFoundError(name)


def test_qos_yaml_is_jazzys_strings_and_round_trips():
    qos = default_qos(durability='transient_local', depth=1)
    text = qos_profiles_to_yaml([qos, default_qos(reliability='best_effort')])
    assert text.startswith('- history: keep_last\n  depth: 1\n  reliability: reliable\n'
                           '  durability: transient_local\n  deadline:\n    sec: 9223372036\n'
                           '    nsec: 854775807\n')
    assert qos_profiles_from_yaml(text)[0] == qos
    assert qos_profiles_from_yaml(text)[1]['reliability'] == 'best_effort'
    # the integers older distributions wrote are understood too
    assert qos_profiles_from_yaml('- history: 1\n  durability: 1\n')[0]['durability'] == \
        'transient_local'


def _write_bag(path, n=500, **kw):
    w = BagWriter(path, **kw)
    enc, text = message_definition('std_msgs/msg/String')
    k = w.add_topic('/chatter', 'std_msgs/msg/String', enc, text, [default_qos()])
    enc2, text2 = message_definition('risouav_msgs/msg/TubePath')
    k2 = w.add_topic('/tube_path', 'risouav_msgs/msg/TubePath', enc2, text2,
                     [default_qos(durability='transient_local', depth=1)], latched_depth=1)
    w.write(k2, 1000, 900, serialize_message(_tube_path()))
    for i in range(n):
        w.write(k, 2000 + i * 1000, 1900 + i * 1000, serialize_message(String(data=f'm{i}')),
                i)
        if i % 100 == 99:
            w.flush()
    return w


def test_writer_output_reads_in_rosbags_and_mcap(tmp_path):
    w = _write_bag(tmp_path / 'bag', compression='zstd')
    w.close()
    store = get_typestore(Stores.EMPTY)
    with Reader(tmp_path / 'bag') as reader:
        for c in reader.connections:
            store.register(get_types_from_msg(c.msgdef.data, c.msgtype))
        msgs = [(c.topic, store.deserialize_cdr(raw, c.msgtype))
                for c, _, raw in reader.messages()]
    assert sum(1 for t, _ in msgs if t == '/chatter') == 500
    tube = [m for t, m in msgs if t == '/tube_path'][0]
    assert tube.valid_chains == _tube_path().valid_chains
    with open(tmp_path / 'bag' / 'bag_0.mcap', 'rb') as f:
        reader = make_reader(f)
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        assert summary.statistics.message_count == 501
        chans = {c.topic: c for c in summary.channels.values()}
        assert chans['/tube_path'].message_encoding == 'cdr'
        assert 'transient_local' in chans['/tube_path'].metadata['offered_qos_profiles']
        assert summary.schemas[chans['/chatter'].schema_id].encoding == 'ros2msg'
        assert summary.schemas[chans['/chatter'].schema_id].name == 'std_msgs/msg/String'
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert 'serialized_metadata' in meta['rosbag2']


def test_split_by_duration_repeats_latched(tmp_path):
    w = _write_bag(tmp_path / 'bag', max_bag_duration=100e-6)
    w.close()
    files = sorted(os.listdir(tmp_path / 'bag'))
    assert len([f for f in files if f.endswith('.mcap')]) >= 4
    total = 0
    for f in files:
        if f.endswith('.mcap'):
            log = read_log(tmp_path / 'bag' / f)
            assert log.counts()['/tube_path'] == 1 and not log.problems
            total += log.counts().get('/chatter', 0)
    assert total == 500


def test_truncated_file_names_offset_and_recovers_flushed_chunks(tmp_path):
    w = _write_bag(tmp_path / 'bag')  # not closed: like a killed writer after 5 flushes
    w._stream.flush()
    path = tmp_path / 'bag' / 'bag_0.mcap'
    size = os.path.getsize(path)
    log = read_log(path)
    assert log.counts() == {'/chatter': 500, '/tube_path': 1}
    assert 'without footer' in str(log.problems[0]) and log.problems[0].offset == size
    # cut into the middle of the last chunk: the earlier chunks still read
    data = open(path, 'rb').read()
    cut = tmp_path / 'cut.mcap'
    end = data.find(b'm450')
    cut.write_bytes(data[:end])
    log = read_log(cut)
    assert log.counts()['/chatter'] == 400
    problem = log.problems[0]
    assert 'truncated' in problem.what and 0 < problem.offset < end
    assert f'at byte offset {problem.offset}' in str(problem)
    _, n = recover(cut, tmp_path / 'fixed')
    assert n == 401
    fixed = read_log(tmp_path / 'fixed')
    assert not fixed.problems and fixed.counts()['/chatter'] == 400
    assert [r.sequence for r in fixed.records if r.channel.topic == '/chatter'] == \
        list(range(400))


def test_damaged_chunk_is_reported_not_decoded(tmp_path):
    w = _write_bag(tmp_path / 'bag')
    w.close()
    path = tmp_path / 'bag' / 'bag_0.mcap'
    data = bytearray(open(path, 'rb').read())
    pos = data.find(b'm250')
    data[pos + 1] ^= 0xFF
    bad = tmp_path / 'bad.mcap'
    bad.write_bytes(bytes(data))
    log = read_log(bad)
    assert log.counts()['/chatter'] == 200
    assert 'CRC mismatch' in log.problems[0].what
    with pytest.raises(McapCorrupt, match='not an MCAP file'):
        list(iter_file(_junk(tmp_path)))


def _junk(tmp_path):
    p = tmp_path / 'junk.mcap'
    p.write_bytes(b'hello world')
    return p
