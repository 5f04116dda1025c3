"""
MAVLink 2 message signing, checked in the order the signing spec gives: signature first.

pymavlink 2.4.50's `MAVLink.check_signature` stores a stream's timestamp before it checks the
signature, so one keyless frame with a timestamp near 2**48 locks the genuine stream out for
good, and it keeps no timestamp across restarts, so a captured frame is accepted again by a
freshly started receiver. `SigningState.check_signature` replaces it (MavlinkLink installs it on
its MAVLink object): the HMAC is verified before any timestamp is looked at or stored, frames
more than one minute older than the local clock are refused, and the last timestamp of every
(system, component, link id) stream and of our own frames is kept in a state file (mode 0600,
written atomically) that the next run starts from. Key and state files are read and written
by risouav_planner.auth (the one reader of secret files: private to their owner, refused
otherwise). Pure Python, no rclpy.
"""

import glob
import hashlib
import hmac
import json
import os
import threading
import time

from risouav_planner.auth import load_key as load_signing_key
from risouav_planner.auth import new_key_file as write_signing_key
from risouav_planner.auth import KEY_BYTES, read_secret_file, write_secret_file
from risouav_planner.errors import RisouavError

MISSION_KEY_FILE = 'mavlink_signing.key'  # a mission's own key, in its output directory
SIGNATURE_BYTES = 6
SIGNATURE_BLOCK = 13  # link id (1), timestamp (6), signature (6)
EPOCH_2015 = 1420070400  # s, Unix time of 2015-01-01 00:00 UTC: the signing timestamp's zero
TICKS_PER_S = 100000  # the signing timestamp counts 10 us units
MAX_AGE = 60 * TICKS_PER_S  # spec: refuse frames more than one minute behind the local time
SAVE_INTERVAL = 1.0  # s: the state file is written at most this often (and at close)
# After an unclean stop the last SAVE_INTERVAL of timestamps may be unsaved: the next run
# starts this far past the saved values (a sender ticks one per frame plus its wall clock).
UNSAVED_MARGIN = int(2 * SAVE_INTERVAL * TICKS_PER_S)


def now_timestamp():
    """Signing time now: 10 us units since 2015-01-01, as the MAVLink signing spec sets it."""
    return int((time.time() - EPOCH_2015) * TICKS_PER_S)


def mission_key_file(out_dir, user_key=None):
    """
    Key file of one mission: user_key once checked (load_signing_key), else a fresh key.

    The fresh key is written to out_dir/MISSION_KEY_FILE (mode 0600), replacing the previous
    mission's key and timestamps: a key per mission, so nothing recorded before can be replayed.
    """
    if user_key:
        load_signing_key(user_key)
        return os.path.abspath(user_key)
    path = os.path.abspath(os.path.join(out_dir, MISSION_KEY_FILE))
    for old in glob.glob(glob.escape(path) + '*'):
        os.unlink(old)
    write_signing_key(path)
    return path


def state_file_of(key_file, system, component):
    """Where an endpoint (system, component) keeps its timestamps for the key in key_file."""
    return f'{key_file}.{system}-{component}.timestamps'


def signature_of(key, frame):
    """First 48 bits of SHA-256(key + frame up to the signature): the MAVLink 2 signature."""
    return hashlib.sha256(bytes(key) + bytes(frame[:-SIGNATURE_BYTES])).digest()[
        :SIGNATURE_BYTES]


def frame_timestamp(frame):
    """(link id, timestamp) of a signed frame."""
    return frame[-SIGNATURE_BLOCK], int.from_bytes(frame[-12:-SIGNATURE_BYTES], 'little')


class SigningState:
    """
    The key, the newest timestamp per incoming stream, and the timestamp of our next frame.

    own: (system, component) of this endpoint: a signed frame carrying it is one of ours sent
    back (a reflection) and is refused. Counters: `signature_rejected` is left to pymavlink
    (unsigned frames never reach here); `bad_signature` and `replay_rejected` are counted here.
    """

    def __init__(self, key, own, state_file=None):
        if len(key) != KEY_BYTES:
            raise ValueError('a MAVLink 2 signing key has 32 bytes')
        self.key = bytes(key)
        self.own = tuple(own)
        self.state_file = state_file
        self.streams = {}  # (system, component, link id) -> last accepted timestamp
        self.tx = 0  # timestamp of our last signed frame
        self.bad_signature = 0
        self.replay_rejected = 0
        self._lock = threading.Lock()
        self._dirty = False
        self._saved_at = -float('inf')
        if state_file and os.path.exists(state_file):
            self._load()

    def _load(self):
        raw = read_secret_file(self.state_file)
        try:
            data = json.loads(raw)
            streams = {(int(s), int(c), int(li)): int(t) for s, c, li, t in data['streams']}
            tx = int(data['tx'])
            clean = bool(data['clean'])
        except (ValueError, KeyError, TypeError) as exc:
            raise RisouavError(f'unreadable signing timestamps ({exc}); replayed frames would '
                               'pass if it were ignored: remove it only with a new key',
                               where=self.state_file) from exc
        margin = 0 if clean else UNSAVED_MARGIN
        self.streams = {k: t + margin for k, t in streams.items()}
        self.tx = tx + margin

    def local_time(self):
        """Newest time this endpoint knows: its clock, its own frames, accepted frames."""
        return max(now_timestamp(), self.tx, max(self.streams.values(), default=0))

    def next_timestamp(self):
        """Timestamp for the next frame we sign: after every one before, and after restarts."""
        with self._lock:
            self.tx = max(self.tx + 1, self.local_time())
            self._dirty = True
            stamp = self.tx
        self.maybe_save()
        return stamp

    def check_signature(self, msgbuf, src_system, src_component):
        """
        Accept a signed frame (pymavlink's hook, same arguments): signature, then timestamp.

        A frame is refused when its HMAC is wrong, when it is one of ours reflected, when its
        timestamp is not newer than its stream's last one, or when it is more than one minute
        behind the local time. Only an accepted frame moves a stream's timestamp.
        """
        frame = bytes(msgbuf)
        if len(frame) < SIGNATURE_BLOCK + 12 or not hmac.compare_digest(
                signature_of(self.key, frame), frame[-SIGNATURE_BYTES:]):
            self.bad_signature += 1
            return False
        link_id, stamp = frame_timestamp(frame)
        stream = (src_system, src_component, link_id)
        with self._lock:
            last = self.streams.get(stream)
            if ((src_system, src_component) == self.own or (last is not None and stamp <= last)
                    or stamp + MAX_AGE < self.local_time()):
                self.replay_rejected += 1
                return False
            self.streams[stream] = stamp
            self._dirty = True
        self.maybe_save()
        return True

    def maybe_save(self, force=False):
        """Write the state file if something changed and SAVE_INTERVAL passed (or force)."""
        if not self.state_file:
            return
        with self._lock:
            now = time.monotonic()
            if not force and (not self._dirty or now - self._saved_at < SAVE_INTERVAL):
                return
            self._write(clean=force)
            self._dirty = False
            self._saved_at = now

    def _write(self, clean):
        data = {'tx': self.tx, 'clean': clean,
                'streams': [[*k, t] for k, t in sorted(self.streams.items())]}
        tmp = f'{self.state_file}.tmp'
        if os.path.lexists(tmp):  # left by a crash mid-write
            os.unlink(tmp)
        write_secret_file(tmp, json.dumps(data).encode('ascii'))
        os.replace(tmp, self.state_file)

    def close(self):
        """Write the final state (marked clean: the next run needs no margin)."""
        self.maybe_save(force=True)
