"""The Atom's MAVLink 2 link against the simulated ArduPilot Rover, over real UDP sockets:
heartbeats and telemetry, modes and arming with their ACKs, GUIDED set-points that move the
boat, the pilot's switch winning, a silent autopilot, signing."""

from __future__ import annotations

import time

import pytest

from onboard.hardware.mavlink import AutopilotError, AutopilotLink, signing_key
from onboard.sim.autopilot import SimulatedAutopilot
from shared.geo import LocalFrame
from shared.net import free_port
from tests.fixtures.waiting import wait_until

HOME = (7.05, 46.2)


@pytest.fixture
def pair():
    port = free_port()
    sim = SimulatedAutopilot(port, HOME, heading_deg=90.0)
    link = AutopilotLink(f"udpout:127.0.0.1:{port}")
    yield sim, link
    link.close()
    sim.close()


def _sail(link, speed, turn, seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        link.drive(speed, turn)
        time.sleep(0.1)


def test_the_link_reads_the_autopilots_pose_fix_and_battery(pair):
    _, link = pair
    state = link.wait_heartbeat(5)
    assert state.mode == "HOLD" and not state.armed
    wait_until(lambda: link.state().battery_percent is not None, 5, "the battery")
    state = link.state()
    assert (state.lon, state.lat) == pytest.approx(HOME, abs=1e-7)
    assert state.heading_deg == pytest.approx(90.0, abs=0.5)
    assert state.fix_type == 3 and state.hdop == pytest.approx(0.9) and state.satellites == 12
    assert state.battery_percent == 100 and state.battery_v == pytest.approx(16.8, abs=0.01)


def test_guided_set_points_sail_the_boat_and_hold_stops_it(pair):
    sim, link = pair
    link.wait_heartbeat(5)
    link.arm()
    link.set_mode("GUIDED")
    assert sim.commands == [
        ("MAV_CMD_COMPONENT_ARM_DISARM", "MAV_RESULT_ACCEPTED"),
        ("MAV_CMD_DO_SET_MODE", "MAV_RESULT_ACCEPTED"),
    ]
    _sail(link, 1.0, 0.0, 4.0)  # heading east, 1 m/s ahead
    frame = LocalFrame(*HOME)
    east, north = frame.to_xy(link.state().lon, link.state().lat)
    assert east > 2.0 and abs(north) < 0.2  # the autopilot's position, as the link read it
    assert link.state().speed_mps == pytest.approx(sim.boat.speed, abs=0.15)
    # Counter-clockwise in the local stack's convention is to port: the compass heading drops.
    _sail(link, 0.5, 0.3, 2.0)
    assert 20.0 < (90.0 - link.state().heading_deg) < 60.0
    assert link.state().yaw_rate_rps is not None and link.state().yaw_rate_rps < -0.2
    link.hold()
    assert link.state().mode == "HOLD"
    wait_until(lambda: abs(sim.boat.speed) < 0.05, 10, "the boat stopping in HOLD")
    assert not link.drive(1.0, 0.0)  # no set-points outside GUIDED


def test_set_points_that_stop_coming_stop_the_boat(pair):
    sim, link = pair
    link.wait_heartbeat(5)
    link.arm()
    link.set_mode("GUIDED")
    _sail(link, 1.0, 0.0, 2.0)
    assert sim.boat.speed > 0.5
    wait_until(lambda: abs(sim.boat.speed) < 0.05, 15, "GUIDED's timeout stopping the boat")


def test_the_pilots_switch_wins_until_the_boat_is_handed_back(pair):
    sim, link = pair
    link.wait_heartbeat(5)
    link.arm()
    link.set_mode("GUIDED")
    sim.pilot_switch("MANUAL")
    wait_until(lambda: link.state().pilot_mode == "MANUAL", 5, "the link noticing the pilot")
    heard = sim.setpoints_heard
    assert not link.drive(1.0, 0.0)
    link.hold()  # the executor's stop must not take the boat from the pilot either
    time.sleep(0.3)
    assert sim.mode == "MANUAL" and sim.setpoints_heard == heard
    link.set_mode("GUIDED")  # handed back
    assert link.state().pilot_mode is None and link.drive(1.0, 0.0)


def test_refusals_and_silence_are_said_in_words(pair):
    sim, link = pair
    link.wait_heartbeat(5)
    sim.fix_type = 1
    with pytest.raises(AutopilotError, match="refused MAV_CMD_COMPONENT_ARM_DISARM: failed"):
        link.arm()
    with pytest.raises(ValueError, match="no Rover mode 'CRUISE'; the modes are MANUAL"):
        link.set_mode("CRUISE")
    sim.go_silent(5.0)
    time.sleep(2.5)
    assert link.state().heartbeat_age_s() > 2.0
    with pytest.raises(AutopilotError, match="did not answer MAV_CMD_DO_SET_MODE in 1 s"):
        link.set_mode("GUIDED", timeout_s=1.0)


def test_a_signed_autopilot_takes_only_frames_signed_with_its_key():
    port = free_port()
    key = signing_key("boat ASV-1")
    sim = SimulatedAutopilot(port, HOME, key=key)
    wrong = AutopilotLink(f"udpout:127.0.0.1:{port}", key=signing_key("someone else"))
    try:
        wait_until(lambda: sim.refused_frames > 0, 5, "the wrong key's heartbeat refused")
        with pytest.raises(AutopilotError, match="did not answer"):
            wrong.arm(timeout_s=1.0)
        assert not sim.armed
    finally:
        wrong.close()
    right = AutopilotLink(f"udpout:127.0.0.1:{port}", key=key)
    try:
        right.wait_heartbeat(5)
        right.arm()
        assert sim.armed
    finally:
        right.close()
        sim.close()


def test_an_endpoint_that_cannot_open_is_named():
    with pytest.raises(AutopilotError, match="cannot open the autopilot link /dev/ttyNOPE"):
        AutopilotLink("/dev/ttyNOPE")


def test_parameters_are_read_and_set_with_the_autopilots_read_back(pair):
    """A ground station's parameter protocol: Rover's defaults read, a value set and echoed,
    a name the firmware lacks named in the error."""
    sim, link = pair
    assert link.param("FENCE_ENABLE") == 0 and link.param("FS_ACTION") == 2  # Rover's
    assert link.set_param("FENCE_ENABLE", 1) == 1
    assert sim.params["FENCE_ENABLE"] == 1
    with pytest.raises(AutopilotError, match="parameter NO_SUCH_PARAM"):
        link.param("NO_SUCH_PARAM", timeout_s=1.0)
