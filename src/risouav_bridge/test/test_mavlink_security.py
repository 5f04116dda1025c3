"""
Impostors against the real bridge and a whole signed mission (processes; run under the lock).

- Unsigned: a spoofed HEARTBEAT (sysid 1) and forged telemetry (a position 500 m off, with a
  boot time going back) from another port change nothing: the bridge's peer stays the vehicle,
  the setpoint stream is not redirected, the forged position is never published, the offboard
  sequence does not restart.
- `risouav mission` signs by default: every MAVLink 2 frame recorded on /mavlink/raw, both
  directions, carries MAVLINK_IFLAG_SIGNED and a signature that verifies with the mission's
  key (recomputed here from the spec's formula, SHA-256 over key + frame, first 48 bits).
"""

import glob
import hashlib
import json
import os
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from test_bridge_helpers import (  # noqa: E402, F401, I100
    procs, RosProbe, sim_port, start_pair, unique_domain)

from risouav_bridge.mavlink import px4  # noqa: E402
from risouav_bridge.mavlink.link import MavlinkLink  # noqa: E402

IFLAG_SIGNED = 0x01
MAGIC_V2 = 0xFD


def _position(state):
    return np.array([state.position.x, state.position.y, state.position.z])


def test_unsigned_spoof_from_another_port_changes_nothing(procs):  # noqa: F811
    sim, bridge, bridge_port = start_pair(procs, [], ['auto_start:=true',
                                                      'takeoff_altitude:=4.0'])
    probe = RosProbe(int(procs.env['ROS_DOMAIN_ID']))
    spoof = MavlinkLink(f'udpout:127.0.0.1:{bridge_port}', 1, 1)
    try:
        probe.wait(lambda: probe.step == 'FOLLOWING', 40, 'FOLLOWING')
        for _ in range(10):
            probe.publish(1.0, 1.0, 4.0)
            probe.spin(0.1)
        probe.wait(lambda: 'peer_rejected' in probe.bridge_counters(), 5, 'diagnostics')
        before = probe.bridge_counters()
        n_states, n_status = len(probe.states), len(probe.status)
        for i in range(40):
            spoof.send(spoof.mav.heartbeat_encode(2, 12, 157, px4.AUTO_LAND, 3))
            spoof.send(spoof.mav.local_position_ned_encode(1 + i, 500.0, 500.0, -50.0,
                                                           0.0, 0.0, 0.0))
            probe.publish(1.0, 1.0, 4.0)
            probe.spin(0.05)
        for _ in range(10):
            probe.publish(1.0, 1.0, 4.0)
            probe.spin(0.1)
        forged = [s for s in probe.states[n_states:] if abs(s.position.x) > 100]
        assert forged == [], forged[0]
        state = probe.states[-1]
        assert state.mode == 'OFFBOARD' and state.armed, state
        assert np.linalg.norm(_position(state) - [1.0, 1.0, 4.0]) < 0.5, _position(state)
        assert [s.state_name for s in probe.status[n_status:]
                if s.state_name != 'FOLLOWING'] == []
        probe.wait(lambda: int(probe.bridge_counters()['peer_rejected']) >=
                   int(before['peer_rejected']) + 80, 10, 'peer_rejected counting the spoofs')
        after = probe.bridge_counters()
        assert after['peer'].endswith(f'{sim_port(sim)})'), after['peer']
        assert int(after['reboots']) == 0 and after['peer_changes'] == '0'
        assert spoof.recv(0.5) == [] and spoof.datagrams == 0  # nothing redirected to it
    finally:
        spoof.close()
        probe.close()
    assert bridge.stop() == 0 and sim.stop() == 0
    assert 'Traceback' not in bridge.output + sim.output


def _raw_frames(record):
    """(direction, frame bytes) of every /mavlink/raw message in the recording's MCAP files."""
    frames = []
    files = sorted(glob.glob(os.path.join(record, '*.mcap'))) or [record]
    for path in files:
        with open(path, 'rb') as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            for _, _, _, msg in reader.iter_decoded_messages(topics=['/mavlink/raw']):
                frames.append((int(msg.direction), bytes(msg.data)))
    return frames


@pytest.mark.e2e
def test_mission_signs_every_frame_both_ways(speed4_mission):
    out = speed4_mission.out     # `risouav mission maps/dense_urban --seed 0 --speed 4`
    assert speed4_mission.returncode == 0, speed4_mission.output[-5000:]
    report = json.loads((out / 'mission.json').read_text())
    assert report['mavlink_signing'] is True and report['completed']
    key_file = out / 'mavlink_signing.key'
    assert os.stat(key_file).st_mode & 0o077 == 0
    key = bytes.fromhex(key_file.read_text().strip())
    frames = _raw_frames(report['record'])
    directions = {d for d, _ in frames}
    assert len(directions) == 2 and len(frames) > 1000, (directions, len(frames))
    v2 = [(d, f) for d, f in frames if f[0] == MAGIC_V2]
    assert len(v2) == len(frames)  # MAVLink 2 only
    unsigned = [f.hex() for _, f in v2 if not f[2] & IFLAG_SIGNED]
    assert unsigned == [], unsigned[:3]
    bad = [f.hex() for _, f in v2 if hashlib.sha256(key + f[:-6]).digest()[:6] != f[-6:]]
    assert bad == [], bad[:3]
    stamps = {}
    for _, f in v2:  # per (system, component, link id) stream, no timestamp twice
        stamps.setdefault((f[5], f[6], f[-13]), []).append(int.from_bytes(f[-12:-6], 'little'))
    assert {(1, 1, 0), (1, 191, 0)} <= set(stamps), set(stamps)
    assert all(len(set(t)) == len(t) for t in stamps.values())
