"""The Atom PC's node as its own process, on simulated hardware in another: its GPS as NMEA
over UDP, the Jetson's perception and the motor driver over Zenoh on loopback, a laptop
watching. A rock the satellite never saw lies on the leg; the Atom is killed with -9 on the
way out, the motors stop by themselves, and the restarted Atom finishes the mission."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from onboard.nodes.laptop import Monitor
from shared.geo import LocalFrame
from shared.net import free_port
from tests.fixtures.packages import write_package
from tests.fixtures.waiting import wait_until

ORIGIN = (7.0, 46.0)
LEG_M = 40.0


@pytest.fixture
def package(tmp_path: Path) -> Path:
    frame = LocalFrame(*ORIGIN)
    lon, lat = frame.to_lonlat(LEG_M, 0.0)
    instance = {
        "nodes": [{"id": 0, "lon": ORIGIN[0], "lat": ORIGIN[1]}, {"id": 1, "lon": lon, "lat": lat}],
        "edges": [{"u": 0, "v": 1, "cost": LEG_M}],
        "start": 0,
        "targets": [1],
    }
    return write_package(instance, tmp_path / "package.json")


def _voyageur(*args: str) -> list[str]:
    return [sys.executable, "-m", "voyageur", *args]


def test_the_atom_sails_on_nmea_and_zenoh_perception_and_survives_a_kill(tmp_path, package):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    gps = f"udp:127.0.0.1:{free_port()}"
    atom_command = _voyageur(
        "onboard", "atom", "--package", str(package), "--gps", gps,
        "--listen", endpoint, "--hold-s", "2", "--state-dir", str(tmp_path / "atom"),
        "--log-dir", str(tmp_path / "logs"),
    )  # fmt: skip
    log = open(tmp_path / "atom.log", "ab")  # noqa: SIM115
    atom = subprocess.Popen(atom_command, stdout=log, stderr=log)
    hardware = subprocess.Popen(
        _voyageur(
            "sim", "hardware", "--package", str(package), "--gps-to", gps,
            "--connect", endpoint, "--rock", f"{LEG_M / 2},0.3,1.5", "--seed", "3",
            "--max-wall-s", "240", "--figure", str(tmp_path / "track.png"),
        ),
        stdout=open(tmp_path / "hardware.json", "wb"),  # noqa: SIM115 (the child's)
        stderr=open(tmp_path / "hardware.log", "wb"),  # noqa: SIM115
    )  # fmt: skip
    monitor = Monitor("ASV-1", 1, [endpoint])
    frame = LocalFrame(*ORIGIN)
    try:
        monitor.open()

        def east_m() -> float:
            state = monitor.latest()
            return frame.to_xy(state.lon, state.lat)[0] if state is not None else -1.0

        wait_until(lambda: east_m() > 8.0, 90, "the boat under way")
        moving = monitor.latest()
        assert moving is not None and moving.mode == "travel"
        health = moving.health
        assert health["gps"] == "quality 1", health
        assert all(health[t] == "ok" for t in ("waterline", "sonar", "depth")), health

        os.kill(atom.pid, signal.SIGKILL)  # on the way out, the rock still ahead
        atom.wait()
        time.sleep(2.0)
        atom = subprocess.Popen(atom_command, stdout=log, stderr=log)
        resumed = wait_until(
            lambda: [s for s in monitor.states.values() if s.seq > moving.seq], 30, "a resume"
        )[0]
        assert resumed.visited_targets == [], "the restarted Atom goes on to the target"

        out = wait_until(
            lambda: (s := monitor.latest()) is not None and s.mode == "done" and s, 200, "done"
        )
        assert out.visited_targets == ["1"]
        assert atom.wait(timeout=30) == 0
    finally:
        monitor.close()
        if atom.poll() is None:
            atom.kill()
        hardware.send_signal(signal.SIGTERM)
        hardware.wait(timeout=30)
        log.close()
    stdout = (tmp_path / "hardware.json").read_text()
    assert stdout.strip(), (tmp_path / "hardware.log").read_text()[-2000:]
    world = json.loads(stdout)
    assert world["collisions"] == 0, world
    # Out to the target's 4 m arrival radius (give or take GPS noise), round the rock, back.
    assert world["distance_m"] > 2 * (LEG_M - 6.0), "the boat went out and back"
    # Home: within the 4 m arrival radius, give or take GPS noise and the coast to a stop.
    assert world["from_start_m"] < 10.0, world
    assert world["watchdog_stops"] >= 2, "the motors stopped when the killed Atom fell silent"
    assert world["thrust_commands_heard"] > 300
    assert Path(world["figure"]).stat().st_size > 10_000, "a picture of the track"
    atom_log = (tmp_path / "atom.log").read_text()
    summary = json.loads(atom_log[atom_log.rindex('{"status"') :])
    assert summary["status"] == "done" and summary["route"] == ["0", "1", "0"]
    assert summary["bad_sentences"] == 0 and summary["malformed_perception"] == 0
    counts, size = _logged_topics(tmp_path / "logs")
    for topic in ("gps", "state", "thrust", "waterline", "sonar", "depth"):
        assert counts.get(topic, 0) > 10, counts
    assert size / 1e6 / (summary["wall_s"] / 60) <= 20, "at most 20 MB a minute"


def test_the_atom_says_what_it_lacks(tmp_path, package):
    from tests.fixtures.cli import voyageur

    no_gps = voyageur("onboard", "atom", "--package", str(package))
    assert no_gps.returncode == 2
    assert "give the boat's position source: --gps (NMEA) or --autopilot (MAVLink)" in no_gps.stderr
    metres = json.loads(package.read_text())
    metres["instance"]["nodes"] = [{"id": 0, "x": 0, "y": 0}, {"id": 1, "x": LEG_M, "y": 0}]
    metres["frame"] = None  # nodes with no place on Earth, and no frame to put them in
    flat = tmp_path / "metres.json"
    flat.write_text(json.dumps(metres))
    gps = f"udp:127.0.0.1:{free_port()}"
    unplaced = voyageur(
        "onboard", "atom", "--package", str(flat), "--gps", gps,
        "--state-dir", str(tmp_path / "atom"),
    )  # fmt: skip
    assert unplaced.returncode != 0 and "pass --origin LON,LAT" in unplaced.stderr
    bad_origin = voyageur(
        "onboard", "atom", "--package", str(flat), "--gps", gps,
        "--origin", "46.0", "--state-dir", str(tmp_path / "atom"),
    )  # fmt: skip
    assert bad_origin.returncode != 0 and "give LON,LAT in degrees" in bad_origin.stderr


def _logged_topics(folder: Path) -> tuple[dict[str, int], int]:
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    counts: dict[str, int] = {}
    size = 0
    for path in sorted(folder.glob("*.mcap")):
        size += path.stat().st_size
        with open(path, "rb") as f:
            try:
                summary = make_reader(f).get_summary()
            except McapError:
                summary = None
            if summary is None or summary.statistics is None:
                continue  # the file the kill -9 cut short has no summary yet
            for channel_id, n in summary.statistics.channel_message_counts.items():
                topic = summary.channels[channel_id].topic
                counts[topic] = counts.get(topic, 0) + n
    return counts, size


def test_without_a_position_for_two_seconds_the_atom_stops_the_motors(tmp_path, package):
    import datetime as dt
    import socket

    from onboard.comms.link import LinkOptions
    from onboard.comms.package import load_package
    from onboard.executor.arrival import Fix
    from onboard.nodes.atom import AtomNode, AtomOptions
    from onboard.sim.hardware import nmea_epoch

    port = free_port()
    link = LinkOptions(state_dir=tmp_path / "atom", listen=(f"tcp/127.0.0.1:{free_port()}",))
    node = AtomNode(load_package(package), AtomOptions(gps=f"udp:127.0.0.1:{port}", link=link))
    gps = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    frame = LocalFrame(*ORIGIN)

    def send(fix: Fix) -> None:
        epoch = nmea_epoch(fix, frame, dt.datetime.now(dt.UTC))
        gps.sendto(("\r\n".join(epoch) + "\r\n").encode(), ("127.0.0.1", port))
        time.sleep(0.05)  # loopback delivery

    try:
        # The first leg's search has a wall-clock deadline; on a busy machine it may be cut and
        # go on over the next steps, the boat holding meanwhile. A second of fixes is plenty.
        t, start = 0.0, Fix(0.5, 0.0, 1, 1.0, 0.0, 0.0)
        send(start)
        first = node.step(t, 0.0)
        while first.mode != "track" and t < 1.0:
            t += 0.1
            send(start)
            first = node.step(t, 0.1)
        assert first.mode == "track" and first.speed_mps > 0, first
        for _ in range(25):  # 2.5 s of GGA sentences that carry no position (quality 0)
            t += 0.1
            send(Fix(float("nan"), float("nan"), 0, 99.0, 0.0, 0.0))
            command = node.step(t, 0.1)
        assert command.mode == "hold" and command.speed_mps == 0 and command.turn_rps == 0
        assert node.health(t)["gps"].startswith("lost")
        assert node.health(t)["sonar"] == "never heard"
        send(Fix(0.6, 0.0, 1, 1.0, 0.0, 0.0))
        assert node.step(t + 0.1, 0.1).mode == "track", "a fix again: under way again"
    finally:
        gps.close()
        node.close()


def test_between_compass_readings_the_heading_carries_on_at_the_rate_of_turn():
    """A boat in a steady 0.5 rad/s turn, its compass heard at 5 Hz, the pose read at 10 Hz:
    the filtered heading stays within a hundredth of a radian of the bow, where the last
    reading alone would lag by 0.05 rad on every step between readings."""
    from onboard.executor.arrival import Fix
    from onboard.local.pose import PoseFilter

    rate, pose = 0.5, PoseFilter()
    pose.correct(Fix(0.0, 0.0, 1, 1.0, 0.0, 1.0), good=True)
    worst, t = 0.0, 0.0
    for step in range(1, 41):
        t = step * 0.1
        pose.predict(0.1)
        if step % 2 == 0:
            pose.compass(rate * t, t)
        if step > 4:
            worst = max(worst, abs(math.remainder(pose.heading - rate * t, math.tau)))
    assert worst < 0.01, worst
    assert pose.turn_rps == pytest.approx(rate)
