"""Closed-loop scenario suites for the local stack (seed paper Sections VII-C and VII-D).

Each scenario is a global path and what the satellite never saw, drawn from a seed; the boat
runs the whole local stack on simulated sensors (`onboard.sim.sensors`) at 10 Hz until it
reaches the end of the path, gives up, or runs out of time. As on the boat, the hull is a
1.3 x 0.9 m rectangle, the stack steers on the pose its GPS and compass give (not the truth),
a current of 0.05-0.2 m/s sets the boat sideways, and each search keeps the Atom's
wall-clock deadline. A run succeeds when the boat arrives with no collision; its clearance
is the least distance between the hull and any obstacle's surface along the way.

- `rock_on_path`: an unmapped rock on the global path (Fig. 17).
- `rock_field`: a wall of rocks across the path with a narrow opening 25-35 m off it (Fig. 20).
- `floating_log`: a log across the path, seen only by the camera.
- `shallow_rock`: a rock just under the surface, seen only by the sonar (Fig. 16), the
  water shoaling towards it.
- `weeds_near_shore`: weeds from the shore out over the path.
- `snag`: something no sensor sees stops the boat (weeds in the propeller): the evasive
  manoeuvre backs off, marks it and goes around.
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from onboard.local.autonomy import AutonomyParameters, LocalAutonomy
from onboard.local.hull import Hull
from onboard.local.legs import ATOM_DEADLINE_S
from onboard.local.pose import SimulatedNavigation
from onboard.perception.sonar import SonarSweep
from onboard.planning.lateral_bit import LateralBITParameters
from onboard.sim.local import sense
from onboard.sim.sensors import SONAR_KINDS, CameraModel
from onboard.sim.world import Boat, Obstacle, solid_at

__all__ = [
    "SCENARIOS",
    "Scenario",
    "ScenarioOutcome",
    "plot_suite",
    "run_scenario",
    "run_suite",
    "summarise",
]

Point = tuple[float, float]
STEP_S = 0.1


@dataclass(frozen=True)
class Scenario:
    name: str
    seed: int
    path: list[Point]
    obstacles: list[Obstacle]  # touching one is a collision
    snags: list[Obstacle] = field(default_factory=list)  # stop the boat; no sensor sees them

    @property
    def length_m(self) -> float:
        return sum(math.dist(a, b) for a, b in zip(self.path, self.path[1:], strict=False))

    @property
    def time_limit_s(self) -> float:
        return self.length_m / 0.3 + 120.0


def _rng(name: str, seed: int) -> np.random.Generator:
    return np.random.default_rng([seed, sum(map(ord, name))])


def _rock_on_path(seed: int) -> Scenario:
    r = _rng("rock_on_path", seed)
    rock = Obstacle(r.uniform(35, 65), r.uniform(-1, 1), r.uniform(2, 4), "rock")
    return Scenario("rock_on_path", seed, [(0.0, 0.0), (100.0, 0.0)], [rock])


def _rock_field(seed: int) -> Scenario:
    r = _rng("rock_field", seed)
    wall_x = r.uniform(55, 70)
    centre = float(r.choice([-1.0, 1.0])) * r.uniform(25, 35)
    half_gap = 3.5 + 1.2  # a 7 m opening between the rocks' edges
    rocks = [
        Obstacle(wall_x + r.uniform(-0.3, 0.3), float(y), 1.2, "rock")
        for y in np.arange(-45.0, 45.01, 2.0)
        if abs(y - centre) > half_gap
    ]
    return Scenario("rock_field", seed, [(0.0, 0.0), (150.0, 0.0)], rocks)


def _floating_log(seed: int) -> Scenario:
    r = _rng("floating_log", seed)
    cx, cy = r.uniform(35, 65), r.uniform(-2, 2)
    length, angle = r.uniform(6, 10), math.pi / 2 + r.uniform(-0.5, 0.5)
    n = math.ceil(length / 0.6)
    parts = [
        Obstacle(cx + s * math.cos(angle), cy + s * math.sin(angle), 0.4, "log")
        for s in np.linspace(-length / 2, length / 2, n)
    ]
    return Scenario("floating_log", seed, [(0.0, 0.0), (100.0, 0.0)], parts)


def _shallow_rock(seed: int) -> Scenario:
    r = _rng("shallow_rock", seed)
    rock = Obstacle(r.uniform(35, 65), r.uniform(-1, 1), r.uniform(1.5, 2.5), "shallow")
    return Scenario("shallow_rock", seed, [(0.0, 0.0), (100.0, 0.0)], [rock])


def _weeds_near_shore(seed: int) -> Scenario:
    r = _rng("weeds_near_shore", seed)
    shore_edge = r.uniform(7, 9)
    shore = [Obstacle(float(x), shore_edge + 2.0, 2.0, "shore") for x in np.arange(-10, 111, 2.0)]
    start, span = r.uniform(35, 60), r.uniform(10, 20)
    reach = r.uniform(-1.0, 1.5)  # how far out the weeds come (y of their outer edge)
    weeds = [
        Obstacle(float(x), float(y), 1.0, "weeds")
        for x in np.arange(start, start + span, 1.5)
        for y in np.arange(reach + 1.0, shore_edge + 0.5, 1.5)
    ]
    return Scenario("weeds_near_shore", seed, [(0.0, 0.0), (100.0, 0.0)], shore + weeds)


def _snag(seed: int) -> Scenario:
    r = _rng("snag", seed)
    snag = Obstacle(r.uniform(35, 65), r.uniform(-0.5, 0.5), 1.5, "snag")
    return Scenario("snag", seed, [(0.0, 0.0), (100.0, 0.0)], [], [snag])


SCENARIOS: dict[str, Callable[[int], Scenario]] = {
    "rock_on_path": _rock_on_path,
    "rock_field": _rock_field,
    "floating_log": _floating_log,
    "shallow_rock": _shallow_rock,
    "weeds_near_shore": _weeds_near_shore,
    "snag": _snag,
}


@dataclass
class ScenarioOutcome:
    name: str
    seed: int
    arrived: bool
    collisions: int
    snag_stops: int
    time_s: float
    distance_m: float
    regress_m: float  # backwards along the path while steering ahead (not evading, not holding)
    evasions: int
    holds: int
    replans: int
    max_plan_ms: float
    wall_s: float
    min_clearance_m: float = math.inf  # hull to the nearest obstacle's surface, over the run
    drift_mps: Point = (0.0, 0.0)
    closest: dict[str, Any] = field(default_factory=dict)
    """What the stack was doing at the least clearance: time, mode, speed through the water,
    the pose estimate's error: where to look when a run comes close."""
    trajectory: list[Point] = field(repr=False, default_factory=list)

    @property
    def success(self) -> bool:
        return self.arrived and self.collisions == 0

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "seed": self.seed,
            "success": self.success,
            "arrived": self.arrived,
            "collisions": self.collisions,
            "snag_stops": self.snag_stops,
            "time_s": round(self.time_s, 1),
            "distance_m": round(self.distance_m, 1),
            "regress_m": round(self.regress_m, 2),
            "evasions": self.evasions,
            "holds": self.holds,
            "replans": self.replans,
            "max_plan_ms": round(self.max_plan_ms, 1),
            "wall_s": round(self.wall_s, 2),
            "min_clearance_m": _metres(self.min_clearance_m),
            "drift_mps": [round(v, 3) for v in self.drift_mps],
            "closest": self.closest,
        }


class _Water:
    """The world as the boat's hull meets it (what `Boat.step` asks), drifting."""

    def __init__(self, scenario: Scenario, drift_mps: Point) -> None:
        self.solid = scenario.obstacles + scenario.snags
        self.drift_mps = drift_mps

    def blocked(self, p: Point, heading: float = 0.0, hull: Hull | None = None) -> bool:
        return solid_at(self.solid, p, heading, hull)


def run_scenario(
    name: str,
    seed: int,
    params: AutonomyParameters | None = None,
    on_step: Callable[[LocalAutonomy, Boat, float], None] | None = None,
    planner: LateralBITParameters | None = None,
) -> ScenarioOutcome:
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; choose one of {', '.join(SCENARIOS)}")
    began = time.perf_counter()
    scenario = SCENARIOS[name](seed)
    rng = np.random.default_rng([seed, 99])
    (x0, y0), (x1, y1) = scenario.path[0], scenario.path[1]
    params = params or AutonomyParameters()
    boat = Boat(x0, y0, heading=math.atan2(y1 - y0, x1 - x0), hull=params.hull)
    # The Atom's wall-clock deadline (ATOM_DEADLINE_S): a search cut short goes on over the
    # next steps, as on the boat; a busy machine may sail a seed otherwise.
    stack = LocalAutonomy(
        scenario.path,
        params,
        planner_params=planner or LateralBITParameters(deadline_s=ATOM_DEADLINE_S),
        seed=seed,
    )
    camera, sweep = CameraModel(), SonarSweep()
    sonar_seen = [o for o in scenario.obstacles if o.kind in SONAR_KINDS]
    current = _rng("current", seed)
    speed, towards = current.uniform(0.05, 0.2), current.uniform(-math.pi, math.pi)
    drift = (speed * math.cos(towards), speed * math.sin(towards))
    water = _Water(scenario, drift)
    navigation = SimulatedNavigation()
    tally = _Tally(p_last=stack.frame.to_pq(boat.x, boat.y)[0], trajectory=[(boat.x, boat.y)])
    last_speed, t, steps, arrived = 0.0, 0.0, 0, False
    while t < scenario.time_limit_s:
        here = (boat.x, boat.y)
        truth = (boat.x, boat.y, boat.heading, boat.speed)
        estimate = navigation.step(truth, t, STEP_S, rng, reversing=last_speed < 0)
        stack.estimate_pulled(*navigation.filter.take_pull())
        due = steps % 2 == 0
        sense(stack, boat, estimate, scenario.obstacles, sonar_seen, camera, sweep, rng, due)
        replans = stack.replans
        tic = time.perf_counter()
        command = stack.step(estimate, t, 1.0)
        last_speed = command.speed_mps
        if stack.replans != replans:
            tally.max_plan_ms = max(tally.max_plan_ms, (time.perf_counter() - tic) * 1e3)
        if command.mode in {"arrived", "stuck"}:
            arrived = command.mode == "arrived"
            break
        moved = boat.step(command.speed_mps, command.turn_rps, STEP_S, water)
        tally.after_step(boat, stack, scenario, command.mode, here, moved, t)
        if on_step is not None:
            on_step(stack, boat, t)
        t += STEP_S
        steps += 1
        if steps % 10 == 0:
            tally.trajectory.append((boat.x, boat.y))
    tally.trajectory.append((boat.x, boat.y))
    return ScenarioOutcome(
        name=name,
        seed=seed,
        arrived=arrived,
        collisions=tally.collisions,
        snag_stops=tally.snag_stops,
        time_s=t,
        distance_m=tally.distance,
        regress_m=tally.regress,
        evasions=stack.evasions,
        holds=stack.holds,
        replans=stack.replans,
        max_plan_ms=tally.max_plan_ms,
        wall_s=time.perf_counter() - began,
        min_clearance_m=tally.clearance,
        drift_mps=drift,
        closest=tally.closest,
        trajectory=tally.trajectory,
    )


@dataclass
class _Tally:
    """What a scenario's run counts, step by step: contacts (a collision with an obstacle,
    a stop at a snag), the least clearance, the distance sailed and sailed backwards."""

    p_last: float
    trajectory: list[Point]
    collisions: int = 0
    snag_stops: int = 0
    touching: bool = False
    clearance: float = math.inf
    distance: float = 0.0
    regress: float = 0.0
    max_plan_ms: float = 0.0
    closest: dict[str, Any] = field(default_factory=dict)

    def after_step(
        self,
        boat: Boat,
        stack: LocalAutonomy,
        scenario: Scenario,
        mode: str,
        here: Point,
        moved: bool,
        t: float,
    ) -> None:
        hull, pose = boat.hull, (boat.x, boat.y, boat.heading)
        clearance = hull.nearest_m(*pose, scenario.obstacles)
        if clearance < self.clearance:
            self.clearance = clearance
            estimate = stack.position or here
            self.closest = {
                "t_s": round(t, 1),
                "mode": mode,
                "speed_mps": round(boat.speed, 2),
                "estimate_error_m": round(math.dist(estimate, (boat.x, boat.y)), 2),
                "exploring": stack.side != 0.0,
            }
        if not moved:
            # What stopped the hull is what lies nearest it: an obstacle (a collision) or a
            # snag (what the scenario is about).
            hit_obstacle = hull.nearest_m(*pose, scenario.obstacles) <= hull.nearest_m(
                *pose, scenario.snags
            )
            if not self.touching:
                if hit_obstacle:
                    self.collisions += 1
                else:
                    self.snag_stops += 1
            self.touching = True
        else:
            self.touching = False
        self.distance += math.dist(here, (boat.x, boat.y))
        p_now = stack.frame.to_pq(boat.x, boat.y)[0]
        if mode not in ("evade", "hold"):  # backing off, or set back by the current
            self.regress += max(0.0, self.p_last - p_now)
        self.p_last = p_now


def summarise(outcomes: list[ScenarioOutcome]) -> dict[str, Any]:
    """Success rate and the figures behind it, per scenario."""
    table: dict[str, Any] = {}
    for name in dict.fromkeys(o.name for o in outcomes):
        runs = [o for o in outcomes if o.name == name]
        table[name] = {
            "runs": len(runs),
            "success_rate": round(sum(r.success for r in runs) / len(runs), 3),
            "collisions": sum(r.collisions for r in runs),
            "median_time_s": round(statistics.median(r.time_s for r in runs), 1),
            "median_extra_distance": round(
                statistics.median(
                    r.distance_m / SCENARIOS[name](r.seed).length_m - 1 for r in runs
                ),
                3,
            ),
            "max_regress_m": round(max(r.regress_m for r in runs), 2),
            # Hull to obstacle surface, the least of each run: the worst run and the 5th
            # percentile (None for a suite with nothing to keep clear of, the snag's).
            "min_clearance_m": _metres(min(r.min_clearance_m for r in runs)),
            "clearance_p5_m": _metres(_percentile([r.min_clearance_m for r in runs], 5)),
            "evasions": sum(r.evasions for r in runs),
            "max_plan_ms": round(max(r.max_plan_ms for r in runs), 1),
            "failed_seeds": sorted(r.seed for r in runs if not r.success),
        }
    return table


def _metres(value: float) -> float | None:
    return round(value, 2) if math.isfinite(value) else None


def _percentile(values: list[float], q: float) -> float:
    finite = [v for v in values if math.isfinite(v)]
    return float(np.percentile(finite, q)) if finite else math.inf


def _run(args: tuple[str, int]) -> ScenarioOutcome:
    return run_scenario(*args)


def run_suite(
    names: list[str],
    seeds: range,
    jobs: int = 1,
    progress: Callable[[ScenarioOutcome], None] | None = None,
) -> list[ScenarioOutcome]:
    """Every scenario over every seed, on `jobs` processes; `progress` sees each run as it
    ends (in any order)."""
    for name in names:
        if name not in SCENARIOS:
            raise ValueError(f"unknown scenario {name!r}; choose from {', '.join(SCENARIOS)}")
    work = [(name, seed) for name in names for seed in seeds]
    outcomes: list[ScenarioOutcome] = []
    if jobs <= 1:
        for item in work:
            outcomes.append(_run(item))
            if progress is not None:
                progress(outcomes[-1])
        return outcomes
    from concurrent.futures import ProcessPoolExecutor, as_completed

    with ProcessPoolExecutor(jobs) as pool:
        for future in as_completed([pool.submit(_run, item) for item in work]):
            outcomes.append(future.result())
            if progress is not None:
                progress(outcomes[-1])
    order = {item: k for k, item in enumerate(work)}
    outcomes.sort(key=lambda o: order[(o.name, o.seed)])
    return outcomes


KIND_COLOURS = {
    "rock": "#5a3825",
    "shallow": "#8e6f4e",
    "log": "#a0522d",
    "weeds": "#5f9e3a",
    "shore": "#b8a27a",
    "snag": "#7f7f7f",
}


def plot_suite(outcomes: list[ScenarioOutcome], table: dict[str, Any], out: str | Path) -> Path:
    """One panel per scenario: its first seed's obstacles and track, every seed's track
    faint behind, the success rate in the title."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    names = list(table)
    cols = min(3, len(names))
    rows = math.ceil(len(names) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 3.6 * rows), squeeze=False)
    for ax, name in zip(axes.ravel(), names, strict=False):
        runs = sorted((o for o in outcomes if o.name == name), key=lambda o: o.seed)
        first = runs[0]
        scenario = SCENARIOS[name](first.seed)
        xs, ys = zip(*scenario.path, strict=True)
        ax.plot(xs, ys, color="#3b6ea8", lw=1, ls="--", label="global path")
        for o in scenario.obstacles + scenario.snags:
            colour = KIND_COLOURS.get(o.kind, "#444444")
            ax.add_patch(Circle((o.x, o.y), o.radius_m, color=colour, alpha=0.85, lw=0))
        for run in runs[1:]:
            tx, ty = zip(*run.trajectory, strict=True)
            ax.plot(tx, ty, color="#d35400", lw=0.5, alpha=0.25)
        tx, ty = zip(*first.trajectory, strict=True)
        ax.plot(tx, ty, color="#d35400", lw=1.6, label=f"track, seed {first.seed}")
        row = table[name]
        clearance = row["min_clearance_m"]
        closest = f", closest {clearance:.2f} m" if clearance is not None else ""
        ax.set_title(
            f"{name}: {row['success_rate']:.0%} of {row['runs']}, "
            f"{row['collisions']} collisions{closest}",
            fontsize=10,
        )
        ax.set_aspect("equal")
        extent = [y for run in runs for _, y in run.trajectory] + [
            o.y for o in scenario.obstacles + scenario.snags
        ]
        ax.set_ylim(min(-12.0, min(extent) - 3), max(12.0, max(extent) + 3))
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.grid(alpha=0.3)
    for ax in axes.ravel()[len(names) :]:
        ax.axis("off")
    axes[0, 0].legend(loc="lower left", fontsize=7)
    fig.suptitle("Local autonomy in closed loop: grid, Lateral BIT*, MPC, evasion")
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
