"""Sonar detection on simulated Ping360 scans: rocks with shadows, weeds without, persistence."""

from __future__ import annotations

import statistics

import numpy as np
import pytest

from onboard.perception.sonar import SonarParameters, SonarTracker, detect
from onboard.sim.sonar import ping360_scan
from onboard.sim.world import Obstacle


@pytest.fixture
def rng():
    """Each test its own seeded noise: a single scan's range is off by up to 0.6 m for about
    one draw in seven, so a shared generator made each test's result hang on which tests ran
    before it (and on which worker)."""
    return np.random.default_rng(1)


def test_a_rock_is_found_at_its_range_and_nothing_in_open_water(rng):
    rock = Obstacle(8.0, 0.0, 0.5)
    found, _ = detect(ping360_scan(0, 0, 0.0, [rock], rng), 20.0)
    assert found is not None and found.range_m == pytest.approx(7.5, abs=0.2)
    assert found.xy() == pytest.approx((found.range_m, 0.0))
    for _ in range(50):
        nothing, _ = detect(ping360_scan(0, 0, 0.0, [], rng), 20.0)
        assert nothing is None  # the ring-down inside 2.5 m and speckle are not obstacles


def test_weeds_echo_without_a_shadow_and_are_not_obstacles(rng):
    weeds = Obstacle(8.0, 0.0, 2.0, kind="weeds")
    for _ in range(20):
        found, _ = detect(ping360_scan(0, 0, 0.0, [weeds], rng), 20.0)
        assert found is None
    # A rock behind them is found in every scan, at its range: within 0.2 m in the median
    # of 15 scans, each within 0.7 m (the speckle moves a single scan's peak by a bin or two).
    rock_behind_weeds = [weeds, Obstacle(13.0, 0.0, 0.5)]
    scans = [detect(ping360_scan(0, 0, 0.0, rock_behind_weeds, rng), 20.0)[0] for _ in range(15)]
    assert all(found is not None for found in scans)
    ranges = [found.range_m for found in scans if found is not None]
    assert statistics.median(ranges) == pytest.approx(12.5, abs=0.2)
    assert all(abs(r - 12.5) < 0.7 for r in ranges), ranges


def test_a_rock_inside_the_minimum_range_is_dropped(rng):
    close = Obstacle(2.0, 0.0, 0.3)
    found, _ = detect(ping360_scan(0, 0, 0.0, [close], rng), 20.0)
    assert found is None


def test_only_persistent_alike_nearby_detections_are_confirmed(rng):
    rock = Obstacle(10.0, 0.0, 0.5)
    tracker = SonarTracker(SonarParameters(persistence=2))
    assert tracker.update(ping360_scan(0, 0, 0.0, [rock], rng), 20.0) is None  # once: not yet
    confirmed = tracker.update(ping360_scan(0, 0, 0.02, [rock], rng), 20.0, 0.02)
    assert confirmed is not None and confirmed.range_m == pytest.approx(9.5, abs=0.2)
    # A flicker: a hit in one scan, then one far away, is never confirmed.
    flicker = SonarTracker()
    assert flicker.update(ping360_scan(0, 0, 0.0, [Obstacle(5.0, 0.0, 0.5)], rng), 20.0) is None
    assert flicker.update(ping360_scan(0, 0, 0.0, [Obstacle(15.0, 0.0, 0.5)], rng), 20.0) is None


def test_a_scan_that_is_not_a_vector_is_named():
    with pytest.raises(ValueError, match="1-D intensity vector"):
        detect(np.zeros((3, 3)), 20.0)
