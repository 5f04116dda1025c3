"""
Replay of a recorded log: its messages published as serialized bytes with their QoS and timing.

Each topic is offered the QoS recorded in its `offered_qos_profiles` (rosbag2's
adapt_offer_to_recorded_offers: the recorded profile when all publishers agreed, else the
default), so latched topics stay latched. Departure from rosbag2: volatile topics get a
history depth of at least 1000, so a fast replay into a slow subscriber does not overwrite
unacknowledged reliable samples; transient_local topics keep their recorded depth, so late
joiners get exactly what they got from the original publisher. A damaged or truncated file is
replayed up to the damage, then the error (with its byte offset) is printed and the exit code
is 2. The command line (`risouav replay FILE`) is risouav_bridge.cli.replay.
"""

import dataclasses
import time

import numpy as np
from rclpy.duration import Duration
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                       ReliabilityPolicy)
from risouav_planner.errors import RisouavError
from rosgraph_msgs.msg import Clock

from risouav_bridge.log.mcap_schema import default_qos, import_type

_COMPAT_KEYS = ('reliability', 'durability', 'deadline', 'liveliness',
                'liveliness_lease_duration')


def replay_qos(offers):
    """Pick the QoS dict to offer on replay from the recorded offers of a topic."""
    if offers and all(all(o[k] == offers[0][k] for k in _COMPAT_KEYS) for o in offers):
        qos = dict(offers[0])
    else:
        qos = default_qos()
    if qos['durability'] != 'transient_local':
        qos['history'] = 'keep_last'
        qos['depth'] = max(int(qos['depth']), 1000)
    elif qos['history'] != 'keep_last':
        qos['history'] = 'keep_last'
        qos['depth'] = max(int(qos['depth']), 1)
    return qos


def parse_remaps(items):
    """['a:=b', ...] -> {'/a': '/b'} (names made absolute)."""
    out = {}
    for item in items or []:
        if ':=' not in item:
            raise RisouavError(f'remap {item!r} is not FROM:=TO', '--remap')
        src, dst = item.split(':=', 1)
        out['/' + src.lstrip('/')] = '/' + dst.lstrip('/')
    return out


# the time a record is played at: when the recorder received it, or when it was published
ORDERS = {'receive': lambda r: r.log_time, 'publish': lambda r: r.publish_time or r.log_time}


def on_recorded_clock(records, clock_records):
    """
    Return the records with publish times on the recorded /clock (a sim-time mission's time).

    A mission flown with `risouav mission --speed F` stamps its messages in sim time (the
    /clock risouav_sim publishes), while DDS publish times are wall time. Each /clock message
    was recorded with its own wall publish time: interpolating between them maps any wall
    publish time onto sim time, monotonically (the order of the records is kept). Without
    /clock records (a real-time recording, stamps on the system clock) the records are
    returned unchanged.
    """
    pairs = sorted((r.publish_time, _clock_ns(r.data)) for r in clock_records
                   if r.publish_time)
    if len(pairs) < 2:
        return records
    # relative to the first pair: ns since 1970 are beyond float64's 53 bits
    w0, s0 = pairs[0]
    wall = np.array([p[0] - w0 for p in pairs], dtype=np.float64)
    sim = np.array([p[1] - s0 for p in pairs], dtype=np.float64)
    pub = np.array([(r.publish_time or r.log_time) - w0 for r in records], dtype=np.float64)
    mapped = np.interp(pub, wall, sim)
    # outside the recorded clock: extrapolated at its mean rate
    rate = (sim[-1] - sim[0]) / max(wall[-1] - wall[0], 1.0)
    mapped = np.where(pub < wall[0], sim[0] - (wall[0] - pub) * rate, mapped)
    mapped = np.where(pub > wall[-1], sim[-1] + (pub - wall[-1]) * rate, mapped)
    return [dataclasses.replace(r, publish_time=s0 + int(round(t)))
            for r, t in zip(records, mapped)]


def _clock_ns(data):
    """Return the ns of a CDR rosgraph_msgs/Clock (int32 sec, uint32 nanosec after the header)."""
    sec = int.from_bytes(data[4:8], 'little' if data[1] == 1 else 'big', signed=True)
    nanosec = int.from_bytes(data[8:12], 'little' if data[1] == 1 else 'big')
    return sec * 1_000_000_000 + nanosec


def select(records, start, duration, order='receive'):
    """Sort records by `order` time; keep [first + start, first + start + duration)."""
    stamp = ORDERS[order]
    records = sorted(records, key=stamp)
    if not records:
        return records, 0
    t0 = stamp(records[0]) + int(start * 1e9)
    t1 = t0 + int(duration * 1e9) if duration > 0 else None
    return [r for r in records if stamp(r) >= t0 and (t1 is None or stamp(r) < t1)], t0


def _to_rclpy_qos(qos):
    def dur(d):
        ns = int(d['sec']) * 1_000_000_000 + int(d['nsec'])
        return Duration(nanoseconds=0 if ns >= 9223372036854775807 else ns)

    def policy(enum, name):
        return getattr(enum, str(name).upper(), enum.SYSTEM_DEFAULT)
    return QoSProfile(
        history=policy(HistoryPolicy, qos['history']), depth=int(qos['depth']),
        reliability=policy(ReliabilityPolicy, qos['reliability']),
        durability=policy(DurabilityPolicy, qos['durability']),
        deadline=dur(qos['deadline']), lifespan=dur(qos['lifespan']),
        liveliness=policy(LivelinessPolicy, qos['liveliness']),
        liveliness_lease_duration=dur(qos['liveliness_lease_duration']))


def create_publishers(node, channels, remaps=None):
    """One publisher per recorded channel, with the QoS replay_qos picks: {topic: publisher}."""
    remaps = remaps or {}
    return {topic: node.create_publisher(import_type(info.type_name), remaps.get(topic, topic),
                                         _to_rclpy_qos(replay_qos(info.offered_qos)))
            for topic, info in channels.items()}


def wait_for_subscribers(pubs, timeout):
    """Wait up to timeout s until every publisher has a subscriber; return whether all do."""
    deadline = time.monotonic() + timeout
    while not all(p.get_subscription_count() > 0 for p in pubs.values()):
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.05)
    return True


def play(records, t0, rate, pubs, clock_pub=None, clock_hz=0.0, order='receive'):
    """
    Publish records at their recorded spacing divided by rate, /clock in between.

    order: 'receive' (log time, as rosbag2 plays) or 'publish' (publish time: the timing the
    publishers had, without the recorder's own delays); records must be sorted by it. The
    clock never runs ahead of the next record: a replay that falls behind (a loaded machine)
    holds recorded time, so nodes on /clock never see recorded messages as late.
    """
    stamp = ORDERS[order]
    wall0 = time.monotonic()
    period = 1.0 / clock_hz if clock_hz > 0 else None
    next_clock = wall0

    def publish_clock(now, upto):
        recorded = min(t0 + int((now - wall0) * rate * 1e9), upto)
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(recorded, 1_000_000_000)
        clock_pub.publish(msg)

    for rec in records:
        target = wall0 + (stamp(rec) - t0) / 1e9 / rate
        while True:
            now = time.monotonic()
            if clock_pub is not None and now >= next_clock:
                publish_clock(now, stamp(rec))
                next_clock += period
            if now >= target:
                break
            wait = target - now
            if clock_pub is not None:
                wait = min(wait, max(next_clock - now, 0.0))
            time.sleep(wait)
        pubs[rec.channel.topic].publish(rec.data)
