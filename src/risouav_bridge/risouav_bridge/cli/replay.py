"""`risouav replay FILE`: publish a recorded log again with its QoS and timing."""

import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from risouav_planner.errors import RisouavError
from rosgraph_msgs.msg import Clock

from risouav_bridge.log import replay as log_replay
from risouav_bridge.log.mcap_io import read_log
from risouav_bridge.log.replay import (create_publishers, ORDERS, parse_remaps, play, select,
                                       wait_for_subscribers)
from risouav_bridge.run.values import positive


def add_arguments(parser):
    """Add the file, the selection (start, duration, topics), remaps, rate, clock, order."""
    parser.description = log_replay.__doc__
    parser.add_argument('file', help='MCAP file or rosbag2 bag directory')
    parser.add_argument('--rate', type=positive, default=1.0, help='playback speed factor')
    parser.add_argument('--start', type=float, default=0.0,
                        help='start this many seconds after the first message')
    parser.add_argument('--duration', type=float, default=0.0,
                        help='replay only this many seconds (0: to the end)')
    parser.add_argument('--topics', nargs='+', default=None, help='only these topics')
    parser.add_argument('--remap', nargs='+', default=None, metavar='FROM:=TO',
                        help='publish topic FROM as TO')
    parser.add_argument('--loop', action='store_true', help='start over at the end')
    parser.add_argument('--clock', type=float, nargs='?', const=40.0, default=0.0,
                        metavar='HZ', help='publish /clock with the recorded time (40 Hz)')
    parser.add_argument('--order', choices=sorted(ORDERS), default='receive',
                        help='play at receive (log) time, as rosbag2 does, or at publish time')
    parser.add_argument('--delay', type=float, default=0.0,
                        help='seconds to wait after creating the publishers')
    parser.add_argument('--wait-for-subscribers', type=float, default=0.0, metavar='SEC',
                        help='wait up to SEC for every publisher to be matched')


def main(args):
    """Replay a recorded log; returns the exit code (2: the file is damaged or unreadable)."""
    try:
        remaps = parse_remaps(args.remap)
        topics = ['/' + t.lstrip('/') for t in args.topics] if args.topics else None
        log = read_log(args.file, topics)
    except RisouavError as exc:
        print(f'risouav replay: {exc}', file=sys.stderr)
        return 2
    for problem in log.problems:
        print(f'risouav replay: warning: {problem}; replaying what precedes it',
              file=sys.stderr, flush=True)
    records, t0 = select(log.records, args.start, args.duration, args.order)
    print(f'risouav replay: {len(records)} messages on {len(log.channels)} topics',
          flush=True)
    rclpy.init()
    node = rclpy.create_node('risouav_replay')
    code = 0
    try:
        pubs = create_publishers(node, log.channels, remaps)
        clock_pub = node.create_publisher(Clock, '/clock', 10) if args.clock > 0 else None
        if args.wait_for_subscribers > 0:
            wait_for_subscribers(pubs, args.wait_for_subscribers)
        if args.delay > 0:
            time.sleep(args.delay)
        while True:
            play(records, t0, args.rate, pubs, clock_pub, args.clock, args.order)
            if not args.loop or not records:
                break
        for pub in pubs.values():
            pub.wait_for_all_acked(rclpy.duration.Duration(seconds=5))
        print(f'risouav replay: published {len(records)} messages', flush=True)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    for problem in log.problems:
        print(f'risouav replay: error: {problem}', file=sys.stderr, flush=True)
        code = 2
    return code
