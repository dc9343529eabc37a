"""The Jetson's stamps on the Atom's clock, and the pose at a stamp."""

from __future__ import annotations

import math

import pytest

from onboard.local.clock import ClockOffset, PoseHistory


def test_the_offset_is_the_least_delay_so_a_stamp_maps_to_when_it_was_taken():
    clock = ClockOffset(window=50)
    assert clock.to_local(5.0, default_s=42.0) == 42.0  # nothing seen yet: "now"
    # The Jetson's clock runs 1000 s behind; messages fly 2-40 ms.
    for i, flight in enumerate([0.02, 0.002, 0.04, 0.01, 0.03]):
        clock.observe(stamp_s=float(i), arrived_s=1000.0 + i + flight)
    assert clock.offset_s == pytest.approx(1000.002)
    assert clock.to_local(10.0, default_s=0.0) == pytest.approx(1010.002)


def test_the_window_forgets_old_delays():
    clock = ClockOffset(window=3)
    clock.observe(0.0, 0.5)  # a clock that has since been stepped
    for i in range(3):
        clock.observe(float(i), i + 1.0)
    assert clock.offset_s == pytest.approx(1.0)


def test_the_pose_at_a_time_is_interpolated_and_turns_the_short_way():
    poses = PoseHistory(seconds=5.0)
    assert poses.at(1.0) is None
    poses.add(0.0, 0.0, 0.0, math.pi - 0.1)
    poses.add(1.0, 1.0, 2.0, -math.pi + 0.1)  # across the ±pi seam
    x, y, heading = poses.at(0.5)  # type: ignore[misc]
    assert (x, y) == pytest.approx((0.5, 1.0))
    assert math.remainder(heading - math.pi, math.tau) == pytest.approx(0.0, abs=1e-9)
    assert poses.at(-3.0) == (0.0, 0.0, math.pi - 0.1)  # older than kept: the oldest
    assert poses.at(9.0) == (1.0, 2.0, -math.pi + 0.1)  # newer: the newest
    for t in range(2, 12):
        poses.add(float(t), float(t), 0.0, 0.0)
    assert poses.at(0.5) == (6.0, 0.0, 0.0), "only the last 5 s are kept"
