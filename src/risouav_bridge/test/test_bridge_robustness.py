"""
Garbage and impostors over real processes: only counters change.

- A flood of garbage datagrams (random bytes, bad CRCs, truncated packets, unknown message
  ids) at the vehicle and at the bridge while flying OFFBOARD: mode, arming, position and the
  link stay as they were; the drops show up in the counters.
- With MAVLink 2 signing on both sides, senders without the key (unsigned, or signed with a
  wrong key) cannot change the vehicle's mode nor fool the bridge.
"""

import os
import socket
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from test_bridge_helpers import (  # noqa: E402, F401, I100
    procs, RosProbe, sim_counters, sim_port, start_pair)

from risouav_bridge.mavlink import px4  # noqa: E402
from risouav_bridge.mavlink.link import MavlinkLink  # noqa: E402


def _position(state):
    return np.array([state.position.x, state.position.y, state.position.z])


def garbage(rng, packet):
    """One garbage datagram of a random kind."""
    kind = rng.integers(4)
    if kind == 0:
        return rng.bytes(int(rng.integers(1, 300)))
    if kind == 1:  # valid packet, corrupted CRC
        b = bytearray(packet)
        b[-1] ^= 0xFF
        return bytes(b)
    if kind == 2:  # truncated
        return packet[:int(rng.integers(1, len(packet) - 1))]
    # MAVLink 2 frame with an unknown message id
    payload = rng.bytes(10)
    msgid = (0xFFF0).to_bytes(3, 'little')
    return bytes([0xFD, len(payload), 0, 0, 0, 1, 1]) + msgid + payload + rng.bytes(2)


def test_garbage_flood_changes_only_counters(procs):  # noqa: F811
    sim, bridge, bridge_port = start_pair(procs, [], ['auto_start:=true',
                                                      'takeoff_altitude:=4.0'])
    vehicle_port = sim_port(sim)
    probe = RosProbe(int(procs.env['ROS_DOMAIN_ID']))
    rng = np.random.default_rng(7)
    enc = MavlinkLink('udpout:127.0.0.1:9', 1, 1)
    sample = enc.mav.heartbeat_encode(2, 12, 157, px4.AUTO_LAND, 4, 3).pack(
        enc.mav)
    enc.close()
    flood = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.wait(lambda: probe.step == 'FOLLOWING', 40, 'FOLLOWING')
        for _ in range(10):
            probe.publish(1.0, 1.0, 4.0)
            probe.spin(0.1)
        before = probe.bridge_counters()
        sent = 0
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            for port in (vehicle_port, bridge_port):
                flood.sendto(garbage(rng, sample), ('127.0.0.1', port))
                sent += 1
            probe.publish(1.0, 1.0, 4.0)
            probe.spin(0.002)
        for _ in range(20):
            probe.publish(1.0, 1.0, 4.0)
            probe.spin(0.1)
        state = probe.states[-1]
        assert state.link_alive and state.armed and state.mode == 'OFFBOARD', state
        assert probe.step == 'FOLLOWING', probe.status[-1]
        assert np.linalg.norm(_position(state) - [1.0, 1.0, 4.0]) < 0.5, _position(state)
        probe.wait(lambda: int(probe.bridge_counters().get('bad_data', 0)) >
                   int(before.get('bad_data', 0)), 5, 'bridge diagnostics')
        after = probe.bridge_counters()
        assert int(after['unknown']) > 0 and int(after['truncated']) > 0
        assert after['peer'].endswith(f'{sim_port(sim)})'), after['peer']
    finally:
        flood.close()
        probe.close()
    assert bridge.stop() == 0 and sim.stop() == 0
    counters = sim_counters(sim)
    assert counters['bad_data'] > 0 and counters['unknown'] > 0 and counters['truncated'] > 0
    assert sent > 1000
    assert 'Traceback' not in bridge.output + sim.output


def test_signing_rejects_senders_without_the_key(procs, tmp_path):  # noqa: F811
    key = tmp_path / 'mavlink.key'
    key.write_text(os.urandom(32).hex() + '\n')
    key.chmod(0o600)  # a key others can read is refused
    sim, bridge, bridge_port = start_pair(
        procs, ['--signing-key-file', str(key)],
        ['auto_start:=true', 'takeoff_altitude:=4.0', f'signing_key_file:={key}'])
    vehicle_port = sim_port(sim)
    probe = RosProbe(int(procs.env['ROS_DOMAIN_ID']))
    unsigned = MavlinkLink(f'udpout:127.0.0.1:{vehicle_port}', 255, 190)
    wrong = MavlinkLink(f'udpout:127.0.0.1:{vehicle_port}', 255, 190,
                        signing_key=os.urandom(32))
    spoof = MavlinkLink(f'udpout:127.0.0.1:{bridge_port}', 1, 1)
    try:
        probe.wait(lambda: probe.step == 'FOLLOWING', 40, 'FOLLOWING over a signed link')
        for _ in range(20):
            for link in (unsigned, wrong):
                link.send(link.mav.command_long_encode(
                    1, 1, px4.MAV_CMD_DO_SET_MODE, 0, *px4.set_mode_params(px4.AUTO_LAND),
                    0, 0, 0, 0))
                link.send(link.mav.command_long_encode(
                    1, 1, px4.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0))
            spoof.send(spoof.mav.heartbeat_encode(2, 12, 29, px4.AUTO_LAND, 3, 3))
            probe.publish(0.0, 0.0, 4.0)
            probe.spin(0.1)
        assert unsigned.recv(0.2) == [] and wrong.recv(0.0) == []  # no ACK for impostors
        state = probe.states[-1]
        assert state.mode == 'OFFBOARD' and state.armed, state
        assert probe.step == 'FOLLOWING'
        probe.wait(lambda: int(probe.bridge_counters().get('signature_rejected', 0)) >= 20, 5,
                   'bridge signature_rejected counter')
    finally:
        for link in (unsigned, wrong, spoof):
            link.close()
        probe.close()
    assert bridge.stop() == 0 and sim.stop() == 0
    assert sim_counters(sim)['signature_rejected'] >= 80
    assert 'signing=on' in sim.output and 'signing on' in bridge.output
