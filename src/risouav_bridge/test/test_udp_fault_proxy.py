"""The UDP fault proxy: forwarding both ways, seeded loss, added latency, cuts."""

import socket
import threading
import time

import pytest

from risouav_bridge.run.fault_proxy import FaultProxy


@pytest.fixture
def link():
    bridge = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    bridge.bind(('127.0.0.1', 0))
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(('127.0.0.1', 0))
    proxies = []

    def make(**faults):
        proxy = FaultProxy(('127.0.0.1', 0), bridge.getsockname(), **faults)
        thread = threading.Thread(target=proxy.run, daemon=True)
        thread.start()
        proxies.append((proxy, thread))
        return proxy

    yield make, vehicle, bridge
    for proxy, thread in proxies:
        proxy.stop()
        thread.join(2)
    bridge.close()
    vehicle.close()


def drain(sock, timeout=0.5):
    sock.settimeout(timeout)
    got = []
    try:
        while True:
            got.append(sock.recvfrom(65535))
    except socket.timeout:
        return got


def test_forwards_both_ways_in_order(link):
    make, vehicle, bridge = link
    proxy = make()
    for i in range(50):
        vehicle.sendto(b'up%d' % i, proxy.address)
    up = drain(bridge)
    assert [d for d, _ in up] == [b'up%d' % i for i in range(50)]
    reply_to = up[0][1]
    bridge.sendto(b'down', reply_to)
    (down, _), = drain(vehicle)
    assert down == b'down'


def test_loss_is_seeded_and_near_the_rate(link):
    make, vehicle, bridge = link
    proxy = make(loss=0.2, seed=7)
    got = 0
    for batch in range(10):  # drained per batch, so the kernel's socket buffers never overflow
        for i in range(100):
            vehicle.sendto(b'%d' % i, proxy.address)
        got += len(drain(bridge, 0.2))
    assert got + proxy.counts['dropped'] == 1000
    assert 740 <= got <= 860  # 20% loss: 800 expected, +-4.5 sigma


def test_latency_delays_every_packet(link):
    make, vehicle, bridge = link
    proxy = make(latency=0.05, jitter=0.01)
    sent = time.monotonic()
    vehicle.sendto(b'x', proxy.address)
    bridge.settimeout(2)
    bridge.recvfrom(100)
    assert time.monotonic() - sent >= 0.04


def test_cut_drops_everything_until_restored(link):
    make, vehicle, bridge = link
    proxy = make()
    proxy.cut.set()
    for _ in range(10):
        vehicle.sendto(b'lost', proxy.address)
    assert drain(bridge, 0.3) == []
    assert proxy.counts['cut'] == 10
    proxy.cut.clear()
    vehicle.sendto(b'back', proxy.address)
    assert [d for d, _ in drain(bridge)] == [b'back']
