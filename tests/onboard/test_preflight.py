"""The boat's configuration file and the preflight check, against the simulated Rover on
MAVLink over UDP and a perception stream over Zenoh: ready when all holds, exit status 1 and
the reason when something blocks a mission, a bad file named with its place."""

from __future__ import annotations

import json
import re
import threading
import time
from pathlib import Path

import pytest
import zenoh

from onboard.comms.topics import TOPICS
from onboard.config import load_config
from onboard.sim.autopilot import SimulatedAutopilot
from shared.errors import ConfigError
from shared.geo import LocalFrame
from shared.net import free_port
from shared.zenoh_link import zenoh_config
from tests.fixtures.cli import voyageur
from tests.fixtures.packages import write_package

ORIGIN = (7.0, 46.0)


def _leg() -> dict[str, object]:
    """Out 30 m east to one target and back."""
    lon, lat = LocalFrame(*ORIGIN).to_lonlat(30.0, 0.0)
    return {
        "nodes": [{"id": 0, "lon": ORIGIN[0], "lat": ORIGIN[1]}, {"id": 1, "lon": lon, "lat": lat}],
        "edges": [{"u": 0, "v": 1, "cost": 30.0}],
        "start": 0,
        "targets": [1],
    }


@pytest.fixture
def package(tmp_path: Path) -> Path:
    return write_package(_leg(), tmp_path / "package.json")


@pytest.fixture
def rover():
    port = free_port()
    sim = SimulatedAutopilot(port, ORIGIN, battery_wh=100.0)
    yield port, sim
    sim.close()


def _config(tmp_path: Path, port: int, endpoint: str, **extra: str) -> Path:
    path = tmp_path / "boat.yaml"
    lines = [
        "boat: ASV-1",
        f"autopilot: {{endpoint: 'udpout:127.0.0.1:{port}'}}",
        "battery: {capacity_wh: 100, wh_per_km: 15}",
        "sensors: {camera: '0'}",
        f"zenoh: {{listen: ['{endpoint}']}}",
        f"state_dir: {tmp_path / 'state'}",
        f"log_dir: {tmp_path / 'logs'}",
        "min_free_log_mb: 1",
        *(f"{k}: {v}" for k, v in extra.items()),
    ]
    path.write_text("\n".join(lines) + "\n")
    return path


def _camera(endpoint: str, stop: threading.Event) -> None:
    """The Jetson's waterline stream at 10 Hz, connected to the boat's endpoint."""
    session = zenoh.open(zenoh_config([], [endpoint], "peer"))
    publisher = session.declare_publisher(TOPICS["waterline"].expr("ASV-1"))
    behind = 1000.0  # the Jetson's monotonic clock has its own epoch
    while not stop.is_set():
        publisher.put(json.dumps({"time_s": time.monotonic() - behind}).encode())
        time.sleep(0.1)
    session.close()


def _checks(run) -> dict[str, dict[str, str]]:
    return {c["name"]: c for c in json.loads(run.stdout)["checks"]}


def test_a_ready_boat_passes_and_a_missing_fix_blocks(tmp_path, package, rover):
    port, sim = rover
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    config = _config(tmp_path, port, endpoint)
    stop = threading.Event()
    camera = threading.Thread(target=_camera, args=(endpoint, stop), daemon=True)
    camera.start()
    try:
        run = voyageur("onboard", "check", "--config", str(config), "--package", str(package))
        assert run.returncode == 0, run.stdout + run.stderr
        checks = _checks(run)
        assert json.loads(run.stdout)["ready"] is True
        assert (
            checks["package"]["status"] == "ok" and "hash verified" in checks["package"]["detail"]
        )
        assert checks["autopilot"]["detail"] == "heartbeat, mode HOLD, disarmed, armable"
        assert checks["gps"]["status"] == "ok" and "HDOP 0.9" in checks["gps"]["detail"]
        assert checks["battery"]["status"] == "ok"
        assert checks["camera"]["status"] == "ok", checks["camera"]
        assert checks["clock"]["status"] == "ok", checks["clock"]
        assert "Jetson offset learnt from" in checks["clock"]["detail"]
        assert checks["state"]["status"] == "ok" and checks["logs"]["status"] == "ok"
        assert "preflight" in run.stderr  # the table, for the person at the shore
        # The HDOP limit is the one this boat's executor trusts, overrides included.
        (tmp_path / "strict").mkdir()
        strict = _config(tmp_path / "strict", port, endpoint, executor="{max_hdop: 0.5}")
        run = voyageur("onboard", "check", "--config", str(strict), "--package", str(package))
        gps = _checks(run)["gps"]
        assert gps["status"] == "warn" and "HDOP 0.9 (fixes count up to 0.5)" in gps["detail"], gps

        sim.fix_type = 1
        sim.set_battery(10.0)
        stop.set()
        camera.join()
        run = voyageur("onboard", "check", "--config", str(config), "--package", str(package))
        assert run.returncode == 1
        checks = _checks(run)
        assert checks["autopilot"]["status"] == "fail"
        assert checks["autopilot"]["detail"].endswith("NOT armable: PreArm: GPS 1: Bad fix")
        assert checks["gps"] == {
            "name": "gps",
            "status": "fail",
            "detail": "no 3D fix (fix type 1)",
        }
        assert checks["battery"]["status"] == "fail"
        assert checks["battery"]["detail"].endswith("15 % reserve need 16 Wh")
        assert checks["camera"]["status"] == "fail" and "0.0 Hz" in checks["camera"]["detail"]
    finally:
        stop.set()


def test_a_silent_autopilot_and_a_package_for_another_boat_block(tmp_path, rover):
    _, _ = rover
    other = write_package(_leg(), tmp_path / "other.json", boat="ASV-2")
    config = _config(tmp_path, free_port(), f"tcp/127.0.0.1:{free_port()}")
    run = voyageur("onboard", "check", "--config", str(config), "--package", str(other))
    assert run.returncode == 1
    checks = _checks(run)
    assert checks["boat"]["detail"] == "the package is for ASV-2, this boat is ASV-1"
    assert (
        checks["autopilot"]["status"] == "fail" and "no heartbeat" in checks["autopilot"]["detail"]
    )


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("boat: ASV-1\n", "an autopilot section (MAVLink) or a gps section (NMEA), one of them"),
        ("boat: ASV-1\ngps: {port: 'udp:127.0.0.1:1'}\nexecutor: {hold: 3}\n", "no parameter hold"),
        ("boat: ASV-1\ngps: {port: 'udp:127.0.0.1:1'}\nhull: {length_m: -1}\n", "hull.length_m"),
        ("boat: [unclosed\n", "is not YAML"),
        ("- just a list\n", "expected a mapping"),
    ],
)
def test_a_bad_configuration_is_named_with_its_place(tmp_path, text, words):
    path = tmp_path / "boat.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=re.escape(words)) as caught:
        load_config(path)
    assert str(caught.value).startswith(str(path))


def test_onboard_run_sails_from_the_configuration(tmp_path, package, rover):
    port, sim = rover
    config = _config(tmp_path, port, f"tcp/127.0.0.1:{free_port()}")
    run = voyageur(
        "onboard", "run", "--config", str(config), "--package", str(package), "--max-wall-s", "6"
    )
    assert run.returncode == 0, run.stderr
    assert ("MAV_CMD_DO_SET_MODE", "MAV_RESULT_ACCEPTED") in sim.commands
    assert sim.armed and sim.setpoints_heard > 10, "armed, GUIDED and driven from the file"


def test_onboard_run_opens_the_autopilot_at_the_configured_baud(tmp_path, package, monkeypatch):
    """`onboard run` ignored boat.yaml's autopilot.baud and opened the port at 57600."""
    import onboard.nodes.atom as atom

    opened = {}

    class Recorded:
        def __init__(self, package, options):
            opened["baud"] = options.autopilot_baud

        def run(self, max_wall_s):
            return {}

    monkeypatch.setattr(atom, "AtomNode", Recorded)
    config = tmp_path / "boat.yaml"
    config.write_text(
        "boat: ASV-1\nautopilot: {endpoint: /dev/ttyACM0, baud: 921600}\n"
        f"state_dir: {tmp_path / 'state'}\nlog_dir: {tmp_path / 'logs'}\n"
    )
    run = voyageur("onboard", "run", "--config", str(config), "--package", str(package))
    assert run.returncode == 0, run.stderr
    assert opened == {"baud": 921600}


def test_the_shipped_example_configuration_is_valid():
    example = Path(__file__).parents[2] / "deploy" / "systemd" / "boat.yaml.example"
    config = load_config(example)
    assert config.autopilot is not None and config.autopilot.endpoint == "/dev/ttyACM0"
    assert config.battery is not None and config.battery.capacity_wh == 250
