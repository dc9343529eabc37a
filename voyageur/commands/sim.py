"""`voyageur sim`: run policies in the lake simulator and tabulate seeded missions."""

from __future__ import annotations

import csv
import json
import math
import statistics
from pathlib import Path
from typing import Annotated, Any

import typer

from onboard.executor.mission import MissionMap, pair
from onboard.sim.run import Simulation
from onboard.sim.world import World
from shared.errors import VoyageurError
from shared.inputs import parse_lonlat
from shared.messages import EdgePath, ExecutorParameters
from shared.planning.instance import Instance, load_instance
from shared.planning.policy import Policy, load_policy
from shared.planning.solve import SolveStatus, solve
from voyageur.console import (
    command_group,
    err,
    frame_size,
    print_json,
    progress_bar,
    write_json,
)

__all__ = ["app"]

app = command_group(
    "The simulator: sail policies in sampled worlds, scenario suites, camera frames."
)

InstanceOpt = Annotated[Path, typer.Option(help="The PCCTP instance the policy was solved on.")]
PolicyOpt = Annotated[
    Path | None, typer.Option(help="Policy JSON (exchange format); solved here when omitted.")
]
GraphOpt = Annotated[
    Path | None, typer.Option(help="graph.geojson with the waterways (from `lake graph`).")
]
HoldOpt = Annotated[float, typer.Option(help="Sampling hold at each target, seconds.")]


def _load(
    instance: Path, policy: Path | None, graph: Path | None
) -> tuple[Instance, Policy, list[EdgePath]]:
    """The instance, its policy (solved here when none is given) and the graph's waterways;
    each malformed file is one clear line."""
    document = load_instance(instance)
    if policy is not None:
        chosen = load_policy(policy)
    else:
        result = solve(document)
        if result.status is SolveStatus.INVALID_INPUT or result.policy is None:
            raise VoyageurError(f"cannot plan {instance}: {result.message}")
        chosen = Policy.parse(result.policy)
    paths = (
        EdgePath.from_graph_geojson(json.loads(graph.read_text(encoding="utf-8")))
        if graph is not None
        else []
    )
    return document, chosen, paths


def _cost_warnings(instance: Instance, mission: MissionMap) -> list[str]:
    """Edges whose cost disagrees with what the simulated boat sails along them, said on
    stderr: the policy's expected cost would not predict the mission's travel."""
    from shared.planning.geometry import cost_warnings

    sailed = {frozenset((e.u, e.v)): mission.leg_length(str(e.u), str(e.v)) for e in instance.edges}
    warnings = cost_warnings(instance, sailed)
    for warning in warnings:
        err.print(f"[yellow]warning:[/] {warning}", soft_wrap=True)
    return warnings


def _forced(mission: MissionMap, open_: list[str], blocked: list[str]) -> dict[str, bool]:
    """The edges forced open or blocked. Any edge may be blocked: a waterway the policy takes
    as open, blocked, makes the boat replan on board."""
    states: dict[str, bool] = {}
    for text, is_open in [(e, True) for e in open_] + [(e, False) for e in blocked]:
        u, _, v = text.partition("-")
        key = pair(u, v)
        if key not in mission.legs:
            raise VoyageurError(f"edge {text}: not an edge of the instance")
        if is_open and mission.p_block.get(key, 0) <= 0:
            raise VoyageurError(
                f"edge {text}: a sure waterway is open already; --open is for uncertain ones"
            )
        states[key] = is_open
    return states


@app.command("run")
def sim_run(
    instance: InstanceOpt,
    policy: PolicyOpt = None,
    graph: GraphOpt = None,
    seed: Annotated[int, typer.Option(help="Draws the true world and the sensor noise.")] = 0,
    open_edge: Annotated[list[str], typer.Option("--open", help="U-V forced open.")] = [],  # noqa: B006
    blocked: Annotated[
        list[str],
        typer.Option(
            "--blocked",
            help="U-V forced blocked; a sure waterway blocked makes the boat replan on board.",
        ),
    ] = [],  # noqa: B006
    hold_s: HoldOpt = 60.0,
    out: Annotated[Path, typer.Option(help="Where the picture goes.")] = Path("artifacts/sim"),
    local_stack: Annotated[
        bool,
        typer.Option(
            help="Drive with the local stack (grid, Lateral BIT*, MPC) instead of the follower."
        ),
    ] = False,
    hidden_rocks: Annotated[
        int, typer.Option(min=0, max=1000, help="Rocks the satellite never saw, on sure legs.")
    ] = 0,
) -> None:
    """One mission in a sampled world: the outcome as JSON, the track as a picture."""
    from onboard.sim.figure import plot_mission

    document, chosen, paths = _load(instance, policy, graph)
    mission = MissionMap.build(document, paths)
    world = World.sample(
        mission,
        seed,
        states=_forced(mission, open_edge, blocked),
        hidden_rocks=hidden_rocks,
        walls=local_stack,
    )
    sim = Simulation(
        chosen,
        mission,
        world,
        seed=seed,
        config=ExecutorParameters(sample_hold_s=hold_s),
        local_stack=local_stack,
    )
    warnings = _cost_warnings(document, mission)
    outcome = sim.run()
    picture = plot_mission(world, outcome, out / f"mission_seed{seed}.png")
    print_json(
        {
            **outcome.as_dict(),
            "expected_cost_m": round(chosen.expected_cost, 1),
            "picture": str(picture),
            **({"warnings": warnings} if warnings else {}),
        }
    )


@app.command("table")
def sim_table(
    instance: InstanceOpt,
    policy: PolicyOpt = None,
    graph: GraphOpt = None,
    runs: Annotated[int, typer.Option(min=1, max=1000, help="Seeds 0..runs-1.")] = 10,
    hold_s: HoldOpt = 60.0,
    out: Annotated[Path, typer.Option(help="Where missions.csv goes.")] = Path("artifacts/sim"),
) -> None:
    """Seeded missions, one row each, like the seed paper's Table 1; a summary on stdout."""

    document, chosen, paths = _load(instance, policy, graph)
    mission = MissionMap.build(document, paths)
    warnings = _cost_warnings(document, mission)
    rows: list[dict[str, Any]] = []
    with progress_bar(counted=True) as bar:
        task = bar.add_task("missions", total=runs)
        for seed in range(runs):
            world = World.sample(mission, seed)
            config = ExecutorParameters(sample_hold_s=hold_s)
            o = Simulation(chosen, mission, world, seed=seed, config=config).run()
            rows.append(
                {
                    "seed": seed,
                    "world": " ".join(
                        f"{k}:{'open' if v else 'blocked'}" for k, v in world.open_edges.items()
                    ),
                    "status": o.status,
                    "targets": f"{o.targets_visited}/{o.targets_reachable}",
                    "findings_correct": o.findings_correct,
                    "distance_km": round(o.distance_m / 1000, 3),
                    "time_h": round(o.sim_time_s / 3600, 3),
                    "collisions": o.collisions,
                    "speed_factor": round(o.speed_factor),
                }
            )
            bar.advance(task)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "missions.csv", "w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    ok = [r for r in rows if r["status"] == "done" and r["findings_correct"]]
    complete = [r for r in ok if r["targets"].split("/")[0] == r["targets"].split("/")[1]]
    sailed_km = [r["distance_km"] for r in rows]
    error_km = statistics.stdev(sailed_km) / math.sqrt(runs) if runs > 1 else math.nan
    print_json(
        {
            "runs": runs,
            "success_rate": len(complete) / runs,
            "expected_cost_km": round(chosen.expected_cost / 1000, 3),
            "mean_distance_km": round(statistics.mean(sailed_km), 3),
            "mean_distance_standard_error_km": round(error_km, 3),
            "mean_time_h": round(statistics.mean(r["time_h"] for r in rows), 3),
            "collisions": sum(r["collisions"] for r in rows),
            "median_speed_factor": statistics.median(r["speed_factor"] for r in rows),
            "table": str(out / "missions.csv"),
            **({"warnings": warnings} if warnings else {}),
        }
    )


@app.command("scenarios")
def sim_scenarios(
    names: Annotated[
        list[str] | None, typer.Argument(help="Scenarios to run (default: all of them).")
    ] = None,
    seeds: Annotated[int, typer.Option(min=1, max=1000, help="Seeds per scenario.")] = 20,
    first_seed: Annotated[int, typer.Option(min=0)] = 0,
    jobs: Annotated[int, typer.Option(min=1, max=64, help="Worker processes.")] = 1,
    out_dir: Annotated[Path, typer.Option(help="scenarios.json, runs.csv and a figure.")] = Path(
        "artifacts/scenarios"
    ),
) -> None:
    """The local stack in closed loop: seeded scenario suites and their success rates."""
    from onboard.sim.scenarios import SCENARIOS, plot_suite, run_suite, summarise

    chosen = names or list(SCENARIOS)
    unknown = [n for n in chosen if n not in SCENARIOS]
    if unknown:
        raise VoyageurError(
            f"unknown scenario {', '.join(unknown)}; choose from {', '.join(SCENARIOS)}"
        )
    out_dir.mkdir(parents=True, exist_ok=True)
    with (
        progress_bar(counted=True) as bar,
        open(out_dir / "runs.jsonl", "w", encoding="utf-8") as log,
    ):
        task = bar.add_task("scenario runs", total=len(chosen) * seeds)

        def done(outcome: Any) -> None:
            log.write(json.dumps(outcome.as_dict()) + "\n")  # each run as it ends
            log.flush()
            bar.advance(task)

        outcomes = run_suite(
            chosen, range(first_seed, first_seed + seeds), jobs=jobs, progress=done
        )
    table = summarise(outcomes)
    write_json(out_dir / "scenarios.json", table)
    rows = [o.as_dict() for o in outcomes]
    with open(out_dir / "runs.csv", "w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    figure = plot_suite(outcomes, table, out_dir / "scenarios.png")
    print_json({"scenarios": table, "figure": str(figure), "runs_csv": str(out_dir / "runs.csv")})


@app.command("render")
def sim_render(
    frames: Annotated[int, typer.Option(min=1, max=100_000, help="How many frames.")] = 200,
    seed: Annotated[int, typer.Option(min=0, help="Draws scenes, poses and looks.")] = 0,
    size: Annotated[str, typer.Option(help="WIDTHxHEIGHT of each frame.")] = "640x480",
    out_dir: Annotated[Path, typer.Option(help="image_K, mask_K, depth_K PNGs.")] = Path(
        "artifacts/renders"
    ),
    varied_skies: Annotated[
        bool,
        typer.Option(
            help="Clouds, and distant hazy coasts as well as tree lines. The default looks "
            "are those the shipped segmentation model was trained on."
        ),
    ] = False,
    open_horizons: Annotated[
        bool,
        typer.Option(
            help="Stretches of open water meeting the sky, and calm water that mirrors the "
            "sky at grazing angles."
        ),
    ] = False,
    colour_casts: Annotated[
        bool,
        typer.Option(help="Most frames tinted as a camera's white balance tints them."),
    ] = False,
    rough_water: Annotated[
        bool,
        typer.Option(
            help="Half the days a breeze breaks the shore's reflection: far water takes the "
            "sky's glow, and a dark shore meets bright water."
        ),
    ] = False,
) -> None:
    """Rendered camera frames with exact water masks and depth, for training and tests."""
    from onboard.sim.camera import render_dataset

    width_height = frame_size(size, "--size")
    with progress_bar(counted=True) as bar:
        task = bar.add_task("frames", total=frames)
        summary = render_dataset(
            out_dir,
            frames,
            seed,
            width_height,
            progress=lambda k: bar.update(task, completed=k),
            varied=varied_skies,
            open_horizons=open_horizons,
            colour_casts=colour_casts,
            rough_water=rough_water,
        )
    print_json(summary)


def _rock(text: str) -> Any:
    from onboard.sim.world import Obstacle

    try:
        x, y, r = (float(v) for v in text.split(","))
    except ValueError:
        raise VoyageurError(f"--rock {text!r}: give X,Y,RADIUS in the mission's metres") from None
    if r <= 0:
        raise VoyageurError(f"--rock {text!r}: the radius must be positive")
    return Obstacle(x, y, r, "rock")


@app.command("hardware")
def sim_hardware(
    package: Annotated[Path, typer.Option(help="The package the Atom runs.")],
    gps_to: Annotated[
        str, typer.Option(help="Where the Atom listens for NMEA: udp:HOST:PORT.")
    ] = "udp:127.0.0.1:10110",
    listen: Annotated[list[str], typer.Option(help="Zenoh endpoint to listen on.")] = [],  # noqa: B006
    connect: Annotated[list[str], typer.Option(help="Zenoh endpoint, e.g. the Atom's.")] = [],  # noqa: B006
    seed: Annotated[int, typer.Option(help="The world's truth and its noise.")] = 0,
    hidden_rocks: Annotated[
        int, typer.Option(min=0, max=200, help="Rocks the satellite never saw, on sure legs.")
    ] = 0,
    rock: Annotated[
        list[str], typer.Option(help="A rock at X,Y,RADIUS (metres); repeat for more.")
    ] = [],  # noqa: B006
    origin: Annotated[
        str | None, typer.Option(help="LON,LAT of x = y = 0, as given to the Atom.")
    ] = None,
    jetson: Annotated[
        bool, typer.Option(help="Also publish the Jetson's perception (off: a real Jetson does).")
    ] = True,
    max_wall_s: Annotated[float | None, typer.Option(help="Stop after this many seconds.")] = None,
    figure: Annotated[
        Path | None, typer.Option(help="At the end, a picture of the track over the map.")
    ] = None,
    tls_dir: Annotated[
        Path | None,
        typer.Option(help="The boat's keys: join the Atom over TLS as the Jetson does."),
    ] = None,
) -> None:
    """The boat's hardware, simulated in real time, for `onboard run --role atom`.

    The lake and hull, a GPS sending NMEA over UDP, the motor driver and the Jetson over
    Zenoh."""
    import signal

    from onboard.comms.package import load_package
    from onboard.sim.hardware import HardwareOptions, SimulatedHardware

    document = load_package(package)
    options = HardwareOptions(
        boat=document.execution.boat,
        gps_to=gps_to,
        listen=tuple(listen),
        connect=tuple(connect),
        mode="peer",
        seed=seed,
        hidden_rocks=hidden_rocks,
        obstacles=tuple(_rock(r) for r in rock),
        origin_lonlat=parse_lonlat(origin, "--origin") if origin else None,
        jetson=jetson,
        tls_dir=tls_dir,
    )
    node = SimulatedHardware(document, options)
    signal.signal(signal.SIGTERM, lambda *_: node.stop())
    outcome = node.run(max_wall_s)
    if figure is not None:
        outcome["figure"] = str(node.picture(figure))
    print_json(outcome)


@app.command("autopilot")
def sim_autopilot(
    port: Annotated[int, typer.Option(help="The UDP port it listens on (udpin), 1-65535.")],
    origin: Annotated[str, typer.Option(help="Where the boat starts: LON,LAT.")],
    heading: Annotated[float, typer.Option(help="Its heading at the start, degrees.")] = 0.0,
    key_file: Annotated[
        Path | None, typer.Option(help="A file holding the MAVLink 2 signing passphrase.")
    ] = None,
    max_wall_s: Annotated[float | None, typer.Option(help="Stop after this long.")] = None,
) -> None:
    """A simulated ArduPilot Rover on MAVLink 2 over UDP, for `voyageur onboard atom
    --autopilot udpout:127.0.0.1:PORT` (or MAVProxy) to drive; Ctrl-C stops it."""
    import time

    from onboard.sim.autopilot import SimulatedAutopilot
    from voyageur.commands.onboard import signing_key_file

    if not 1 <= port <= 65535:
        raise VoyageurError(f"--port {port}: give a UDP port from 1 to 65535")
    key = signing_key_file(key_file, "--key-file")
    sim = SimulatedAutopilot(port, parse_lonlat(origin, "--origin"), heading_deg=heading, key=key)
    began = time.monotonic()
    try:
        while max_wall_s is None or time.monotonic() - began < max_wall_s:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        sim.close()
    lon, lat = sim.lonlat
    print_json(
        {
            "lon": lon,
            "lat": lat,
            "mode": sim.mode,
            "armed": sim.armed,
            "setpoints": sim.setpoints_heard,
            "commands": sim.commands,
        }
    )
