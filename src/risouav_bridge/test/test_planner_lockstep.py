"""PlannerLockstep: TIMESYNC answers wait for a lagging planner, never for a stopped one."""

from risouav_bridge.mavlink.lockstep import PlannerLockstep


class Wall:
    """A wall clock the test moves by hand."""

    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def gate_and_wall():
    """Return a gate (lag 0.25 s, wall_max 1 s) on a hand-moved wall clock, and that clock."""
    wall = Wall()
    return PlannerLockstep(lag=0.25, wall_max=1.0, wall=wall), wall


def test_requests_are_answered_at_once_while_setpoints_are_fresh_or_not_followed():
    gate, wall = gate_and_wall()
    assert gate.on_request(1, 0.0, following=True) == 1     # no setpoint yet: not waited for
    assert gate.on_setpoint(0.0) is None
    assert gate.on_request(2, 0.2, following=True) == 2     # 0.2 s old: fresh
    assert gate.on_request(3, 5.0, following=False) == 3    # old, but not following
    assert gate.counters == {'timesync_held': 0, 'timesync_released': 0}


def test_a_lagging_planner_holds_the_newest_request_until_its_next_setpoint():
    gate, wall = gate_and_wall()
    gate.on_setpoint(10.0)
    wall.t += 0.1
    assert gate.on_request(7, 10.3, following=True) is None    # 0.3 s of sim time old
    wall.t += 0.1
    assert gate.on_request(8, 10.32, following=True) is None
    wall.t += 0.2
    assert gate.on_setpoint(10.32) == 8        # the newest held, answered with the setpoint
    assert gate.on_setpoint(10.42) is None     # answered once
    assert gate.on_request(9, 10.45, following=True) == 9
    assert gate.counters == {'timesync_held': 2, 'timesync_released': 1}


def test_a_planner_silent_for_wall_max_of_wall_time_is_not_waited_for():
    gate, wall = gate_and_wall()
    gate.on_setpoint(10.0)
    wall.t += 0.9
    assert gate.on_request(1, 10.5, following=True) is None
    wall.t += 0.2                                # 1.1 s of wall time since the last setpoint
    assert gate.on_request(2, 10.6, following=True) == 2
    assert gate.on_setpoint(20.0) is None        # the one held before was superseded
