"""
A MAVLink 2 endpoint that survives garbage and impostors: parse per datagram, count and drop.

Pure Python/pymavlink (no rclpy), shared by the bridge and the simulated vehicle. UDP URLs
('udpin:host:port', 'udp:host:port', 'udpout:host:port') get a socket of our own, parsed one
datagram at a time so that a truncated or corrupted datagram can never swallow the next one.
Other URLs (serial, tcp) go through pymavlink's own mavutil connection.

Peer pinning (UDP): a 'udpin' link learns its reply address from the first datagram holding a
verified packet (accepted by `peer_filter`, and validly signed when signing is on) and keeps it;
a 'udpout' link is pinned to its configured address. Datagrams from any other address are
dropped whole and counted (`peer_rejected`). With signing on, a validly signed, fresh packet
(accepted by `peer_filter`) from a new address re-pins a 'udpin' link once the pinned peer has
been silent for REPIN_QUIET s (a vehicle whose address changed: NAT, reboot). Without signing
anyone can forge a packet, so a new address takes over only after the pinned peer has been
silent for UNSIGNED_REPIN_QUIET s (a restarted vehicle comes back from a new port); while the
genuine peer speaks, a spoofer gets nothing.

Signing (mavlink.signing): with a key, every frame sent is signed and every frame received must
carry a valid signature with a fresh timestamp, checked before any timestamp is stored.
"""

import os
import select
import socket
import threading
import time

os.environ.setdefault('MAVLINK20', '1')
from pymavlink import mavutil  # noqa: E402  (MAVLINK20 must be set before the import)
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from risouav_bridge.mavlink.signing import (  # noqa: E402, F401  (load_signing_key: re-export)
    load_signing_key, SigningState, state_file_of)

MAX_DATAGRAM = 65535
REPIN_QUIET = 1.0  # s the pinned peer must be silent before a signed packet may re-pin
UNSIGNED_REPIN_QUIET = 3.0  # s of silence before an unsigned one may (a vehicle restart)


def _reject_unsigned(mav, msgid):
    """Signing policy: no message is accepted without a valid signature."""
    return False


class _Sink:
    """File object for pymavlink's encoder: keeps the last packed bytes instead of writing."""

    def __init__(self):
        self.last = b''

    def write(self, buf):
        self.last = bytes(buf)


class MavlinkLink:
    """
    One MAVLink 2 link with counters of what was dropped.

    Counters: `datagrams`, `packets` (valid), `bad_data` (bad CRC/prefix/length and rejected
    signatures), `unknown` (unknown message ids), `truncated` (datagrams ending inside a
    packet), `sent`, `signature_rejected` (unsigned or wrongly signed when signing is on),
    `replay_rejected` (validly signed but not fresh: replayed, reflected or over a minute old),
    `peer_rejected` (datagrams from an address other than the pinned peer), `peer_changes`.

    signing_key (32 bytes) or signing_key_file (checked by load_signing_key; the timestamps
    are then kept next to it, state_file_of) turn signing on.
    """

    def __init__(self, url, source_system, source_component, signing_key=None,
                 peer_filter=None, on_packet=None, signing_key_file=None):
        self.url = url
        self.peer_filter = peer_filter
        self.on_packet = on_packet  # on_packet(direction 'tx'|'rx', msgid, bytes)
        self._lock = threading.Lock()
        self._sink = _Sink()
        self._conn = None
        self._sock = None
        self.peer = None
        self._peer_heard = -float('inf')
        kind, _, rest = url.partition(':')
        if signing_key_file:
            signing_key = load_signing_key(signing_key_file)
        self._signing = None if signing_key is None else SigningState(
            signing_key, (source_system, source_component),
            state_file_of(signing_key_file, source_system, source_component)
            if signing_key_file else None)
        if kind in ('udpin', 'udp', 'udpout'):
            host, _, port = rest.rpartition(':')
            self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            if kind == 'udpout':
                self.peer = (socket.gethostbyname(host), int(port))
                self._sock.bind(('0.0.0.0' if host not in ('127.0.0.1', 'localhost')
                                 else '127.0.0.1', 0))
            else:
                self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                self._sock.bind((host, int(port)))
            self._learn_peer = kind != 'udpout'
            self.mav = mavlink2.MAVLink(self._sink, source_system, source_component)
        else:
            self._conn = mavutil.mavlink_connection(
                url, source_system=source_system, source_component=source_component,
                dialect='common', autoreconnect=True)
            self.mav = self._conn.mav
            self._learn_peer = False
        self.mav.robust_parsing = True
        if self._signing is not None:
            self.mav.signing.secret_key = self._signing.key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.allow_unsigned_callback = _reject_unsigned
            self.mav.signing.link_id = 0
            # pymavlink's own check stores the timestamp before the signature is verified
            self.mav.check_signature = self._signing.check_signature
        self.datagrams = 0
        self.packets = 0
        self.bad_data = 0
        self.unknown = 0
        self.truncated = 0
        self.sent = 0
        self.peer_rejected = 0
        self.peer_changes = 0

    @property
    def local_port(self):
        """Return the UDP port this link receives on (None for non-UDP links)."""
        return self._sock.getsockname()[1] if self._sock is not None else None

    @property
    def signing(self):
        """Tell whether MAVLink 2 signing is on for this link."""
        return self._signing is not None

    @property
    def replay_rejected(self):
        """Count validly signed frames refused as not fresh (replayed, reflected, too old)."""
        return self._signing.replay_rejected if self.signing else 0

    @property
    def signature_rejected(self):
        """Count packets dropped for a missing or wrong signature."""
        return self.mav.signing.reject_count - self.replay_rejected if self.signing else 0

    def counters(self):
        """All counters as a dict (for diagnostics)."""
        return {'datagrams': self.datagrams, 'packets': self.packets, 'bad_data': self.bad_data,
                'unknown': self.unknown, 'truncated': self.truncated, 'sent': self.sent,
                'signature_rejected': self.signature_rejected,
                'replay_rejected': self.replay_rejected, 'peer_rejected': self.peer_rejected,
                'peer_changes': self.peer_changes}

    def send(self, msg):
        """Pack (sequence number, signature) and send one message; returns its bytes."""
        with self._lock:
            if self._signing is not None:
                self.mav.signing.timestamp = self._signing.next_timestamp()
            buf = msg.pack(self.mav)
            self.mav.seq = (self.mav.seq + 1) % 256
            if self._conn is not None:
                self._conn.write(buf)
            else:
                if self.peer is None:
                    return buf
                try:
                    self._sock.sendto(buf, self.peer)
                except OSError:
                    return buf
            self.sent += 1
        if self.on_packet is not None:
            self.on_packet('tx', msg.get_msgId(), buf)
        return buf

    def recv(self, timeout=0.0):
        """
        Wait up to `timeout` s for one datagram (UDP) or some bytes; return its valid messages.

        Bad data, and datagrams from an address other than the pinned peer, are counted and
        dropped here, never returned.
        """
        if self._conn is not None:
            return self._recv_stream(timeout)
        ready, _, _ = select.select([self._sock], [], [], max(0.0, timeout))
        if not ready:
            return []
        try:
            data, addr = self._sock.recvfrom(MAX_DATAGRAM)
        except (BlockingIOError, ConnectionRefusedError):
            return []
        self.datagrams += 1
        msgs = self._parse(data)
        if not self._from_peer(addr, msgs):
            self.peer_rejected += 1
            return []
        self._report(msgs)
        return msgs

    def _from_peer(self, addr, msgs):
        """Pin or keep the peer (module docstring's rule); tell whether addr is the peer."""
        now = time.monotonic()
        if addr == self.peer:
            if msgs:
                self._peer_heard = now
            return True
        quiet = REPIN_QUIET if self.signing else UNSIGNED_REPIN_QUIET
        may_pin = self._learn_peer and (self.peer is None or now - self._peer_heard > quiet)
        verified = msgs and (self.peer_filter is None or any(self.peer_filter(m) for m in msgs))
        if not (may_pin and verified):
            return self.peer is None and self._learn_peer and not msgs
        if self.peer is not None:
            self.peer_changes += 1
        self.peer = addr
        self._peer_heard = now
        return True

    def _parse(self, data):
        mav = self.mav
        try:
            found = mav.parse_buffer(data) or []
        except Exception:  # a parser error on garbage must never reach the caller
            found = []
            self.bad_data += 1
        if mav.buf_len() > 0:  # a datagram ends inside a packet: drop the rest
            self.truncated += 1
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
        return self._sort(found)

    def _sort(self, found):
        good = []
        for m in found:
            mtype = m.get_type()
            if mtype == 'BAD_DATA':
                self.bad_data += 1
                continue
            if isinstance(m, mavlink2.MAVLink_unknown):
                self.unknown += 1
                continue
            self.packets += 1
            good.append(m)
        return good

    def _report(self, msgs):
        if self.on_packet is not None:
            for m in msgs:  # the whole frame as received, signature included
                self.on_packet('rx', m.get_msgId(), bytes(m.get_msgbuf()))

    def _recv_stream(self, timeout):
        msg = self._conn.recv_match(blocking=timeout > 0, timeout=timeout)
        msgs = self._sort([msg]) if msg is not None else []
        self._report(msgs)
        return msgs

    def close(self):
        """Close the socket or connection; save the signing timestamps."""
        if self._sock is not None:
            self._sock.close()
        if self._conn is not None:
            self._conn.close()
        if self._signing is not None:
            self._signing.close()
