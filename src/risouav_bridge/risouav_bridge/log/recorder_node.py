"""
mcap_recorder: records every topic of the graph to a rosbag2-compatible MCAP bag.

Topics are discovered while running (every `discovery_interval` s) and filtered by the
`topics` list or the `include`/`exclude` regexes. Each subscription requests the QoS that
matches all of the topic's publishers, as rosbag2 does (reliable only when every publisher is
reliable, transient_local only when every publisher is, so that latched messages are caught),
and takes raw CDR bytes: no decode/encode in the hot path. A callback takes every message
already waiting in its subscription (`take_batch`), not just the one the executor delivered, and
only appends tuples to a queue; a writer thread owns the MCAP writer, flushing at least every
`flush_interval` s. SIGINT/SIGTERM stop the spin loop, the readers are drained of what DDS
already acknowledged, and the file is finalised with its summary and metadata.yaml (exit 0).
Counts of received, written and dropped messages, and `seq_gaps` (messages missing from a
single publisher's DDS sequence numbers: lost before the callback), go to /diagnostics every
second and to stdout at exit.

With use_sim_time it records as `ros2 bag record --use-sim-time` does: each message's log time
is the node's ROS time (/clock) when its callback took it (one clock read per batch), not the
DDS reception time; the publish time stays the publisher's source timestamp. Until the first
/clock message nothing is subscribed, so nothing is stamped 0 (rosbag2 waits for /clock before
it starts recording); discovery then runs on the steady clock, not sim time.
"""

import collections
import datetime
import os
import re
import signal
import sys
import threading
import time

from rcl_interfaces.msg import ParameterDescriptor
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import InvalidHandle
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from risouav_bridge.log.mcap_io import BagWriter, ROSBAG2_CHUNK_SIZE
from risouav_bridge.log.mcap_schema import (import_type, INFINITE_DURATION,
                                            message_definition, SchemaNotFound)
from risouav_planner.ros import Diagnostics
from risouav_planner.ros.clock import ClockReceiver
from risouav_planner.ros.clock import NodeTime

_INFINITE_NS = 9223372036854775807


def qos_to_dict(qos):
    """Convert an rclpy QoSProfile to the QoS dict written to offered_qos_profiles."""
    def duration(d):
        ns = d.nanoseconds
        if ns >= _INFINITE_NS:
            return dict(INFINITE_DURATION)
        return {'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}
    return {'history': qos.history.name.lower(), 'depth': int(qos.depth),
            'reliability': qos.reliability.name.lower(),
            'durability': qos.durability.name.lower(), 'deadline': duration(qos.deadline),
            'lifespan': duration(qos.lifespan), 'liveliness': qos.liveliness.name.lower(),
            'liveliness_lease_duration': duration(qos.liveliness_lease_duration),
            'avoid_ros_namespace_conventions': bool(qos.avoid_ros_namespace_conventions)}


def request_qos(offers, depth):
    """Choose the QoS that connects to every offer (rosbag2's adapt_request_to_offers)."""
    reliable = bool(offers) and all(o.reliability == ReliabilityPolicy.RELIABLE for o in offers)
    latched = bool(offers) and all(o.durability == DurabilityPolicy.TRANSIENT_LOCAL
                                   for o in offers)
    pub_depth = max([o.depth for o in offers] + [1])
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=max(depth, pub_depth),
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                    else DurabilityPolicy.VOLATILE)), latched, pub_depth


def topic_selected(name, topics, include, exclude, include_hidden=False):
    """Whether a topic is recorded: listed (or matching include), not excluded, not hidden."""
    if not include_hidden and any(part.startswith('_') for part in name.split('/')):
        return False
    if topics:
        if name not in topics:
            return False
    elif include is not None and not include.search(name):
        return False
    return not (exclude is not None and exclude.search(name))


class SequenceGaps:
    """
    Count messages missing from the publishers' sequence numbers: drops measured, not guessed.

    DDS numbers each writer's samples 1, 2, 3, ...; on a topic with exactly one publisher a
    jump from n to n + k (k > 1) means k - 1 messages never reached the recorder (lost in DDS
    before the callback, e.g. reader history overflow); messages lost after the last one that
    arrived cannot be seen this way. Topics with several publishers
    interleave their numbers, so they are not counted (`set_single(key, False)`); a number
    that goes back (publisher restarted) only resets the count's reference.
    """

    def __init__(self):
        self.missing = 0
        self.per_key = collections.Counter()
        self._last = {}
        self._off = set()

    def set_single(self, key, single):
        """Enable (one publisher) or disable (several, or none) counting on a topic."""
        if single:
            self._off.discard(key)
        elif key not in self._off:
            self._off.add(key)
            self._last.pop(key, None)

    def see(self, key, seq):
        """Account for a received publication sequence number on topic key."""
        if key in self._off:
            return
        last = self._last.get(key)
        if last is not None and seq > last + 1:
            self.missing += seq - last - 1
            self.per_key[key] += seq - last - 1
        self._last[key] = seq


class McapRecorder(Node):
    """Discovers topics, subscribes raw with matched QoS, and hands messages to the writer."""

    def __init__(self):
        super().__init__('mcap_recorder')
        ro = {'read_only': True}
        params = {
            'output': ('', 'bag directory to create (default rosbag2_<date>-<time>)'),
            'topics': ([''], 'exact topic names to record (empty: all, filtered by regexes)'),
            'include': ('', 'regex a topic must match to be recorded (empty: all)'),
            'exclude': ('', 'regex of topics not to record'),
            'include_hidden': (False, 'also record hidden topics (a part starting with _)'),
            'compression': ('none', 'chunk compression: none or zstd'),
            'chunk_size': (ROSBAG2_CHUNK_SIZE, 'chunk size before compression, bytes'),
            'max_bag_size': (0, 'split after this many bytes (0: never)'),
            'max_bag_duration': (0.0, 'split after this many seconds (0: never)'),
            'flush_interval': (1.0, 'longest time between flushes to disk, s'),
            'discovery_interval': (0.2, 'period of topic discovery, s'),
            'queue_size': (1000000, 'messages buffered for the writer before dropping'),
            'subscription_depth': (1000, 'minimum history depth of the subscriptions'),
            'take_batch': (10000, 'most messages taken from one subscription per callback'),
            'fsync': (True, 'fsync the file after every flush'),
            'executor': ('single', 'single: rclpy executor, with publish timestamps and '
                                   'sequence numbers; events: the EventsExecutor, whose '
                                   'callbacks get no message info (publish time = receive '
                                   'time, no seq_gaps)'),
        }
        for name, (default, text) in params.items():
            self.declare_parameter(name, default, ParameterDescriptor(description=text, **ro))
        p = {name: self.get_parameter(name).value for name in params}
        output = p['output'] or datetime.datetime.now().strftime('rosbag2_%Y_%m_%d-%H_%M_%S')
        self._topics = set(t for t in p['topics'] if t)
        self._include = re.compile(p['include']) if p['include'] else None
        self._exclude = re.compile(p['exclude']) if p['exclude'] else None
        self._include_hidden = p['include_hidden']
        self._depth = int(p['subscription_depth'])
        self._queue_size = int(p['queue_size'])
        self._take_batch = max(1, int(p['take_batch']))
        if p['executor'] not in ('single', 'events'):
            raise ValueError(f"executor must be single or events, not {p['executor']!r}")
        self.executor_kind = p['executor']
        self.writer = BagWriter(
            output, compression=p['compression'], chunk_size=p['chunk_size'],
            max_bag_size=p['max_bag_size'], max_bag_duration=p['max_bag_duration'],
            flush_interval=p['flush_interval'], fsync=p['fsync'])
        self.output = self.writer.bag_dir
        self._queue = collections.deque()
        self._wake = threading.Event()
        self._stop = False
        self._subs = {}
        self._sub_keys = {}
        self._takers = {}  # topic -> [subscription, msg type, on_message]
        self._gaps = SequenceGaps()
        self._skipped = set()
        self._next_key = 0
        self.received = 0
        self.dropped = 0
        self.peak_queued = 0  # deepest the writer's queue got: how far writing lagged
        self.drained = 0  # taken from the readers at stop: how far taking lagged
        self.write_error = None
        self._thread = threading.Thread(target=self._write_loop, name='mcap_writer',
                                        daemon=True)
        self._thread.start()
        self._diag = Diagnostics(self, 'mcap_recorder')
        self._time = NodeTime(self)
        self.sim_time = self._time.simulated
        self.discover()
        # discovery is DDS's business, in wall time; sim time would run it F times as often
        self.create_timer(float(p['discovery_interval']), self.discover,
                          clock=Clock(clock_type=ClockType.STEADY_TIME) if self.sim_time
                          else None)
        self.create_timer(1.0, self._report)

    # -- discovery ---------------------------------------------------------------------------
    def discover(self):
        """Subscribe to every new topic that has publishers and passes the filters."""
        if not self._time.started():
            return  # no /clock yet: a message taken now would be logged at time 0
        self._check_publishers()
        for name, types in self.get_topic_names_and_types():
            if name in self._subs or name in self._skipped:
                continue
            if not topic_selected(name, self._topics, self._include, self._exclude,
                                  self._include_hidden):
                self._skipped.add(name)
                continue
            infos = self.get_publishers_info_by_topic(name)
            if not infos:
                continue  # wait for a publisher, so that its QoS can be matched
            type_name = types[0]
            try:
                encoding, text = message_definition(type_name)
            except SchemaNotFound as exc:
                self.get_logger().warning(f'not recording {name}: {exc}')
                self._skipped.add(name)
                continue
            offers = [i.qos_profile for i in infos]
            qos, latched, pub_depth = request_qos(offers, self._depth)
            type_hash = str(infos[0].topic_type_hash) if infos[0].topic_type_hash else ''
            if not type_hash.startswith('RIHS'):
                type_hash = ''
            key = self._next_key
            self._next_key += 1
            self._queue.append(('topic', name, type_name, encoding, text,
                                [qos_to_dict(o) for o in offers], type_hash,
                                pub_depth if latched else 0))
            msg_type = import_type(type_name)
            holder = []
            on_message, callback = self._make_callback(key, holder)
            self._subs[name] = self.create_subscription(msg_type, name, callback, qos, raw=True)
            holder.extend((self._subs[name], msg_type, on_message))
            self._takers[name] = holder
            self._sub_keys[name] = key
            self.get_logger().info(
                f'recording {name} ({type_name}, {qos.reliability.name.lower()}, '
                f'{qos.durability.name.lower()})')

    def _check_publishers(self):
        for name, sub in self._subs.items():
            self._gaps.set_single(self._sub_keys[name], sub.get_publisher_count() == 1)

    def _make_callback(self, key, holder):
        """
        Build the callbacks of topic `key`: queue the message, then drain the subscription.

        The executor delivers one message per wait; taking every further message already in
        the DDS reader history in the same call (up to `take_batch`) removes the executor's
        per-message cost, which is what limited the recorder to ~6,500 small msgs/s. Only
        tuples are appended here; the writer thread does the rest. Returns (on_message, the
        executor's callback); `holder` is filled with [subscription, msg type, on_message].
        """
        queue = self._queue
        append = queue.append
        limit = self._queue_size
        batch = self._take_batch
        gaps = self._gaps
        with_info = self.executor_kind == 'single'
        clock = self.get_clock() if self.sim_time else None

        def on_message(data, info):  # two parameters: rclpy then passes the message info
            # sim time: the whole batch is logged at the node's time of this callback
            stamp = clock.now().nanoseconds if clock is not None else None
            if info is None:
                now = time.time_ns() if stamp is None else stamp
                info = {'received_timestamp': now, 'source_timestamp': now}
            n = 0
            dropped = 0
            handle = holder[0].handle if holder else None
            while True:
                n += 1
                seq = info.get('publication_sequence_number') or 0
                if seq:
                    gaps.see(key, seq)
                if len(queue) >= limit:
                    dropped += 1
                else:
                    append((key, info['received_timestamp'] if stamp is None else stamp,
                            info['source_timestamp'], seq, data))
                if handle is None or n >= batch:
                    break
                try:
                    with handle:
                        taken = handle.take_message(holder[1], True)
                except InvalidHandle:  # destroyed while closing
                    break
                if taken is None:
                    break
                data, info = taken
                if not with_info:
                    now = time.time_ns() if stamp is None else stamp
                    info = {'received_timestamp': now, 'source_timestamp': now}
            self.received += n
            self.dropped += dropped
        return on_message, (on_message if with_info else (lambda data: on_message(data, None)))

    # -- writing -----------------------------------------------------------------------------
    def _write_loop(self):
        writer = self.writer
        queue = self._queue
        keys = {}
        try:
            while True:
                stop = self._stop
                if len(queue) > self.peak_queued:
                    self.peak_queued = len(queue)
                while queue:
                    item = queue.popleft()
                    if item[0] == 'topic':
                        keys[len(keys)] = writer.add_topic(
                            item[1], item[2], item[3], item[4], item[5], item[6],
                            latched_depth=item[7])
                        continue
                    key, recv, sent, seq, data = item
                    writer.write(keys[key], recv, sent, data, seq)
                writer.maybe_flush()
                if stop:
                    break
                time.sleep(0.002)
        except Exception as exc:  # a failing disk must be said, not swallowed
            self.write_error = exc
            print(f'mcap_recorder: writing failed: {exc}', file=sys.stderr, flush=True)
            while not self._stop:  # and must not fill the memory: what arrives now is dropped
                for _ in range(len(queue)):
                    queue.popleft()
                    self.dropped += 1
                time.sleep(0.1)

    def stats(self):
        """Return the counts of received, written and dropped messages."""
        return {'received': self.received, 'written': self.writer.written,
                'dropped': self.dropped + len(self._queue) * (self.write_error is not None),
                'seq_gaps': self._gaps.missing, 'queued': len(self._queue),
                'peak_queued': self.peak_queued, 'drained': self.drained,
                'topics': self._next_key}

    def _report(self):
        s = self.stats()
        level = 'ok' if not (s['dropped'] or s['seq_gaps'] or self.write_error) else 'warn'
        text = f'recording to {self.output}'
        if self.write_error is not None:
            level, text = 'error', f'writing failed, recording stopped: {self.write_error}'
        self._diag.report(level, text, file=self.output, **s)

    def drain(self, timeout=2.0):
        """
        Take what the DDS readers already hold before closing; returns the messages taken.

        Messages acknowledged by DDS but not yet delivered to a callback are in the readers'
        histories: stopping without taking them would lose them. Bounded by `timeout` (publishers
        still running), well inside launch's 5 s between SIGINT and SIGTERM.
        """
        deadline = time.monotonic() + timeout
        taken = 0
        busy = True
        while busy and time.monotonic() < deadline:
            busy = False
            for sub, msg_type, on_message in list(self._takers.values()):
                before = self.received
                try:
                    with sub.handle:
                        first = sub.handle.take_message(msg_type, True)
                except InvalidHandle:
                    continue
                if first is None:
                    continue
                data, info = first
                if self.executor_kind != 'single':
                    info = None
                on_message(data, info)
                taken += self.received - before
                busy = True
        return taken

    def close(self):
        """Drain the readers, stop subscriptions and the writer, finalise the bag; stats."""
        self.drained += self.drain()
        for sub in self._subs.values():
            self.destroy_subscription(sub)
        self._subs.clear()
        self._takers.clear()
        self._stop = True
        self._thread.join()
        self._time.close()
        if self.write_error is None:
            self.writer.close()
        return self.stats()


def main(args=None):
    """Entry point of the mcap_recorder executable."""
    stop = threading.Event()

    def on_signal(signum, frame):
        stop.set()  # the spin loop below notices within its 0.1 s wait

    # rclpy's own handlers would shut the context down under the executor (and, with the
    # EventsExecutor, not end spin()); ours only ask the loop to stop, so that the readers
    # can still be drained and the bag finalised while the context is valid.
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = clock = None
    code = 0
    try:
        node = McapRecorder()
        # the EventsExecutor takes every subscription's messages, whatever its callback group
        clock = ClockReceiver(node) if node.executor_kind != 'events' else None
        if node.executor_kind == 'events':
            executor = EventsExecutor()
        else:
            executor = SingleThreadedExecutor()
        executor.add_node(node)
        print(f'mcap_recorder: ready, recording to {node.output}', flush=True)
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:  # a recorder that cannot start says why and exits non-zero
        print(f'mcap_recorder: fatal: {exc}', file=sys.stderr, flush=True)
        code = 1
    finally:
        if node is not None:
            s = node.close()
            print(f"mcap_recorder: received {s['received']} written {s['written']} "
                  f"dropped {s['dropped']} seq_gaps {s['seq_gaps']} drained {s['drained']} "
                  f"peak_queued {s['peak_queued']} topics {s['topics']} -> {node.output}",
                  flush=True)
            if node.write_error is not None or s['dropped']:
                code = code or 3
            if clock is not None:
                clock.close()
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    os._exit(main())
