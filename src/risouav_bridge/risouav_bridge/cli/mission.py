"""`risouav mission SCENARIO`: the whole mission, end to end, and its report."""

import json
import os
import sys

import numpy as np
from risouav_planner.errors import RisouavError

from risouav_bridge.mission import runner
from risouav_bridge.mission.runner import MissionError, run_mission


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
    parser.add_argument('--connection', default='',
                        help='MAVLink URL of the bridge (default udpin:127.0.0.1:PORT); e.g. '
                             'udpin:0.0.0.0:14540 for a vehicle on another host')
    parser.add_argument('--external-vehicle', action='store_true',
                        help='do not start risouav_sim: fly a vehicle started elsewhere')
    parser.add_argument('--timeout', type=float, default=600.0, help='mission timeout, s')
    parser.add_argument('--ready-timeout', type=float, default=60.0)
    parser.add_argument('--plan-timeout', type=float, default=120.0)
    parser.add_argument('--takeoff-timeout', type=float, default=120.0)
    parser.add_argument('--land-timeout', type=float, default=120.0)
    parser.add_argument('--progress-interval', type=float, default=2.0)
    parser.add_argument('--verbose', action='store_true', help='echo every process line')


def main(args):
    """Run the mission; write DIR/mission.json; exit code 0 when the mission completed."""
    try:
        report = run_mission(args)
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
    print(f'wrote {path}')
    return 0 if report['completed'] else 1


def _json_default(value):
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating,)):
        return float(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f'not JSON serialisable: {type(value)}')
