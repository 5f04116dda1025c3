"""
Application-level authentication of what crosses to the UAV from off board (issue 14).

The Fast DDS of the Jazzy wheels has no security plugins (SROS2 fails closed), so the
dispatcher's route and a ground station's commands carry their own signature
(risouav_msgs/Authentication): HMAC-SHA256 with a key shared by sender and UAV, over a
canonical encoding of every field of the message but `auth`, together with a key id, a counter
and a wall-clock stamp. The receiver refuses an unsigned, wrongly signed, stale (stamp outside
a window) or replayed (counter not above the last accepted for its key) message.

Not over the CDR bytes (rclpy.serialization): Fast CDR leaves its alignment padding
uninitialised, so the same message serializes to different bytes in different processes.
Pure Python: messages are read and filled through their generated classes' attributes only.

Key files hold 32 raw bytes or their hex; read_secret_file refuses a file that a group or
other users may read, and is the one reader of secret files (MAVLink signing keys too).
"""

import dataclasses
import hashlib
import hmac
import numbers
import os
import stat
import struct

from risouav_planner.errors import RisouavError

DOMAIN = b'RISOUAV-AUTH-1'   # tag of the MAC input: a MAC made for something else never fits
KEY_BYTES = 32               # HMAC-SHA256 keys: as long as the hash (RFC 2104, section 3)
MAC_BYTES = 32               # HMAC-SHA256 tag length
WINDOW_S = 30.0              # default: a stamp further than this from the receiver's clock
UNSIGNED = 'unsigned'        # reasons a message is refused (counted by the verifier)
UNKNOWN_KEY = 'unknown key'
BAD_MAC = 'wrong signature'
STALE = 'stale'
REPLAYED = 'replayed'
REASONS = (UNSIGNED, UNKNOWN_KEY, BAD_MAC, STALE, REPLAYED)
AUTH_FIELD = 'auth'          # the risouav_msgs/Authentication field of a signed message
NS_PER_S = 1_000_000_000


class AuthenticationError(RisouavError):
    """A message refused because it is not authentic; `reason` is one of REASONS."""

    def __init__(self, reason, message, where=None):
        self.reason = reason
        super().__init__(message, where)


@dataclasses.dataclass(frozen=True)
class Signature:
    """What a signed message carries besides its content (risouav_msgs/Authentication)."""

    key_id: str
    counter: int
    stamp_ns: int
    mac: bytes


def read_secret_file(path):
    """
    Return the bytes of a secret file (a key) that only its owner can read.

    Refused (RisouavError naming the file): a file that is not a regular file, that a group or
    other users may read or write, or that belongs to another user than this process's (or
    root): such a key may be known to, or chosen by, someone else. The mode is checked on the
    open file, so the file checked is the file read.
    """
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, 'O_CLOEXEC', 0))
    except OSError as exc:
        raise RisouavError(f'cannot open the secret file: {exc.strerror}', str(path)) from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise RisouavError('a secret file must be a regular file', str(path))
        if st.st_mode & 0o077:
            raise RisouavError(f'a secret file must be private (mode {st.st_mode & 0o777:o}: '
                               f'group or others have access; chmod 600 it)', str(path))
        if st.st_uid not in (os.geteuid(), 0):
            raise RisouavError(f'the secret file belongs to user {st.st_uid}, not to this user '
                               f'({os.geteuid()})', str(path))
        chunks = []
        while chunk := os.read(fd, 65536):
            chunks.append(chunk)
        return b''.join(chunks)
    finally:
        os.close(fd)


def write_secret_file(path, data):
    """Create a new file, mode 600, holding data (refuses to overwrite an existing one)."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, 'O_CLOEXEC', 0),
                     0o600)
    except OSError as exc:
        raise RisouavError(f'cannot create the secret file: {exc.strerror}', str(path)) from None
    with os.fdopen(fd, 'wb') as f:
        f.write(data)


def new_key_file(path):
    """Write a fresh random key (hex, one line) to a new private file; return the key."""
    key = os.urandom(KEY_BYTES)
    write_secret_file(path, key.hex().encode('ascii') + b'\n')
    return key


def load_key(path):
    """
    Read an authentication key: KEY_BYTES raw bytes, or their hex on one line.

    The same format as a MAVLink 2 signing key (risouav_bridge.mavlink.link), so one tool
    makes both; a route key and a MAVLink key should still differ.
    """
    data = read_secret_file(path)
    if len(data) == KEY_BYTES:
        return data
    try:
        key = bytes.fromhex(data.strip().decode('ascii'))
    except (UnicodeDecodeError, ValueError):
        key = b''
    if len(key) != KEY_BYTES:
        raise RisouavError(f'a key is {KEY_BYTES} raw bytes or {2 * KEY_BYTES} hex characters',
                           str(path))
    return key


def key_fingerprint(key):
    """Key id of a key: 16 hex digits of a hash of it (names the key, reveals nothing)."""
    return hashlib.sha256(DOMAIN + b' key id\0' + key).hexdigest()[:16]


def mac_input(key_id, counter, stamp_ns, payload):
    """Return the bytes the MAC covers: tag, length-prefixed key id, counter, stamp, payload."""
    kid = key_id.encode('utf-8')
    return b''.join((DOMAIN, struct.pack('>H', len(kid)), kid,
                     struct.pack('>Qq', counter, stamp_ns), payload))


def compute_mac(key, key_id, counter, stamp_ns, payload):
    """HMAC-SHA256 tag of a message (RFC 2104 over mac_input)."""
    return hmac.new(key, mac_input(key_id, counter, stamp_ns, payload), hashlib.sha256).digest()


def _encode(value, out):
    """Append a tagged, length-prefixed encoding of a message field's value to out."""
    if hasattr(value, 'get_fields_and_field_types'):
        names = list(value.get_fields_and_field_types())
        out.append(b'M' + struct.pack('>I', len(names)))
        for name in names:
            _encode(name, out)
            _encode(getattr(value, name), out)
    elif isinstance(value, str):
        data = value.encode('utf-8')
        out.append(b'S' + struct.pack('>I', len(data)) + data)
    elif isinstance(value, (bytes, bytearray)):
        out.append(b'B' + struct.pack('>I', len(value)) + bytes(value))
    elif isinstance(value, bool):
        out.append(b'T' if value else b'F')
    elif isinstance(value, numbers.Integral):
        out.append(b'I' + int(value).to_bytes(9, 'big', signed=True))  # int64 and uint64
    elif isinstance(value, numbers.Real):
        out.append(b'D' + struct.pack('>d', float(value)))
    else:  # list, array.array, numpy array: a sequence or fixed array
        items = list(value)
        out.append(b'L' + struct.pack('>I', len(items)))
        for item in items:
            _encode(item, out)


def message_type(msg):
    """'pkg/msg/Name' of a generated message instance."""
    return f'{type(msg).__module__.split(".")[0]}/msg/{type(msg).__name__}'


def message_payload(msg):
    """
    Return what a message's signature covers: its type and every field but `auth`, canonically.

    Each value is tagged with its kind and lengths are prefixed, so no two messages (of any
    types) encode alike; floats are their IEEE 754 doubles, so nothing is rounded away.
    """
    out = [message_type(msg).encode('ascii'), b'\0']
    names = [n for n in msg.get_fields_and_field_types() if n != AUTH_FIELD]
    for name in names:
        _encode(name, out)
        _encode(getattr(msg, name), out)
    return b''.join(out)


def signature_of(msg):
    """Return the Signature in a message's `auth` field (mac empty when unsigned)."""
    a = getattr(msg, AUTH_FIELD)
    return Signature(a.key_id, int(a.counter), a.stamp.sec * NS_PER_S + a.stamp.nanosec,
                     bytes(a.hmac))


def sign_message(signer, msg, now_ns):
    """Fill msg.auth with signer's signature at wall time now_ns (time.time_ns()); return msg."""
    sig = signer.sign(message_payload(msg), now_ns)
    a = getattr(msg, AUTH_FIELD)
    a.key_id, a.counter, a.hmac = sig.key_id, sig.counter, list(sig.mac)
    a.stamp.sec, a.stamp.nanosec = divmod(sig.stamp_ns, NS_PER_S)
    return msg


class Signer:
    """
    Signs messages with one key; the counter is strictly increasing across restarts.

    It starts at the wall clock in ns and steps by at least one: a restarted sender is above
    what it sent before as long as its clock does not go back.
    """

    def __init__(self, key):
        self.key_id = key_fingerprint(key)
        self._key = key
        self._counter = 0

    def sign(self, payload, now_ns):
        """Return the Signature of payload, made at wall time now_ns."""
        self._counter = max(self._counter + 1, int(now_ns))
        return Signature(self.key_id, self._counter, int(now_ns),
                         compute_mac(self._key, self.key_id, self._counter, int(now_ns),
                                     payload))


class Verifier:
    """
    Accepts a message only if signed by a known key, fresh, and not seen before.

    Fresh: |stamp - now| <= window_s (sender and receiver clocks agree within that, e.g. by
    NTP or GNSS time). Not seen: its counter is above the last accepted for the same key id;
    a restarted receiver forgets the counters, so the window alone bounds a replay then.
    """

    def __init__(self, keys, window_s=WINDOW_S):
        if not window_s > 0:
            raise RisouavError(f'authentication window must be > 0 s, not {window_s}')
        self._keys = {key_fingerprint(k): k for k in keys}
        self._window_ns = int(window_s * 1e9)
        self._last = {}
        self.counters = dict.fromkeys(('accepted',) + REASONS, 0)

    @property
    def key_ids(self):
        """Ids of the keys this verifier accepts."""
        return sorted(self._keys)

    def verify(self, payload, signature, now_ns, where=None):
        """Return None for an authentic message; raise AuthenticationError saying why not."""
        try:
            self._check(payload, signature, int(now_ns), where)
        except AuthenticationError as exc:
            self.counters[exc.reason] += 1
            raise
        self._last[signature.key_id] = signature.counter
        self.counters['accepted'] += 1

    def verify_message(self, msg, now_ns, where=None):
        """verify() for a message with an `auth` field (risouav_msgs/Authentication)."""
        self.verify(message_payload(msg), signature_of(msg), now_ns, where)

    def _check(self, payload, sig, now_ns, where):
        if not sig.mac:
            raise AuthenticationError(UNSIGNED, 'unsigned (no authentication)', where)
        key = self._keys.get(sig.key_id)
        if key is None:
            raise AuthenticationError(UNKNOWN_KEY, f'signed with unknown key id {sig.key_id!r}',
                                      where)
        expected = compute_mac(key, sig.key_id, sig.counter, sig.stamp_ns, payload)
        if not hmac.compare_digest(expected, bytes(sig.mac)):
            raise AuthenticationError(BAD_MAC, f'wrong signature (key id {sig.key_id})', where)
        if abs(now_ns - sig.stamp_ns) > self._window_ns:
            age = (now_ns - sig.stamp_ns) * 1e-9
            when = f'{age:.1f} s ago' if age > 0 else f'{-age:.1f} s in the future'
            raise AuthenticationError(STALE, f'stale: signed {when}, outside the '
                                      f'{self._window_ns * 1e-9:.0f} s window', where)
        last = self._last.get(sig.key_id)
        if last is not None and sig.counter <= last:
            raise AuthenticationError(REPLAYED, f'replayed: counter {sig.counter} not above '
                                      f'{last}, the last accepted from key {sig.key_id}', where)


class CommandVerifier:
    """A ground station's command (risouav_msgs/GroundCommand): authentic, and one it knows."""

    def __init__(self, verifier, commands=('start', 'hold', 'land')):
        self.verifier = verifier
        self.commands = tuple(commands)

    def check(self, msg, now_ns):
        """Return msg.command; AuthenticationError if not authentic, RisouavError if unknown."""
        where = f'ground command {msg.command!r}'
        self.verifier.verify_message(msg, now_ns, where)
        if msg.command not in self.commands:  # checked after: forged garbage counts as forged
            raise RisouavError(f'unknown command (one of {", ".join(self.commands)})', where)
        return msg.command
