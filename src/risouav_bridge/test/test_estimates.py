"""Estimator loss at the bridge's receive path: non-finite and frozen estimates are no position."""

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from risouav_bridge.mavlink import telemetry
from risouav_bridge.mavlink.telemetry import TelemetryObserver


class _Sink:
    def write(self, buf):
        pass


def _decoded(msg):
    """Return msg as the bridge receives it: packed by the autopilot (1, 1), parsed."""
    mav = mavlink2.MAVLink(_Sink(), 1, 1)
    return mavlink2.MAVLink(_Sink(), 255, 0).decode(bytearray(msg.pack(mav)))


def _position(ms, x, y, z, vx=0.0, vy=0.0, vz=0.0):
    return _decoded(mavlink2.MAVLink_local_position_ned_message(ms, x, y, z, vx, vy, vz))


def test_non_finite_positions_and_attitudes_are_rejected_counted_and_warned_once():
    obs = TelemetryObserver(1, 1)
    obs.observe(_position(1000, 1.0, 2.0, -3.0), 1.0)
    v = obs.vehicle
    good = v.position.copy()
    assert np.array_equal(good, [2.0, 1.0, 3.0]) and v.position_time == 1.0
    warned = []
    for k, bad in enumerate([(math.nan, 2.0, -3.0), (1.0, math.inf, -3.0), (1.0, 2.0, -3.0)]):
        vx = math.nan if k == 2 else 0.0                   # a NaN velocity is no estimate either
        events = obs.observe(_position(1100 + 100 * k, *bad, vx=vx), 1.1 + 0.1 * k)
        warned += [e for e in events if e[0] == telemetry.WARN]
        assert (telemetry.POSITION, None) not in events
    assert np.array_equal(v.position, good) and v.position_time == 1.0
    assert obs.counters['estimates_invalid'] == 3 and len(warned) == 1  # once per run
    assert 'not finite' in warned[0][1]
    obs.observe(_decoded(mavlink2.MAVLink_attitude_message(1500, 0.0, 0.0, 0.5, 0, 0, 0)), 1.5)
    yaw = v.yaw
    events = obs.observe(_decoded(mavlink2.MAVLink_attitude_message(
        1600, 0.0, 0.0, math.nan, 0, 0, 0)), 1.6)
    assert v.yaw == yaw and obs.counters['attitude_invalid'] == 1 and events
    assert obs.rx_time == 1.6                               # heard, though not believed
    events = obs.observe(_position(1700, 1.5, 2.0, -3.0), 1.7)  # a good one ends the run
    assert (telemetry.POSITION, None) in events and v.position_time == 1.7
    events = obs.observe(_position(1800, math.nan, 0.0, 0.0), 1.8)
    assert [e for e in events if e[0] == telemetry.WARN]    # a new run warns again


def test_a_frozen_estimate_is_not_fresh():
    obs = TelemetryObserver(1, 1)
    v = obs.vehicle
    obs.observe(_position(5000, 1.0, 2.0, -3.0, vx=2.0), 5.0)
    for k in range(5):                                      # the same message, repeated
        assert (telemetry.POSITION, None) not in obs.observe(
            _position(5000, 1.0, 2.0, -3.0, vx=2.0), 5.1 + 0.1 * k)
    assert v.position_time == 5.0 and obs.counters['estimates_frozen'] == 5
    obs.observe(_position(4990, 1.0, 2.0, -3.0), 5.7)       # 10 ms back: reordered, not news
    assert v.position_time == 5.0 and obs.counters['reboots'] == 0
    # time advancing, velocity 2 m/s north, but the position never moves: frozen after 0.5 s
    times = []
    for k in range(1, 30):
        events = obs.observe(_position(5000 + 33 * k, 1.0, 2.0, -3.0, vx=2.0), 6.0 + 0.033 * k)
        if (telemetry.POSITION, None) in events:
            times.append(33 * k)
    assert times and max(times) <= 1000 * telemetry.FROZEN_AFTER + 33
    assert obs.counters['estimates_frozen'] > 6
    # hovering with an unmoving position and no velocity is a fresh estimate
    for k in range(30):
        assert (telemetry.POSITION, None) in obs.observe(
            _position(7000 + 33 * k, 4.0, 2.0, -3.0), 8.0 + 0.033 * k)


def test_a_reboot_still_resets_the_clock_and_is_reported():
    obs = TelemetryObserver(1, 1)
    obs.observe(_position(90000, 1.0, 2.0, -3.0), 1.0)
    events = obs.observe(_position(2000, 0.0, 0.0, 0.0), 1.1)
    assert (telemetry.REBOOT, None) in events and obs.vehicle.position_time == 1.1
