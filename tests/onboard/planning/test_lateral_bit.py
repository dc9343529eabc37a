"""Lateral BIT*: curvilinear coordinates, paths around obstacles, repair, no-solution."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from onboard.planning.curvilinear import Curvilinear
from onboard.planning.lateral_bit import LateralBIT, LateralBITParameters, PlanStatus, Window

STRAIGHT = [(0.0, 0.0), (100.0, 0.0)]


def _circles(*circles):
    def blocked(xy):
        out = np.zeros(len(xy), dtype=bool)
        for x, y, r in circles:
            out |= np.hypot(xy[:, 0] - x, xy[:, 1] - y) < r
        return out

    return blocked


def _clear_of(path, blocked, step=0.1):
    pts = np.asarray(path)
    for a, b in itertools.pairwise(pts):
        n = max(2, math.ceil(math.dist(a, b) / step))
        seg = a + (b - a) * np.linspace(0, 1, n)[:, None]
        if blocked(seg).any():
            return False
    return True


def test_curvilinear_coordinates_round_trip_on_a_bent_path():
    frame = Curvilinear([(0, 0), (50, 0), (50, 40)])
    assert frame.length == pytest.approx(90.0)
    for p, q in [(10, 3), (30, -4), (70, 2.5), (85, -1)]:
        x, y = frame.to_xy([p], [q])[0]
        assert frame.to_pq(x, y) == pytest.approx((p, q), abs=1e-9)
    # Left of the path is +q: north of the first leg, west of the second.
    assert frame.to_xy([10], [3])[0] == pytest.approx((10, 3))
    assert frame.to_xy([70], [3])[0] == pytest.approx((47, 20))
    with pytest.raises(ValueError, match="at least two distinct points"):
        Curvilinear([(1, 1), (1, 1)])


def test_in_open_water_the_local_path_is_the_global_path():
    planner = LateralBIT(STRAIGHT, seed=1)
    planner.reset((30.0, 0.0), Window(-5, 35, -15, 15))
    result = planner.plan((0.0, 0.0), _circles())
    assert result.status is PlanStatus.SOLVED
    assert result.cost == pytest.approx(30.0, rel=1e-6)  # the seeds along the path
    assert max(abs(q) for _, q in result.path_pq) < 1e-9
    assert result.path_xy[0] == (0.0, 0.0) and result.path_xy[-1] == pytest.approx((30.0, 0.0))


@pytest.mark.parametrize("seed", range(5))
def test_a_rock_on_the_path_is_passed_with_a_short_detour(seed):
    rock = _circles((15.0, 0.3, 4.0))
    planner = LateralBIT(STRAIGHT, seed=seed)
    planner.reset((30.0, 0.0), Window(-5, 35, -15, 15))
    result = planner.plan((0.0, 0.0), rock)
    assert result.solved
    assert _clear_of(result.path_xy, rock)
    assert 30.0 < result.cost < 30.0 * 1.8
    assert max(abs(q) for _, q in result.path_pq) < 9.0  # hugs the rock, not the window edge
    assert result.first_solution_s <= result.seconds


def test_a_new_obstacle_prunes_the_tree_and_the_repair_goes_around_it():
    planner = LateralBIT(STRAIGHT, seed=3)
    planner.reset((30.0, 0.0), Window(-5, 35, -15, 15))
    first = planner.plan((0.0, 0.0), _circles())
    assert first.solved and not first.repaired
    log = _circles((20.0, 0.0, 2.5))
    second = planner.plan((2.0, 0.0), log)
    assert second.solved and second.repaired
    assert _clear_of(second.path_xy, log)
    # The goal side of the tree survived the cut: far fewer vertices than a fresh start.
    assert planner.tree is not None and (planner.tree.parent >= 0).sum() > 5


def test_a_boat_that_moved_reconnects_to_the_tree_without_a_new_search():
    planner = LateralBIT(STRAIGHT, seed=4)
    planner.reset((30.0, 0.0), Window(-5, 35, -15, 15))
    rock = _circles((15.0, 0.0, 3.0))
    assert planner.plan((0.0, 0.0), rock).solved
    moved = planner.plan((1.5, 0.4), rock, improve=False)
    assert moved.solved and moved.batches == 0
    assert moved.path_xy[0] == (1.5, 0.4) and _clear_of(moved.path_xy, rock)


def test_a_wall_across_the_window_gives_no_path_within_the_deadline():
    wall = _circles(*[(15.0, y, 1.5) for y in np.arange(-20, 21, 1.0)])
    params = LateralBITParameters(max_batches=3, deadline_s=1.0)
    planner = LateralBIT(STRAIGHT, params, seed=0)
    planner.reset((30.0, 0.0), Window(-5, 35, -15, 15))
    assert not planner.plan((0.0, 0.0), wall).solved  # none, or none yet


def test_a_boat_inside_an_obstacle_margin_can_still_leave():
    margin = _circles((1.0, 0.0, 1.0))  # the boat sits in an inflated margin
    planner = LateralBIT(STRAIGHT, seed=2)
    planner.reset((30.0, 0.0), Window(-5, 35, -15, 15))
    assert planner.plan((0.5, 0.0), margin).solved


def test_a_search_cut_short_by_its_deadline_says_so_and_a_finished_one_does_not():
    wall = _circles(*[(20.0, float(y), 1.5) for y in range(-16, 17, 2)])  # the whole window
    slow = LateralBIT(STRAIGHT, LateralBITParameters(deadline_s=0.0), seed=1)
    slow.reset((30.0, 0.0), Window(-5, 35, -15, 15))
    assert slow.plan((0.0, 0.0), wall).status is PlanStatus.SEARCHING and slow.out_of_time
    patient = LateralBIT(STRAIGHT, LateralBITParameters(deadline_s=math.inf), seed=1)
    patient.reset((30.0, 0.0), Window(-5, 35, -15, 15))
    assert patient.plan((0.0, 0.0), wall).status is PlanStatus.NO_PATH
    assert not patient.out_of_time
    assert patient.plan((0.0, 0.0), _circles()).solved and not patient.out_of_time


def test_a_search_cut_short_goes_on_at_the_next_call_until_it_finds_the_way():
    """A slow computer: every call stops after its few expansions, and the search still
    ends, with the same kind of path as one that had all the time it wanted, even when a
    new obstacle cuts the tree part-way through."""
    rock = _circles((15.0, 0.3, 4.0))
    planner = LateralBIT(STRAIGHT, LateralBITParameters(deadline_s=0.0), seed=2)
    planner.reset((30.0, 0.0), Window(-5, 35, -15, 15))
    calls, result = 0, None
    while (result is None or not result.solved) and calls < 500:
        calls += 1
        blocked = rock if calls < 5 else _circles((15.0, 0.3, 4.0), (25.0, -6.0, 2.0))
        result = planner.plan((0.0, 0.0), blocked)
        assert result.status is not PlanStatus.NO_PATH, "an unfinished search is kept"
        assert (result.status is PlanStatus.SEARCHING) == planner.searching
    assert result is not None and result.solved and calls > 5, "it took many calls, and it finished"
    assert not planner.searching and result.batches >= 1
    assert _clear_of(result.path_xy, _circles((15.0, 0.3, 4.0), (25.0, -6.0, 2.0)))
    assert 30.0 < result.cost < 30.0 * 1.8


def test_a_search_left_behind_by_the_boat_starts_again_from_where_it_is():
    wall = _circles(*[(20.0, float(y), 1.5) for y in range(-16, 17, 2)])
    planner = LateralBIT(STRAIGHT, LateralBITParameters(deadline_s=0.0), seed=1)
    planner.reset((30.0, 0.0), Window(-5, 35, -15, 15))
    assert planner.plan((0.0, 0.0), wall).status is PlanStatus.SEARCHING and planner.searching
    result = planner.plan((5.0, 0.0), _circles())  # moved 5 m: a search from here
    while result.status is PlanStatus.SEARCHING:
        result = planner.plan((5.0, 0.0), _circles())
    assert result.solved and result.path_xy[0] == (5.0, 0.0)


def test_searches_resumed_over_a_changing_map_stay_sound():
    """A camera refining a rock's edge at every step while each search is cut short: what
    comes back is always a path to the goal clear of the map of its call."""
    planner = LateralBIT(STRAIGHT, LateralBITParameters(deadline_s=0.0, min_expansions=4), seed=7)
    planner.reset((30.0, 0.0), Window(-5, 35, -15, 15))
    rng = np.random.default_rng(0)
    found = 0
    for _ in range(400):
        rocks = _circles((15.0, rng.uniform(-1, 1), rng.uniform(2.5, 4.5)), (22.0, -5.0, 1.5))
        result = planner.plan((0.0, 0.0), rocks)
        if result.solved:
            found += 1
            assert _clear_of(result.path_xy, rocks)
            assert result.path_xy[-1] == pytest.approx((30.0, 0.0))
    assert found >= 3


def _room(*circles):
    """Metres from each point to the nearest circle's edge (<= 0: inside one)."""

    def room(xy):
        out = np.full(len(xy), np.inf)
        for x, y, r in circles:
            out = np.minimum(out, np.hypot(xy[:, 0] - x, xy[:, 1] - y) - r)
        return out

    return room


def _least_room(path, room, step=0.1):
    least = math.inf
    for a, b in itertools.pairwise(np.asarray(path)):
        n = max(2, math.ceil(math.dist(a, b) / step))
        least = min(least, float(room(a + (b - a) * np.linspace(0, 1, n)[:, None]).min()))
    return least


# Two rocks' margins leave an opening from q = -0.3 to q = 3.7 at p = 15: the global path
# runs through it 0.3 m from the lower margin's edge.
OPENING = ((15.0, -3.3, 3.0), (15.0, 6.7, 3.0))


@pytest.mark.parametrize("seed", range(3))
def test_where_there_is_room_the_path_keeps_off_the_obstacles_margin(seed):
    blocked, room = _circles(*OPENING), _room(*OPENING)
    hugging = LateralBIT(STRAIGHT, seed=seed)
    hugging.reset((30.0, 0.0), Window(-5, 35, -15, 15))
    plain = hugging.plan((0.0, 0.0), blocked)
    assert plain.solved and _least_room(plain.path_xy, room) < 0.5  # the shortest grazes it
    keeping_off = LateralBIT(STRAIGHT, seed=seed)
    keeping_off.reset((30.0, 0.0), Window(-5, 35, -15, 15))
    result = keeping_off.plan((0.0, 0.0), blocked, room=room)
    assert result.solved and _clear_of(result.path_xy, blocked)
    assert _least_room(result.path_xy, room) > 0.7
    assert result.cost < 30.0 * 1.3  # a small detour, not the window's edge


def test_an_obstacle_seen_beside_the_tree_reprices_it_and_the_path_moves_off():
    """The tree was grown in open water; then a rock is seen whose margin passes 0.3 m from
    the path without cutting it. The tree's costs follow the map, so the next search moves
    the path off rather than keep the one it priced before."""
    planner = LateralBIT(STRAIGHT, seed=5)
    planner.reset((30.0, 0.0), Window(-5, 35, -15, 15))
    assert planner.plan((0.0, 0.0), _circles(), room=_room()).solved
    blocked, room = _circles(*OPENING), _room(*OPENING)
    result = planner.plan((0.0, 0.0), blocked, room=room)
    assert result.solved and not result.repaired  # nothing was cut
    assert _least_room(result.path_xy, room) > 0.7
