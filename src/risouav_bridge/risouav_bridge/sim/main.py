"""
risouav_sim: a simulated PX4-style multicopter behind a MAVLink 2 endpoint.

The airframe flies the paper's model, eq. (1), within the limits of eq. (14) (sim.airframe),
or with --airframe multicopter a holonomic multicopter within PX4's MPC_* limits; on the wire
it answers MAVLink clients as PX4 does (sim.commander, sim.params, sim.services) and streams
PX4 SITL's onboard telemetry set (sim.telemetry), and its ground station set on a second link
(--gcs-connection, PX4 SITL's UDP 14550). Garbage is counted and dropped (mavlink.link).
With --clock it publishes its physics time on /clock (sim.clock, the only rclpy use), the time
of a graph on use_sim_time, run --speed-factor times faster than real time.
"""

import argparse
import faulthandler
import signal
import sys

from risouav_planner.errors import RisouavError
from risouav_planner.scenario import load_scenario

from risouav_bridge.mavlink.link import load_signing_key, MavlinkLink
from risouav_bridge.run.values import boolean
from risouav_bridge.sim.clock import ClockPublisher
from risouav_bridge.sim.config import AIRFRAMES, SimConfig, sim_limits
from risouav_bridge.sim.vehicle import SimVehicle

CLOCK_CLOSE_TIMEOUT_S = 3.0  # the launcher's SIGINT-to-SIGTERM wait is 5 s


def build_parser():
    """Command line of risouav_sim; its defaults are SimConfig's."""
    d = SimConfig()
    lim = d.limits
    p = argparse.ArgumentParser(prog='risouav_sim', description=__doc__.split('\n\n')[1],
                                allow_abbrev=False)
    p.add_argument('--connection', default='udpout:127.0.0.1:14540',
                   help='MAVLink endpoint (pymavlink URL); PX4 SITL sends to 14540')
    p.add_argument('--system-id', type=int, default=d.system_id)
    p.add_argument('--home-lat', type=float, default=d.home[0],
                   help="deg WGS84, local origin (--scenario: its origin's)")
    p.add_argument('--home-lon', type=float, default=d.home[1],
                   help="deg WGS84, local origin (--scenario: its origin's)")
    p.add_argument('--home-alt', type=float, default=d.home[2],
                   help='m, local origin: WGS84 ellipsoidal height, reported as AMSL with a '
                        "geoid separation of 0 (--scenario: its origin's)")
    p.add_argument('--start', type=float, nargs=3, default=list(d.start),
                   metavar=('X', 'Y', 'Z'), help='start position on the ground, ENU m')
    p.add_argument('--start-yaw', type=float, default=d.start_yaw, help='rad from east (ENU)')
    p.add_argument('--offboard-loss-timeout', type=float, default=d.loss_timeout,
                   help='COM_OF_LOSS_T, s')
    p.add_argument('--failsafe', choices=['hold', 'land', 'return'], default=d.failsafe,
                   help='COM_OBL_RC_ACT: action on offboard loss (5 Hold, 4 Land, 3 Return; '
                        'any 0-7 can be set through PARAM_SET)')
    p.add_argument('--resume-offboard', action='store_true',
                   help="PX4's return to OFFBOARD when setpoints come back during the "
                        'offboard-loss failsafe (default: the failsafe mode stays)')
    p.add_argument('--gcs-connection', default='udpout:127.0.0.1:14550',
                   help='second MAVLink endpoint for a ground station, at the same time as '
                        '--connection (PX4 SITL sends to 14550); empty: none')
    p.add_argument('--airframe', choices=list(AIRFRAMES), default=d.airframe,
                   help="'heading': the paper's eq. (1), flies along its heading (the "
                        "planner's model); 'multicopter': holonomic, PX4's MPC_* limits")
    p.add_argument('--wind', type=float, nargs=3, default=list(d.wind),
                   metavar=('E', 'N', 'U'), help='mean wind, m/s ENU')
    p.add_argument('--gust', type=float, default=d.gust, help='gust std, m/s (tau 5 s)')
    p.add_argument('--gps-noise', type=float, default=d.gps_noise,
                   help='reported-position noise std, m (Gauss-Markov, tau 2 s)')
    p.add_argument('--seed', type=int, default=d.seed)
    p.add_argument('--v-max', type=float, default=lim.v_max, help='V_max, m/s')
    p.add_argument('--u-max', type=float, default=lim.u_max, help='U_max, m/s')
    p.add_argument('--w-max', type=float, default=lim.w_max, help='W_max, rad/s')
    p.add_argument('--v-dot-max', type=float, default=lim.v_dot_max, help='m/s^2')
    p.add_argument('--u-dot-max', type=float, default=lim.u_dot_max, help='m/s^2')
    p.add_argument('--w-dot-max', type=float, default=lim.w_dot_max, help='rad/s^2')
    p.add_argument('--rate', type=float, default=d.rate, help='physics rate, Hz (>= 100)')
    p.add_argument('--speed-factor', type=float, default=d.speed_factor,
                   help='sim time runs this many times faster than wall time')
    p.add_argument('--clock', type=boolean, nargs='?', const=True, default=False,
                   metavar='true|false',
                   help='publish the sim time on /clock (rosgraph_msgs/Clock) for nodes with '
                        'use_sim_time (a launch file passes true or false)')
    p.add_argument('--clock-rate', type=float, default=50.0,
                   help='/clock messages per s of sim time (the resolution of sim-time timers)')
    p.add_argument('--takeoff-altitude', type=float, default=d.takeoff_altitude,
                   help='MIS_TAKEOFF_ALT, m')
    p.add_argument('--rtl-altitude', type=float, default=d.rtl_altitude,
                   help='RTL_RETURN_ALT, m')
    p.add_argument('--battery-wh', type=float, default=d.battery_wh,
                   help='battery capacity, Wh')
    p.add_argument('--signing-key-file', default='',
                   help='MAVLink 2 signing key (32 raw bytes or 64 hex chars, mode 0600, your '
                        'own); its timestamps are kept in FILE.SYS-1.timestamps; empty: off')
    p.add_argument('--estimate-fault', choices=['nan', 'frozen'], default='nan',
                   help='what SIGUSR1 does to the estimator: NaN position and attitude, or the '
                        'last message repeated (time_boot_ms too)')
    p.add_argument('--estimate-fault-for', type=float, default=2.0,
                   help='s an estimate fault started by SIGUSR1 lasts')
    p.add_argument('--duration', type=float, default=None, help='stop after this sim time, s')
    p.add_argument('--scenario', default='',
                   help='scenario directory: start on the ground under its UAV start pose, with '
                        'its limits of (1) and (14) (explicit options still win)')
    return p


def scenario_defaults(path):
    """
    Option defaults taken from a scenario: the start pose's ground point and the limits.

    With an `origin`, the home (the local origin's WGS84 position) is the origin: the local
    frame is then the scenario's ENU frame on the globe, and the global position follows it.
    """
    sc = load_scenario(path)
    lim = sc.limits
    x, y, _ = sc.uav_start
    out = {'start': [float(x), float(y), 0.0], 'start_yaw': float(sc.uav_start_yaw),
           'v_max': lim.v_max, 'u_max': lim.u_max, 'w_max': lim.w_max,
           'v_dot_max': lim.v_dot_max, 'u_dot_max': lim.u_dot_max,
           'w_dot_max': lim.w_dot_max}
    if sc.origin is not None:
        out.update(home_lat=sc.origin.lat, home_lon=sc.origin.lon, home_alt=sc.origin.alt)
    return out


def config_from_args(args):
    """Return the SimConfig of parsed options (ValueError names a setting the sim refuses)."""
    limits = sim_limits(args.v_max, args.u_max, args.w_max, args.v_dot_max, args.u_dot_max,
                        args.w_dot_max)
    return SimConfig(
        limits=limits, start=tuple(args.start), start_yaw=args.start_yaw,
        home=(args.home_lat, args.home_lon, args.home_alt),
        loss_timeout=args.offboard_loss_timeout, failsafe=args.failsafe, wind=tuple(args.wind),
        gust=args.gust, gps_noise=args.gps_noise, seed=args.seed, rate=args.rate,
        speed_factor=args.speed_factor, takeoff_altitude=args.takeoff_altitude,
        rtl_altitude=args.rtl_altitude, battery_wh=args.battery_wh, system_id=args.system_id,
        airframe=args.airframe, resume_offboard=args.resume_offboard)


def main(argv=None):
    """Entry point of the risouav_sim executable."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.scenario:
        try:
            parser.set_defaults(**scenario_defaults(args.scenario))
        except RisouavError as exc:
            print(f'risouav_sim: {exc}', file=sys.stderr, flush=True)
            return 2
        args = parser.parse_args(argv)
    stop = []

    def on_signal(signum, frame):
        stop.append(signum)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    faults = []   # SIGUSR1: an estimate fault, started by the run loop at its next step
    signal.signal(signal.SIGUSR1, lambda *_: faults.append(args.estimate_fault))
    gcs = None
    try:
        link = MavlinkLink(args.connection, args.system_id, 1,
                           signing_key_file=args.signing_key_file or None)
        if args.gcs_connection:
            # the same key: unsigned frames are refused on every port; its own link id, so
            # that a client on both ports sees two monotonic timestamp streams
            key = load_signing_key(args.signing_key_file) if args.signing_key_file else None
            gcs = MavlinkLink(args.gcs_connection, args.system_id, 1, signing_key=key)
            gcs.mav.signing.link_id = 1
        sim = SimVehicle(link, config_from_args(args), log=lambda s: print(s, flush=True),
                         gcs_link=gcs)
        clock = ClockPublisher(args.clock_rate) if args.clock else None
    except (ValueError, OSError, ImportError) as exc:
        print(f'risouav_sim: {exc}', file=sys.stderr, flush=True)
        return 2
    print(f'risouav_sim ready: {args.connection} local_port={link.local_port} '
          f'gcs={args.gcs_connection or "off"} airframe={args.airframe} '
          f'home={args.home_lat:.7f},{args.home_lon:.7f},{args.home_alt:.2f} '
          f'signing={"on" if link.signing else "off"} speed_factor={args.speed_factor} '
          f'clock={f"{args.clock_rate:g}Hz" if clock else "off"}', flush=True)
    try:
        def should_stop():
            while faults:
                kind = faults.pop()
                sim.fail_estimate(kind, sim.t, args.estimate_fault_for)
                print(f'estimate fault: {kind} for {args.estimate_fault_for:g} s', flush=True)
            return bool(stop)
        sim.run(should_stop=should_stop, duration=args.duration, on_time=clock,
                lockstep=clock is not None)
    finally:
        c = dict(sim.counters, **sim.mission_protocol.counters, **link.counters())
        if clock is not None:
            c.update(clock_published=clock.published, sim_time=round(sim.t, 3),
                     lockstep_held_s=round(sim.lockstep_held_s, 2))
        if gcs is not None:
            c.update({f'gcs_{k}': v for k, v in gcs.counters().items()})
        print('risouav_sim stopped: ' + ' '.join(f'{k}={v}' for k, v in c.items()), flush=True)
        link.close()
        if gcs is not None:
            gcs.close()
        if clock is not None:
            close_clock(clock)
    return 0


def close_clock(clock, timeout=CLOCK_CLOSE_TIMEOUT_S):
    """
    Close the /clock participant, or end the process if that hangs.

    A DDS participant's teardown can hang while its peers exit at the same moment (a sim of
    a two-graph test never printed its report and was SIGKILLed 10 s after SIGINT). Past
    `timeout` faulthandler's own thread prints every thread's stack and ends the process with
    code 1, even if the hang holds the GIL: the launcher sees a failed exit, not a kill.
    """
    faulthandler.dump_traceback_later(timeout, exit=True)
    try:
        clock.close()
    finally:
        faulthandler.cancel_dump_traceback_later()


if __name__ == '__main__':
    sys.exit(main())
