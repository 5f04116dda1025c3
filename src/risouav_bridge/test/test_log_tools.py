"""`risouav log info|export|plot|recover` on a mission-like log."""

import csv
import io
import json
import math
import os
import subprocess

from geometry_msgs.msg import Point, PoseStamped
from rclpy.serialization import serialize_message
from risouav_bridge.log.mcap_io import BagWriter, read_log
from risouav_bridge.log.mcap_schema import default_qos, message_definition
from risouav_bridge.log.tools import export, log_summary, slot_minima
from risouav_msgs.msg import AmbulanceState, LinkQuality, Setpoint, TubePath, TubeSphere
from risouav_msgs.msg import VehicleState


def _mission_bag(path, seconds=20, killed=False):
    w = BagWriter(path, compression='zstd')
    keys = {}
    for topic, tn in (('vehicle_state', 'risouav_msgs/msg/VehicleState'),
                      ('vehicle_pose', 'geometry_msgs/msg/PoseStamped'),
                      ('setpoint', 'risouav_msgs/msg/Setpoint'),
                      ('link_quality', 'risouav_msgs/msg/LinkQuality'),
                      ('ambulance/state', 'risouav_msgs/msg/AmbulanceState'),
                      ('tube_path', 'risouav_msgs/msg/TubePath')):
        latched = topic == 'tube_path'
        qos = default_qos(durability='transient_local', depth=1) if latched else default_qos()
        keys[topic] = w.add_topic('/' + topic, tn, *message_definition(tn), [qos],
                                  latched_depth=1 if latched else 0)
    t0 = 1_700_000_000_000_000_000
    tube = TubePath(route_id='r', spheres=[TubeSphere(k=k, center=Point(x=10.0 * k, z=40.0))
                                           for k in range(4)])
    w.write(keys['tube_path'], t0, t0, serialize_message(tube))
    for i in range(seconds * 10):
        t = t0 + i * 100_000_000
        vs = VehicleState(link_alive=True, armed=True, mode='OFFBOARD')
        vs.velocity.x, vs.velocity.y = 3.0, 4.0
        vs.position.x = 0.5 * i
        w.write(keys['vehicle_state'], t, t, serialize_message(vs))
        pose = PoseStamped()
        pose.pose.position.x, pose.pose.position.z = 0.5 * i, 40.0
        w.write(keys['vehicle_pose'], t, t, serialize_message(pose))
        w.write(keys['link_quality'], t, t, serialize_message(
            LinkQuality(snr_db=5.0 - 0.01 * i, snr_min_db=1.0, rate=2.0)))
        w.write(keys['ambulance/state'], t, t, serialize_message(
            AmbulanceState(position=Point(x=0.5 * i, y=-5.0), speed=5.0)))
        if i % 4 == 0:
            w.write(keys['setpoint'], t, t, serialize_message(Setpoint(
                position=Point(x=0.5 * i, z=41.0), segment=1 + i // 100, slot=1 + i % 25)))
    if killed:
        w.flush()
        w._stream.close()
    else:
        w.close()


def _risouav(*args):
    return subprocess.run(['risouav', *map(str, args)], capture_output=True, text=True,
                          timeout=120)


def test_info_text_and_json(tmp_path):
    _mission_bag(tmp_path / 'm')
    run = _risouav('log', 'info', tmp_path / 'm', '--json')
    assert run.returncode == 0, run.stderr
    info = json.loads(run.stdout)
    by = {t['topic']: t for t in info['topics']}
    assert by['/vehicle_state']['count'] == 200 and by['/setpoint']['count'] == 50
    assert by['/vehicle_state']['type'] == 'risouav_msgs/msg/VehicleState'
    assert math.isclose(info['duration_s'], 19.9)
    assert math.isclose(by['/link_quality']['rate_hz'], 200 / 19.9)
    assert by['/tube_path']['durability'] == 'transient_local'
    assert info['size_bytes'] == os.path.getsize(tmp_path / 'm' / 'm_0.mcap')
    assert info['problems'] == []
    text = _risouav('log', 'info', tmp_path / 'm' / 'm_0.mcap').stdout
    assert '/ambulance/state' in text and 'risouav_msgs/msg/AmbulanceState' in text


def test_export_csv_and_jsonl_decode_fields(tmp_path):
    _mission_bag(tmp_path / 'm')
    out = tmp_path / 'vs.csv'
    run = _risouav('log', 'export', tmp_path / 'm', 'vehicle_state', '-o', out)
    assert run.returncode == 0, run.stderr
    rows = list(csv.DictReader(open(out)))
    assert len(rows) == 200
    assert float(rows[10]['position.x']) == 5.0 and rows[10]['mode'] == 'OFFBOARD'
    buf = io.StringIO()
    n = export(read_log(tmp_path / 'm'), '/tube_path', 'jsonl', buf)
    line = json.loads(buf.getvalue().splitlines()[0])
    assert n == 1 and line['message']['spheres'][2]['center']['x'] == 20.0
    bad = _risouav('log', 'export', tmp_path / 'm', 'nope')
    assert bad.returncode == 2 and 'no topic /nope' in bad.stderr


def test_plot_writes_the_figures(tmp_path):
    _mission_bag(tmp_path / 'm')
    run = _risouav('log', 'plot', tmp_path / 'm', '-o', tmp_path / 'plots')
    assert run.returncode == 0, run.stderr
    for name in ('speed_snr.png', 'fig6d_path.png', 'fig7b_snr_slots.png'):
        path = tmp_path / 'plots' / name
        assert path.is_file() and path.read_bytes()[:4] == b'\x89PNG'


def test_recover_cli_on_killed_file(tmp_path):
    _mission_bag(tmp_path / 'm', killed=True)
    info = log_summary(read_log(tmp_path / 'm' / 'm_0.mcap'))
    assert info['problems'] and 'without footer' in info['problems'][0]['what']
    run = _risouav('log', 'recover', tmp_path / 'm' / 'm_0.mcap')
    assert run.returncode == 0, run.stderr
    fixed = read_log(tmp_path / 'm' / 'm_0_recovered')
    assert not fixed.problems
    assert fixed.counts()['/vehicle_pose'] == 200
    assert (tmp_path / 'm' / 'm_0_recovered' / 'metadata.yaml').is_file()


def test_slot_minima_group_link_samples_by_the_setpoint_in_force():
    t_sp = [0.0, 1.0, 2.0, 3.0]
    labels = [(0, 0), (1, 1), (1, 2), (1, 2)]
    t_link = [0.5, 1.1, 1.5, 2.2, 2.9, 3.5]
    snr = [99.0, 70.0, 65.0, 80.0, 60.0, 75.0]
    los = [True, True, True, True, False, True]
    out = slot_minima(t_sp, labels, t_link, snr, los)
    assert out == [{'k': 1, 'slot': 1, 'snr_db_min': 65.0, 'los': True},
                   {'k': 1, 'slot': 2, 'snr_db_min': 60.0, 'los': False}]
    assert slot_minima(t_sp, labels, t_link, snr, los, until=2.5)[1]['los']
