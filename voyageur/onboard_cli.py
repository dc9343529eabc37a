"""`voyageur onboard`: the boat's processes: fetch the package, run a role, list the topics."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

from shared.errors import VoyageurError
from voyageur.groups import command_group

__all__ = ["lonlat", "onboard_app", "run_role"]

onboard_app = command_group(
    "The boat's runtime over Eclipse Zenoh: executor, simulator, laptop monitor."
)


def lonlat(text: str, option: str) -> tuple[float, float]:
    """LON,LAT from the command line, checked."""
    try:
        lon, lat = (float(v) for v in text.split(","))
    except ValueError:
        raise VoyageurError(f"{option} {text!r}: give LON,LAT in degrees, e.g. 7.05,46.2") from None
    if not (-180 <= lon <= 180 and -90 <= lat <= 90):
        raise VoyageurError(f"{option} {text!r}: longitude within ±180, latitude within ±90")
    return lon, lat


Endpoints = Annotated[list[str], typer.Option(help="Zenoh endpoint, e.g. tcp/127.0.0.1:7447.")]


def executor_overrides(pairs: list[str], hold_s: float | None) -> dict[str, object]:
    """`--executor KEY=VALUE` (and `--hold`) as overrides of the package's executor
    parameters; the names are `ExecutorParameters`' fields."""
    from shared.messages import ExecutorParameters

    out: dict[str, object] = {}
    known = ExecutorParameters.model_fields
    for text in pairs:
        key, sep, value = text.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or key not in known:
            raise VoyageurError(
                f"--executor {text!r}: give KEY=VALUE with KEY one of {', '.join(known)}"
            )
        out[key] = value.strip()
    if hold_s is not None:
        out["sample_hold_s"] = hold_s
    return out


@onboard_app.command("fetch")
def fetch(
    server: Annotated[str, typer.Option(help="The mission server, e.g. http://10.0.0.2:8000.")],
    token: Annotated[str, typer.Option(help="The boat's token.", envvar="VOYAGEUR_BOAT_TOKEN")],
    execution: Annotated[int, typer.Option(help="The execution to run.")],
    out: Annotated[Path, typer.Option(help="Where the verified package is cached.")],
) -> None:
    """Download an execution's policy, instance and graph; check the policy's sha256."""
    from onboard.package import fetch_package
    from voyageur.cli import _print_json

    package = fetch_package(server, token, execution, out)
    _print_json({"package": str(out), "policy_sha256": package.policy_sha256})


@onboard_app.command("run")
def run(
    role: Annotated[
        str,
        typer.Option(
            help="all (executor + simulator), atom (executor + local stack on real GPS), "
            "jetson (perception), laptop (monitor)."
        ),
    ] = "all",
    package: Annotated[Path | None, typer.Option(help="A package from `onboard fetch`.")] = None,
    state_dir: Annotated[Path, typer.Option(help="Execution state (kept across restarts).")] = Path(
        "artifacts/onboard"
    ),
    listen: Endpoints = [],  # noqa: B006
    connect: Endpoints = [],  # noqa: B006
    mode: Annotated[
        str, typer.Option(help="Zenoh mode: router (the boat's hub), peer.")
    ] = "router",
    command_key: Annotated[
        str | None,
        typer.Option(
            help="The server's command key (GET /v1/command-key).", envvar="VOYAGEUR_COMMAND_KEY"
        ),
    ] = None,
    seed: Annotated[int, typer.Option(help="The simulated world and its noise.")] = 0,
    speedup: Annotated[float, typer.Option(min=0.1, help="Simulated seconds per second.")] = 1.0,
    hold: Annotated[
        float | None,
        typer.Option(help="Sampling hold at each target, seconds (default: the package's)."),
    ] = None,
    executor: Annotated[
        list[str],
        typer.Option(
            help="Override one of the package's executor parameters, KEY=VALUE (repeatable), "
            "e.g. watchdog_s=900; `voyageur onboard params` lists them."
        ),
    ] = [],  # noqa: B006
    server: Annotated[
        str | None, typer.Option(help="Also post states to this server over REST.")
    ] = None,
    token: Annotated[
        str | None,
        typer.Option(help="The boat's token, for --server.", envvar="VOYAGEUR_BOAT_TOKEN"),
    ] = None,
    log_dir: Annotated[
        Path | None, typer.Option(help="Record every topic to MCAP files here.")
    ] = None,
    start_paused: Annotated[
        bool, typer.Option(help="Hold at the start until a signed resume (the operator's go).")
    ] = False,
    boat: Annotated[str | None, typer.Option(help="laptop: the boat to watch.")] = None,
    execution: Annotated[int | None, typer.Option(help="laptop: the execution to watch.")] = None,
    camera: Annotated[
        str | None,
        typer.Option(help="jetson: an OpenCV source (device number, file, frames/%05d.jpg, URL)."),
    ] = None,
    depth: Annotated[
        str | None, typer.Option(help="jetson: depth images beside the camera (16-bit PNG, mm).")
    ] = None,
    ping360: Annotated[
        str | None, typer.Option(help="jetson: the Ping360 (udp:HOST:PORT or a serial device).")
    ] = None,
    ping1d: Annotated[
        str | None, typer.Option(help="jetson: the Ping1D echosounder (udp:HOST:PORT or serial).")
    ] = None,
    model: Annotated[
        Path | None,
        typer.Option(help="jetson: a segmentation model (ONNX); default the shipped one."),
    ] = None,
    refine_masks: Annotated[
        bool,
        typer.Option(
            help="jetson: snap each water mask to the frame's edges: better single masks, "
            "a jumpier waterline, about 75 ms more per frame on one core."
        ),
    ] = False,
    max_wall_s: Annotated[
        float | None,
        typer.Option(help="Stop after this many seconds (default: run until stopped)."),
    ] = None,
    local_stack: Annotated[
        bool,
        typer.Option(help="all: sail with the grid, Lateral BIT* and the MPC (slower)."),
    ] = False,
    hidden_rocks: Annotated[
        int, typer.Option(min=0, max=200, help="all: rocks the satellite never saw.")
    ] = 0,
    gps: Annotated[
        str | None,
        typer.Option(help="atom: the GPS's NMEA: udp:HOST:PORT to listen on, /dev/ttyUSB0[:BAUD]."),
    ] = None,
    origin: Annotated[
        str | None,
        typer.Option(
            help="atom, all: LON,LAT of x = y = 0, for a package whose nodes are in metres."
        ),
    ] = None,
    tls_dir: Annotated[
        Path | None,
        typer.Option(
            help="The boat's keys (`voyageur onboard keys`): Zenoh over TLS with mutual "
            "authentication, every endpoint tls/HOST:PORT; the Atom also enforces who may "
            "publish what."
        ),
    ] = None,
) -> None:
    """Run one role of the boat's processes (`all` runs the executor on the simulator)."""
    from voyageur.cli import _print_json

    if role == "laptop":
        if boat is None or execution is None or not connect:
            raise VoyageurError("--role laptop needs --boat, --execution and --connect")
        from onboard.monitor import Monitor
        from shared.zenoh_link import ZenohTls

        tls = ZenohTls(tls_dir, "laptop") if tls_dir is not None else None
        monitor = Monitor(boat, execution, connect, tls=tls)
        monitor.open()
        printed = -1
        try:
            while True:
                for seq in sorted(s for s in monitor.states if s > printed):
                    print(monitor.states[seq].model_dump_json(), flush=True)
                    printed = seq
                latest = monitor.latest()
                if latest is not None and latest.mode == "done":
                    return
                time.sleep(0.2)
        finally:
            monitor.close()
    if role == "jetson":
        if boat is None:
            raise VoyageurError("--role jetson needs --boat (the boat whose keys it publishes on)")
        from onboard.perception.node import PerceptionNode, PerceptionOptions

        try:
            node = PerceptionNode(
                PerceptionOptions(
                    boat=boat,
                    camera=camera,
                    depth=depth,
                    ping360=ping360,
                    ping1d=ping1d,
                    model=model,
                    refine_masks=refine_masks,
                    listen=tuple(listen),
                    connect=tuple(connect),
                    mode="peer" if mode == "router" and connect else mode,
                    tls_dir=tls_dir,
                )
            )
        except ValueError as exc:
            raise VoyageurError(str(exc)) from None
        _print_json(node.run(max_wall_s))
        return
    if role not in ("all", "atom"):
        raise VoyageurError(f"--role {role}: choose all, atom, jetson or laptop")
    if package is None:
        raise VoyageurError(
            f"--role {role} needs --package (make one with `voyageur onboard fetch`)"
        )
    from onboard.link import LinkOptions
    from onboard.package import load_package

    link = LinkOptions(
        state_dir=state_dir,
        listen=tuple(listen),
        connect=tuple(connect),
        mode=mode,
        command_key=command_key,
        server_url=server,
        token=token,
        log_dir=log_dir,
        tls_dir=tls_dir,
    )
    if role == "atom":
        if gps is None:
            raise VoyageurError(
                "--role atom needs --gps: udp:HOST:PORT to listen on, or a serial device"
            )
        from onboard.atom import AtomNode, AtomOptions

        atom_options = AtomOptions(
            gps=gps,
            link=link,
            executor=executor_overrides(executor, hold),
            origin_lonlat=lonlat(origin, "--origin") if origin else None,
            start_paused=start_paused,
        )
        _print_json(AtomNode(load_package(package), atom_options).run(max_wall_s))
        return
    from onboard.runtime import BoatRuntime, RuntimeOptions

    options = RuntimeOptions(
        link,
        seed=seed,
        speedup=speedup,
        executor=executor_overrides(executor, hold),
        origin_lonlat=lonlat(origin, "--origin") if origin else None,
        start_paused=start_paused,
        local_stack=local_stack,
        hidden_rocks=hidden_rocks,
    )
    _print_json(BoatRuntime(load_package(package), options).run(max_wall_s))


@onboard_app.command("replay")
def replay_command(
    logs: Annotated[list[Path], typer.Argument(help="MCAP files of one mission, in order.")],
    package: Annotated[Path, typer.Option(help="The package the mission ran.")],
    hold: Annotated[
        float | None,
        typer.Option(help="The sampling hold the mission used (default: the package's)."),
    ] = None,
    executor: Annotated[
        list[str], typer.Option(help="The executor overrides the mission ran with, KEY=VALUE.")
    ] = [],  # noqa: B006
) -> None:
    """Feed a log's GPS fixes and commands into a fresh executor; do its decisions match?"""
    from onboard.package import load_package
    from onboard.recorder import replay
    from voyageur.cli import _print_json

    missing = [str(p) for p in logs if not p.exists()]
    if missing:
        raise VoyageurError(f"no such log: {', '.join(missing)}")
    loaded = load_package(package)
    result = replay(logs, loaded, loaded.executor.overridden(executor_overrides(executor, hold)))
    from voyageur.cli import err

    for note in result["notes"]:
        err.print(f"[yellow]{note}[/]")
    _print_json(result)
    if not result["matches_log"]:
        raise typer.Exit(1)


@onboard_app.command("keys")
def keys(
    out_dir: Annotated[Path, typer.Option(help="The boat's key folder.")] = Path("boat-keys"),
    boat: Annotated[str, typer.Option(help="The boat's name, in the certificates.")] = "boat",
    host: Annotated[
        list[str],
        typer.Option(help="A name or IP address of a boat computer (repeatable)."),
    ] = [],  # noqa: B006
    replace: Annotated[
        bool, typer.Option(help="Issue every certificate anew (the CA stays).")
    ] = False,
) -> None:
    """The boat's CA and a certificate for each process (atom, jetson, laptop, server), for
    Zenoh over TLS with mutual authentication (`--tls-dir`)."""
    from shared.tls import issue_boat_keys
    from shared.zenoh_link import ROLES
    from voyageur.cli import _print_json

    try:
        written = issue_boat_keys(out_dir, ROLES, boat=boat, hosts=tuple(host), replace=replace)
    except ValueError as exc:
        raise VoyageurError(str(exc)) from None
    _print_json(
        {
            "folder": str(out_dir),
            "written": [p.name for p in written],
            "copy": {
                "atom": ["ca.pem", "atom.pem", "atom.key"],
                "jetson": ["ca.pem", "jetson.pem", "jetson.key"],
                "laptop": ["ca.pem", "laptop.pem", "laptop.key"],
                "server": ["ca.pem", "server.pem", "server.key"],
            },
            "keep_apart": "ca.key: only the computer that issues certificates needs it",
        }
    )


@onboard_app.command("params")
def params() -> None:
    """The executor's parameters: name, default and what each decides."""
    from shared.messages import ExecutorParameters
    from voyageur.cli import _print_json

    _print_json(
        [
            {"name": name, "default": field.default, "doc": field.description}
            for name, field in ExecutorParameters.model_fields.items()
        ]
    )


@onboard_app.command("topics")
def topics() -> None:
    """Every topic: key expression, rate and schema."""
    from onboard.topics import TOPICS
    from voyageur.cli import _print_json

    _print_json(
        [
            {
                "name": t.name,
                "key": t.key,
                "rate_hz": t.rate_hz,
                "schema": t.schema.__name__,
                "doc": t.doc,
            }
            for t in TOPICS.values()
        ]
    )


def run_role(role: str, argv: list[str] | None = None) -> None:
    """A node module's `main()`: `python -m onboard.atom ARGS` is `voyageur onboard run --role
    atom ARGS`, with the same options, messages and exit codes."""
    import sys

    from voyageur.cli import main as cli_main

    args = sys.argv[1:] if argv is None else argv
    cli_main(["onboard", "run", "--role", role, *args])
