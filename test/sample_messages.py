"""Fully populated risouav_msgs messages shared by the publishing process and the test."""

from geometry_msgs.msg import Point, Twist, Vector3
from risouav_msgs.msg import TubePath, TubeSphere


def tube_path():
    """Build a TubePath with every field set to a distinct, non-default value."""
    msg = TubePath(route_id='dense_urban/A-B', energy=123.25, energy_joules=45678.5,
                   valid_chains='340282366920938463463374607431768211457', seed=42,
                   segment_times=[8.0, 8.3, 5.2])
    msg.header.frame_id = 'map'
    msg.header.stamp.sec = 17
    msg.header.stamp.nanosec = 250
    for k in range(4):
        msg.spheres.append(TubeSphere(
            k=k, center=Point(x=1.5 * k, y=-2.0 * k, z=40.0 + k), radius=15.0,
            yaw=0.1 * k, bs_id=f'bs{k % 2}', snr_db=3.5 + k))
    for k in range(3):
        msg.inputs.append(Twist(linear=Vector3(x=k + 0.5, y=-k - 0.25, z=0.125),
                                angular=Vector3(z=0.01 * k)))
    return msg
