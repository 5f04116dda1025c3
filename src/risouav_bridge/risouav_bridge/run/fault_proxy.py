"""
A UDP fault proxy for the MAVLink link: packet loss, latency with jitter, and link cuts.

It sits between the vehicle and the bridge: datagrams arriving on `listen` (from the vehicle
side) go out of a second socket to `forward` (the bridge side), and the bridge's replies go back
to whichever vehicle address spoke last, exactly as a UDP MAVLink link behaves. Each direction
drops a packet with probability `loss` and delays it by `latency` plus a uniform jitter in
[-jitter, +jitter], keeping per-direction order like a real link queue. SIGUSR1 cuts the link
(everything dropped), SIGUSR2 restores it; `--cut-at T --cut-for D` schedules a cut. No rclpy.
"""

import argparse
import heapq
import select
import signal
import socket
import sys
import threading
import time

import numpy as np


class FaultProxy:
    """Forward UDP both ways between a vehicle side and a bridge side, with faults."""

    def __init__(self, listen, forward, loss=0.0, latency=0.0, jitter=0.0, seed=0):
        self.listen_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.listen_sock.bind(listen)
        self.forward_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.forward_sock.bind((listen[0], 0))
        self.forward = forward
        self.loss = float(loss)
        self.latency = float(latency)
        self.jitter = float(jitter)
        self.rng = np.random.default_rng(seed)
        self.cut = threading.Event()
        self.counts = {'up': 0, 'down': 0, 'dropped': 0, 'cut': 0}
        self._vehicle_addr = None
        self._queue = []  # (due, seq, sock, data, addr)
        self._seq = 0
        self._last_due = {'up': 0.0, 'down': 0.0}
        self._stop = threading.Event()

    @property
    def address(self):
        """(host, port) the vehicle side should send to."""
        return self.listen_sock.getsockname()

    def _schedule(self, direction, sock, data, addr):
        if self.cut.is_set():
            self.counts['cut'] += 1
            return
        if self.loss and self.rng.random() < self.loss:
            self.counts['dropped'] += 1
            return
        delay = self.latency + (self.rng.uniform(-self.jitter, self.jitter) if self.jitter else 0)
        due = max(time.monotonic() + max(delay, 0.0), self._last_due[direction])
        self._last_due[direction] = due
        self._seq += 1
        heapq.heappush(self._queue, (due, self._seq, sock, data, addr))
        self.counts[direction] += 1

    def _flush(self):
        now = time.monotonic()
        while self._queue and self._queue[0][0] <= now:
            _, _, sock, data, addr = heapq.heappop(self._queue)
            try:
                sock.sendto(data, addr)
            except OSError:
                pass  # a peer not listening yet is what UDP does: the packet is gone

    def run(self):
        """Forward until stop() is called."""
        socks = [self.listen_sock, self.forward_sock]
        while not self._stop.is_set():
            timeout = 0.05
            if self._queue:
                timeout = min(timeout, max(0.0, self._queue[0][0] - time.monotonic()))
            ready, _, _ = select.select(socks, [], [], timeout)
            for sock in ready:
                data, addr = sock.recvfrom(65535)
                if sock is self.listen_sock:
                    self._vehicle_addr = addr
                    self._schedule('up', self.forward_sock, data, self.forward)
                elif self._vehicle_addr is not None:
                    self._schedule('down', self.listen_sock, data, self._vehicle_addr)
            self._flush()

    def stop(self):
        """Stop the forwarding loop."""
        self._stop.set()


def _addr(text):
    host, _, port = text.rpartition(':')
    return (host or '127.0.0.1', int(port))


def main(argv=None):
    """Run `risouav_fault_proxy --listen H:P --forward H:P [--loss --latency --jitter]`."""
    parser = argparse.ArgumentParser(prog='risouav_fault_proxy', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     allow_abbrev=False)
    parser.add_argument('--listen', type=_addr, required=True, help='vehicle side host:port')
    parser.add_argument('--forward', type=_addr, required=True, help='bridge side host:port')
    parser.add_argument('--loss', type=float, default=0.0, help='drop probability, 0..1')
    parser.add_argument('--latency', type=float, default=0.0, help='added delay, s')
    parser.add_argument('--jitter', type=float, default=0.0, help='uniform jitter, +- s')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--cut-at', type=float, default=None, help='cut the link at t, s')
    parser.add_argument('--cut-for', type=float, default=3.0, help='length of the cut, s')
    ns = parser.parse_args(argv)
    if not 0.0 <= ns.loss <= 1.0 or ns.latency < 0 or ns.jitter < 0:
        parser.error('loss must be in [0, 1], latency and jitter >= 0')
    proxy = FaultProxy(ns.listen, ns.forward, ns.loss, ns.latency, ns.jitter, ns.seed)

    def on_cut(*_):
        proxy.cut.set()
        print('link cut', flush=True)

    def on_restore(*_):
        proxy.cut.clear()
        print('link restored', flush=True)

    signal.signal(signal.SIGUSR1, on_cut)
    signal.signal(signal.SIGUSR2, on_restore)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: proxy.stop())
    if ns.cut_at is not None:
        for delay, action in ((ns.cut_at, on_cut), (ns.cut_at + ns.cut_for, on_restore)):
            timer = threading.Timer(delay, action)
            timer.daemon = True
            timer.start()
    print(f'fault proxy ready {proxy.address[0]}:{proxy.address[1]} -> '
          f'{ns.forward[0]}:{ns.forward[1]} loss={ns.loss} latency={ns.latency} '
          f'jitter={ns.jitter}', flush=True)
    proxy.run()
    print(f'fault proxy counts {proxy.counts}', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
