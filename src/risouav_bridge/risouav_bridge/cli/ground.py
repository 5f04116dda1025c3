"""`risouav ground`: a ground station's signed command (start, hold, land), or a new key file."""

import sys
import time

import rclpy
from risouav_msgs.msg import GroundCommand
from risouav_planner.auth import load_key, new_key_file, sign_message, Signer
from risouav_planner.errors import RisouavError

TOPIC = '/ground/command'


def add_arguments(parser):
    """Add the command, the key file and how long to wait for the bridge."""
    parser.add_argument('command', choices=('start', 'hold', 'land', 'keygen'),
                        help='command to send; keygen writes a new key file (mode 600)')
    parser.add_argument('--key', required=True,
                        help='key file shared with the bridge (its command_key_file)')
    parser.add_argument('--timeout', type=float, default=10.0,
                        help='s to wait for the bridge to subscribe to ' + TOPIC)


def main(args):
    """Sign and publish one GroundCommand; 0 when a subscriber was there to take it."""
    try:
        if args.command == 'keygen':
            new_key_file(args.key)
            print(f'new key in {args.key}')
            return 0
        signer = Signer(load_key(args.key))
    except RisouavError as exc:
        print(f'risouav ground: {exc}', file=sys.stderr)
        return 2
    rclpy.init()
    try:
        node = rclpy.create_node('ground_station')
        pub = node.create_publisher(GroundCommand, TOPIC, 10)
        deadline = time.monotonic() + args.timeout
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        if pub.get_subscription_count() == 0:
            print(f'risouav ground: nobody subscribes to {TOPIC} (is the bridge up?)',
                  file=sys.stderr)
            return 1
        # signed last: the stamp is as fresh as it can be when it leaves
        pub.publish(sign_message(signer, GroundCommand(command=args.command), time.time_ns()))
        time.sleep(0.5)  # reliable delivery completes before the node goes
        print(f'{args.command} sent (key {signer.key_id})')
        return 0
    finally:
        rclpy.try_shutdown()
