"""
MAVLink 2 signing and peer pinning of MavlinkLink, over real UDP sockets.

The other end is pymavlink's own MAVLink encoder (an independent implementation of the spec),
and signatures are recomputed here from the spec's formula: the first 48 bits of
SHA-256(secret key + header + payload + CRC + link id + timestamp).
"""

import hashlib
import json
import os
import socket
import stat
import subprocess
import time

os.environ.setdefault('MAVLINK20', '1')
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402
import pytest  # noqa: E402
from risouav_planner.errors import RisouavError  # noqa: E402

from risouav_bridge.mavlink.link import MavlinkLink  # noqa: E402
from risouav_bridge.mavlink.signing import (  # noqa: E402
    load_signing_key, mission_key_file, SigningState, state_file_of, write_signing_key)

SCENARIO = os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', '..', '..', 'maps',
                        'dense_urban')
EPOCH_2015 = 1420070400
TICKS = 100000  # 10 us


class _Keep:
    def write(self, buf):
        pass


class Sender:
    """A vehicle or an attacker: pymavlink's stock encoder behind its own UDP socket."""

    def __init__(self, system=1, component=1, key=None, timestamp=None):
        self.mav = mavlink2.MAVLink(_Keep(), system, component)
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = timestamp if timestamp is not None else now_ts()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(('127.0.0.1', 0))
        self.sock.settimeout(0.05)

    def frame(self, msg):
        """Pack msg (signed when the sender has a key)."""
        return msg.pack(self.mav)

    def heartbeat(self):
        """Pack a PX4 autopilot HEARTBEAT."""
        return self.frame(self.mav.heartbeat_encode(2, 12, 157, 0, 3))

    def position(self, x, time_boot_ms=1000):
        """Pack a LOCAL_POSITION_NED at NED (x, 0, -5)."""
        return self.frame(self.mav.local_position_ned_encode(time_boot_ms, x, 0.0, -5.0,
                                                             0.0, 0.0, 0.0))

    def send(self, port, data):
        """Send one datagram to 127.0.0.1:port."""
        self.sock.sendto(data, ('127.0.0.1', port))

    def received(self):
        """Return the datagrams waiting on the socket."""
        out = []
        while True:
            try:
                out.append(self.sock.recv(65535))
            except socket.timeout:
                return out

    def close(self):
        """Close the socket."""
        self.sock.close()


def now_ts():
    """Return the signing time now, per the spec (10 us since 2015-01-01 UTC)."""
    return int((time.time() - EPOCH_2015) * TICKS)


def spec_signature(key, frame):
    """Compute the 48-bit signature of a signed frame by the spec's formula."""
    return hashlib.sha256(key + frame[:-6]).digest()[:6]


def exchange(link, sender, data, port=None):
    """Send one datagram to the link and return what the link's recv() gives back."""
    before = link.datagrams
    sender.send(port or link.local_port, data)
    out = []
    end = time.monotonic() + 10.0
    while link.datagrams == before and time.monotonic() < end:
        out += link.recv(0.2)
    return out


@pytest.fixture
def key():
    """Make a signing key in memory (no state file)."""
    return os.urandom(32)


@pytest.fixture
def key_file(tmp_path):
    """Write a fresh key file of mode 0600."""
    path = tmp_path / 'mavlink.key'
    write_signing_key(str(path))
    return path


# ---- key files --------------------------------------------------------------------------------

def test_key_file_written_private_and_only_once(tmp_path):
    path = str(tmp_path / 'k')
    key = write_signing_key(path)
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    assert len(key) == 32 and load_signing_key(path) == key
    with pytest.raises(RisouavError, match='cannot create'):
        write_signing_key(path)


def test_key_file_readable_by_others_is_refused(tmp_path):
    path = tmp_path / 'k'
    path.write_text(os.urandom(32).hex())
    for mode in (0o644, 0o640, 0o604, 0o620):
        os.chmod(path, mode)
        with pytest.raises(RisouavError, match='chmod 600'):
            load_signing_key(str(path))
        with pytest.raises(RisouavError, match=str(path)):
            MavlinkLink('udpin:127.0.0.1:0', 1, 191, signing_key_file=str(path))
    os.chmod(path, 0o600)
    assert len(load_signing_key(str(path))) == 32


@pytest.mark.skipif(os.geteuid() != 0, reason='giving a file away needs root')
def test_key_file_of_another_user_is_refused(tmp_path):
    path = tmp_path / 'k'
    write_signing_key(str(path))
    os.chown(path, 65534, 65534)
    with pytest.raises(RisouavError, match='belongs to user 65534'):
        load_signing_key(str(path))


def test_mission_key_is_fresh_each_time(tmp_path, key_file):
    os.makedirs(tmp_path / 'out')
    first = mission_key_file(str(tmp_path / 'out'), None)
    k1 = load_signing_key(first)
    second = mission_key_file(str(tmp_path / 'out'), None)
    assert second == first and load_signing_key(second) != k1
    assert stat.S_IMODE(os.stat(second).st_mode) == 0o600
    assert mission_key_file(str(tmp_path / 'out'), str(key_file)) == str(key_file)
    os.chmod(key_file, 0o644)
    with pytest.raises(RisouavError):
        mission_key_file(str(tmp_path / 'out'), str(key_file))


def test_mission_refuses_a_key_others_can_read(tmp_path):
    """Exit 2 with the file named, before any process is started."""
    path = tmp_path / 'shared.key'
    path.write_text(os.urandom(32).hex())
    os.chmod(path, 0o644)
    out = tmp_path / 'out'
    proc = subprocess.run(['risouav', 'mission', SCENARIO, '--out', str(out), '--signing-key',
                           str(path)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert str(path) in proc.stderr and 'chmod 600' in proc.stderr, proc.stderr
    assert not (out / 'launch.log').exists()
    both = subprocess.run(['risouav', 'mission', SCENARIO, '--signing-key', str(path),
                           '--no-signing'], capture_output=True, text=True, timeout=120)
    assert both.returncode == 2 and 'not allowed with' in both.stderr, both.stderr


# ---- what is sent -----------------------------------------------------------------------------

def test_sent_frames_carry_a_valid_spec_signature(key_file):
    key = load_signing_key(str(key_file))
    vehicle = Sender()
    link = MavlinkLink(f'udpout:127.0.0.1:{vehicle.sock.getsockname()[1]}', 1, 191,
                       signing_key_file=str(key_file))
    try:
        stamps = []
        for _ in range(5):
            link.send(link.mav.heartbeat_encode(18, 8, 0, 0, 4))
        time.sleep(0.2)
        frames = vehicle.received()
        assert len(frames) == 5
        for frame in frames:
            assert frame[0] == 0xFD and frame[2] & 0x01  # MAVLink 2, MAVLINK_IFLAG_SIGNED
            assert frame[-6:] == spec_signature(key, frame)
            stamps.append(int.from_bytes(frame[-12:-6], 'little'))
        assert all(b > a for a, b in zip(stamps, stamps[1:]))
        assert abs(stamps[0] - now_ts()) < 5 * TICKS  # the wall clock, per the spec
        # and pymavlink itself, with the key, accepts them
        rx = mavlink2.MAVLink(_Keep())
        rx.signing.secret_key = key
        assert [m.get_type() for f in frames for m in rx.parse_buffer(f) or []] == \
            ['HEARTBEAT'] * 5
    finally:
        link.close()
        vehicle.close()


def test_received_raw_bytes_include_the_signature(key_file):
    key = load_signing_key(str(key_file))
    raw = []
    link = MavlinkLink('udpin:127.0.0.1:0', 1, 191, signing_key_file=str(key_file),
                       on_packet=lambda d, msgid, data: raw.append((d, data)))
    vehicle = Sender(key=key)
    try:
        frame = vehicle.heartbeat()
        assert [m.get_type() for m in exchange(link, vehicle, frame)] == ['HEARTBEAT']
        assert raw == [('rx', frame)]
    finally:
        link.close()
        vehicle.close()


# ---- what is accepted -------------------------------------------------------------------------

def test_keyless_frame_with_timestamp_near_2_48_does_not_lock_the_link_out(key_file):
    key = load_signing_key(str(key_file))
    link = MavlinkLink('udpin:127.0.0.1:0', 1, 191, signing_key_file=str(key_file))
    vehicle = Sender(key=key)
    attacker = Sender(key=os.urandom(32), timestamp=2 ** 48 - 100)
    try:
        assert [m.get_type() for m in exchange(link, vehicle, vehicle.heartbeat())] == \
            ['HEARTBEAT']
        # the attacker's frames claim the vehicle's stream (1, 1, link 0) far in the future:
        # a wrong key, and a right-looking frame with a random signature
        forged = bytearray(attacker.heartbeat())
        assert exchange(link, attacker, bytes(forged)) == []
        forged[-6:] = os.urandom(6)
        assert exchange(link, attacker, bytes(forged)) == []
        assert link.signature_rejected == 2
        for _ in range(3):  # the genuine stream goes on
            got = exchange(link, vehicle, vehicle.position(1.0))
            assert [m.get_type() for m in got] == ['LOCAL_POSITION_NED']
        unsigned = Sender()
        assert exchange(link, unsigned, unsigned.heartbeat()) == []
        assert link.signature_rejected == 3 and link.replay_rejected == 0
    finally:
        link.close()
        vehicle.close()
        attacker.close()


def test_replayed_frame_is_rejected_after_a_restart(key_file):
    key = load_signing_key(str(key_file))
    vehicle = Sender(key=key)
    link = MavlinkLink('udpin:127.0.0.1:0', 1, 191, signing_key_file=str(key_file))
    port = link.local_port
    captured = vehicle.position(99.0)
    try:
        assert len(exchange(link, vehicle, captured)) == 1
        assert exchange(link, vehicle, captured) == []  # the same run refuses it too
        assert link.replay_rejected == 1
    finally:
        link.close()
    state = state_file_of(str(key_file), 1, 191)
    assert stat.S_IMODE(os.stat(state).st_mode) == 0o600
    with open(state) as f:
        assert json.load(f)['clean'] is True
    link = MavlinkLink(f'udpin:127.0.0.1:{port}', 1, 191, signing_key_file=str(key_file))
    try:
        assert exchange(link, vehicle, captured) == []
        assert link.replay_rejected == 1 and link.signature_rejected == 0
        got = exchange(link, vehicle, vehicle.position(1.0))  # a fresh frame passes
        assert [m.x for m in got] == [1.0]
    finally:
        link.close()
        vehicle.close()


def test_frame_unsaved_at_a_crash_is_still_rejected_after_it(key_file):
    """The state file lags up to a second; a run after a crash starts past that second."""
    key = load_signing_key(str(key_file))
    state_file = state_file_of(str(key_file), 1, 191)
    vehicle = Sender(key=key)
    first, unsaved = vehicle.heartbeat(), vehicle.position(5.0)
    state = SigningState(key, (1, 191), state_file)
    assert state.check_signature(first, 1, 1)  # saved at once (the first write)
    assert state.check_signature(unsaved, 1, 1)  # within SAVE_INTERVAL: not saved yet
    del state  # killed: close() never ran
    with open(state_file) as f:
        assert json.load(f)['clean'] is False
    after = SigningState(key, (1, 191), state_file)
    assert not after.check_signature(unsaved, 1, 1) and after.replay_rejected == 1
    vehicle.mav.signing.timestamp = now_ts() + 3 * TICKS  # the sender's clock 3 s on
    assert after.check_signature(vehicle.heartbeat(), 1, 1)
    vehicle.close()


def test_frame_over_a_minute_old_is_rejected_on_a_new_stream(key):
    link = MavlinkLink('udpin:127.0.0.1:0', 1, 191, signing_key=key)
    old = Sender(key=key, timestamp=now_ts() - 61 * TICKS)
    recent = Sender(system=1, component=2, key=key, timestamp=now_ts() - 50 * TICKS)
    try:
        assert exchange(link, old, old.heartbeat()) == []
        assert link.replay_rejected == 1
        assert len(exchange(link, recent, recent.heartbeat())) == 1
    finally:
        link.close()
        old.close()
        recent.close()


def test_own_frames_sent_back_are_rejected(key):
    link = MavlinkLink('udpin:127.0.0.1:0', 1, 191, signing_key=key)
    mirror = Sender(system=1, component=191, key=key)  # what an attacker reflects back
    try:
        assert exchange(link, mirror, mirror.heartbeat()) == []
        assert link.replay_rejected == 1
    finally:
        link.close()
        mirror.close()


def test_outgoing_timestamps_start_after_the_saved_ones(key_file):
    ahead = now_ts() + 600 * TICKS  # our clock went back 10 min since the last run
    state = state_file_of(str(key_file), 1, 191)
    fd = os.open(state, os.O_WRONLY | os.O_CREAT, 0o600)
    with os.fdopen(fd, 'w') as f:
        json.dump({'tx': ahead, 'clean': True, 'streams': []}, f)
    vehicle = Sender()
    link = MavlinkLink(f'udpout:127.0.0.1:{vehicle.sock.getsockname()[1]}', 1, 191,
                       signing_key_file=str(key_file))
    try:
        link.send(link.mav.heartbeat_encode(18, 8, 0, 0, 4))
        time.sleep(0.2)
        (frame,) = vehicle.received()
        assert int.from_bytes(frame[-12:-6], 'little') > ahead
    finally:
        link.close()
        vehicle.close()


def test_state_file_readable_by_others_is_refused(key_file):
    link = MavlinkLink('udpin:127.0.0.1:0', 1, 191, signing_key_file=str(key_file))
    link.close()
    os.chmod(state_file_of(str(key_file), 1, 191), 0o644)
    with pytest.raises(RisouavError, match='timestamps'):
        MavlinkLink('udpin:127.0.0.1:0', 1, 191, signing_key_file=str(key_file))


# ---- peer pinning -----------------------------------------------------------------------------

def _bridge_link(**kw):
    return MavlinkLink('udpin:127.0.0.1:0', 1, 191,
                       peer_filter=lambda m: m.get_srcSystem() == 1, **kw)


def test_unsigned_spoof_from_another_port_changes_nothing():
    link = _bridge_link()
    vehicle, spoofer = Sender(), Sender()
    try:
        other = Sender(system=7)  # before the vehicle: another system does not pin the link
        assert exchange(link, other, other.heartbeat()) == [] and link.peer is None
        assert len(exchange(link, vehicle, vehicle.heartbeat())) == 1
        assert link.peer == vehicle.sock.getsockname()
        for data in (spoofer.heartbeat(), spoofer.position(500.0, time_boot_ms=1)):
            assert exchange(link, spoofer, data) == []
        assert link.peer == vehicle.sock.getsockname()
        assert link.peer_rejected == 3 and link.peer_changes == 0
        link.send(link.mav.heartbeat_encode(18, 8, 0, 0, 4))
        time.sleep(0.2)
        assert len(vehicle.received()) == 1 and spoofer.received() == []
        assert [m.x for m in exchange(link, vehicle, vehicle.position(2.0))] == [2.0]
        other.close()
    finally:
        link.close()
        vehicle.close()
        spoofer.close()


def test_signed_packet_from_a_new_address_repins_only_after_the_peer_went_quiet(key):
    link = _bridge_link(signing_key=key)
    vehicle = Sender(key=key)
    try:
        assert len(exchange(link, vehicle, vehicle.heartbeat())) == 1
        first = link.peer
        unsigned = Sender()
        assert exchange(link, unsigned, unsigned.heartbeat()) == [] and link.peer == first
        unsigned.close()
        moved = Sender(key=key)  # the vehicle behind a new address (NAT rebinding, reboot)
        moved.mav.signing.timestamp = vehicle.mav.signing.timestamp + 10
        assert exchange(link, moved, moved.heartbeat()) == []  # the peer spoke just now
        assert link.peer == first and link.peer_rejected == 2
        time.sleep(1.3)  # REPIN_QUIET of silence from the pinned peer
        assert len(exchange(link, moved, moved.heartbeat())) == 1
        assert link.peer == moved.sock.getsockname() and link.peer_changes == 1
        assert exchange(link, vehicle, vehicle.heartbeat()) == []  # the old address is out
        moved.close()
    finally:
        link.close()
        vehicle.close()


def test_udpout_link_drops_datagrams_from_others(key):
    bridge_side = Sender(system=1, component=191, key=key)
    link = MavlinkLink(f'udpout:127.0.0.1:{bridge_side.sock.getsockname()[1]}', 1, 1,
                       signing_key=key)
    stranger = Sender(system=1, component=190, key=key)
    try:
        link.send(link.mav.heartbeat_encode(2, 12, 0, 0, 3))  # binds the link's port
        port = link.local_port
        assert exchange(link, stranger, stranger.heartbeat(), port) == []
        assert link.peer_rejected == 1
        assert len(exchange(link, bridge_side, bridge_side.heartbeat(), port)) == 1
    finally:
        link.close()
        bridge_side.close()
        stranger.close()
