"""
rosbag2-compatible MCAP writing, linear-scan reading and recovery (no rclpy import).

Writing (`BagWriter`): a rosbag2 bag directory `<bag>/` holding `<bag>_0.mcap`, `<bag>_1.mcap`,
... and `metadata.yaml` (version 9, as Jazzy writes it). Every file has profile `ros2`, `cdr`
messages, `ros2msg` schemas, channel metadata `offered_qos_profiles` (and `topic_type_hash`
when known), and at close the `rosbag2` metadata record rosbag2 writes. Chunks are 768 KiB
(rosbag2's default) with no compression or zstd; the chunk in progress is finalised, flushed
and fsync'ed at least every `flush_interval` seconds, so a killed writer loses at most that
much. Unlike rosbag2's default preset, chunk CRCs are on (rosbag2's `resilient` preset) so that
a damaged chunk is detected rather than decoded into garbage. Files split by size or duration;
the retained messages of latched (transient_local) topics are repeated into each new file.

Reading (`iter_file`, `read_log`) never trusts the summary: it scans records from the start,
so that a file without footer (killed writer) yields every complete chunk, and a corrupt or
truncated file yields everything before the damage and then raises `McapCorrupt` naming the
byte offset and what was wrong. `recover` rewrites such files into a valid bag.
"""

import collections
import dataclasses
import os
import struct
import time
import zlib

import lz4.frame
from mcap.writer import CompressionType, Writer
from risouav_planner.errors import RisouavError
import yaml
import zstandard

from risouav_bridge.log.mcap_schema import qos_profiles_from_yaml, qos_profiles_to_yaml

MAGIC = b'\x89MCAP0\r\n'
ROSBAG2_CHUNK_SIZE = 768 * 1024
METADATA_VERSION = 9
OPCODES = {1: 'header', 2: 'footer', 3: 'schema', 4: 'channel', 5: 'message', 6: 'chunk',
           7: 'message index', 8: 'chunk index', 9: 'attachment', 10: 'attachment index',
           11: 'statistics', 12: 'metadata', 13: 'metadata index', 14: 'summary offset',
           15: 'data end'}
LIBRARY = 'risouav mcap_recorder (mcap-python)'


class McapCorrupt(RisouavError):
    """A file is damaged or truncated at `offset`; everything before it was readable."""

    def __init__(self, path, offset, what):
        self.path = path
        self.offset = offset
        self.what = what
        super().__init__(f'at byte offset {offset}: {what}', str(path))


@dataclasses.dataclass
class ChannelInfo:
    """One MCAP channel with its schema: a recorded topic."""

    id: int
    topic: str
    type_name: str
    message_encoding: str
    schema_encoding: str
    schema_text: str
    metadata: dict

    @property
    def offered_qos(self):
        """Return the offered QoS profiles (list of dicts) recorded for this topic."""
        return qos_profiles_from_yaml(self.metadata.get('offered_qos_profiles', ''))


@dataclasses.dataclass
class Record:
    """A message as recorded: channel, receive (log) and publish time in ns, CDR bytes."""

    channel: ChannelInfo
    log_time: int
    publish_time: int
    sequence: int
    data: bytes


class _Cursor:
    """Bounds-checked little-endian reads of a record body, for clear errors."""

    def __init__(self, buf, base, what):
        self.buf = buf
        self.pos = 0
        self.base = base
        self.what = what

    def take(self, n, field):
        if self.pos + n > len(self.buf):
            raise ValueError(f'{self.what} record at offset {self.base}: field {field} '
                             f'needs {n} bytes but only {len(self.buf) - self.pos} remain')
        out = self.buf[self.pos:self.pos + n]
        self.pos += n
        return out

    def u16(self, field):
        return struct.unpack('<H', self.take(2, field))[0]

    def u32(self, field):
        return struct.unpack('<I', self.take(4, field))[0]

    def u64(self, field):
        return struct.unpack('<Q', self.take(8, field))[0]

    def string(self, field):
        return bytes(self.take(self.u32(field), field)).decode('utf-8')

    def string_map(self, field):
        size = self.u32(field)
        inner = _Cursor(self.take(size, field), self.base, self.what)
        out = {}
        while inner.pos < len(inner.buf):
            key = inner.string(field + ' key')
            out[key] = inner.string(field + ' value')
        return out


def _decompress(compression, data, size, where):
    if compression == '':
        return bytes(data)
    if compression == 'zstd':
        try:
            return zstandard.ZstdDecompressor().decompress(bytes(data), max_output_size=size)
        except zstandard.ZstdError as exc:
            raise ValueError(f'{where}: zstd data does not decompress ({exc})')
    if compression == 'lz4':
        try:
            return lz4.frame.decompress(bytes(data))
        except RuntimeError as exc:
            raise ValueError(f'{where}: lz4 data does not decompress ({exc})')
    raise ValueError(f'{where}: unsupported chunk compression {compression!r}')


class _Scan:
    """State of one linear scan: schemas and channels seen so far."""

    def __init__(self, path):
        self.path = str(path)
        self.schemas = {}
        self.channels = {}
        self.header = None
        self.footer = False
        self.metadata = {}

    def channel_info(self, channel_id, offset):
        info = self.channels.get(channel_id)
        if info is None:
            raise ValueError(f'message record at offset {offset} names channel {channel_id} '
                             'which no earlier channel record defines')
        return info

    def handle(self, opcode, body, offset, in_chunk=None):
        """Parse one record; yields Records for messages (and chunk contents)."""
        name = OPCODES.get(opcode, f'opcode 0x{opcode:02x}')
        cur = _Cursor(body, offset, name)
        if opcode == 5:
            channel_id = cur.u16('channel_id')
            sequence = cur.u32('sequence')
            log_time = cur.u64('log_time')
            publish_time = cur.u64('publish_time')
            yield Record(self.channel_info(channel_id, offset), log_time, publish_time,
                         sequence, bytes(body[cur.pos:]))
        elif opcode == 3:
            schema_id = cur.u16('id')
            sname = cur.string('name')
            encoding = cur.string('encoding')
            data = bytes(cur.take(cur.u32('data'), 'data'))
            self.schemas[schema_id] = (sname, encoding, data.decode('utf-8', 'replace'))
        elif opcode == 4:
            channel_id = cur.u16('id')
            schema_id = cur.u16('schema_id')
            topic = cur.string('topic')
            encoding = cur.string('message_encoding')
            meta = cur.string_map('metadata')
            sname, sencoding, stext = self.schemas.get(schema_id, ('', '', ''))
            if schema_id and schema_id not in self.schemas:
                raise ValueError(f'channel record at offset {offset} for {topic} names schema '
                                 f'{schema_id} which no earlier schema record defines')
            self.channels[channel_id] = ChannelInfo(
                channel_id, topic, sname, encoding, sencoding, stext, meta)
        elif opcode == 6:
            if in_chunk is not None:
                raise ValueError(f'chunk record nested in the chunk at offset {in_chunk}')
            cur.u64('message_start_time')
            cur.u64('message_end_time')
            size = cur.u64('uncompressed_size')
            crc = cur.u32('uncompressed_crc')
            compression = cur.string('compression')
            records = cur.take(cur.u64('records'), 'records')
            data = _decompress(compression, records, size, f'chunk at offset {offset}')
            if len(data) != size:
                raise ValueError(f'chunk at offset {offset}: {len(data)} bytes after '
                                 f'decompression, header says {size}')
            if crc and zlib.crc32(data) != crc:
                raise ValueError(f'chunk at offset {offset}: CRC mismatch (records damaged)')
            pos = 0
            while pos < len(data):
                if pos + 9 > len(data):
                    raise ValueError(f'chunk at offset {offset}: record header at +{pos} '
                                     'is cut off')
                inner_op, length = struct.unpack_from('<BQ', data, pos)
                if pos + 9 + length > len(data):
                    raise ValueError(f'chunk at offset {offset}: record at +{pos} declares '
                                     f'{length} bytes, past the chunk end')
                body = memoryview(data)[pos + 9:pos + 9 + length]
                yield from self.handle(inner_op, body, offset, in_chunk=offset)
                pos += 9 + length
        elif opcode == 1:
            self.header = (cur.string('profile'), cur.string('library'))
        elif opcode == 2:
            self.footer = True
        elif opcode == 12:
            mname = cur.string('name')
            self.metadata[mname] = cur.string_map('metadata')


def iter_file(path, scan=None):
    """
    Yield every Record of one MCAP file in file order, by linear scan.

    Raises McapCorrupt (after yielding everything before it) when the file is damaged,
    truncated, or ends without footer (a writer that never finished).
    """
    path = str(path)
    scan = scan or _Scan(path)
    with open(path, 'rb') as f:
        buf = f.read()
    view = memoryview(buf)
    if len(buf) < 8 or buf[:8] != MAGIC:
        raise McapCorrupt(path, 0, 'not an MCAP file (bad or missing magic)')
    pos = 8
    end = len(buf)
    while pos < end:
        if scan.footer:
            if buf[pos:] == MAGIC:
                return
            raise McapCorrupt(path, pos, 'bytes after the footer are not the closing magic')
        if pos + 9 > end:
            raise McapCorrupt(path, pos, f'record header cut off: {end - pos} bytes left of 9 '
                              '(file truncated)')
        opcode, length = struct.unpack_from('<BQ', buf, pos)
        if opcode not in OPCODES:
            raise McapCorrupt(path, pos, f'unknown record opcode 0x{opcode:02x} '
                              '(data damaged)')
        if pos + 9 + length > end:
            raise McapCorrupt(path, pos, f'{OPCODES[opcode]} record declares {length} bytes '
                              f'but the file ends {end - pos - 9} bytes later (truncated)')
        try:
            yield from scan.handle(opcode, view[pos + 9:pos + 9 + length], pos)
        except (ValueError, UnicodeDecodeError, struct.error) as exc:
            raise McapCorrupt(path, pos, str(exc)) from None
        pos += 9 + length
    if not scan.footer:
        raise McapCorrupt(path, end, 'file ends without footer: the writer did not finish '
                          '(killed?); the data up to here is intact, run `risouav log recover`')
    raise McapCorrupt(path, end, 'file ends without the closing magic')


def bag_files(path):
    """List the MCAP files of a log: the file itself, or a bag directory's files in order."""
    path = str(path)
    if os.path.isdir(path):
        meta = os.path.join(path, 'metadata.yaml')
        if os.path.isfile(meta):
            with open(meta, encoding='utf-8') as f:
                info = yaml.safe_load(f) or {}
            rel = info.get('rosbag2_bagfile_information', {}).get('relative_file_paths', [])
            files = [os.path.join(path, os.path.basename(r)) for r in rel]
            if files and all(os.path.isfile(f) for f in files):
                return files
        files = sorted((f for f in os.listdir(path) if f.endswith('.mcap')), key=_split_index)
        if not files:
            raise RisouavError('no .mcap file in the directory', path)
        return [os.path.join(path, f) for f in files]
    if not os.path.isfile(path):
        raise RisouavError('no such file or directory', path)
    return [path]


def _split_index(name):
    stem = name[:-5]
    tail = stem.rsplit('_', 1)[-1]
    return (int(tail) if tail.isdigit() else -1, name)


@dataclasses.dataclass
class LogContents:
    """Everything readable in a log: topics, records in file order, and the problems met."""

    files: list
    channels: dict  # topic -> ChannelInfo (first seen)
    records: list
    problems: list  # McapCorrupt per damaged file
    headers: list
    size: int

    def counts(self):
        """Messages per topic."""
        out = collections.Counter(r.channel.topic for r in self.records)
        return {topic: out.get(topic, 0) for topic in self.channels}


def read_log(path, topics=None):
    """Read a file or bag directory completely; damaged files contribute what precedes damage."""
    files = bag_files(path)
    channels, records, problems, headers = {}, [], [], []
    wanted = set(topics) if topics else None
    for file in files:
        scan = _Scan(file)
        try:
            for rec in iter_file(file, scan):
                if wanted is None or rec.channel.topic in wanted:
                    records.append(rec)
        except McapCorrupt as exc:
            problems.append(exc)
        headers.append(scan.header)
        for info in scan.channels.values():
            if wanted is None or info.topic in wanted:
                channels.setdefault(info.topic, info)
    return LogContents(files, channels, records, problems, headers,
                       sum(os.path.getsize(f) for f in files))


class BagWriter:
    """
    A rosbag2 bag directory written as MCAP: topics, messages, splitting, bounded flushes.

    Not thread-safe: one thread (the recorder's writer thread) owns it.
    """

    def __init__(self, bag_dir, compression='none', chunk_size=ROSBAG2_CHUNK_SIZE,
                 max_bag_size=0, max_bag_duration=0.0, flush_interval=1.0, fsync=True,
                 ros_distro='jazzy'):
        if compression not in ('none', 'zstd'):
            raise RisouavError(f'compression must be none or zstd, not {compression!r}',
                               'BagWriter')
        if flush_interval <= 0:
            raise RisouavError('flush_interval must be > 0', 'BagWriter')
        self.bag_dir = os.path.abspath(str(bag_dir))
        if os.path.exists(self.bag_dir) and os.listdir(self.bag_dir):
            raise RisouavError('output bag directory exists and is not empty', self.bag_dir)
        os.makedirs(self.bag_dir, exist_ok=True)
        self.name = os.path.basename(self.bag_dir.rstrip('/'))
        self.compression = compression
        self.chunk_size = int(chunk_size)
        self.max_bag_size = int(max_bag_size)
        self.max_bag_duration_ns = int(max_bag_duration * 1e9)
        self.flush_interval = float(flush_interval)
        self.fsync = fsync
        self.ros_distro = ros_distro
        self.topics = []  # index -> dict(topic, type, encoding, text, qos, hash, latched)
        self.retained = {}  # latched topic index -> deque of (log, pub, seq, data)
        self.files = []  # finished file infos
        self.topic_counts = collections.Counter()
        self.written = 0
        self._closed = False
        self._open_file()

    # -- files -------------------------------------------------------------------------------
    def _open_file(self):
        index = len(self.files)
        self._rel = f'{self.name}_{index}.mcap'
        self._stream = open(os.path.join(self.bag_dir, self._rel), 'wb')
        self._writer = Writer(
            self._stream, chunk_size=self.chunk_size,
            compression=CompressionType.ZSTD if self.compression == 'zstd'
            else CompressionType.NONE)
        self._writer.start(profile='ros2', library=LIBRARY)
        self._schema_ids = {}
        self._channel_ids = {}
        self._file_counts = collections.Counter()
        self._file_start = None
        self._file_end = None
        self._pending = 0
        self._last_flush = time.monotonic()
        self._stream.flush()

    def _finish_file(self):
        info = self._file_info()
        self._writer.add_metadata('rosbag2', {
            'serialized_metadata': yaml.safe_dump(self._bag_info([info]), sort_keys=False),
            'ROS_DISTRO': self.ros_distro})
        self._writer.finish()
        self._stream.flush()
        if self.fsync:
            os.fsync(self._stream.fileno())
        self._stream.close()
        self.files.append(info)

    def _file_info(self):
        start = self._file_start or 0
        return {'path': self._rel,
                'starting_time': {'nanoseconds_since_epoch': start},
                'duration': {'nanoseconds': (self._file_end or start) - start},
                'message_count': sum(self._file_counts.values()),
                'counts': dict(self._file_counts)}

    def _channel(self, key):
        cid = self._channel_ids.get(key)
        if cid is None:
            t = self.topics[key]
            sid = self._schema_ids.get(t['type'])
            if sid is None:
                sid = self._writer.register_schema(
                    t['type'], t['schema_encoding'], t['schema_text'].encode('utf-8'))
                self._schema_ids[t['type']] = sid
            meta = {'offered_qos_profiles': qos_profiles_to_yaml(t['qos'])}
            if t['type_hash']:
                meta['topic_type_hash'] = t['type_hash']
            cid = self._writer.register_channel(t['topic'], 'cdr', sid, meta)
            self._channel_ids[key] = cid
        return cid

    # -- public ------------------------------------------------------------------------------
    def add_topic(self, topic, type_name, schema_encoding, schema_text, offered_qos,
                  type_hash='', latched_depth=0):
        """Declare a topic; returns its key for write(). latched_depth > 0: repeat on split."""
        self.topics.append({'topic': topic, 'type': type_name,
                            'schema_encoding': schema_encoding, 'schema_text': schema_text,
                            'qos': list(offered_qos), 'type_hash': type_hash or ''})
        key = len(self.topics) - 1
        if latched_depth > 0:
            self.retained[key] = collections.deque(maxlen=int(latched_depth))
        return key

    def write(self, key, log_time, publish_time, data, sequence=0):
        """Append one serialized message; splits the file first when a limit is reached."""
        if self._file_start is not None and (
                (self.max_bag_size and self._size_estimate() >= self.max_bag_size) or
                (self.max_bag_duration_ns and
                 log_time - self._file_start >= self.max_bag_duration_ns)):
            self.split()
        self._add(key, log_time, publish_time, data, sequence)
        self.topic_counts[key] += 1
        self.written += 1
        if key in self.retained:
            self.retained[key].append((log_time, publish_time, sequence, data))

    def _add(self, key, log_time, publish_time, data, sequence):
        cid = self._channel(key)
        self._writer.add_message(cid, log_time, data, publish_time, sequence & 0xFFFFFFFF)
        self._pending += len(data) + 31
        self._file_counts[self.topics[key]['topic']] += 1
        if self._file_start is None or log_time < self._file_start:
            self._file_start = log_time
        if self._file_end is None or log_time > self._file_end:
            self._file_end = log_time
        if self._pending > self.chunk_size:
            self._pending = 0  # the library finalised the chunk

    def _size_estimate(self):
        return self._stream.tell() + self._pending

    def split(self):
        """Close the current file and continue in the next, repeating latched messages."""
        self._finish_file()
        self._open_file()
        for key, kept in self.retained.items():
            for log_time, publish_time, sequence, data in kept:
                self._add(key, log_time, publish_time, data, sequence)

    def maybe_flush(self, now=None):
        """Flush when flush_interval has passed since the last flush; True if it flushed."""
        now = time.monotonic() if now is None else now
        if now - self._last_flush >= self.flush_interval:
            self.flush()
            return True
        return False

    def flush(self):
        """Finalise the chunk in progress, write it out and fsync: it survives a SIGKILL."""
        self._writer.flush()
        if self.fsync:
            os.fsync(self._stream.fileno())
        self._pending = 0
        self._last_flush = time.monotonic()

    def close(self):
        """Finish the file with its summary and write metadata.yaml; idempotent."""
        if self._closed:
            return
        self._closed = True
        self._finish_file()
        write_metadata_yaml(self.bag_dir, self._bag_info(self.files))

    def _bag_info(self, files):
        starts = [f['starting_time']['nanoseconds_since_epoch'] for f in files
                  if f['message_count']]
        ends = [f['starting_time']['nanoseconds_since_epoch'] + f['duration']['nanoseconds']
                for f in files if f['message_count']]
        start = min(starts) if starts else 0
        counts = collections.Counter()
        for f in files:
            counts.update(f['counts'])
        topics = []
        for t in self.topics:
            topics.append({'topic_metadata': {
                'name': t['topic'], 'type': t['type'], 'serialization_format': 'cdr',
                'offered_qos_profiles': t['qos'], 'type_description_hash': t['type_hash']},
                'message_count': counts.get(t['topic'], 0)})
        return bag_info_dict(files, start, (max(ends) - start) if ends else 0, topics,
                             self.ros_distro)


def bag_info_dict(files, start, duration, topics, ros_distro='jazzy'):
    """Build the rosbag2_bagfile_information mapping of metadata.yaml (version 9)."""
    return {
        'version': METADATA_VERSION,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': int(duration)},
        'starting_time': {'nanoseconds_since_epoch': int(start)},
        'message_count': int(sum(f['message_count'] for f in files)),
        'topics_with_message_count': topics,
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [f['path'] for f in files],
        'files': [{k: f[k] for k in ('path', 'starting_time', 'duration', 'message_count')}
                  for f in files],
        'custom_data': {},
        'ros_distro': ros_distro,
    }


def write_metadata_yaml(bag_dir, info):
    """Write <bag_dir>/metadata.yaml atomically."""
    tmp = os.path.join(bag_dir, 'metadata.yaml.tmp')
    with open(tmp, 'w', encoding='utf-8') as f:
        yaml.safe_dump({'rosbag2_bagfile_information': info}, f, sort_keys=False)
    os.replace(tmp, os.path.join(bag_dir, 'metadata.yaml'))


def recover(path, out_dir, compression='none'):
    """
    Rewrite a killed or damaged log into a valid bag directory `out_dir`.

    Every message readable by linear scan (all complete chunks) is kept with its times and
    sequence; schemas, channels and QoS metadata are carried over. Returns (LogContents of
    the input, number of messages written).
    """
    log = read_log(path)
    writer = BagWriter(out_dir, compression=compression, fsync=True,
                       flush_interval=3600.0)
    keys = {}
    try:
        for info in log.channels.values():
            latched = any(q.get('durability') == 'transient_local' for q in info.offered_qos)
            keys[info.topic] = writer.add_topic(
                info.topic, info.type_name, info.schema_encoding, info.schema_text,
                info.offered_qos, info.metadata.get('topic_type_hash', ''),
                latched_depth=1 if latched else 0)
        for rec in log.records:
            writer.write(keys[rec.channel.topic], rec.log_time, rec.publish_time, rec.data,
                         rec.sequence)
    finally:
        writer.close()
    return log, writer.written
