"""
StreamRates, the telemetry rates the bridge asks for, against a scripted autopilot.

Each command it returns is packed into a real COMMAND_LONG by pymavlink and decoded back, so
the test reads what goes on the wire: MAV_CMD_SET_MESSAGE_INTERVAL (511), param1 the message
id, param2 the interval in us (1e6 / Hz).
"""

from pymavlink.dialects.v20 import common as mavlink2

from risouav_bridge.mavlink.stream_rates import StreamRates

ACCEPTED, TEMPORARILY_REJECTED, FAILED = 0, 1, 4
ATTITUDE, GLOBAL_POSITION_INT = 30, 33


def on_wire(commands):
    """Return [(command, msgid, Hz)] of the COMMAND_LONGs the returned commands become."""
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)
    out = []
    for command, params in commands:
        packed = mavlink2.MAVLink_command_long_message(1, 1, command, 0, *params).pack(mav)
        msg = mav.decode(bytearray(packed))
        out.append((msg.command, int(msg.param1), round(1e6 / msg.param2, 3)))  # float32
    return out


def rates(attitude=30.0, position=10.0, **kw):
    r = StreamRates({ATTITUDE: attitude, GLOBAL_POSITION_INT: position}, **kw)
    r.restart()
    return r


def test_each_rate_is_asked_in_turn_until_accepted():
    r = rates()
    assert on_wire(r.update(0.0)) == [(511, ATTITUDE, 30.0)]
    assert r.update(0.1) == []                 # one at a time: waits for the ACK
    r.on_ack(400, ACCEPTED, 0.2)               # another command's ACK is not ours
    assert r.update(0.3) == []
    r.on_ack(511, ACCEPTED, 0.3)
    assert on_wire(r.update(0.35)) == [(511, GLOBAL_POSITION_INT, 10.0)]
    r.on_ack(511, ACCEPTED, 0.4)
    assert r.update(5.0) == []
    assert r.status() == {'ATTITUDE': 'set', 'GLOBAL_POSITION_INT': 'set'}
    assert r.counters['stream_rates_set'] == 2


def test_unanswered_requests_are_resent_then_given_up():
    r = rates(ack_timeout=0.5, attempts=3)
    sent = [(t, on_wire(r.update(t))) for t in (0.0, 0.2, 0.5, 0.9, 1.0, 1.4, 1.5)]
    attitude = [t for t, c in sent if c == [(511, ATTITUDE, 30.0)]]
    assert attitude == [0.0, 0.5, 1.0]          # every ack_timeout, `attempts` times
    # at 1.5 the third attempt timed out: ATTITUDE is left alone and the next one is asked
    assert sent[-1][1] == [(511, GLOBAL_POSITION_INT, 10.0)]
    assert r.status()['ATTITUDE'] == 'unanswered'


def test_a_refusal_moves_on_and_a_busy_autopilot_is_asked_again():
    r = rates(ack_timeout=0.5)
    r.update(0.0)
    r.on_ack(511, TEMPORARILY_REJECTED, 0.1)
    assert r.update(0.3) == []
    assert on_wire(r.update(0.6)) == [(511, ATTITUDE, 30.0)]
    r.on_ack(511, FAILED, 0.7)
    assert on_wire(r.update(0.7)) == [(511, GLOBAL_POSITION_INT, 10.0)]
    assert r.status() == {'ATTITUDE': 'refused', 'GLOBAL_POSITION_INT': 'asked'}


def test_zero_leaves_a_stream_alone_and_restart_asks_again():
    r = rates(position=0.0)
    assert on_wire(r.update(0.0)) == [(511, ATTITUDE, 30.0)]
    r.on_ack(511, ACCEPTED, 0.1)
    assert r.update(0.2) == []                  # GLOBAL_POSITION_INT: the autopilot's rate
    r.restart()                                 # a reboot: the defaults are back
    assert on_wire(r.update(0.3)) == [(511, ATTITUDE, 30.0)]
    assert r.status() == {'ATTITUDE': 'asked'}


def test_nothing_is_asked_before_a_link():
    r = StreamRates({ATTITUDE: 30.0})
    assert r.update(0.0) == [] and r.status() == {}
    r.on_ack(511, ACCEPTED, 0.1)                # a stray ACK changes nothing
    assert r.status() == {}
