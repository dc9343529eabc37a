"""Device adapters against devices that speak the real protocols: a simulated Ping360 and
Ping1D over UDP on loopback (the Ping protocol, through bluerobotics-ping), NMEA sentences."""

from __future__ import annotations

import math

import pynmea2
import pytest

from onboard.hardware.nmea import NmeaGps
from onboard.hardware.ping import DeviceError, EchoSounder, Ping360Scanner, gradians
from onboard.perception.sonar import SonarTracker
from onboard.sim.ping_device import FakePingDevice
from onboard.sim.world import Obstacle
from shared.geo import LocalFrame
from shared.net import free_port
from tests.fixtures import FIXTURES


def test_gradians_run_clockwise_from_the_bow():
    assert gradians(0.0) == 0
    assert gradians(-math.pi / 2) == 100  # starboard
    assert gradians(math.pi / 2) == 300  # port


def test_a_ping360_sweep_over_udp_finds_the_rock_where_it_is():
    rock = Obstacle(12.0, 3.0, 1.5)  # ahead and to port of a boat heading east
    with FakePingDevice("ping360", lambda: (0.0, 0.0, 0.0), [rock], seed=1) as device:
        scanner = Ping360Scanner(device.address)
        tracker = SonarTracker()
        confirmed = []
        for step in range(-30, 31):
            beam = scanner.scan(math.radians(step * 0.9))
            assert beam.profile.shape == (400,)
            assert beam.max_range_m == pytest.approx(20.0, rel=1e-3)
            found = tracker.update(beam.profile, beam.max_range_m, beam.angle_rad)
            if found is not None:
                confirmed.append(found)
        assert device.requests >= 61
    assert confirmed
    for found in confirmed:
        x, y = found.xy()
        assert math.dist((x, y), (rock.x, rock.y)) < rock.radius_m + 0.6


def test_a_ping1d_reports_the_depth_under_the_boat():
    with FakePingDevice("ping1d", lambda: (4.0, 0.0, 0.0), depth=lambda x, y: 1.0 + x) as dev:
        assert EchoSounder(dev.address).depth() == pytest.approx(5.0)


def test_a_sonar_that_does_not_answer_is_named():
    with pytest.raises(DeviceError, match="no Ping device answered"):
        Ping360Scanner(f"udp:127.0.0.1:{free_port()}")
    with pytest.raises(DeviceError, match="udp:HOST:PORT"):
        EchoSounder("udp:nowhere")


def test_nmea_fixes_land_in_the_mission_frame_with_quality_and_motion():
    frame = LocalFrame(lon0=-4.0, lat0=52.0)
    gps = NmeaGps(frame)
    rmc = pynmea2.RMC(
        "GP",
        "RMC",
        ("120000", "A", "5200.000", "N", "00400.000", "W", "2.0", "90.0", "140626", "", ""),
    )
    assert gps.feed(str(rmc)) is None
    gga = pynmea2.GGA(
        "GP",
        "GGA",
        (
            "120000",
            "5200.0540",
            "N",
            "00359.9120",
            "W",
            "4",
            "12",
            "0.8",
            "10.0",
            "M",
            "0",
            "M",
            "",
            "",
        ),
    )
    fix = gps.feed(str(gga))
    assert fix is not None and fix.quality == 4 and fix.hdop == pytest.approx(0.8)
    assert fix.y == pytest.approx(0.054 / 60 * math.pi / 180 * 6_371_000, rel=1e-3)
    assert fix.x > 0  # east of the origin
    assert fix.speed_mps == pytest.approx(2.0 * 1852 / 3600)
    assert fix.heading_rad == pytest.approx(0.0, abs=1e-9)  # course 090: due east
    no_fix = pynmea2.GGA(
        "GP", "GGA", ("120001", "", "", "", "", "0", "00", "", "", "M", "", "M", "", "")
    )
    lost = gps.feed(str(no_fix))
    assert lost is not None and lost.quality == 0
    broken = str(gga)[:-2] + "00"  # a corrupted checksum
    assert gps.feed(broken) is None and gps.bad == 1
    assert len(list(gps.fixes([str(rmc), str(gga), "garbage"]))) == 1


def test_a_camera_image_sequence_with_depth_frames(tmp_path):
    import cv2
    import numpy as np

    from onboard.hardware.camera import CameraSource

    sequence = FIXTURES / "maritime" / "sequence"
    for k in range(3):
        depth = np.full((384, 512), 4000, np.uint16)
        depth[:10] = 0  # no depth in the sky
        cv2.imwrite(str(tmp_path / f"{k:05d}.png"), depth)
    camera = CameraSource(str(sequence / "%05d.jpg"), depth=str(tmp_path / "%05d.png"))
    frames = [camera.read() for _ in range(3)]
    camera.close()
    assert [f.index for f in frames if f is not None] == [0, 1, 2]
    first = frames[0]
    assert first is not None and first.rgb.shape == (384, 512, 3)
    assert first.depth_m is not None and first.depth_m[100, 100] == pytest.approx(4.0)
    assert np.isnan(first.depth_m[0, 0])
    with pytest.raises(OSError, match="OpenCV cannot open it"):
        CameraSource(str(tmp_path / "missing.mp4"))


def test_simulated_nmea_epochs_read_back_as_the_fix_with_the_compass_heading():
    import datetime as dt
    import socket

    from onboard.executor.arrival import Fix
    from onboard.hardware.gps import GpsPort
    from onboard.sim.hardware import nmea_epoch

    frame = LocalFrame(lon0=7.0, lat0=46.0)
    when = dt.datetime(2026, 6, 1, 9, 30, 15, 250_000, tzinfo=dt.UTC)
    # Backing up (negative speed) and pointing north-west: the bow's heading, not the course.
    sent = Fix(123.4, -56.7, 1, 1.3, math.radians(135.0), -0.4)
    port = free_udp_port()
    gps_port = GpsPort(f"udp:127.0.0.1:{port}")
    out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        epoch = "\r\n".join(nmea_epoch(sent, frame, when)) + "\r\n"
        out.sendto(epoch.encode(), ("127.0.0.1", port))
        lines = _lines_within(gps_port, 2.0)
    finally:
        out.close()
        gps_port.close()
    assert [line[3:6] for line in lines] == ["GGA", "RMC", "HDT"]
    gga, rmc, hdt = lines
    gps = NmeaGps(frame)
    assert gps.feed(rmc) is None and gps.feed(hdt) is None  # the motion, then the position
    fix = gps.feed(gga)
    assert gps.bad == 0 and gps.compass and fix is not None
    assert fix.x == pytest.approx(sent.x, abs=0.2) and fix.y == pytest.approx(sent.y, abs=0.2)
    assert fix.quality == 1 and fix.hdop == pytest.approx(1.3)
    assert fix.heading_rad == pytest.approx(math.radians(135.0), abs=1e-3)
    assert fix.speed_mps == pytest.approx(0.4, abs=0.01)  # speed over ground has no sign
    lost = nmea_epoch(Fix(math.nan, math.nan, 0, 99.0, 0.0, 0.0), frame, when)
    no_fix = NmeaGps(frame).feed(lost[0])
    assert no_fix is not None and no_fix.quality == 0 and math.isnan(no_fix.x)


def test_a_gps_address_that_cannot_work_says_how_to_write_one():
    from onboard.hardware.gps import GpsPort

    with pytest.raises(ValueError, match="udp:HOST:PORT"):
        GpsPort("udp:10110")
    with pytest.raises(ValueError, match="cannot open the serial port"):
        GpsPort("/dev/no-such-gps")
    with pytest.raises(ValueError, match="/dev/ttyUSB0"):
        GpsPort("/dev/ttyUSB0:fast")


def free_udp_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _lines_within(port, timeout_s: float) -> list[str]:
    import time

    deadline = time.monotonic() + timeout_s
    lines: list[str] = []
    while time.monotonic() < deadline and len(lines) < 3:
        lines += port.lines()
        time.sleep(0.01)
    return lines
