"""The Atom on an autopilot (the simulated ArduPilot Rover on MAVLink 2 over UDP): the EKF's
pose in and GUIDED set-points out for a whole mission; a pilot's mode switch pausing it until
the operator resumes; a silent autopilot pausing it."""

from __future__ import annotations

import contextlib
import datetime as dt
import math
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from shapely.geometry import Point as ShapelyPoint

from onboard.comms.link import LinkOptions
from onboard.comms.package import load_package
from onboard.comms.recorder import replay
from onboard.nodes.atom import AtomNode, AtomOptions
from onboard.nodes.laptop import Monitor
from onboard.sim.autopilot import SimulatedAutopilot
from shared.geo import LocalFrame
from shared.messages import OperatorCommand
from shared.net import free_port
from tests.fixtures.packages import write_package
from tests.fixtures.waiting import wait_until

ORIGIN = (7.0, 46.0)
LEG_M = 30.0


@pytest.fixture
def package(tmp_path: Path) -> Path:
    lon, lat = LocalFrame(*ORIGIN).to_lonlat(LEG_M, 0.0)
    instance = {
        "nodes": [{"id": 0, "lon": ORIGIN[0], "lat": ORIGIN[1]}, {"id": 1, "lon": lon, "lat": lat}],
        "edges": [{"u": 0, "v": 1, "cost": LEG_M}],
        "start": 0,
        "targets": [1],
    }
    return write_package(instance, tmp_path / "package.json")


def _atom_on_rover(tmp_path, package, **options) -> tuple[SimulatedAutopilot, AtomNode]:
    """A simulated Rover and an Atom in this process steering it over MAVLink (`options`:
    more of the Atom's)."""
    port = free_port()
    sim = SimulatedAutopilot(port, ORIGIN, heading_deg=90.0)
    link = LinkOptions(state_dir=tmp_path / "atom", listen=(f"tcp/127.0.0.1:{free_port()}",))
    node = AtomNode(
        load_package(package),
        AtomOptions(gps=None, autopilot=f"udpout:127.0.0.1:{port}", link=link, **options),
    )
    return sim, node


def _until(run_for, condition, what: str, timeout_s: float = 30.0) -> None:
    """Step the node until `condition` holds: the simulated Rover runs in real time, and a
    slow machine only takes longer."""
    wait_until(lambda: run_for(0.2) is not None and condition(), timeout_s, what, 0.0)


def _arms(sim: SimulatedAutopilot) -> int:
    return sum(1 for name, _ in sim.commands if name == "MAV_CMD_COMPONENT_ARM_DISARM")


@contextlib.contextmanager
def _sailing(tmp_path, package, **options):
    """The Atom in this process on the simulated Rover: the autopilot, the node, the clock's
    zero and a function stepping the node at 10 Hz for some seconds (the boat's speed then)."""
    sim, node = _atom_on_rover(tmp_path, package, **options)
    began = time.monotonic()

    def run_for(seconds: float) -> float:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            node.step(time.monotonic() - began, 0.1)
            time.sleep(0.1)
        return sim.boat.speed

    try:
        yield sim, node, began, run_for
    finally:
        node.close()
        sim.close()


@pytest.fixture
def afloat(tmp_path, package):
    with _sailing(tmp_path, package) as sailing:
        yield sailing


def test_a_whole_mission_in_guided_on_the_autopilots_pose(tmp_path, package):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    sim = SimulatedAutopilot(port, ORIGIN, heading_deg=90.0)
    command = [
        sys.executable, "-m", "voyageur", "onboard", "atom", "--package", str(package),
        "--autopilot", f"udpout:127.0.0.1:{port}", "--listen", endpoint, "--hold-s", "2",
        "--state-dir", str(tmp_path / "atom"),
    ]  # fmt: skip
    log = open(tmp_path / "atom.log", "ab")  # noqa: SIM115 (the child keeps it)
    atom = subprocess.Popen(command, stdout=log, stderr=log)
    monitor = Monitor("ASV-1", 1, [endpoint])
    try:
        monitor.open()
        # The fence goes up first, then arming and GUIDED; the health says so once done.
        moving = wait_until(
            lambda: (
                (s := monitor.latest()) is not None
                and s.health.get("autopilot", "").startswith("GUIDED")
                and s
            ),
            60,
            "under way in GUIDED",
        )
        assert moving.mode == "travel"
        assert moving.health["autopilot"].startswith("GUIDED, armed, battery"), moving.health
        assert moving.health["gps"] == "quality 1"
        # The laptop's link drops for 10 s: the boat sails on (it is autonomous), and the
        # laptop catches up from the boat's history when it is back.
        monitor.close()
        time.sleep(10.0)
        away = math.hypot(sim.boat.x, sim.boat.y)
        assert away > 5.0, "still under way with no laptop"
        monitor = Monitor("ASV-1", 1, [endpoint])
        monitor.open()
        out = wait_until(
            lambda: (s := monitor.latest()) is not None and s.mode == "done" and s, 180, "done"
        )
        assert out.visited_targets == ["1"]
        assert atom.wait(timeout=30) == 0
    finally:
        monitor.close()
        if atom.poll() is None:
            atom.kill()
        log.close()
        sim.close()
    home = math.hypot(sim.boat.x, sim.boat.y)
    assert home < 8.0, f"the boat ended {home:.1f} m from home"
    assert sim.setpoints_heard > 200, "driven by GUIDED set-points"
    assert sim.mode == "LOITER", "holding its position once the mission was done"
    assert ("MAV_CMD_COMPONENT_ARM_DISARM", "MAV_RESULT_ACCEPTED") in sim.commands
    assert sim.battery_wh < sim.capacity_wh


def _resume(node: AtomNode, command_id: int) -> None:
    node.executor.apply(
        OperatorCommand(
            id=command_id, execution_id=1, command="resume", issued_at=dt.datetime.now(dt.UTC)
        )
    )


def test_the_pilots_switch_pauses_the_mission_until_the_operator_resumes(afloat):
    sim, node, began, run_for = afloat

    def paused() -> bool:
        return node.executor.memory.paused

    wait_until(lambda: run_for(0.5) > 0.3, 60, "under way in GUIDED")
    sim.pilot_switch("MANUAL")
    run_for(1.5)
    assert paused()
    assert node.health(time.monotonic() - began)["autopilot"] == "the pilot has it (MANUAL)"
    heard = sim.setpoints_heard
    run_for(1.0)
    assert sim.setpoints_heard == heard and sim.mode == "MANUAL", "the pilot keeps it"
    _resume(node, 1)  # the operator hands the mission back to the boat
    run_for(3.0)
    assert sim.mode == "GUIDED" and sim.setpoints_heard > heard + 10
    assert not paused()

    sim.go_silent(6.0)  # a loose cable: no heartbeat, no pose
    run_for(4.5)
    assert paused()
    assert node.health(time.monotonic() - began)["autopilot"].startswith("silent")


def test_a_low_battery_turns_the_boat_home_by_the_way_known_open(tmp_path):
    frame = LocalFrame(*ORIGIN)
    nodes = []
    for i, x in enumerate((0.0, LEG_M, 2 * LEG_M)):  # 0 - 1 - 2 along a line, targets 1 and 2
        lon, lat = frame.to_lonlat(x, 0.0)
        nodes.append({"id": i, "lon": lon, "lat": lat})
    instance = {
        "nodes": nodes,
        "edges": [{"u": 0, "v": 1, "cost": LEG_M}, {"u": 1, "v": 2, "cost": LEG_M}],
        "start": 0,
        "targets": [1, 2],
    }
    package = write_package(instance, tmp_path / "package.json")
    port = free_port()
    sim = SimulatedAutopilot(port, ORIGIN, heading_deg=90.0, battery_wh=100.0)
    link = LinkOptions(
        state_dir=tmp_path / "atom",
        listen=(f"tcp/127.0.0.1:{free_port()}",),
        log_dir=tmp_path / "logs",
    )
    options = AtomOptions(
        gps=None, autopilot=f"udpout:127.0.0.1:{port}", link=link, battery_wh=100.0, linger_s=0
    )
    node = AtomNode(load_package(package), options)
    outcome: dict[str, object] = {}
    sailing = threading.Thread(target=lambda: outcome.update(node.run(max_wall_s=150)))
    sailing.start()

    def phase() -> str:
        return node.executor.memory.phase

    def battery() -> int | None:
        assert node.autopilot is not None
        return node.autopilot.state().battery_percent

    try:
        wait_until(lambda: sim.boat.x > 8.0, 60, "under way to the first target")
        assert phase() == "travel"
        # The way home finishes the leg out (about 50 m: 1.1 Wh with the margin): 17 Wh of
        # 100 holds it and the 15 Wh floor; 15 Wh does not.
        sim.set_battery(17.0)
        wait_until(lambda: battery() == 17, 5, "the battery's word")
        time.sleep(0.5)
        assert phase() == "travel", "enough for the way home and the floor"
        sim.set_battery(15.0)
        wait_until(lambda: phase() == "homing", 5, "the turn for home")
        sailing.join(timeout=150)
        assert outcome["status"] == "done"
        # The leg being sailed is finished (its end is target 1), then home: 2 is skipped.
        assert node.executor.memory.visited == ["1"]
        assert math.hypot(sim.boat.x, sim.boat.y) < 8.0
    finally:
        sim.close()
        sailing.join(timeout=10)
    # The log replays the same mission: the battery's turn for home is in it.
    replayed = replay(sorted((tmp_path / "logs").glob("*.mcap")), load_package(package))
    assert replayed["matches_log"], replayed
    assert replayed["replayed"]["visited_targets"] == ["1"]


def test_the_atom_wants_one_position_source(tmp_path, package):
    link = LinkOptions(state_dir=tmp_path / "atom", listen=(f"tcp/127.0.0.1:{free_port()}",))
    with pytest.raises(ValueError, match="--gps \\(NMEA\\) or --autopilot \\(MAVLink\\), one"):
        AtomNode(load_package(package), AtomOptions(gps=None, link=link))


def test_the_fence_is_turned_on_and_a_breach_is_the_autopilots_to_handle(afloat):
    """Rover's fence is off by default (FENCE_ENABLE 0): uploaded, it did nothing, and on a
    breach the Atom put the boat in HOLD, replacing ArduPilot's RTL; on a boat HOLD drifts."""
    sim, node, _, run_for = afloat

    wait_until(lambda: run_for(0.5) > 0.3, 60, "under way in GUIDED")
    # The autopilot holds the fence the Atom made: the leg's waterway widened by 30 m.
    assert sim.fence is not None
    assert len(sim.fence.exterior.coords) == len(node.fence.exterior.coords)
    frame = LocalFrame(*ORIGIN)
    assert sim.fence.contains(ShapelyPoint(*frame.to_lonlat(15.0, 25.0)))
    assert not sim.fence.contains(ShapelyPoint(*frame.to_lonlat(15.0, 40.0)))
    assert sim.params["FENCE_ENABLE"] == 1 and sim.params["FENCE_ACTION"] == 1  # RTL
    assert int(sim.params["FENCE_TYPE"]) & 4, "the polygon fence is on"
    modes_asked = sum(1 for name, _ in sim.commands if name == "MAV_CMD_DO_SET_MODE")
    sim.boat.y = 45.0  # a gust, a current, a bad fix: the boat is out of the fence
    _until(run_for, lambda: node.executor.memory.paused, "the breach noticed")
    assert sim.breaches == 1 and sim.mode == "RTL", "the autopilot's fence action"
    assert "Fence Breached" in sim.texts
    assert node.executor.memory.paused
    assert node.driver is not None and node.driver.health() == "outside the fence: RTL"
    heard = sim.setpoints_heard
    _until(run_for, lambda: sim.boat.y < 44.0, "RTL sailing it back")
    assert sim.setpoints_heard == heard and sim.mode == "RTL", "the Atom keeps its hands off"
    assert sum(1 for name, _ in sim.commands if name == "MAV_CMD_DO_SET_MODE") == modes_asked
    assert sim.boat.y < 45.0, "RTL sails it back towards home"


@pytest.mark.parametrize("who", ["rc", "gcs"])
def test_a_human_disarm_is_never_undone(afloat, who):
    """The Atom re-armed the boat 0.02-1.1 s after an RC disarm and 1.1 s after a ground
    station's, and the mission carried on."""
    sim, node, _, run_for = afloat

    wait_until(lambda: run_for(0.5) > 0.3, 60, "under way in GUIDED")
    arms = _arms(sim)
    sim.rc_disarm() if who == "rc" else sim.gcs_disarm()
    _until(run_for, lambda: node.executor.memory.paused, "the disarm noticed")
    run_for(3.0)  # time enough for the re-arm it once sent within 1.1 s
    assert not sim.armed, "still disarmed: a human's disarm stands"
    assert _arms(sim) == arms + (who == "gcs")
    assert node.executor.memory.paused
    assert node.driver is not None
    health = node.driver.health()
    assert health.startswith("disarmed by someone else") and "resume to re-arm" in health
    _resume(node, 1)  # the operator's deliberate word
    _until(run_for, lambda: sim.armed and sim.mode == "GUIDED", "re-armed in GUIDED")
    assert sim.armed and sim.mode == "GUIDED" and not node.executor.memory.paused


def test_a_brief_autopilot_silence_rides_through_and_a_long_one_resumes_by_itself(
    tmp_path, package
):
    """A 3 s silence paused the mission until an operator resumed it, drifting meanwhile.
    The Atom's timeout here is 6 s: a brief silence of 1.5 s (its heartbeat a second apart
    at most) leaves it 3.5 s of margin on a slow machine."""
    with _sailing(tmp_path, package, autopilot_timeout_s=6.0) as (sim, node, _, run_for):
        wait_until(lambda: run_for(0.5) > 0.3, 60, "under way in GUIDED")
        assert node.autopilot is not None
        paused_meanwhile = []

        def heard_again() -> bool:
            paused_meanwhile.append(node.executor.memory.paused)
            return not sim.silent and node.autopilot.state().heartbeat_age_s() < 1.0

        sim.go_silent(1.5)  # well under the timeout
        _until(run_for, lambda: sim.silent, "the autopilot silent")
        _until(run_for, heard_again, "the autopilot heard again")
        assert not any(paused_meanwhile)
        assert not node.executor.memory.paused
        sim.go_silent(8.0)  # past it: paused while silent
        _until(run_for, lambda: node.executor.memory.paused, "paused by the silence")
        _until(run_for, lambda: not node.executor.memory.paused, "resumed by itself")
        heard = sim.setpoints_heard
        _until(run_for, lambda: sim.setpoints_heard > heard, "set-points again")
        assert sim.setpoints_heard > heard and sim.mode == "GUIDED"


def test_an_arming_refusal_is_said_with_the_autopilots_reason_and_not_hammered(
    tmp_path, package, caplog
):
    """With no GPS fix the Atom retried arming 549 times in 50 s, each refusal logged
    without the autopilot's reason."""
    sim, node = _atom_on_rover(tmp_path, package)
    sim.fix_type = 1
    assert node.driver is not None
    now = [0.0]  # the driver's clock for its retry: it moves when the test says
    node.driver.clock = lambda: now[0]

    def step_until(condition, what: str) -> None:
        def stepped() -> bool:
            node.step(now[0], 0.1)
            return condition()

        wait_until(stepped, 30, what, 0.05)

    try:
        with caplog.at_level("WARNING", logger="onboard.nodes.autopilot_driver"):
            step_until(lambda: "again in 5 s" in caplog.text, "the first refusal")
            for _ in range(30):  # the driver's clock still: no second try, however many steps
                node.step(now[0], 0.1)
            assert _arms(sim) == 1
            now[0] = 5.1
            step_until(lambda: _arms(sim) == 2, "the try after 5 s")
        arms = [c for c in sim.commands if c[0] == "MAV_CMD_COMPONENT_ARM_DISARM"]
        assert 1 <= len(arms) <= 2, arms  # one try, and one more after 5 s
        assert all(result == "MAV_RESULT_FAILED" for _, result in arms)
        assert any("PreArm: GPS 1: Bad fix" in r.getMessage() for r in caplog.records)
    finally:
        node.close()
        sim.close()


def test_an_emergency_stop_disarms_at_once_and_resume_rearms(afloat, monkeypatch):
    sim, node, _, run_for = afloat

    wait_until(lambda: run_for(0.5) > 0.3, 60, "under way in GUIDED")
    stop = OperatorCommand(id=1, execution_id=1, command="estop", issued_at=dt.datetime.now(dt.UTC))
    # As the link hands over a signed command that came over Zenoh (its verification
    # has its own tests): once, at the next step.
    queued = [stop]
    monkeypatch.setattr(node.link, "pending_commands", lambda t: [queued.pop()] if queued else [])
    run_for(0.3)
    wait_until(lambda: not sim.armed, 3, "the motors disarmed")
    assert ("MAV_CMD_COMPONENT_ARM_DISARM", "MAV_RESULT_ACCEPTED") in sim.commands[-1:]
    assert run_for(4.0) < 0.1 and node.executor.memory.paused
    _resume(node, 2)
    run_for(3.0)
    assert sim.armed and sim.mode == "GUIDED" and sim.boat.speed > 0.2, "re-armed, away"


def test_a_late_camera_frame_lands_where_the_boat_was_when_it_was_taken(afloat, monkeypatch):
    from shared.messages import WaterlineScan

    sim, node, began, _ = afloat
    jetson_behind_s = 1000.0  # the Jetson's monotonic clock: another epoch altogether
    frames: list[WaterlineScan] = []
    monkeypatch.setattr(node, "_drain", lambda: [("waterline", f) for f in frames[:1]])
    seen: list[tuple[tuple[float, float], list[tuple[float, float]]]] = []

    def frame(stamp_s: float) -> WaterlineScan:
        """A camera frame seeing an obstacle 5 m ahead, stamped on the Jetson's clock."""
        return WaterlineScan(
            time_s=stamp_s,
            frame_index=0,
            obstacle_points_m=[(5.0, 0.0)],
            water_fraction=0.5,
            segment_ms=20.0,
            track_ms=2.0,
        )

    def capture(
        at: tuple[float, float], obstacles: list[tuple[float, float]], free: object
    ) -> None:
        seen.append((at, obstacles))

    def step() -> float:
        now = time.monotonic() - began
        stack = node.legs.stack
        if stack is not None and not seen and frames:
            monkeypatch.setattr(
                stack,
                "observe_camera",
                lambda at, obstacles, free: seen.append((at, obstacles)),
            )
        node.step(now, 0.1)
        return now

    def sail(seconds: float) -> float:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            step()
            time.sleep(0.1)
        return sim.boat.x

    wait_until(lambda: sail(0.5) > 5.0, 60, "under way")
    # A frame that flew 1 ms, so the Atom learns the offset; then one taken 1 s ago.
    now = time.monotonic() - began
    frames[:] = [frame(now - jetson_behind_s - 0.001)]
    step()
    frames.clear()
    back = node.poses.at(time.monotonic() - began - 1.0)
    assert back is not None
    now = step()
    frames[:] = [frame(now - 1.0 - jetson_behind_s)]
    seen.clear()
    step()
    frames.clear()
    (at, obstacles) = seen[-1]
    # Placed 5 m ahead of where the boat was a second ago, not of where it is.
    assert at[0] == pytest.approx(back[0], abs=0.3)
    assert at[0] < node.pose.x - 0.5, "the boat has moved on since"
    assert obstacles[0][0] == pytest.approx(at[0] + 5.0 * math.cos(back[2]), abs=0.3)
    assert node.health(time.monotonic() - began)["perception_age"].endswith(" ms")


def test_an_atom_that_stops_leaves_the_boat_holding(tmp_path, package):
    sim, node = _atom_on_rover(tmp_path, package)
    try:
        node.run(max_wall_s=8.0)  # Ctrl-C, a stop of the service: the same way out
        assert sim.mode == "LOITER", "not left in GUIDED to coast on its timeout"
    finally:
        sim.close()
