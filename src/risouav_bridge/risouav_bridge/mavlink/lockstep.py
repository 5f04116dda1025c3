"""
The lockstep waits for the planner too (issue 17: `risouav mission --speed F`).

risouav_sim holds its physics while the bridge's TIMESYNC answers lag its telemetry (PX4
SITL's lockstep). That keeps the sim time with the bridge, but not with the planner: on a busy
machine the receding horizon fell behind the ambulance's reports, sent no setpoint from any of
them (each was older than its 0.5 s of sim time when it got to it), and the vehicle held. So,
with sim time, while the bridge follows setpoints and the newest one is more than `lag` s of
sim time old, the bridge keeps its TIMESYNC answer back and gives it with the next setpoint:
the sim holds, the planner catches up, then the sim goes on.

It never waits for a planner that has stopped: once no setpoint has come for `wall_max` s of
wall time, requests are answered at once again, so the bridge's own setpoint timeout (its hold,
then its landing) runs in sim time as it does without the gate. The sim's own cap (a hold lasts
at most its LOCKSTEP_HOLD_MAX of wall time) bounds each wait as well. Pure Python: the caller
passes its node time and, optionally, a wall clock.
"""

import time

PLANNER_LAG_S = 0.25      # sim s: the receding horizon's setpoints come every 0.1 s of it
PLANNER_WALL_MAX_S = 1.0  # wall s without a setpoint after which a planner is not waited for


class PlannerLockstep:
    """Which TIMESYNC request to answer now; one held back is answered with the next setpoint."""

    def __init__(self, lag=PLANNER_LAG_S, wall_max=PLANNER_WALL_MAX_S, wall=time.monotonic):
        self.lag = float(lag)
        self.wall_max = float(wall_max)
        self._wall = wall
        self._setpoint = None       # (node time, wall time) of the newest setpoint
        self._held = None           # ts1 of the request held back
        self.counters = {'timesync_held': 0, 'timesync_released': 0}

    def behind(self, now, following):
        """Say whether the planner lags: following, its newest setpoint > lag s old, not gone."""
        if not following or self._setpoint is None:
            return False
        t, wall = self._setpoint
        return now - t > self.lag and self._wall() - wall < self.wall_max

    def on_request(self, ts1, now, following):
        """Take a TIMESYNC request at node time now; return the ts1 to answer now, or None."""
        if self.behind(now, following):
            self._held = ts1        # the newest: the sim reads the newest answer it got
            self.counters['timesync_held'] += 1
            return None
        self._held = None
        return ts1

    def on_setpoint(self, now):
        """Take a setpoint at node time now; return a held-back ts1 to answer now, or None."""
        self._setpoint = (now, self._wall())
        held, self._held = self._held, None
        if held is not None:
            self.counters['timesync_released'] += 1
        return held
