"""
mavlink_bridge on sim time (use_sim_time, issue 17): its periods and timeouts run on /clock.

1. risouav_sim --clock --speed-factor 4, the bridge with use_sim_time: the setpoints and
   HEARTBEATs the bridge sends, counted on the wire by a UDP relay of the test's own between
   the two, come at setpoint_rate and 1 Hz per second of /clock (the sim's time, read by the
   test), so about 4 times as often per wall second.
2. The test publishes /clock itself at exactly 5 times its steady clock and plays the vehicle
   (HEARTBEAT, LOCAL_POSITION_NED): before /clock ticks the bridge sends nothing; once it ticks
   its HEARTBEAT comes once per sim second; when the vehicle falls silent the bridge reports
   the link lost link_timeout s of sim time later (link_timeout / 5 s of wall time), where a
   bridge on the steady clock would take link_timeout wall s.
"""

import os
import re
import select
import socket
import sys
import threading
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from test_bridge_helpers import procs, PROBE_NAME, RosProbe  # noqa: E402, F401, I100

from risouav_bridge.mavlink.link import MavlinkLink  # noqa: E402
from risouav_bridge.run.launcher import free_udp_port  # noqa: E402

SETPOINT_RATE = 20.0  # the bridge's default, Hz
SET_POSITION_TARGET_LOCAL_NED = 84
HEARTBEAT = 0
ATTITUDE, LOCAL_POSITION_NED, GLOBAL_POSITION_INT = 30, 32, 33


def msgid_of(datagram):
    """Return the message id of the first MAVLink packet of a datagram (v1 or v2 header)."""
    if len(datagram) >= 10 and datagram[0] == 0xFD:
        return int.from_bytes(datagram[7:10], 'little')
    if len(datagram) >= 6 and datagram[0] == 0xFE:
        return datagram[5]
    return None


class CountingRelay:
    """Forward UDP between a vehicle (udpout to `port`) and a udpin bridge; count each side's."""

    def __init__(self, bridge_port):
        self.vehicle_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.vehicle_sock.bind(('127.0.0.1', 0))
        self.bridge_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.bridge_sock.bind(('127.0.0.1', 0))
        self.port = self.vehicle_sock.getsockname()[1]
        self.bridge = ('127.0.0.1', bridge_port)
        self.vehicle = None
        self.counts = {}
        self.vehicle_counts = {}
        self._lock = threading.Lock()
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def count(self, msgid, sender='bridge'):
        """Return how many packets of msgid the bridge (or the vehicle) sent so far."""
        with self._lock:
            return (self.counts if sender == 'bridge' else self.vehicle_counts).get(msgid, 0)

    def _run(self):
        while not self._stop:
            ready, _, _ = select.select([self.vehicle_sock, self.bridge_sock], [], [], 0.1)
            for sock in ready:
                data, addr = sock.recvfrom(65535)
                if sock is self.vehicle_sock:
                    self.vehicle = addr
                    with self._lock:
                        key = msgid_of(data)
                        self.vehicle_counts[key] = self.vehicle_counts.get(key, 0) + 1
                    self.bridge_sock.sendto(data, self.bridge)
                elif self.vehicle is not None:
                    with self._lock:
                        key = msgid_of(data)
                        self.counts[key] = self.counts.get(key, 0) + 1
                    self.vehicle_sock.sendto(data, self.vehicle)

    def close(self):
        """Stop forwarding and close the sockets."""
        self._stop = True
        self._thread.join(timeout=2)
        self.vehicle_sock.close()
        self.bridge_sock.close()


def start_bridge(procs, port, *params):  # noqa: F811
    """Start mavlink_bridge on use_sim_time, udpin on port; wait for its ready line."""
    bridge = procs.start(['mavlink_bridge', '--ros-args', '-p', 'use_sim_time:=true',
                          '-p', f'connection:=udpin:127.0.0.1:{port}',
                          '-p', f'expected_setpoint_publisher:={PROBE_NAME}']
                         + [a for kv in params for a in ('-p', kv)])
    bridge.wait_for('ready', 30)
    return bridge


def test_setpoint_and_heartbeat_rates_are_per_sim_second(procs):  # noqa: F811
    from rosgraph_msgs.msg import Clock
    bridge_port = free_udp_port()
    bridge = start_bridge(procs, bridge_port, 'auto_start:=true', 'takeoff_altitude:=3.0',
                          'hold_land_timeout:=0.0')
    relay = CountingRelay(bridge_port)
    probe = RosProbe(int(procs.env['ROS_DOMAIN_ID']))
    clock = []  # every /clock received, s
    sim = None
    probe.node.create_subscription(
        Clock, '/clock', lambda m: clock.append(m.clock.sec + m.clock.nanosec * 1e-9), 10)
    try:
        sim = procs.start(['risouav_sim', '--connection', f'udpout:127.0.0.1:{relay.port}',
                           '--clock', '--speed-factor', '4'])
        sim.wait_for('ready', 20)
        # the sequence runs (streaming from STREAMING on), and the takeoff is left behind
        probe.wait(lambda: probe.step in ('FOLLOWING', 'HOLDING'), 40, 'FOLLOWING / HOLDING')
        probe.wait(lambda: clock, 10, '/clock at the test')
        marks = []
        streams = (ATTITUDE, LOCAL_POSITION_NED, GLOBAL_POSITION_INT)
        for _ in range(2):
            marks.append((time.monotonic(), clock[-1], relay.count(SET_POSITION_TARGET_LOCAL_NED),
                          relay.count(HEARTBEAT),
                          [relay.count(m, 'vehicle') for m in streams]))
            probe.spin(5.0)
        (w0, s0, n0, h0, v0), (w1, s1, n1, h1, v1) = marks
        wall, sim_s = w1 - w0, s1 - s0
        sim_rate, wall_rate = (n1 - n0) / sim_s, (n1 - n0) / wall
        print(f'sim time ran {sim_s / wall:.2f} x wall; setpoints {n1 - n0}: {sim_rate:.1f} Hz '
              f'sim, {wall_rate:.1f} Hz wall; HEARTBEAT {h1 - h0} in {sim_s:.1f} sim s')
        assert sim_s / wall > 2.5, 'the sim did not run well faster than real time'
        # a tick lost to a busy machine is never made up (no bursts), hence the lower margin
        assert 0.75 * SETPOINT_RATE < sim_rate < 1.1 * SETPOINT_RATE, sim_rate
        assert wall_rate > 2.5 * SETPOINT_RATE, wall_rate  # not paced on the wall clock
        assert abs((h1 - h0) - sim_s) <= 2 + 0.1 * sim_s, (h1 - h0, sim_s)
        # the vehicle's streams per sim second: ATTITUDE and GLOBAL_POSITION_INT at the rates
        # the bridge asked for (its defaults 30 and 10 Hz, PX4's onboard 100 and 50),
        # LOCAL_POSITION_NED at the autopilot's own 30 Hz
        got = [(b - a) / sim_s for a, b in zip(v0, v1)]
        print(f'vehicle streams per sim s: ATTITUDE {got[0]:.1f}, LOCAL_POSITION_NED '
              f'{got[1]:.1f}, GLOBAL_POSITION_INT {got[2]:.1f}')
        for rate, want in zip(got, (30.0, 30.0, 10.0)):
            assert 0.8 * want < rate < 1.1 * want, (got, rate, want)
        assert probe.states[-1].link_alive and probe.step in ('FOLLOWING', 'HOLDING')
    finally:
        probe.close()
        try:
            assert bridge.stop() == 0, bridge.output
            assert sim is None or sim.stop() == 0, sim.output
        finally:
            relay.close()
    assert 'Traceback' not in bridge.output + sim.output


class SimClock:
    """/clock from the test: ROS time = EPOCH + SPEED x (steady time since it was made)."""

    SPEED = 5.0
    EPOCH = 1_700_000_000.0

    def __init__(self, node):
        from rosgraph_msgs.msg import Clock
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        self._msg = Clock()
        self._pub = node.create_publisher(
            Clock, '/clock', QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE))
        self.wall0 = time.monotonic()
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self):
        """Start publishing (100 Hz of sim time)."""
        self._thread.start()

    def now(self):
        """Return the sim time being published, s after EPOCH."""
        return self.SPEED * (time.monotonic() - self.wall0)

    def _run(self):
        while not self._stop:
            ns = int((self.EPOCH + self.now()) * 1e9)
            self._msg.clock.sec, self._msg.clock.nanosec = divmod(ns, 1_000_000_000)
            self._pub.publish(self._msg)
            time.sleep(0.01 / self.SPEED)

    def close(self):
        """Stop ticking."""
        self._stop = True
        if self._thread.is_alive():
            self._thread.join(timeout=2)


class Vehicle:
    """A MAVLink vehicle on the test's sim time: HEARTBEAT at 1 Hz, LOCAL_POSITION_NED 10 Hz."""

    def __init__(self, port, clock):
        self.link = MavlinkLink(f'udpout:127.0.0.1:{port}', 1, 1)
        self.clock = clock
        self.talking = True
        self.last_heartbeat = None  # sim time of the last HEARTBEAT sent
        self.heartbeats = []  # steady times of the bridge's HEARTBEATs received
        self._lock = threading.Lock()
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def bridge_heartbeats_since(self, t):
        """Return how many HEARTBEATs of the bridge arrived after steady time t."""
        with self._lock:
            return sum(1 for h in self.heartbeats if h > t)

    def silence(self):
        """Stop talking right after the next HEARTBEAT; return its sim time."""
        with self._lock:
            self.talking = 'last'
        while True:
            with self._lock:
                if self.talking is False:
                    return self.last_heartbeat
            time.sleep(0.001)

    def _run(self):
        next_hb = next_pos = self.clock.now()
        while not self._stop:
            for msg in self.link.recv(0.002):
                if msg.get_type() == 'HEARTBEAT':
                    with self._lock:
                        self.heartbeats.append(time.monotonic())
            with self._lock:
                if self.talking is False:
                    continue
                now = self.clock.now()
                if now >= next_pos:
                    self.link.send(self.link.mav.local_position_ned_encode(
                        int(now * 1000) + 1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
                    next_pos = now + 0.1
                if now >= next_hb:
                    self.link.send(self.link.mav.heartbeat_encode(
                        2, 12, 1, 0, 3, 3))  # quadrotor, PX4, custom mode on, STANDBY
                    self.last_heartbeat = now
                    next_hb = now + 1.0
                    if self.talking == 'last':
                        self.talking = False

    def close(self):
        """Stop and close the link."""
        self._stop = True
        self._thread.join(timeout=2)
        self.link.close()


def test_link_timeout_runs_in_sim_time(procs):  # noqa: F811
    link_timeout = 3.0
    port = free_udp_port()
    bridge = start_bridge(procs, port, f'link_timeout:={link_timeout}')
    probe = RosProbe(int(procs.env['ROS_DOMAIN_ID']))
    clock = SimClock(probe.node)
    vehicle = Vehicle(port, clock)
    try:
        # no /clock yet: the vehicle talks, the bridge keeps still (no time to stamp with)
        t = time.monotonic()
        probe.spin(2.0)
        assert vehicle.bridge_heartbeats_since(t) == 0
        assert not any(s.link_alive for s in probe.states), probe.states[-1]
        clock.start()
        probe.wait(lambda: probe.states and probe.states[-1].link_alive, 20, 'link alive')
        t = time.monotonic()
        sim0 = clock.now()
        probe.spin(2.0)  # 10 s of sim time
        beats, sim_s = vehicle.bridge_heartbeats_since(t), clock.now() - sim0
        print(f'bridge HEARTBEAT: {beats} in {sim_s:.1f} sim s ({time.monotonic() - t:.1f} '
              'wall s)')
        assert abs(beats - sim_s) <= 2, (beats, sim_s)  # 1 Hz of sim time, not of wall time
        assert probe.states[-1].link_alive

        first = len(probe.states)
        cut = vehicle.silence()
        wall_cut = clock.wall0 + cut / clock.SPEED
        probe.wait(lambda: any(not s.link_alive for s in probe.states[first:]), 15,
                   'link lost')
        lost, wall_lost = clock.now(), time.monotonic()
        print(f'link lost {lost - cut:.2f} sim s ({wall_lost - wall_cut:.2f} wall s) after the '
              f'last HEARTBEAT; link_timeout {link_timeout} s')
        # on sim time: link_timeout sim s after (plus ticks and delivery, x5); on the steady
        # clock it would have taken link_timeout wall s = 15 sim s
        assert link_timeout - 0.5 < lost - cut < link_timeout + 3.0, lost - cut
        assert wall_lost - wall_cut < 0.6 * link_timeout, wall_lost - wall_cut
        line = bridge.wait_for('link to the vehicle lost', 5)
        m = re.search(r'no HEARTBEAT for ([0-9.]+) s', line)
        assert link_timeout <= float(m.group(1)) < link_timeout + 1.0, m.group(0)
    finally:
        vehicle.close()
        clock.close()
        probe.close()
    assert bridge.stop() == 0, bridge.output
    assert 'Traceback' not in bridge.output
