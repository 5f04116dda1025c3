"""
risouav_planner.auth against an independent HMAC-SHA256 (RFC 2104 written out on hashlib).

The oracle builds the MAC input byte by byte from the Authentication.msg description and
computes HMAC with its own ipad/opad, itself checked against RFC 4231's test vector.
"""

import hashlib
import os
import struct

from geometry_msgs.msg import Point
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from risouav_msgs.msg import GroundCommand, MapRoute

from risouav_planner import auth
from risouav_planner.errors import RisouavError

KEY = bytes(range(32))
OTHER = bytes(range(1, 33))
NOW = 1_800_000_000_000_000_000   # ns, a wall-clock time in 2027


def rfc2104_sha256(key, data):
    """HMAC-SHA256 from its definition: H((K ^ opad) || H((K ^ ipad) || data))."""
    block = 64
    if len(key) > block:
        key = hashlib.sha256(key).digest()
    key = key.ljust(block, b'\0')
    inner = hashlib.sha256(bytes(k ^ 0x36 for k in key) + data).digest()
    return hashlib.sha256(bytes(k ^ 0x5C for k in key) + inner).digest()


def oracle_mac(key, key_id, counter, stamp_ns, payload):
    """Compute the MAC of the input Authentication.msg describes, built without struct."""
    kid = key_id.encode()
    data = (b'RISOUAV-AUTH-1' + len(kid).to_bytes(2, 'big') + kid +
            counter.to_bytes(8, 'big') + stamp_ns.to_bytes(8, 'big', signed=True) + payload)
    return rfc2104_sha256(key, data)


def test_oracle_matches_rfc4231_test_case_2():
    mac = rfc2104_sha256(b'Jefe', b'what do ya want for nothing?')
    assert mac.hex() == ('5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843')


def test_mac_is_hmac_sha256_of_the_documented_input():
    for key_id, counter, stamp, payload in [('', 0, 0, b''), ('ab12', 7, NOW, b'route\0xyz'),
                                            ('k', 2**64 - 1, -5, bytes(300))]:
        assert auth.compute_mac(KEY, key_id, counter, stamp, payload) == \
            oracle_mac(KEY, key_id, counter, stamp, payload)


def sign(signer, payload, now=NOW):
    return signer.sign(payload, now)


def reason(verifier, payload, sig, now=NOW):
    with pytest.raises(auth.AuthenticationError) as info:
        verifier.verify(payload, sig, now)
    return info.value.reason


def test_signed_message_is_accepted_and_its_mac_is_the_oracles():
    signer = auth.Signer(KEY)
    sig = sign(signer, b'payload')
    assert sig.mac == oracle_mac(KEY, sig.key_id, sig.counter, sig.stamp_ns, b'payload')
    assert sig.key_id == hashlib.sha256(b'RISOUAV-AUTH-1 key id\0' + KEY).hexdigest()[:16]
    v = auth.Verifier([KEY])
    v.verify(b'payload', sig, NOW)
    assert v.counters['accepted'] == 1


def test_unsigned_forged_and_unknown_key_are_refused():
    v = auth.Verifier([KEY])
    good = sign(auth.Signer(KEY), b'payload')
    assert reason(v, b'payload', auth.Signature('', 0, 0, b'')) == auth.UNSIGNED
    assert reason(v, b'paylaad', good) == auth.BAD_MAC                      # content changed
    for changed in (dict(counter=good.counter + 1), dict(stamp_ns=good.stamp_ns + 1),
                    dict(mac=bytes(32)), dict(mac=good.mac[:16])):
        fields = dict(vars(good), **changed)
        assert reason(v, b'payload', auth.Signature(**fields)) == auth.BAD_MAC
    # signed with another key: its id is unknown; with this key's id, the MAC is wrong
    other = sign(auth.Signer(OTHER), b'payload')
    assert reason(v, b'payload', other) == auth.UNKNOWN_KEY
    spoofed = auth.Signature(good.key_id, other.counter, other.stamp_ns, other.mac)
    assert reason(v, b'payload', spoofed) == auth.BAD_MAC
    assert v.counters == {'accepted': 0, 'unsigned': 1, 'unknown key': 1,
                          'wrong signature': 6, 'stale': 0, 'replayed': 0}
    v.verify(b'payload', good, NOW)   # no failure advanced the counter


def test_stamp_window_both_ways():
    v = auth.Verifier([KEY], window_s=30.0)
    s = auth.Signer(KEY)
    assert reason(v, b'p', sign(s, b'p', NOW - 30_000_000_001)) == auth.STALE
    assert reason(v, b'p', sign(s, b'p', NOW + 30_000_000_001)) == auth.STALE
    v.verify(b'p', sign(s, b'p', NOW - 30_000_000_000), NOW)   # the window's edge is inside


def test_replay_and_older_counters_are_refused():
    v = auth.Verifier([KEY])
    s = auth.Signer(KEY)
    first, second = sign(s, b'a'), sign(s, b'b')
    assert second.counter > first.counter     # same clock reading: still strictly increasing
    v.verify(b'b', second, NOW)
    assert reason(v, b'b', second) == auth.REPLAYED
    assert reason(v, b'a', first) == auth.REPLAYED
    # a forged message with a huge counter raises nothing in the verifier's memory
    forged = auth.Signature(first.key_id, 2**63, NOW, bytes(32))
    assert reason(v, b'c', forged) == auth.BAD_MAC
    v.verify(b'c', sign(s, b'c'), NOW)


def test_signer_counter_survives_a_clock_step_back_and_a_restart():
    s = auth.Signer(KEY)
    a = sign(s, b'x', NOW)
    b = sign(s, b'x', NOW - 10**9)            # the clock went back one second
    assert b.counter == a.counter + 1
    restarted = auth.Signer(KEY)
    assert sign(restarted, b'x', NOW + 10**9).counter > b.counter


def test_each_key_has_its_own_counter():
    v = auth.Verifier([KEY, OTHER])
    v.verify(b'p', sign(auth.Signer(KEY), b'p', NOW + 10**9), NOW)
    v.verify(b'p', sign(auth.Signer(OTHER), b'p', NOW), NOW)   # lower counter, other key
    assert v.key_ids == sorted([auth.key_fingerprint(KEY), auth.key_fingerprint(OTHER)])


def command(name, signer=None, now=NOW):
    msg = GroundCommand(command=name)
    return auth.sign_message(signer, msg, now) if signer else msg


def test_command_verifier():
    cv = auth.CommandVerifier(auth.Verifier([KEY]))
    s = auth.Signer(KEY)
    assert cv.check(command(GroundCommand.LAND, s), NOW) == 'land'
    with pytest.raises(RisouavError) as info:
        cv.check(command('self-destruct', s), NOW)
    assert not isinstance(info.value, auth.AuthenticationError)
    assert 'self-destruct' in str(info.value)
    for forged in (command('hold', auth.Signer(OTHER)), command('hold')):
        with pytest.raises(auth.AuthenticationError):
            cv.check(forged, NOW)
    changed = command('hold', s)
    changed.command = 'land'                        # a signed hold made into a land
    with pytest.raises(auth.AuthenticationError, match='wrong signature'):
        cv.check(changed, NOW)


# ---- messages ---------------------------------------------------------------------------

def text(s):
    data = s.encode()
    return b'S' + len(data).to_bytes(4, 'big') + data


def test_payload_of_a_command_is_its_documented_encoding():
    msg = command('hold', auth.Signer(KEY))
    assert auth.message_payload(msg) == b'risouav_msgs/msg/GroundCommand\0' + text('command') + \
        text('hold')                               # auth itself is not covered


def test_payload_covers_every_field_of_a_route():
    def route():
        return MapRoute(route_id='r', route_points=[Point(x=1.0, y=2.0), Point(x=3.0)],
                        segment_times=[4.5])
    base = auth.message_payload(route())
    header = (text('header') + b'M' + (2).to_bytes(4, 'big') + text('stamp') + b'M' +
              (2).to_bytes(4, 'big') + text('sec') + b'I' + (0).to_bytes(9, 'big') +
              text('nanosec') + b'I' + (0).to_bytes(9, 'big') + text('frame_id') + text(''))
    point = (b'M' + (3).to_bytes(4, 'big') + text('x') + b'D' + struct.pack('>d', 3.0) +
             text('y') + b'D' + struct.pack('>d', 0.0) + text('z') + b'D' +
             struct.pack('>d', 0.0))
    assert base.startswith(b'risouav_msgs/msg/MapRoute\0' + header + text('route_id') +
                           text('r') + text('route_points') + b'L' + (2).to_bytes(4, 'big'))
    assert base.endswith(point + text('segment_times') + b'L' + (1).to_bytes(4, 'big') +
                         b'D' + struct.pack('>d', 4.5))
    edits = [lambda m: setattr(m, 'route_id', 's'),
             lambda m: setattr(m.header, 'frame_id', 'map'),
             lambda m: setattr(m.header.stamp, 'nanosec', 1),
             lambda m: setattr(m.route_points[1], 'z', 1e-300),
             lambda m: setattr(m.route_points[0], 'x', -1.0),
             lambda m: m.route_points.append(Point()),
             lambda m: setattr(m, 'segment_times', [4.5, 0.0]),
             lambda m: setattr(m, 'segment_times', [float.fromhex('0x1.2000000000001p+2')])]
    for edit in edits:
        m = route()
        edit(m)
        assert auth.message_payload(m) != base
    signed = auth.sign_message(auth.Signer(KEY), route(), NOW)
    assert auth.message_payload(signed) == base


def test_a_signed_route_survives_cdr_transport():
    """What a subscriber deserializes verifies: the payload does not depend on CDR bytes."""
    msg = auth.sign_message(auth.Signer(KEY), MapRoute(
        route_id='A-B', route_points=[Point(x=0.1, y=-7.25), Point(x=1e6, y=3.0)],
        segment_times=[12.5]), NOW)
    received = deserialize_message(serialize_message(msg), MapRoute)
    assert received.auth.stamp.sec * 10**9 + received.auth.stamp.nanosec == NOW
    auth.Verifier([KEY]).verify_message(received, NOW)
    received.route_points[1].y = 3.0000000001
    with pytest.raises(auth.AuthenticationError, match='wrong signature'):
        auth.Verifier([KEY]).verify_message(received, NOW)


def test_bad_window_is_refused():
    with pytest.raises(RisouavError):
        auth.Verifier([KEY], window_s=0.0)


# ---- key files -------------------------------------------------------------------------

def test_key_file_round_trip_and_formats(tmp_path):
    path = tmp_path / 'route.key'
    key = auth.new_key_file(path)
    assert os.stat(path).st_mode & 0o777 == 0o600
    assert path.read_text() == key.hex() + '\n'
    assert auth.load_key(path) == key
    raw = tmp_path / 'raw.key'
    auth.write_secret_file(raw, KEY)
    assert auth.load_key(raw) == KEY
    with pytest.raises(RisouavError, match='cannot create'):
        auth.write_secret_file(raw, OTHER)      # never overwrites a key
    assert auth.read_secret_file(raw) == KEY
    for bad in (b'abc', bytes(31), b'zz' * 32, (KEY.hex() + 'ab').encode()):
        short = tmp_path / f'bad{len(bad)}'
        auth.write_secret_file(short, bad)
        with pytest.raises(RisouavError, match='32 raw bytes'):
            auth.load_key(short)


@pytest.mark.parametrize('mode', [0o640, 0o604, 0o620, 0o602, 0o644, 0o660])
def test_secret_file_readable_by_others_is_refused(tmp_path, mode):
    path = tmp_path / 'k'
    auth.write_secret_file(path, KEY)
    os.chmod(path, mode)
    with pytest.raises(RisouavError, match=f'mode {mode:o}') as info:
        auth.read_secret_file(path)
    assert str(path) in str(info.value)


def test_secret_file_missing_or_not_a_file(tmp_path):
    with pytest.raises(RisouavError, match='cannot open') as info:
        auth.read_secret_file(tmp_path / 'missing')
    assert 'missing' in str(info.value)
    d = tmp_path / 'dir'
    d.mkdir(mode=0o700)
    with pytest.raises(RisouavError, match='regular file'):
        auth.read_secret_file(d)


@pytest.mark.skipif(os.geteuid() != 0, reason='giving a file to another user needs root')
def test_secret_file_of_another_user_is_refused(tmp_path):
    path = tmp_path / 'k'
    auth.write_secret_file(path, KEY)
    os.chown(path, 65534, 65534)
    with pytest.raises(RisouavError, match='belongs to user 65534'):
        auth.read_secret_file(path)
