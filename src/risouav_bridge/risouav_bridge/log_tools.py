"""
`risouav log info|export|plot|recover|reproduce FILE`: inspect, decode, plot, repair, re-plan.

All commands accept an MCAP file or a rosbag2 bag directory and read it by linear scan, so
they work on a file a killed recorder left behind (its problem is reported with its offset).
Decoding uses the schemas stored in the file (mcap_ros2), not the installed packages.
"""

import argparse
import csv
import json
import math
import os
import sys

from risouav_bridge.mcap_io import read_log, recover
from risouav_planner.errors import RisouavError


def log_summary(log):
    """Summarise a LogContents: topics, types, counts, rates, duration, size, problems."""
    times = [r.log_time for r in log.records]
    start, end = (min(times), max(times)) if times else (0, 0)
    duration = (end - start) / 1e9
    counts = log.counts()
    topics = []
    for topic, info in sorted(log.channels.items()):
        n = counts.get(topic, 0)
        qos = info.offered_qos
        topics.append({
            'topic': topic, 'type': info.type_name, 'count': n,
            'rate_hz': n / duration if duration > 0 else 0.0,
            'durability': qos[0]['durability'] if qos else '',
            'reliability': qos[0]['reliability'] if qos else ''})
    return {'files': [os.path.basename(f) for f in log.files], 'size_bytes': log.size,
            'messages': len(log.records), 'start_ns': start, 'end_ns': end,
            'duration_s': duration, 'topics': topics,
            'profile': [h[0] if h else None for h in log.headers],
            'problems': [{'file': p.path, 'offset': p.offset, 'what': p.what}
                         for p in log.problems]}


def _print_info(s):
    print(f"files:     {', '.join(s['files'])}")
    print(f"size:      {s['size_bytes']} B")
    print(f"duration:  {s['duration_s']:.3f} s")
    print(f"messages:  {s['messages']}")
    width = max([len(t['topic']) for t in s['topics']] + [5])
    twidth = max([len(t['type']) for t in s['topics']] + [4])
    print(f"{'topic':<{width}}  {'type':<{twidth}}  {'count':>8}  {'rate/Hz':>9}  qos")
    for t in s['topics']:
        print(f"{t['topic']:<{width}}  {t['type']:<{twidth}}  {t['count']:>8}  "
              f"{t['rate_hz']:>9.2f}  {t['reliability']}/{t['durability']}")
    for p in s['problems']:
        print(f"problem:   {p['file']} at byte offset {p['offset']}: {p['what']}")


class Decoder:
    """Decodes CDR messages of a log with the schemas stored in it."""

    def __init__(self):
        from mcap_ros2.decoder import DecoderFactory
        self._factory = DecoderFactory()
        self._decoders = {}

    def decode(self, rec):
        """Decode one Record into a mcap_ros2 dynamic message object."""
        info = rec.channel
        fn = self._decoders.get(info.topic)
        if fn is None:
            from mcap.records import Schema
            schema = Schema(id=1, name=info.type_name, encoding=info.schema_encoding,
                            data=info.schema_text.encode('utf-8'))
            fn = self._factory.decoder_for(info.message_encoding, schema)
            if fn is None:
                raise RisouavError(f'cannot decode {info.message_encoding} messages',
                                   info.topic)
            self._decoders[info.topic] = fn
        return fn(rec.data)


def to_plain(obj):
    """Turn a decoded message into dicts, lists and scalars (bytes become lists of ints)."""
    if hasattr(obj, '__slots__'):
        return {k: to_plain(getattr(obj, k)) for k in obj.__slots__}
    if isinstance(obj, (list, tuple)):
        return [to_plain(v) for v in obj]
    if isinstance(obj, (bytes, bytearray)):
        return list(obj)
    if isinstance(obj, float) and not math.isfinite(obj):
        return str(obj)
    return obj


def flatten(d, prefix=''):
    """Nested dict -> {'a.b.c': scalar}; lists become JSON text in one column."""
    out = {}
    for k, v in d.items():
        key = f'{prefix}{k}'
        if isinstance(v, dict):
            out.update(flatten(v, key + '.'))
        elif isinstance(v, list):
            out[key] = json.dumps(v)
        else:
            out[key] = v
    return out


def export(log, topic, fmt, stream):
    """Write one topic decoded, one row/line per message; returns the count."""
    if topic not in log.channels:
        raise RisouavError(f'no topic {topic} in the log (topics: '
                           f'{", ".join(sorted(log.channels))})', 'export')
    decoder = Decoder()
    writer = None
    n = 0
    for rec in log.records:
        if rec.channel.topic != topic:
            continue
        row = {'log_time': rec.log_time, 'publish_time': rec.publish_time}
        plain = to_plain(decoder.decode(rec))
        if fmt == 'jsonl':
            row['message'] = plain
            stream.write(json.dumps(row) + '\n')
        else:
            row.update(flatten(plain))
            if writer is None:
                writer = csv.DictWriter(stream, fieldnames=list(row))
                writer.writeheader()
            writer.writerow(row)
        n += 1
    return n


def _series(log, topic, fn):
    decoder = Decoder()
    t, v = [], []
    for rec in log.records:
        if rec.channel.topic.lstrip('/') == topic:
            t.append(rec.log_time / 1e9)
            v.append(fn(decoder.decode(rec)))
    return t, v


def plot(log, out_dir):
    """Write speed_snr.png, fig6d_path.png and fig7b_snr_slots.png; returns their paths."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    os.makedirs(out_dir, exist_ok=True)
    times = [r.log_time for r in log.records]
    t0 = min(times) / 1e9 if times else 0.0
    written = []

    ts, speed = _series(log, 'vehicle_state', lambda m: math.sqrt(
        m.velocity.x ** 2 + m.velocity.y ** 2 + m.velocity.z ** 2))
    tq, snr = _series(log, 'link_quality', lambda m: (m.snr_db, m.snr_min_db))
    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    ax1.plot([t - t0 for t in ts], speed, 'b-')
    ax1.set_ylabel('UAV speed (m/s)')
    ax1.set_title('Vehicle speed and link SNR over the flight')
    ax2.plot([t - t0 for t in tq], [s[0] for s in snr], 'g-', label='SNR at the MT')
    if snr:
        ax2.axhline(snr[0][1], color='r', linestyle='--', label='SNR_min')
    ax2.set_ylabel('SNR (dB)')
    ax2.set_xlabel('time since start of log (s)')
    ax2.legend(loc='best')
    path = os.path.join(out_dir, 'speed_snr.png')
    fig.savefig(path, dpi=100)
    plt.close(fig)
    written.append(path)

    # Fig. 6(d) and 7(b), drawn as `risouav mission` draws them
    from risouav_bridge.mission_figures import draw_fig6d, draw_fig7b
    tsp, ref = _series(log, 'setpoint', lambda m: (
        m.position.x, m.position.y, m.position.z, m.segment, m.slot))
    _, flown = _series(log, 'vehicle_pose', lambda m: (
        m.pose.position.x, m.pose.position.y, m.pose.position.z))
    if not flown:
        _, flown = _series(log, 'vehicle_state', lambda m: (
            m.position.x, m.position.y, m.position.z))
    _, tube = _series(log, 'tube_path', lambda m: [(s.center.x, s.center.y, s.center.z)
                                                   for s in m.spheres])
    tmt, mt = _series(log, 'ambulance/state', lambda m: (m.position.x, m.position.y,
                                                         m.finished))
    arrived = next((t for t, m in zip(tmt, mt) if m[2]), None)
    mt = [m[:2] for m in mt]
    written.append(draw_fig6d(os.path.join(out_dir, 'fig6d_path.png'), flown,
                              [r[:3] for r in ref], mt, tube[-1] if tube else None))
    _, los = _series(log, 'link_quality', lambda m: m.los_bsru and m.los_rumt)
    written.append(draw_fig7b(os.path.join(out_dir, 'fig7b_snr_slots.png'),
                              slot_minima(tsp, [r[3:] for r in ref], tq,
                                          [s[0] for s in snr], los, arrived),
                              snr[0][1] if snr else None))
    return written


def slot_minima(t_setpoints, labels, t_link, snr_db, los, until=None):
    """
    Per trajectory slot, the minimum SNR and whether LoS held, from a recorded flight.

    A link sample belongs to the slot (segment, slot) of the setpoint in force when it was
    received; slots of segment 0 (the start pose) and samples after `until` (the ambulance's
    arrival: the UAV lands) are left out. Returns dicts in slot order.
    """
    import bisect
    out = {}
    for t, s, ok in zip(t_link, snr_db, los):
        if until is not None and t > until:
            break
        i = bisect.bisect_right(t_setpoints, t) - 1
        if i < 0 or labels[i][0] < 1:
            continue
        cur = out.setdefault(tuple(labels[i]), {'k': labels[i][0], 'slot': labels[i][1],
                                                'snr_db_min': s, 'los': True})
        cur['snr_db_min'] = min(cur['snr_db_min'], s)
        cur['los'] = cur['los'] and bool(ok)
    return [out[key] for key in sorted(out)]


def main(argv):
    """Run a `risouav log` sub-command; returns the exit code."""
    parser = argparse.ArgumentParser(prog='risouav log', description=__doc__.split('\n')[1])
    sub = parser.add_subparsers(dest='cmd', required=True)
    p = sub.add_parser('info', help='topics, types, counts, rates, duration, size')
    p.add_argument('file')
    p.add_argument('--json', action='store_true', help='print JSON')
    p = sub.add_parser('export', help='one topic decoded to CSV or JSON lines')
    p.add_argument('file')
    p.add_argument('topic')
    p.add_argument('--format', choices=('csv', 'jsonl'), default='csv')
    p.add_argument('-o', '--output', default='-', help='output file (default stdout)')
    p = sub.add_parser('plot', help='speed/SNR over time, Fig. 6(d), Fig. 7(b)')
    p.add_argument('file')
    p.add_argument('-o', '--output', default='plots', help='output directory')
    p = sub.add_parser('recover', help='rewrite a killed/damaged log into a valid bag')
    p.add_argument('file')
    p.add_argument('-o', '--output', default=None,
                   help='bag directory to write (default <input>_recovered)')
    p.add_argument('--compression', choices=('none', 'zstd'), default='none')
    from risouav_bridge import reproduce
    p = sub.add_parser('reproduce', help="replay the planner inputs into fresh planner nodes, "
                       "compare their setpoints with the recorded ones")
    reproduce.add_arguments(p)
    ns = parser.parse_args(argv)
    if ns.cmd == 'reproduce':
        return reproduce.run(ns)
    try:
        if ns.cmd == 'recover':
            out = ns.output or (ns.file.rstrip('/').removesuffix('.mcap') + '_recovered')
            log, n = recover(ns.file, out, ns.compression)
            for problem in log.problems:
                print(f'recover: {problem}', file=sys.stderr)
            print(f'recovered {n} messages on {len(log.channels)} topics into {out}')
            return 0
        topics = None
        if ns.cmd == 'export':
            topics = ['/' + ns.topic.lstrip('/')]
        log = read_log(ns.file, topics)
        if ns.cmd == 'info':
            s = log_summary(log)
            if ns.json:
                print(json.dumps(s, indent=2))
            else:
                _print_info(s)
        elif ns.cmd == 'export':
            if ns.output == '-':
                n = export(log, topics[0], ns.format, sys.stdout)
            else:
                with open(ns.output, 'w', newline='', encoding='utf-8') as f:
                    n = export(log, topics[0], ns.format, f)
            print(f'exported {n} messages of {topics[0]}', file=sys.stderr)
        elif ns.cmd == 'plot':
            for path in plot(log, ns.output):
                print(path)
        for problem in log.problems:
            print(f'risouav log: warning: {problem}', file=sys.stderr)
        return 0
    except RisouavError as exc:
        print(f'risouav log: {exc}', file=sys.stderr)
        return 2
