"""`risouav mission SCENARIO`: the whole mission, end to end, and its report."""

import json
import os
import signal
import sys

import numpy as np
from risouav_beamformer.beamforming import PHASE_MODES
from risouav_planner.errors import RisouavError

from risouav_bridge.mission import runner
from risouav_bridge.mission.runner import MissionError, run_mission, StopRequest
from risouav_bridge.run.values import positive
from risouav_bridge.sim.config import AIRFRAMES


def add_arguments(parser):
    """Add the options of a mission (scenario, recording, ambulance, link faults, timeouts)."""
    parser.description = runner.__doc__
    parser.add_argument('scenario', help='scenario directory (e.g. maps/dense_urban)')
    parser.add_argument('--record', help='MCAP file to record to (default DIR/mission.mcap)')
    parser.add_argument('--out', default='out/mission', help='output directory')
    parser.add_argument('--seed', type=int, default=0, help='random seed of the whole run')
    parser.add_argument('--late-factor', type=float, default=1.0,
                        help='ambulance travel times stretched by this factor (1.2 = 20%% late)')
    parser.add_argument('--delay', type=float, default=0.0, help='ambulance start delay, s')
    parser.add_argument('--stop-at', type=int, default=-1,
                        help='route point index where the ambulance stops')
    parser.add_argument('--stop-duration', type=float, default=0.0, help='stop length, s')
    parser.add_argument('--speed-noise', type=float, default=0.0,
                        help='relative std of the ambulance segment durations')
    parser.add_argument('--mavlink-port', type=int, default=0,
                        help='UDP port of the MAVLink link (default: a free one)')
    parser.add_argument('--link-loss', type=float, default=None,
                        help='run the MAVLink link through the fault proxy with this loss')
    parser.add_argument('--link-latency', type=float, default=0.0,
                        help='fault proxy: added latency, s')
    parser.add_argument('--link-jitter', type=float, default=0.0,
                        help='fault proxy: latency jitter, +- s')
    parser.add_argument('--link-cut-at', type=float, default=None,
                        help='cut the MAVLink link (fault proxy) S s after the ambulance starts')
    parser.add_argument('--link-cut-for', type=float, default=3.0,
                        help='length of the --link-cut-at cut, s')
    parser.add_argument('--estimate-fault-at', type=float, default=None,
                        help="fail the vehicle's estimator S s after the ambulance starts")
    parser.add_argument('--estimate-fault', choices=['nan', 'frozen'], default='nan',
                        help='NaN estimates, or the last one repeated (frozen)')
    parser.add_argument('--estimate-fault-for', type=float, default=2.0,
                        help='estimate fault length, s')
    parser.add_argument('--airframe', choices=list(AIRFRAMES), default=AIRFRAMES[0],
                        help="the simulated vehicle's airframe: 'heading' (eq. (1), the "
                             "planner's model) or 'multicopter' (holonomic, PX4's MPC_* limits)")
    parser.add_argument('--phase-mode', choices=list(PHASE_MODES), default=PHASE_MODES[0],
                        help="RIS phases the beamformer applies: 'exact' (per-element path "
                             "lengths) or 'far_field' (the paper's eq. (17))")
    parser.add_argument('--kill-node', default='',
                        help='SIGKILL this process of the graph at --kill-at (fault injection)')
    parser.add_argument('--kill-at', type=float, default=None,
                        help='s after the ambulance starts, for --kill-node')
    parser.add_argument('--dead-node-land-after', type=float, default=20.0,
                        help='hold and land when a critical process is dead (not respawned) '
                             'this long, s')
    parser.add_argument('--managed', action='store_true',
                        help='lifecycle-managed graph (issue 17): the lifecycle manager brings '
                             'the planners and the beamformer up in order and, when one dies, '
                             'holds, lands and reports it (no respawn)')
    parser.add_argument('--route-time-limit', type=float, default=0.0, metavar='S',
                        help='end the route after S s of ambulance route time (the FlyMission '
                             "goal's route_time_limit; 0: the whole route); then land")
    parser.add_argument('--no-land', action='store_true',
                        help='stop after the route without landing (the report says '
                             'landed: false); for fault benchmarks')
    parser.add_argument('--connection', default='',
                        help='MAVLink URL of the bridge (default udpin:127.0.0.1:PORT); e.g. '
                             'udpin:0.0.0.0:14540 for a vehicle on another host')
    parser.add_argument('--external-vehicle', action='store_true',
                        help='do not start risouav_sim: fly a vehicle started elsewhere')
    signing = parser.add_mutually_exclusive_group()
    signing.add_argument('--signing-key', metavar='FILE', default='',
                         help='MAVLink 2 signing key shared with the vehicle (32 bytes or 64 hex '
                              'chars, mode 0600, your own); default: a fresh key per mission '
                              'in DIR')
    signing.add_argument('--no-signing', action='store_true',
                         help='fly with MAVLink signing off (mission.json: mavlink_signing '
                              'false)')
    parser.add_argument('--timeout', type=float, default=600.0, help='mission timeout, s')
    parser.add_argument('--ready-timeout', type=float, default=60.0)
    parser.add_argument('--plan-timeout', type=float, default=120.0)
    parser.add_argument('--takeoff-timeout', type=float, default=120.0)
    parser.add_argument('--land-timeout', type=float, default=120.0)
    parser.add_argument('--abort-land-timeout', type=float, default=120.0,
                        help='on a signal or a fault: wait this long for touchdown, s')
    parser.add_argument('--progress-interval', type=float, default=2.0)
    parser.add_argument('--verbose', action='store_true', help='echo every process line')
    parser.add_argument('--speed', type=positive, default=None, metavar='F',
                        help='run the vehicle, the ambulance and every node on /clock '
                             '(use_sim_time) at F times real time: risouav_sim publishes its '
                             'physics time; every time option (--kill-at, --link-*, '
                             'timeouts given to the executive) is then sim time. Default: real '
                             'time, no /clock')


def main(args):
    """
    Run the mission and write DIR/mission.json; return the exit code.

    0 completed, 1 not completed (the reason in mission.json), 128 + N when stopped by
    signal N (130 SIGINT, 143 SIGTERM, 129 SIGHUP; mission.json says ended_by), 2 when
    nothing could be started.
    """
    stop = StopRequest()
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, stop.request)
    try:
        report = run_mission(args, stop)
    except (RisouavError, MissionError) as exc:
        print(f'risouav mission: {exc}', file=sys.stderr)
        return 2
    path = os.path.join(args.out, 'mission.json')
    with open(path, 'w') as f:
        json.dump(report, f, indent=2, default=_json_default)
    if report.get('slots_flown'):
        print(f"slots flown {report['slots_flown']}, LoS {100 * report['los_fraction']:.1f}% "
              f"of the time, SNR min {report['snr_db']['min']:.1f} dB mean "
              f"{report['snr_db']['mean']:.1f} dB, max speed "
              f"{report['max_speed']['horizontal']:.1f} m/s, tracking error p95 "
              f"{report['tracking_error']['p95']:.2f} m, energy {report['energy']:.1f} "
              f"({report['energy_joules'] / 1000:.1f} kJ)")
    fs = report.get('failsafe', {})
    if fs.get('count'):
        print(f"failsafe: {fs['count']} episodes, {fs['total_s']:.1f} s: " + ', '.join(
            f"{e['cause']!r} at {e['start']:.1f} s "
            f"({'resumed' if e['resumed'] else 'not resumed'})" for e in fs['episodes']))
    if report.get('processes_respawned'):
        print(f"processes respawned: {report['processes_respawned']}")
    if not report['completed']:
        print(f"not completed ({report['ended_by']}): {report.get('not_completed_because')}")
    print(f'wrote {path}')
    if report['completed']:
        return 0
    return stop.code if report['ended_by'] == stop.signal and stop.code else 1


def _json_default(value):
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating,)):
        return float(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f'not JSON serialisable: {type(value)}')
