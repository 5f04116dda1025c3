"""PX4 mode words, type masks and ENU <-> NED (pure, no ROS)."""

import math

from hypothesis import given, strategies as st
import numpy as np

from risouav_bridge.mavlink import px4

finite = st.floats(-1e4, 1e4, allow_nan=False)


def test_mode_words_match_reference():
    assert px4.OFFBOARD == 0x00060000
    assert px4.POSCTL == 0x00030000
    assert px4.AUTO_TAKEOFF == 0x02040000
    assert px4.AUTO_LOITER == 0x03040000
    assert px4.AUTO_RTL == 0x05040000
    assert px4.AUTO_LAND == 0x06040000
    assert px4.mode_name(px4.AUTO_LOITER) == 'AUTO.LOITER'
    assert px4.mode_name(px4.OFFBOARD) == 'OFFBOARD'
    assert px4.split_custom_mode(px4.AUTO_LAND) == (4, 6)


def test_set_mode_params_send_the_main_mode_number_not_the_word():
    assert px4.set_mode_params(px4.OFFBOARD) == (1.0, 6.0, 0.0)
    assert px4.set_mode_params(px4.AUTO_LAND) == (1.0, 4.0, 6.0)


def test_type_masks():
    assert px4.position_target_mask(False, True) == 0x09F8
    assert px4.position_target_mask(True, True) == 0x09C0
    assert px4.decode_type_mask(0x09F8) == {'position': True, 'velocity': False, 'yaw': True,
                                            'yaw_rate': False}
    assert px4.decode_type_mask(0x09C0)['velocity']
    assert px4.decode_type_mask(0x05F8)['yaw_rate']  # yaw rate instead of yaw
    assert px4.decode_type_mask(0x0DC7) == {'position': False, 'velocity': True, 'yaw': False,
                                            'yaw_rate': False}
    for bad in (0x0E38, 0x09F9, 0x01F8, 0x0FFF, 0x0BF8 | px4.FORCE_SET):
        assert px4.decode_type_mask(bad) is None, hex(bad)


@given(finite, finite, finite)
def test_enu_ned_roundtrip(x, y, z):
    ned = px4.enu_to_ned([x, y, z])
    assert list(ned) == [y, x, -z]
    assert np.allclose(px4.ned_to_enu(ned), [x, y, z])


@given(st.floats(-10, 10))
def test_yaw_conversion_roundtrip_and_wrap(yaw):
    ned = px4.yaw_enu_to_ned(yaw)
    assert -math.pi <= ned < math.pi
    back = px4.yaw_ned_to_enu(ned)
    assert abs(px4.wrap_pi(back - yaw)) < 1e-9


def test_yaw_east_is_ninety_degrees_ned():
    assert math.isclose(px4.yaw_enu_to_ned(0.0), math.pi / 2)  # facing east
    assert math.isclose(px4.yaw_enu_to_ned(math.pi / 2), 0.0)  # facing north


def test_geofence_clamp():
    p, moved = px4.clamp_to_geofence([5.0, -20.0, 200.0], [-10, -10, 2], [10, 10, 120])
    assert moved and list(p) == [5.0, -10.0, 120.0]
    p, moved = px4.clamp_to_geofence([1.0, 1.0, 5.0], [-10, -10, 2], [10, 10, 120])
    assert not moved


def test_local_to_global_one_degree_of_latitude():
    # PX4's sphere (R = 6371000 m): one degree of latitude is R * pi / 180 = 111194.93 m
    lat, lon, alt = px4.local_to_global(111194.93, 0.0, -10.0, 47.0, 8.0, 400.0)
    assert abs(lat - 48.0) < 1e-6 and abs(lon - 8.0) < 1e-12 and alt == 410.0
