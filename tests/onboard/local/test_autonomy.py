"""The local stack in closed loop on the simulator: each scenario's hazard is passed with no
collision, and the stack holds station rather than guess when the way is shut."""

from __future__ import annotations

import functools
import math
import time

import numpy as np
import pytest

from onboard.local.autonomy import AutonomyParameters, Command, LocalAutonomy
from onboard.perception.sonar import SonarSweep
from onboard.planning.lateral_bit import LateralBITParameters
from onboard.sim.scenarios import SCENARIOS, ScenarioOutcome, run_scenario, summarise
from onboard.sim.sensors import CameraModel, depth_under
from onboard.sim.world import Boat, Obstacle

HAZARDS = [
    ("rock_on_path", 3),
    ("rock_field", 1),
    ("floating_log", 2),
    ("shallow_rock", 5),
    ("weeds_near_shore", 4),
    ("snag", 6),
]


# Each search runs to its end: a seed sails the same on a loaded CI machine as here (the
# wall-clock deadline has its own tests below, and `voyageur sim scenarios` keeps the Atom's).
UNHURRIED = LateralBITParameters(deadline_s=math.inf)


@functools.cache
def _sailed(name: str, seed: int) -> tuple[ScenarioOutcome, tuple[float, ...]]:
    """A hazard's scenario sailed once (each is seeded, so once is enough for every test
    here), and for the shallow rock what the sonar and camera layers held at the rock when
    the boat came within 10 m: (sonar, camera)."""
    seen: list[float] = []
    if name != "shallow_rock":
        return run_scenario(name, seed, planner=UNHURRIED), ()
    rock = SCENARIOS[name](seed).obstacles[0]

    def watch(stack, boat, t):
        if math.dist((boat.x, boat.y), (rock.x, rock.y)) < 10 and not seen:
            g = stack.grid
            cells = [
                g.index(rock.x + dx, rock.y + dy)
                for dx in np.arange(-rock.radius_m - 1, rock.radius_m + 1, 0.25)
                for dy in np.arange(-rock.radius_m - 1, rock.radius_m + 1, 0.25)
            ]
            seen.append(max(g.layers["sonar"][r, c] for r, c in cells))
            seen.append(max(g.layers["camera"][r, c] for r, c in cells))

    return run_scenario(name, seed, on_step=watch, planner=UNHURRIED), tuple(seen)


@pytest.mark.parametrize(("name", "seed"), HAZARDS)
def test_each_hazard_is_passed_without_a_collision(name, seed):
    outcome, _ = _sailed(name, seed)
    assert outcome.arrived, outcome.as_dict()
    assert outcome.collisions == 0, outcome.as_dict()
    # No drunken sailor: barely any going backwards along the path outside evasions; at a
    # rock wall the boat explores along it and turns back from a dead end, but not for long;
    # past a snag it has marked just ahead, the way round may begin a few metres back.
    allowed = {"rock_field": 15.0, "snag": 6.0}.get(name, 2.0)
    assert outcome.regress_m < allowed, outcome.as_dict()
    # The hull (1.3 x 0.9 m, steered on the GPS and compass's estimate, set by a current)
    # never touched anything; the snag is the one thing it is meant to meet.
    assert outcome.min_clearance_m > 0.0, outcome.as_dict()
    assert math.hypot(*outcome.drift_mps) >= 0.05
    if name == "snag":
        assert outcome.evasions >= 1 and outcome.snag_stops >= 1
    if name == "shallow_rock":  # avoided only because the sonar saw it
        assert outcome.success
        sonar, camera = _sailed(name, seed)[1]
        assert sonar > 0, "the sonar layer held no evidence at the rock"
        assert camera <= 0, "the camera cannot see a rock under the surface"


def _walled_off(
    params: LateralBITParameters, steps: int
) -> tuple[LocalAutonomy, list[Command], list[bool]]:
    """The boat before a wall across the whole window; the commands, and after each step
    whether a search was still going on."""
    path = [(0.0, 0.0), (100.0, 0.0)]
    stack = LocalAutonomy(path, planner_params=params)
    wall = [Obstacle(12.0, float(y), 1.2) for y in np.arange(-20, 20.5, 1.0)]
    camera = CameraModel(fov_rad=math.radians(170), columns=120)
    rng = np.random.default_rng(0)
    commands, searching = [], []
    for k in range(steps):
        hits, misses = camera.scan(0.0, 0.0, 0.0, wall, rng)
        stack.observe_camera((0.0, 0.0), hits, misses)
        commands.append(stack.step((0.0, 0.0, 0.0), k * 0.1, 1.0))
        searching.append(stack.planner.searching)
        if stack.q_centre != 0.0:
            break
    return stack, commands, searching


def test_the_stack_holds_station_when_the_way_ahead_is_walled_off():
    stack, commands, _ = _walled_off(LateralBITParameters(deadline_s=math.inf), 15)
    # No way through for the first second: hold station, thrusters at zero.
    assert [c.mode for c in commands[:10]] == ["hold"] * 10
    assert all(c.speed_mps == 0.0 and c.turn_rps == 0.0 for c in commands[:10])
    # Then it looks sideways for a way round the end of what it has seen.
    assert stack.q_centre != 0.0


def test_searches_cut_short_by_a_slow_computer_hold_until_one_ends():
    """Every call runs out of time after a few expansions: the stack holds while the search
    goes on, however long that takes, and explores only once it has ended empty."""
    small = LateralBITParameters(deadline_s=0.0, first_batch=120, batch=60, max_batches=2)
    stack, commands, searching = _walled_off(small, 2000)
    assert stack.q_centre != 0.0, "the search ended, found nothing, and the boat explores"
    assert all(searching), "each step's search was cut short and went on at the next"
    assert len(commands) > 15, "holding on past the second a finished search would wait"
    assert {c.mode for c in commands[:-1]} == {"hold"}


def test_a_step_that_plans_twice_keeps_one_deadline():
    """Walled off, the step that begins a sideways move plans twice (its replan, then the
    move's first search): the second search gets only what the first left of the step's
    deadline, so the 10 Hz loop is not held up for two deadlines."""
    params = LateralBITParameters(deadline_s=0.05)
    calls: list[tuple[int, float | None, float]] = []
    step = 0

    def logged(plan):
        def timed(*args, **kwargs):
            tic = time.perf_counter()
            result = plan(*args, **kwargs)
            calls.append((step, kwargs.get("deadline_s"), time.perf_counter() - tic))
            return result

        return timed

    path = [(0.0, 0.0), (100.0, 0.0)]
    stack = LocalAutonomy(path, planner_params=params)
    stack.planner.plan = logged(stack.planner.plan)  # type: ignore[method-assign]
    wall = [Obstacle(12.0, float(y), 1.2) for y in np.arange(-20, 20.5, 1.0)]
    camera = CameraModel(fov_rad=math.radians(170), columns=120)
    rng = np.random.default_rng(0)
    for step in range(300):
        hits, misses = camera.scan(0.0, 0.0, 0.0, wall, rng)
        stack.observe_camera((0.0, 0.0), hits, misses)
        stack.step((0.0, 0.0, 0.0), step * 0.1, 1.0)
        if stack.q_centre != 0.0:
            break
    assert stack.q_centre != 0.0, "the boat began a sideways move"
    steps = [k for k in {c[0] for c in calls} if sum(c[0] == k for c in calls) > 1]
    assert steps, "some step planned twice"
    for k in steps:
        spent = 0.0
        for _, deadline, took in (c for c in calls if c[0] == k):
            # A first search that overran the deadline (a slow or loaded machine) leaves the
            # second nothing: 0, never a negative budget.
            left = max(0.0, params.deadline_s - spent)
            assert deadline is not None and deadline <= left + 1e-9
            spent += took


class _Current:
    """Open water that sets a hull 0.15 m/s towards a wall 12 m ahead."""

    drift_mps = (0.15, 0.05)

    def blocked(self, p, heading=0.0, hull=None):
        return False


def test_a_holding_boat_keeps_station_against_a_current():
    # Seed 2002 of rock_field: holding with its thrusters at zero while a search went on,
    # the boat was set 1.7 m onto the wall it had stopped short of. Here it holds for good
    # (it never explores), before a wall no search gets through.
    stack = LocalAutonomy(
        [(0.0, 0.0), (100.0, 0.0)],
        AutonomyParameters(hold_after_s=math.inf),
        planner_params=LateralBITParameters(deadline_s=math.inf),
    )
    wall = [Obstacle(12.0, float(y), 1.2) for y in np.arange(-20, 20.5, 1.0)]
    camera = CameraModel(fov_rad=math.radians(170), columns=120)
    rng = np.random.default_rng(0)
    boat = Boat(0.0, 0.0, heading=0.0)
    held = []
    for k in range(150):  # 15 s
        hits, misses = camera.scan(boat.x, boat.y, boat.heading, wall, rng)
        stack.observe_camera((boat.x, boat.y), hits, misses)
        command = stack.step((boat.x, boat.y, boat.heading), k * 0.1, 1.0)
        if command.mode != "hold":
            break
        held.append(math.hypot(boat.x, boat.y))
        boat.step(command.speed_mps, command.turn_rps, 0.1, _Current())
    assert len(held) == 150, "no way through: a hold of 15 s"
    # Unheld, the current would have set it 2.4 m; kept, it stays within a metre of its spot.
    assert max(held) < 1.0, max(held)


def test_the_end_of_a_leg_is_the_goal_even_after_exploring_sideways():
    """Exploring moves the window off the path; near the leg's end the goal is the end
    itself, where the executor waits, not a point 20 m beside it."""
    stack = LocalAutonomy([(0.0, 0.0), (40.0, 0.0)], seed=1)
    stack.side, stack.q_centre = -1.0, -20.0  # as after a sideways move to the right
    command = stack.step((15.0, -12.0, 0.0), 0.0, 1.0)
    assert command.mode == "track"
    assert stack.planner.goal == pytest.approx((40.0, 0.0))
    assert stack.path[-1] == pytest.approx((40.0, 0.0))
    window = stack.planner.window
    assert window is not None and window.q_min <= -12.0 and window.q_max >= 0.0


def test_what_was_mapped_moves_with_the_estimate_when_a_fix_pulls_it():
    # Seed 1008's collision: a rock mapped from one estimate, the estimate then pulled
    # 0.3-0.5 m by GPS noise, and the hull steered that much nearer the rock than it knew.
    stack = LocalAutonomy([(0.0, 0.0), (50.0, 0.0)])
    for _ in range(3):
        stack.observe_camera((0.0, 0.0), hits=[(6.0, 0.0)], misses=[])
    assert stack.blocked(np.array([[6.0, 0.0]]))[0]
    stack.estimate_pulled(0.0, 1.5)  # the boat is now believed 1.5 m further north
    # The rock is where the boat saw it, relative to the boat: 6 m ahead of the estimate.
    assert stack.grid.occupied_at([(6.0, 1.5)])[0]
    assert not stack.grid.occupied_at([(6.0, -0.5)])[0]


def test_the_stack_reads_the_current_across_its_heading_and_not_the_gps_pulls():
    """A boat heading east at 1 m/s, set 0.15 m/s north by a current, its estimate pulled
    back and forth by fixes: the stack's drift is the current across its heading (what it
    tells the MPC), and a pull is no motion."""
    stack = LocalAutonomy([(0.0, 0.0), (400.0, 0.0)], params=AutonomyParameters())
    x = y = 0.0
    for k in range(300):  # 30 s at 10 Hz
        pull = 0.3 if k % 10 == 5 else (-0.3 if k % 10 == 0 and k else 0.0)
        x, y = x + 0.1, y + 0.015 + pull
        stack.estimate_pulled(0.0, pull)
        stack.step((x, y, 0.0), k * 0.1, 1.0)
    assert stack.drift_mps[0] == pytest.approx(0.0, abs=1e-9)
    assert stack.drift_mps[1] == pytest.approx(0.15, abs=0.01)


def test_the_clear_side_is_the_one_away_from_what_was_sensed():
    stack = LocalAutonomy([(0.0, 0.0), (50.0, 0.0)])
    assert stack._clear_side(0.0, 0.0, 0.0) == 0.0
    for _ in range(3):  # a rock 2 m off the starboard side of a boat heading east
        stack.observe_camera((0.0, 0.0), hits=[(0.5, -2.0), (0.0, -2.0)], misses=[])
    assert stack._clear_side(0.0, 0.0, 0.0) == 1.0
    assert stack._clear_side(0.0, 0.0, math.pi) == -1.0  # heading west, it is to port


def test_the_suite_summary_reports_rates_and_failures():
    outcomes = [_sailed("rock_on_path", 3)[0], _sailed("snag", 6)[0]]
    table = summarise(outcomes)
    assert table["rock_on_path"]["success_rate"] == 1.0
    assert table["snag"]["evasions"] >= 1
    assert table["rock_on_path"]["failed_seeds"] == []


def test_simulated_sensors_see_what_they_should():
    rng = np.random.default_rng(0)
    log = Obstacle(10.0, 0.0, 0.5, "log")
    shallow = Obstacle(10.0, 0.0, 1.0, "shallow")
    hits, _misses = CameraModel().scan(0, 0, 0, [log], rng)
    assert len(hits) >= 1 and np.allclose(hits[:, 0], 9.5, atol=0.6)
    hits, _ = CameraModel().scan(0, 0, 0, [shallow], rng)
    assert len(hits) == 0  # under the surface: the camera sees water
    assert depth_under(8.5, 0.0, [shallow]) < 1.5 < depth_under(30.0, 0.0, [shallow])
    sweep = SonarSweep()
    angles = [sweep.next_angle() for _ in range(200)]
    assert max(angles) <= sweep.sector_rad / 2 + 1e-9
    assert min(angles) >= -sweep.sector_rad / 2 - 1e-9
    with pytest.raises(ValueError, match="unknown scenario"):
        run_scenario("whirlpool", 0)
