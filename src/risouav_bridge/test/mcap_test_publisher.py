"""
Test publisher for the recorder tests: known counts of several types, latched ones included.

Run as a process: `python mcap_test_publisher.py COUNT`. It publishes the latched topics at
once (before any recorder exists), waits until every volatile publisher is matched by a
subscription, publishes COUNT messages on each volatile topic, waits for them to be
acknowledged, prints 'all published' and keeps running (so latched data stays available) until
killed.
"""

import sys
import time

from geometry_msgs.msg import PoseStamped
import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from risouav_msgs.msg import LinkQuality, MavlinkPacket, TubePath, VehicleState
from std_msgs.msg import String

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def volatile_message(topic, i):
    """Build the i-th message published on a volatile test topic (deterministic payload)."""
    if topic == 'chatter':
        return String(data=f'message {i}')
    if topic == 'vehicle_pose':
        msg = PoseStamped()
        msg.header.frame_id = 'map'
        msg.header.stamp.sec = i
        msg.pose.position.x = 0.5 * i
        msg.pose.orientation.w = 1.0
        return msg
    if topic == 'link_quality':
        return LinkQuality(snr_db=1.0 + 0.01 * i, rate=2.0, snr_min_db=1.0, los_bsru=True,
                           bs_id='bs0')
    if topic == 'vehicle_state':
        msg = VehicleState(link_alive=True, armed=i % 2 == 0, mode='OFFBOARD', yaw=0.1)
        msg.velocity.x = 3.0
        msg.velocity.y = 4.0
        msg.header.stamp.sec = i
        return msg
    if topic == 'mavlink/raw':
        return MavlinkPacket(direction=i % 2, msgid=84, data=bytes([0xFD, i % 256, 1, 2, 3]))
    raise KeyError(topic)


VOLATILE = {'chatter': String, 'vehicle_pose': PoseStamped, 'link_quality': LinkQuality,
            'vehicle_state': VehicleState, 'mavlink/raw': MavlinkPacket}


def latched_messages():
    """Return the latched topics and the one message each carries."""
    tube = TubePath(route_id='test-route', seed=7, valid_chains='2196', energy=12.5)
    return {'tube_path': (TubePath, tube), 'mission_name': (String, String(data='latched'))}


def main(argv):
    """Publish COUNT messages per volatile topic after the recorder matched."""
    count = int(argv[1])
    rclpy.init()
    node = rclpy.create_node('mcap_test_publisher')
    latched = []
    for topic, (msg_type, msg) in latched_messages().items():
        pub = node.create_publisher(msg_type, topic, LATCHED)
        pub.publish(msg)
        latched.append(pub)
    pubs = {t: node.create_publisher(m, t, QoSProfile(depth=max(count, 10)))
            for t, m in VOLATILE.items()}
    print('latched published', flush=True)
    while not all(p.get_subscription_count() > 0 for p in pubs.values()):
        time.sleep(0.05)
    time.sleep(0.5)  # discovery is two-way: let the readers' side settle too
    for i in range(count):
        for topic, pub in pubs.items():
            pub.publish(volatile_message(topic, i))
        if i % 20 == 19:
            time.sleep(0.005)
    for pub in pubs.values():
        pub.wait_for_all_acked(rclpy.duration.Duration(seconds=10))
    print('all published', flush=True)
    while True:
        time.sleep(1.0)


if __name__ == '__main__':
    sys.exit(main(sys.argv))
