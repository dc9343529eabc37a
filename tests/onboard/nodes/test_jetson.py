"""The Jetson's perception node as its own process: the real 85-frame camera sequence through
the shipped segmentation model, a Ping360 and a Ping1D speaking the Ping protocol over UDP,
everything published over Zenoh on loopback to a subscriber standing in for the Atom PC."""

from __future__ import annotations

import subprocess
import sys
import threading
import time

import pytest
import zenoh

from onboard.sim.ping_device import FakePingDevice
from onboard.sim.world import Obstacle
from shared.messages import DepthSounding, SonarReturn, WaterlineScan
from shared.net import free_port
from shared.zenoh_link import zenoh_config
from tests.fixtures import FIXTURES

SEQUENCE = FIXTURES / "maritime" / "sequence"


def _voyageur(*args: str) -> list[str]:
    return [sys.executable, "-m", "voyageur", *args]


def test_jetson_publishes_waterline_sonar_and_depth_to_the_atom() -> None:
    rock = Obstacle(8.0, 0.0, 1.0, "rock")  # 7 m ahead of the transducer, to its edge
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    got: dict[str, list[bytes]] = {"waterline": [], "sonar": [], "depth": []}
    lock = threading.Lock()

    def keep(sample: zenoh.Sample) -> None:
        topic = str(sample.key_expr).rsplit("/", 1)[-1]
        with lock:
            got.setdefault(topic, []).append(sample.payload.to_bytes())

    with (
        FakePingDevice("ping360", lambda: (0.0, 0.0, 0.0), [rock], seed=2) as sonar,
        FakePingDevice("ping1d", lambda: (0.0, 0.0, 0.0), depth=lambda x, y: 3.0) as sounder,
    ):
        node = subprocess.Popen(
            _voyageur(
                "onboard", "jetson", "--boat", "b7",
                "--camera", str(SEQUENCE / "%05d.jpg"),
                "--ping360", sonar.address, "--ping1d", sounder.address,
                "--listen", endpoint, "--mode", "peer", "--max-wall-s", "60",
            ),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )  # fmt: skip
        atom = zenoh.open(zenoh_config([], [endpoint], "peer"))
        sub = atom.declare_subscriber("voyageur/boat/b7/perception/*", keep)
        try:
            deadline = time.monotonic() + 45
            while time.monotonic() < deadline and node.poll() is None:
                with lock:
                    if len(got["waterline"]) >= 8 and len(got["sonar"]) >= 60 and got["depth"]:
                        break
                time.sleep(0.2)
        finally:
            sub.undeclare()
            atom.close()
            node.terminate()
            _, err = node.communicate(timeout=20)
    assert len(got["waterline"]) >= 8, f"camera frames published: {err[-2000:]}"

    scans = [WaterlineScan.model_validate_json(p) for p in got["waterline"]]
    for scan in scans:
        assert len(scan.obstacle_points_m) + len(scan.free_points_m) == 80
        assert 0.05 < scan.water_fraction < 0.95, "the boat's camera sees water and shore"
        for ahead, left in scan.obstacle_points_m:
            assert 0 < ahead <= 20.0 and abs(left) < ahead * 1.3, "points lie in the view"
    assert any(scan.obstacle_points_m for scan in scans), "the sequence's shore is seen"
    assert [s.frame_index for s in scans] == sorted(s.frame_index for s in scans)

    returns = [SonarReturn.model_validate_json(p) for p in got["sonar"]]
    confirmed = [r for r in returns if r.obstacle_range_m is not None]
    assert confirmed, "the rock ahead is confirmed by consecutive beams"
    for r in confirmed:
        assert abs(r.angle_rad) < 0.3 and r.obstacle_range_m == pytest.approx(7.0, abs=0.8)
    # Many bearings, not one (the subscriber may join after the first beam, at 0).
    assert len({round(r.angle_rad, 2) for r in returns}) > 10, "the sonar sweeps its sector"
    assert any(r.obstacle_range_m is None and r.clear_to_m > 15 for r in returns)

    depths = [DepthSounding.model_validate_json(p) for p in got["depth"]]
    assert all(d.depth_m == pytest.approx(3.0) for d in depths)


def test_jetson_without_sensors_says_which_to_give() -> None:
    done = subprocess.run(
        _voyageur("onboard", "jetson", "--boat", "b7"),
        capture_output=True,
        text=True,
    )
    assert done.returncode != 0
    assert "--camera, --ping360 and/or --ping1d" in done.stderr


def test_jetson_reports_a_sonar_that_is_not_there_and_keeps_going() -> None:
    done = subprocess.run(
        _voyageur(
            "onboard", "jetson", "--boat", "b7",
            "--ping360", f"udp:127.0.0.1:{free_port()}", "--max-wall-s", "2",
        ),
        capture_output=True,
        text=True,
        timeout=60,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "no Ping device answered" in done.stdout
