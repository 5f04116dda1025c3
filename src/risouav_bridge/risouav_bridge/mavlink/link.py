"""
A MAVLink 2 endpoint that survives garbage: parse per datagram, count and drop what is bad.

Pure Python/pymavlink (no rclpy), shared by the bridge and the simulated vehicle. UDP URLs
('udpin:host:port', 'udp:host:port', 'udpout:host:port') get a socket of our own, parsed one
datagram at a time so that a truncated or corrupted datagram can never swallow the next one;
the reply address of a 'udpin' link is only learnt from datagrams that held a valid packet
(accepted by `peer_filter`), so a flood from a third sender cannot steal the link. Other URLs
(serial, tcp) go through pymavlink's own mavutil connection.
"""

import os
import select
import socket
import threading
import time

os.environ.setdefault('MAVLINK20', '1')
from pymavlink import mavutil  # noqa: E402  (MAVLINK20 must be set before the import)
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

MAX_DATAGRAM = 65535


def load_signing_key(path):
    """
    Read a 32-byte MAVLink 2 signing key: raw 32 bytes, or 64 hex characters on one line.

    Raises ValueError naming the file if it is neither.
    """
    with open(path, 'rb') as f:
        data = f.read()
    if len(data) == 32:
        return data
    text = data.strip()
    try:
        key = bytes.fromhex(text.decode('ascii'))
    except (UnicodeDecodeError, ValueError):
        key = b''
    if len(key) != 32:
        raise ValueError(f'{path}: a signing key is 32 raw bytes or 64 hex characters')
    return key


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
    packet), `sent`, `signature_rejected` (unsigned or wrongly signed when signing is on).
    """

    def __init__(self, url, source_system, source_component, signing_key=None,
                 peer_filter=None, on_packet=None):
        self.url = url
        self.peer_filter = peer_filter
        self.on_packet = on_packet  # on_packet(direction 'tx'|'rx', msgid, bytes)
        self._lock = threading.Lock()
        self._sink = _Sink()
        self._conn = None
        self._sock = None
        self.peer = None
        kind, _, rest = url.partition(':')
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
        if signing_key is not None:
            self.mav.signing.secret_key = bytes(signing_key)
            self.mav.signing.sign_outgoing = True
            self.mav.signing.allow_unsigned_callback = _reject_unsigned
            self.mav.signing.link_id = 0
            # 10 us units since 2015-01-01, as the MAVLink signing spec sets it.
            self.mav.signing.timestamp = int((time.time() - 1420070400) * 100000)
        self.datagrams = 0
        self.packets = 0
        self.bad_data = 0
        self.unknown = 0
        self.truncated = 0
        self.sent = 0

    @property
    def local_port(self):
        """Return the UDP port this link receives on (None for non-UDP links)."""
        return self._sock.getsockname()[1] if self._sock is not None else None

    @property
    def signing(self):
        """Tell whether MAVLink 2 signing is on for this link."""
        return self.mav.signing.secret_key is not None

    @property
    def signature_rejected(self):
        """Packets dropped for a missing or wrong signature."""
        return self.mav.signing.reject_count if self.signing else 0

    def counters(self):
        """All counters as a dict (for diagnostics)."""
        return {'datagrams': self.datagrams, 'packets': self.packets, 'bad_data': self.bad_data,
                'unknown': self.unknown, 'truncated': self.truncated, 'sent': self.sent,
                'signature_rejected': self.signature_rejected}

    def send(self, msg):
        """Pack (sequence number, signature) and send one message; returns its bytes."""
        with self._lock:
            if self._conn is not None:
                buf = msg.pack(self.mav)
                self._conn.write(buf)
                self.mav.seq = (self.mav.seq + 1) % 256
            else:
                buf = msg.pack(self.mav)
                self.mav.seq = (self.mav.seq + 1) % 256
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

        Bad data is counted and dropped here, never returned.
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
        if msgs and self._learn_peer:
            if self.peer_filter is None or any(self.peer_filter(m) for m in msgs):
                self.peer = addr
        return msgs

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
            if self.on_packet is not None:
                self.on_packet('rx', m.get_msgId(), bytes(m.get_msgbuf()))
        return good

    def _recv_stream(self, timeout):
        msg = self._conn.recv_match(blocking=timeout > 0, timeout=timeout)
        return self._sort([msg]) if msg is not None else []

    def close(self):
        """Close the socket or connection."""
        if self._sock is not None:
            self._sock.close()
        if self._conn is not None:
            self._conn.close()
