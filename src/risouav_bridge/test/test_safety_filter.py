"""
The setpoint safety filter against a separate geometry: a brute-force grid on box worlds.

The reference is independent of the filter's shapely columns and of fcl: the distance from a
point to an axis-aligned box is the closed form |max(lo - q, 0, q - hi)|, evaluated on a
0.1 m grid of candidate points; the nearest candidate farther than the clearance from every
box and inside the fence is the brute-force answer.
"""

import math

import numpy as np
import pytest
from risouav_planner.world import World

from risouav_bridge.mavlink import safety
from risouav_bridge.mavlink.safety import finite_target, SafetyFilter

BOXES = [(0.0, 0.0, 10.0, 10.0, 20.0), (12.0, 0.0, 20.0, 10.0, 8.0)]
CLEARANCE = 3.0
BOX_MIN = (-30.0, -30.0, 2.0)
BOX_MAX = (50.0, 40.0, 40.0)
STEP = 0.1


@pytest.fixture(scope='module')
def world():
    return World.from_boxes(BOXES, bounds_xy=((-30, -30), (50, 40)))


@pytest.fixture(scope='module')
def flt(world):
    return SafetyFilter(BOX_MIN, BOX_MAX, world, CLEARANCE)


def _box_distance(q):
    """Closed-form distance (N,) from points q (N,3) to the nearest box (0 inside)."""
    d = np.full(len(q), np.inf)
    for x0, y0, x1, y1, h in BOXES:
        lo, hi = np.array([x0, y0, 0.0]), np.array([x1, y1, h])
        gap = np.maximum(np.maximum(lo - q, 0.0), q - hi)
        d = np.minimum(d, np.linalg.norm(gap, axis=1))
    return d


def _brute_force_nearest(p, reach):
    """Nearest grid point within reach of p that is clear of every box and in the fence."""
    axes = [np.arange(max(p[i] - reach, BOX_MIN[i]), min(p[i] + reach, BOX_MAX[i]) + 1e-9,
                      STEP) for i in range(3)]
    best, best_d = None, math.inf
    for x in axes[0]:       # one yz slab at a time keeps the memory small
        yy, zz = np.meshgrid(axes[1], axes[2], indexing='ij')
        q = np.column_stack([np.full(yy.size, x), yy.ravel(), zz.ravel()])
        q = q[_box_distance(q) > CLEARANCE]
        if len(q) == 0:
            continue
        d = np.linalg.norm(q - p, axis=1)
        k = int(np.argmin(d))
        if d[k] < best_d:
            best, best_d = q[k], d[k]
    return best, best_d


# targets: deep inside, near a wall inside, below a roof, near a corner outside, in the 2 m
# gap between the boxes (less than twice the clearance), just above the lower roof
CASES = [(5.0, 5.0, 10.0), (1.0, 5.0, 10.0), (5.0, 5.0, 19.0), (-1.0, -1.0, 10.0),
         (11.0, 5.0, 5.0), (16.0, 5.0, 9.0)]


@pytest.mark.parametrize('target', CASES)
def test_nearest_clear_point_matches_a_brute_force_grid(flt, world, target):
    p = np.array(target)
    q, why = flt.apply(p)
    assert why == safety.BUILDING
    d = float(np.linalg.norm(q - p))
    ref, ref_d = _brute_force_nearest(p, d + 0.5)
    assert ref is not None
    # the grid point is within STEP * sqrt(3) / 2 of the true nearest; the filter keeps
    # MARGIN (+ its circumscribed-polygon factor, 0.5 % of the clearance) beyond the clearance
    slack = STEP * math.sqrt(3) / 2
    assert ref_d - slack - 1e-9 <= d <= ref_d + slack + safety.MARGIN + 0.005 * CLEARANCE + 0.01
    assert _box_distance(q[None])[0] > CLEARANCE            # clear by the closed form
    assert world.points_clear(q[None], CLEARANCE)[0]        # and by the world's own test
    assert np.all(q >= BOX_MIN) and np.all(q <= BOX_MAX)


def test_near_a_roof_edge_the_filter_is_safe_but_may_go_farther(flt, world):
    """The columns have square roof edges where the inflated box is rounded (module doc)."""
    p = np.array([5.0, 11.5, 21.0])              # 1.5 m out of and 1 m above the edge
    q, why = flt.apply(p)
    d = float(np.linalg.norm(q - p))
    ref, ref_d = _brute_force_nearest(p, d + 0.5)
    assert abs(ref_d - (CLEARANCE - math.hypot(1.5, 1.0))) < STEP   # radially off the edge
    assert ref_d - STEP <= d <= ref_d + (math.sqrt(2) - 1) * CLEARANCE
    assert _box_distance(q[None])[0] > CLEARANCE and world.points_clear(q[None], CLEARANCE)[0]


def test_safe_targets_pass_unchanged_and_the_fence_clamps(flt):
    p = np.array([-10.0, 20.0, 15.0])
    q, why = flt.apply(p)
    assert why is None and np.array_equal(q, p)
    q, why = flt.apply([-40.0, 20.0, 70.0])     # outside the fence and above the band
    assert why == safety.FENCE and np.array_equal(q, [-30.0, 20.0, 40.0])
    q, why = flt.apply([5.0, 5.0, 60.0])        # above the band over a building: fence only
    assert why == safety.FENCE and np.array_equal(q, [5.0, 5.0, 40.0])


def test_no_world_is_the_fence_box_only():
    flt = SafetyFilter((-5, -5, 2), (5, 5, 30))
    q, why = flt.apply([50.0, 0.0, 100.0])
    assert why == safety.FENCE and list(q) == [5.0, 0.0, 30.0]
    assert flt.is_safe([0.0, 0.0, 10.0]) and not flt.is_safe([0.0, math.nan, 10.0])


def test_fallback_search_finds_a_clear_point_when_the_columns_leave_none(world):
    """A band entirely under the roof of a fence-filling column: only the search can answer."""
    tight = SafetyFilter((-2.0, -2.0, 2.0), (12.0, 12.0, 15.0), world, CLEARANCE)
    q, why = tight.apply([5.0, 5.0, 10.0])
    assert why == safety.BUILDING and q is None      # nowhere in this fence is clear
    wide = SafetyFilter((-6.0, 3.0, 2.0), (16.0, 7.0, 30.0), world, CLEARANCE)
    wide._free = [f.buffer(-1e9) for f in wide._free]   # no column answer: force the search
    q, why = wide.apply([5.0, 5.0, 10.0])
    assert why == safety.BUILDING and world.points_clear(q[None], CLEARANCE)[0]
    # the search's spheres step SEARCH_STEP: within a step of the exact west exit (8 m away)
    assert abs(np.linalg.norm(q - [5.0, 5.0, 10.0]) - 8.0) < safety.SEARCH_STEP + 0.05


def test_finite_target_refuses_any_non_finite_field():
    assert finite_target([1.0, 2.0, 3.0], [0.0, 0.0, 0.0], 0.5)
    assert finite_target([1.0, 2.0, 3.0])
    assert not finite_target([1.0, math.nan, 3.0])
    assert not finite_target([1.0, 2.0, 3.0], [math.inf, 0.0, 0.0])
    assert not finite_target([1.0, 2.0, 3.0], None, math.nan)
