"""
Fly a recorded flight's planning again, offline (`risouav log reproduce FILE --scenario DIR`).

The planner's inputs in the log (the ambulance's route and reports, the vehicle's states) are
replayed at their publish times (not the recorder's receive times, which carry the recorder's
own delays), on recorded time (/clock, use_sim_time), into fresh route_listener, tube_planner and
receding_horizon nodes (launch/reproduce.launch.yaml), whose outputs are recorded and compared
with the log's: the tube sphere by sphere, and each setpoint with the one computed from the
same ambulance report (Setpoint.source_stamp). With the same seed both must be identical: a
flight team can check that a planner build still flies a logged mission the same way, or
debug a flight's decisions offline.

Time stands still (no /clock) after the first route until receding_horizon has sampled the
tube's slots, as the ambulance waited for the planners in flight; the replay ends
AFTER_ARRIVAL_S after the ambulance reported its arrival (the UAV only lands then). A tube
that replaced another mid-flight is put in force at a report that depends on the planners'
speed, so a flight with a replan is reproduced up to the replan only (first_difference).

Writes DIR/reproduce.json and the reproduced log DIR/reproduced; the exit code is 0 when the
reproduction matches (`ok`), 1 when it does not, 2 when it could not run. reproduce.json:
file, scenario, seed, rate, tolerance_m, inputs_replayed, setpoints_recorded,
setpoints_reproduced, setpoints_compared (same source_stamp in both), setpoints_identical,
setpoints_within_tolerance, following_recorded (segment >= 1),
following_reproduced_fraction, max_position_difference_m, first_difference, tubes_identical
(per route), tube_identical, exit_codes, reproduced_log, runtime_s, ok. The command line is
risouav_bridge.cli.reproduce.
"""

import json
import math
import os
import shutil
import time

import rclpy
from risouav_planner.errors import RisouavError
from rosgraph_msgs.msg import Clock

from risouav_bridge.log.decode import decoded_topic, Decoder
from risouav_bridge.log.mcap_io import read_log
from risouav_bridge.log.replay import (create_publishers, on_recorded_clock, ORDERS, play,
                                       select, wait_for_subscribers)
from risouav_bridge.run.launcher import Launch, launch_file_path, LaunchDescription

INPUTS = ('/ambulance/route', '/ambulance/state', '/vehicle_state')
LAUNCH_FILE = 'reproduce.launch.yaml'
NODES = ('route_listener', 'tube_planner', 'receding_horizon', 'mcap_recorder')
CLOCK_HZ = 100.0
MIN_COVERAGE = 0.99     # share of the recorded following setpoints that must be reproduced
AFTER_ARRIVAL_S = 2.0   # s of the log replayed after the ambulance reported R[K]


def _key(stamp):
    return (int(stamp['sec']), int(stamp['nanosec']))


def _position(sp):
    p = sp['position']
    return (p['x'], p['y'], p['z'])


def compare_setpoints(recorded, reproduced, tolerance=0.0):
    """
    Match setpoints (plain dicts) by source_stamp and compare them field by field.

    Setpoints from the same report must be equal; positions and velocities may differ by
    `tolerance` (m, m/s). Returns the figures of reproduce.json.
    """
    rec = {_key(sp['source_stamp']): sp for sp in recorded}
    rep = {_key(sp['source_stamp']): sp for sp in reproduced}
    common = sorted(set(rec) & set(rep))
    following = [k for k, sp in rec.items() if sp['segment'] >= 1]
    identical, within, worst, first = 0, 0, 0.0, None
    for k in common:
        a, b = rec[k], rep[k]
        if a == b:
            identical += 1
            within += 1
            continue
        d = math.dist(_position(a), _position(b))
        dv = math.dist(*[(s['velocity']['x'], s['velocity']['y'], s['velocity']['z'])
                         for s in (a, b)])
        rest = [f for f in a if f not in ('position', 'velocity') and a[f] != b[f]]
        worst = max(worst, d)
        if d <= tolerance and dv <= tolerance and not rest:
            within += 1
        elif first is None:
            first = {'source_stamp': list(k), 'recorded': a, 'reproduced': b,
                     'position_difference_m': d, 'fields': rest}
    covered = sum(k in rep for k in following)
    return {
        'setpoints_recorded': len(rec), 'setpoints_reproduced': len(rep),
        'setpoints_compared': len(common), 'setpoints_identical': identical,
        'setpoints_within_tolerance': within,
        'following_recorded': len(following),
        'following_reproduced_fraction': covered / len(following) if following else 0.0,
        'max_position_difference_m': worst, 'first_difference': first,
    }


def compare_tubes(recorded, reproduced):
    """Per route id, whether the first tube of each log is the same (header aside)."""
    def first_per_route(tubes):
        out = {}
        for t in tubes:
            out.setdefault(t['route_id'], {k: v for k, v in t.items() if k != 'header'})
        return out
    a, b = first_per_route(recorded), first_per_route(reproduced)
    return {rid: rid in b and a[rid] == b[rid] for rid in a}


def _check_log(log, path):
    missing = [t for t in INPUTS + ('/setpoint', '/tube_path') if t not in log.channels]
    if missing:
        raise RisouavError(f'the log has no {", ".join(missing)}: not a recorded mission '
                           f'(topics: {", ".join(sorted(log.channels)) or "none"})', path)
    if not any(r.channel.topic == INPUTS[0] for r in log.records):
        raise RisouavError(f'no {INPUTS[0]} message in the log: no route to plan from', path)
    if 'source_stamp' not in log.channels['/setpoint'].schema_text:
        raise RisouavError('its setpoints have no source_stamp (recorded by an older '
                           'receding_horizon): they cannot be matched to their reports', path)


def _default_out(path):
    return os.path.abspath(path).rstrip('/').removesuffix('.mcap') + '_reproduced'


def _prepare_out(out):
    if os.path.exists(out):
        if not os.path.exists(os.path.join(out, 'reproduce.json')):
            raise RisouavError('exists and is not an earlier reproduction: choose another '
                               '--out', out)
        shutil.rmtree(out)
    os.makedirs(out)


def _arrival(log):
    """(publish time, stamp) of the ambulance's first report from R[K], or None."""
    decoder = Decoder()
    for r in log.records:
        if r.channel.topic == '/ambulance/state':
            msg = decoder.decode(r)
            if msg.finished:
                return (r.publish_time or r.log_time,
                        (msg.header.stamp.sec, msg.header.stamp.nanosec))
    return None


def _play_inputs(log, graph, rate, end, say):
    """Replay the inputs on recorded time, holding the clock while the tube is prepared."""
    published = ORDERS['publish']
    records, _ = select([r for r in log.records if r.channel.topic in INPUTS
                         and (end is None or published(r) <= end)], 0.0, 0.0, 'publish')
    first_route = next(i for i, r in enumerate(records) if r.channel.topic == INPUTS[0])
    rclpy.init()
    node = rclpy.create_node('risouav_reproduce')
    try:
        pubs = create_publishers(node, {t: log.channels[t] for t in INPUTS})
        clock_pub = node.create_publisher(Clock, '/clock', 10)
        if not wait_for_subscribers(pubs, 30.0):
            raise RisouavError('the planner nodes did not subscribe to the inputs within 30 s')
        head, tail = records[:first_route + 1], records[first_route + 1:]
        play(head, published(records[0]), rate, pubs, clock_pub, CLOCK_HZ, 'publish')
        say('route replayed; waiting for the tube and its slots (clock held)')
        line = graph['receding_horizon'].wait_for_output('slots of route', 300)
        if line is None:
            raise RisouavError('receding_horizon prepared no tube within 300 s:\n' +
                               graph['tube_planner'].output[-2000:])
        say(f'{line.strip()}; replaying {len(tail)} more messages at rate {rate:g}')
        play(tail, published(head[-1]), rate, pubs, clock_pub, CLOCK_HZ, 'publish')
        for pub in pubs.values():
            pub.wait_for_all_acked(rclpy.duration.Duration(seconds=5))
        time.sleep(1.0)  # the last report's setpoint reaches the recorder
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return len(records)


def reproduce(path, scenario, seed=None, rate=1.0, out=None, tolerance=0.0, echo=False):
    """Run the reproduction; return the report (also written to OUT/reproduce.json)."""
    t_start = time.monotonic()
    log = read_log(path, INPUTS + ('/setpoint', '/tube_path', '/clock'))
    _check_log(log, path)
    # a mission on sim time (--speed): publish times onto its /clock, the time of its stamps
    clock = [r for r in log.records if r.channel.topic == '/clock']
    log.records = on_recorded_clock([r for r in log.records if r.channel.topic != '/clock'],
                                    clock)
    recorded_tubes = decoded_topic(log, '/tube_path')
    arrival = _arrival(log)
    end_ns = end_stamp = None
    if arrival is not None:   # hovering at R[K] after it is not worth replaying
        end_ns = arrival[0] + int(AFTER_ARRIVAL_S * 1e9)
        end_stamp = (arrival[1][0] + int(AFTER_ARRIVAL_S), arrival[1][1])
    if seed is None:
        seed = int(recorded_tubes[0]['seed']) if recorded_tubes else 0
    out = os.path.abspath(out or _default_out(path))
    _prepare_out(out)
    bag = os.path.join(out, 'reproduced')
    lines = []
    desc = LaunchDescription(launch_file_path(LAUNCH_FILE),
                             {'scenario': os.path.abspath(scenario), 'seed': str(seed),
                              'record': bag})
    graph = Launch(desc, echo=echo, sink=lambda name, ln: lines.append(f'[{name}] {ln}'))

    def say(text):
        print(f'reproduce: {text}', flush=True)
    try:
        graph.start()
        for name in NODES:
            if graph[name].wait_for_output('ready', 60) is None:
                raise RisouavError(f'{name} did not start:\n{graph[name].output[-2000:]}')
        say(f'replaying the planner inputs of {path} (seed {seed}) to '
            f'{AFTER_ARRIVAL_S:g} s after the ambulance arrived')
        n_inputs = _play_inputs(log, graph, rate, end_ns, say)
    finally:
        codes = graph.shutdown()
        with open(os.path.join(out, 'launch.log'), 'w') as f:
            f.write('\n'.join(lines) + '\n')
    again = read_log(bag)
    report = {'file': os.path.abspath(path), 'scenario': os.path.abspath(scenario),
              'seed': seed, 'rate': rate, 'tolerance_m': tolerance, 'inputs_replayed': n_inputs}
    recorded = [sp for sp in decoded_topic(log, '/setpoint')
                if end_stamp is None or _key(sp['source_stamp']) <= end_stamp]
    report.update(compare_setpoints(recorded, decoded_topic(again, '/setpoint'), tolerance))
    tubes = compare_tubes(recorded_tubes, decoded_topic(again, '/tube_path'))
    report['tubes_identical'] = tubes
    report['tube_identical'] = bool(tubes) and all(tubes.values())
    report['exit_codes'] = codes
    report['reproduced_log'] = bag
    report['runtime_s'] = round(time.monotonic() - t_start, 2)
    report['ok'] = bool(report['tube_identical'] and report['setpoints_compared'] > 0
                        and report['setpoints_within_tolerance'] == report['setpoints_compared']
                        and report['following_reproduced_fraction'] >= MIN_COVERAGE)
    with open(os.path.join(out, 'reproduce.json'), 'w') as f:
        json.dump(report, f, indent=2)
    return report
