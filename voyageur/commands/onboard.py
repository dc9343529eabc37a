"""`voyageur onboard`: the boat's processes, one command each, and their package and keys.

`atom`, `jetson` and `laptop` are the three computers of a boat (see docs/boat.md); `sim` is
the Atom's executor sailing a simulated boat. Each takes only its own options."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from shared.errors import VoyageurError
from shared.inputs import parse_lonlat
from voyageur.console import command_group, err, print_json

if TYPE_CHECKING:
    from onboard.comms.link import LinkOptions

__all__ = ["app", "executor_overrides", "signing_key_file"]

app = command_group(
    "The boat's processes over Eclipse Zenoh: Atom, Jetson, field laptop, simulated boat."
)


@app.callback()
def _boat_logs(ctx: typer.Context) -> None:
    """The boat's processes log JSON lines (`LogLine`), at the level the root was given."""
    from shared.logs import configure

    configure(ctx.find_root().params.get("log_level", "info"), json_lines=True)


def executor_overrides(pairs: list[str], hold_s: float | None) -> dict[str, object]:
    """`--executor KEY=VALUE` (and `--hold-s`) as overrides of the package's executor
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


def signing_key_file(path: Path | None, option: str) -> bytes | None:
    """The MAVLink 2 signing key from a file holding its passphrase, or a clear error."""
    if path is None:
        return None
    from onboard.hardware.mavlink import signing_key

    try:
        return signing_key(path.read_text(encoding="utf-8").strip())
    except OSError as exc:
        raise VoyageurError(f"{option} {path}: {exc.strerror}") from None


@app.command("fetch")
def fetch(
    server: Annotated[str, typer.Option(help="The mission server, e.g. http://10.0.0.2:8000.")],
    token: Annotated[str, typer.Option(help="The boat's token.", envvar="VOYAGEUR_BOAT_TOKEN")],
    execution: Annotated[int, typer.Option(help="The execution to run.")],
    out: Annotated[Path, typer.Option(help="The package file to write, e.g. package.json.")],
) -> None:
    """Download an execution's policy, instance and graph; check the policy's sha256."""
    from onboard.comms.package import fetch_package

    package = fetch_package(server, token, execution, out)
    print_json({"package": str(out), "policy_sha256": package.policy_sha256})


# Options more than one role takes.
Listen = Annotated[
    list[str], typer.Option(help="Zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7447.")
]
Connect = Annotated[
    list[str], typer.Option(help="Zenoh endpoint to connect to, e.g. tcp/10.0.0.2:7447.")
]
Mode = Annotated[str, typer.Option(help="Zenoh mode: router (the boat's hub) or peer.")]
TlsDir = Annotated[
    Path | None,
    typer.Option(
        help="The boat's keys (`voyageur onboard keys`): Zenoh over TLS with mutual "
        "authentication, every endpoint tls/HOST:PORT; the Atom also enforces who may "
        "publish what."
    ),
]
MaxWall = Annotated[
    float | None, typer.Option(help="Stop after this many seconds (default: run until stopped).")
]
PackageOpt = Annotated[
    Path, typer.Option(help="A package from `voyageur onboard fetch`.", show_default=False)
]
StateDir = Annotated[Path, typer.Option(help="Execution state (kept across restarts).")]
CommandKey = Annotated[
    str | None,
    typer.Option(
        help="The server's command key (GET /v1/command-key).", envvar="VOYAGEUR_COMMAND_KEY"
    ),
]
HoldS = Annotated[
    float | None,
    typer.Option(help="Sampling hold at each target, seconds (default: the package's)."),
]
ExecutorOpt = Annotated[
    list[str],
    typer.Option(
        help="Override one of the package's executor parameters, KEY=VALUE (repeatable), "
        "e.g. watchdog_s=900; `voyageur onboard params` lists them."
    ),
]
ServerOpt = Annotated[str | None, typer.Option(help="Also post states to this server over REST.")]
TokenOpt = Annotated[
    str | None,
    typer.Option(help="The boat's token, for --server.", envvar="VOYAGEUR_BOAT_TOKEN"),
]
LogDir = Annotated[Path | None, typer.Option(help="Record every topic to MCAP files here.")]
StartPaused = Annotated[
    bool, typer.Option(help="Hold at the start until a signed resume (the operator's go).")
]
Origin = Annotated[
    str | None, typer.Option(help="LON,LAT of x = y = 0, for a package whose nodes are in metres.")
]


def _link(
    state_dir: Path,
    listen: list[str],
    connect: list[str],
    mode: str,
    command_key: str | None,
    server: str | None,
    token: str | None,
    log_dir: Path | None,
    tls_dir: Path | None,
) -> LinkOptions:
    from onboard.comms.link import LinkOptions

    return LinkOptions(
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


@app.command("atom")
def atom(
    package: PackageOpt,
    gps: Annotated[
        str | None,
        typer.Option(
            help="The GPS's NMEA: udp:HOST:PORT to listen on, or /dev/ttyUSB0[:BAUD].",
            show_default=False,
        ),
    ] = None,
    autopilot: Annotated[
        str | None,
        typer.Option(
            help="The autopilot over MAVLink instead (ArduPilot Rover): udpout:HOST:PORT, "
            "udpin:0.0.0.0:14550 or /dev/ttyACM0; its EKF is the position, GUIDED drives.",
            show_default=False,
        ),
    ] = None,
    autopilot_key_file: Annotated[
        Path | None,
        typer.Option(help="A file holding the MAVLink 2 signing passphrase.", show_default=False),
    ] = None,
    battery_wh: Annotated[
        float | None,
        typer.Option(
            min=1, help="The pack's capacity: with it, home once the battery needs it (Wh)."
        ),
    ] = None,
    wh_per_km: Annotated[
        float, typer.Option(min=0.1, help="What a kilometre at cruise costs (Wh).")
    ] = 15.0,
    state_dir: StateDir = Path("artifacts/onboard"),
    listen: Listen = [],  # noqa: B006
    connect: Connect = [],  # noqa: B006
    mode: Mode = "router",
    tls_dir: TlsDir = None,
    command_key: CommandKey = None,
    server: ServerOpt = None,
    token: TokenOpt = None,
    log_dir: LogDir = None,
    hold_s: HoldS = None,
    executor: ExecutorOpt = [],  # noqa: B006
    origin: Origin = None,
    start_paused: StartPaused = False,
    max_wall_s: MaxWall = None,
) -> None:
    """The Atom PC: the executor and the local stack on the real GPS (or the autopilot's
    EKF), the boat's Zenoh hub."""
    from onboard.comms.package import load_package
    from onboard.nodes.atom import AtomNode, AtomOptions

    key = signing_key_file(autopilot_key_file, "--autopilot-key-file")
    options = AtomOptions(
        gps=gps,
        autopilot=autopilot,
        autopilot_key=key,
        battery_wh=battery_wh,
        wh_per_km=wh_per_km,
        link=_link(state_dir, listen, connect, mode, command_key, server, token, log_dir, tls_dir),
        executor=executor_overrides(executor, hold_s),
        origin_lonlat=parse_lonlat(origin, "--origin") if origin else None,
        start_paused=start_paused,
    )
    print_json(AtomNode(load_package(package), options).run(max_wall_s))


@app.command("sim")
def sim(
    package: PackageOpt,
    state_dir: StateDir = Path("artifacts/onboard"),
    listen: Listen = [],  # noqa: B006
    connect: Connect = [],  # noqa: B006
    mode: Mode = "router",
    tls_dir: TlsDir = None,
    command_key: CommandKey = None,
    server: ServerOpt = None,
    token: TokenOpt = None,
    log_dir: LogDir = None,
    hold_s: HoldS = None,
    executor: ExecutorOpt = [],  # noqa: B006
    origin: Origin = None,
    start_paused: StartPaused = False,
    seed: Annotated[int, typer.Option(help="The simulated world and its noise.")] = 0,
    speedup: Annotated[float, typer.Option(min=0.1, help="Simulated seconds per second.")] = 1.0,
    local_stack: Annotated[
        bool, typer.Option(help="Sail with the grid, Lateral BIT* and the MPC (slower).")
    ] = False,
    hidden_rocks: Annotated[
        int, typer.Option(min=0, max=200, help="Rocks the satellite never saw.")
    ] = 0,
    max_wall_s: MaxWall = None,
) -> None:
    """The executor on a simulated boat and lake, over Zenoh as on the water."""
    from onboard.comms.package import load_package
    from onboard.nodes.simulated import BoatRuntime, RuntimeOptions

    options = RuntimeOptions(
        _link(state_dir, listen, connect, mode, command_key, server, token, log_dir, tls_dir),
        seed=seed,
        speedup=speedup,
        executor=executor_overrides(executor, hold_s),
        origin_lonlat=parse_lonlat(origin, "--origin") if origin else None,
        start_paused=start_paused,
        local_stack=local_stack,
        hidden_rocks=hidden_rocks,
    )
    print_json(BoatRuntime(load_package(package), options).run(max_wall_s))


@app.command("jetson")
def jetson(
    boat: Annotated[
        str, typer.Option(help="The boat whose keys it publishes on.", show_default=False)
    ],
    camera: Annotated[
        str | None,
        typer.Option(help="An OpenCV source (device number, file, frames/%05d.jpg, URL)."),
    ] = None,
    depth: Annotated[
        str | None, typer.Option(help="Depth images beside the camera (16-bit PNG, mm).")
    ] = None,
    ping360: Annotated[
        str | None, typer.Option(help="The Ping360 (udp:HOST:PORT or a serial device).")
    ] = None,
    ping1d: Annotated[
        str | None, typer.Option(help="The Ping1D echosounder (udp:HOST:PORT or serial).")
    ] = None,
    model: Annotated[
        Path | None, typer.Option(help="A segmentation model (ONNX); default the shipped one.")
    ] = None,
    refine_masks: Annotated[
        bool,
        typer.Option(
            help="Snap each water mask to the frame's edges: better single masks, a jumpier "
            "waterline, about 75 ms more per frame on one core."
        ),
    ] = False,
    listen: Listen = [],  # noqa: B006
    connect: Connect = [],  # noqa: B006
    mode: Annotated[
        str | None,
        typer.Option(help="Zenoh mode: router or peer [default: peer with --connect, else router]"),
    ] = None,
    tls_dir: TlsDir = None,
    max_wall_s: MaxWall = None,
) -> None:
    """The Jetson: camera segmentation and sonar, published to the Atom."""
    from onboard.nodes.jetson import PerceptionNode, PerceptionOptions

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
                mode=mode or ("peer" if connect else "router"),
                tls_dir=tls_dir,
            )
        )
    except ValueError as exc:
        raise VoyageurError(str(exc)) from None
    print_json(node.run(max_wall_s))


@app.command("laptop")
def laptop(
    boat: Annotated[str, typer.Option(help="The boat to watch.", show_default=False)],
    execution: Annotated[int, typer.Option(help="The execution to watch.", show_default=False)],
    connect: Annotated[
        list[str],
        typer.Option(help="The boat's Zenoh endpoint, e.g. tcp/10.0.0.2:7447.", show_default=False),
    ],
    tls_dir: TlsDir = None,
) -> None:
    """The field laptop: every state of one execution, in order, as JSON lines, until done."""
    from onboard.nodes.laptop import Monitor
    from shared.zenoh_link import ZenohTls

    if not connect:
        raise VoyageurError("give the boat's endpoint with --connect, e.g. tcp/10.0.0.2:7447")
    tls = ZenohTls(tls_dir, "laptop") if tls_dir is not None else None
    monitor = Monitor(boat, execution, connect, tls=tls)
    monitor.open()
    try:
        monitor.follow(lambda state: print(state.model_dump_json(), flush=True))
    finally:
        monitor.close()


@app.command("replay")
def replay_command(
    logs: Annotated[list[Path], typer.Argument(help="MCAP files of one mission, in order.")],
    package: Annotated[Path, typer.Option(help="The package the mission ran.")],
    hold_s: Annotated[
        float | None,
        typer.Option(help="The sampling hold the mission used (default: the package's)."),
    ] = None,
    executor: Annotated[
        list[str], typer.Option(help="The executor overrides the mission ran with, KEY=VALUE.")
    ] = [],  # noqa: B006
) -> None:
    """Feed a log's GPS fixes and commands into a fresh executor; do its decisions match?"""
    from onboard.comms.package import load_package
    from onboard.comms.recorder import replay

    missing = [str(p) for p in logs if not p.exists()]
    if missing:
        raise VoyageurError(f"no such log: {', '.join(missing)}")
    loaded = load_package(package)
    result = replay(logs, loaded, loaded.executor.overridden(executor_overrides(executor, hold_s)))

    for note in result["notes"]:
        err.print(f"[yellow]{note}[/]")
    print_json(result)
    if not result["matches_log"]:
        raise typer.Exit(1)


@app.command("keys")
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

    try:
        written = issue_boat_keys(out_dir, ROLES, boat=boat, hosts=tuple(host), replace=replace)
    except ValueError as exc:
        raise VoyageurError(str(exc)) from None
    print_json(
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


@app.command("params")
def params() -> None:
    """The executor's parameters: name, default and what each decides."""
    from shared.messages import ExecutorParameters

    print_json(
        [
            {"name": name, "default": field.default, "doc": field.description}
            for name, field in ExecutorParameters.model_fields.items()
        ]
    )


@app.command("topics")
def topics() -> None:
    """Every topic: key expression, rate and schema."""
    from onboard.comms.topics import TOPICS

    print_json(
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


ConfigOpt = Annotated[Path, typer.Option("--config", help="The boat's YAML configuration.")]


@app.command("check")
def check(
    config: ConfigOpt,
    package: PackageOpt,
    listen_s: Annotated[
        float, typer.Option(min=0.5, max=60, help="How long to listen to each stream, s.")
    ] = 3.0,
) -> None:
    """Preflight: the package, the position (autopilot or GPS), the battery against the
    mission, each sensor's stream, disk and state; one table, exit status 1 when something
    blocks a mission."""
    from rich.table import Table

    from onboard.config import load_config
    from onboard.preflight import blocking, preflight

    checks = preflight(load_config(config), package, listen_s=listen_s)
    table = Table("check", "", "detail", title="preflight")
    marks = {"ok": "[green]ok[/]", "warn": "[yellow]warn[/]", "fail": "[red]FAIL[/]"}
    for c in checks:
        table.add_row(c.name, marks[c.status], c.detail)
    err.print(table)
    failed = blocking(checks)
    print_json(
        {
            "ready": not failed,
            "checks": [{"name": c.name, "status": c.status, "detail": c.detail} for c in checks],
        }
    )
    if failed:
        raise typer.Exit(1)


@app.command("run")
def run(
    config: ConfigOpt,
    package: PackageOpt,
    start_paused: StartPaused = False,
    max_wall_s: MaxWall = None,
) -> None:
    """The Atom PC from the boat's configuration file: its position source (autopilot or
    GPS), battery, Zenoh endpoints and keys, server, state and logs."""
    from onboard.comms.package import load_package
    from onboard.config import load_config
    from onboard.hardware.mavlink import signing_key
    from onboard.nodes.atom import AtomNode, AtomOptions

    boat = load_config(config)
    passphrase = boat.signing_passphrase()
    z = boat.zenoh
    options = AtomOptions(
        gps=boat.gps.port if boat.gps is not None else None,
        autopilot=boat.autopilot.endpoint if boat.autopilot is not None else None,
        autopilot_key=signing_key(passphrase) if passphrase else None,
        autopilot_timeout_s=boat.autopilot.timeout_s if boat.autopilot is not None else 3.0,
        autopilot_baud=boat.autopilot.baud if boat.autopilot is not None else 57600,
        battery_wh=boat.battery.capacity_wh if boat.battery is not None else None,
        wh_per_km=boat.battery.wh_per_km if boat.battery is not None else 15.0,
        battery_floor=boat.battery.reserve_percent / 100 if boat.battery is not None else 0.15,
        link=_link(
            boat.state_dir,
            z.listen,
            z.connect,
            z.mode,
            boat.command_key,
            boat.server.url if boat.server is not None else None,
            boat.server_token(),
            boat.log_dir,
            z.tls_dir,
        ),
        executor=boat.executor,
        origin_lonlat=boat.origin,
        start_paused=start_paused,
    )
    loaded = load_package(package)
    if loaded.execution.boat != boat.boat:
        raise VoyageurError(
            f"{package} is for {loaded.execution.boat}; this configuration is {boat.boat}'s"
        )
    print_json(AtomNode(loaded, options).run(max_wall_s))
