"""
`risouav mission --speed 4` (issue 17): the whole graph on the /clock of risouav_sim.

Checked from mission.json and the test's own wall clock, not from the runner's figures of
speed: the route's sim time is the scenario's route duration, the wall time the runner
measured over it lies within the test's own, the slots of the route were sampled in sim time,
the lockstep never made the graph crawl (at least half of real time), and the mission
completed and landed. How much faster is the machine's, and the bench measures it: in real
time the graph takes 1.7 of the two cores, and at --speed 4 this machine kept 1.04-1.49x
alone (195-199 slots) and 1.06-1.08x in full runs (191-198 slots: a saturated machine skips
some). LoS is printed, not asserted here: the LoS tests (test_mission_e2e, the link cut)
assert it at the same speed, from their own samples of the flight.
"""

import json

import pytest
from risouav_fixtures import DENSE_URBAN as SCENARIO
from risouav_planner.scenario import load_scenario

SPEED = 4.0

pytestmark = pytest.mark.e2e


def test_a_mission_at_speed_4_runs_on_sim_time(speed4_mission):
    route = load_scenario(SCENARIO).route
    flown = speed4_mission           # `risouav mission SCENARIO --seed 0 --speed 4`
    wall = flown.wall_s
    assert flown.returncode == 0, flown.output[-5000:]
    report = json.loads((flown.out / 'mission.json').read_text())
    clock = report['clock']
    print(f"--speed {SPEED:g}: LoS {report['los_fraction']:.3f}, slots "
          f"{report['slots_flown']}, tracking {report['tracking_error']}, clock {clock}, "
          f'{wall:.0f} s wall for the whole mission')
    assert report['completed'] and report['landed'], report.get('not_completed_because')
    assert clock['use_sim_time'] is True and clock['speed'] == SPEED
    # the route's time is sim time: the scenario's duration, over a wall time within the test's
    assert abs(clock['route_s'] - route.duration) < 0.05 * route.duration + 0.5, clock
    assert clock['route_wall_s'] < wall
    assert 0.5 < clock['speed_kept'] <= SPEED * 1.05, clock
    assert report['slots_flown'] >= 180, report['slots_flown']
    assert all(code == 0 for code in report['exit_codes'].values()), report['exit_codes']
