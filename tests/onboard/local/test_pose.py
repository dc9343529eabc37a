"""The pose the local stack steers on: GPS with a metre of noise and a compass through the
Atom's filter, on a hull set sideways by a current."""

from __future__ import annotations

import math

import numpy as np
import pytest

from onboard.executor.arrival import Fix
from onboard.local.pose import PoseFilter, SimulatedNavigation


def _errors(navigation: SimulatedNavigation, drift=(0.0, 0.15), seconds=120.0):
    """The estimate's error (metres) every step after the first 30 s, for a hull going east
    at 1 m/s through water that sets it north."""
    rng = np.random.default_rng(3)
    x = y = 0.0
    out = []
    for step in range(round(seconds / 0.1)):
        t = step * 0.1
        ex, ey, _ = navigation.step((x, y, 0.0, 1.0), t, 0.1, rng)
        if t > 30.0:
            out.append((ex - x, ey - y))
        x += (1.0 + drift[0]) * 0.1
        y += drift[1] * 0.1
    return np.array(out)


def test_the_estimate_follows_a_hull_the_current_sets_sideways():
    errors = _errors(SimulatedNavigation())
    bias = np.abs(errors.mean(axis=0))
    rms = math.sqrt(float((errors**2).sum(axis=1).mean()))
    # Dead reckoning along the course over ground carries the current: no lag across it.
    assert bias.max() < 0.15, bias
    # A tenth of the way to each fix: a metre of GPS noise becomes about a quarter of one.
    assert rms < 0.4, rms


def test_the_filter_says_how_far_fixes_pulled_it_for_the_grid_to_follow():
    pose = PoseFilter()
    pose.correct(Fix(0.0, 0.0, 1, 1.0, 0.0, 0.0), True)  # the first fix sets, pulls nothing
    assert pose.take_pull() == (0.0, 0.0)
    pose.correct(Fix(10.0, 0.0, 1, 1.0, 0.0, 0.0), True)
    pose.correct(Fix(10.0, 5.0, 1, 1.0, 0.0, 0.0), True)
    pose.correct(Fix(50.0, 50.0, 1, 1.0, 0.0, 0.0), False)  # a poor fix pulls nothing
    dx, dy = pose.take_pull()
    assert (dx, dy) == (pose.x, pose.y)  # every metre the estimate moved towards fixes
    assert (dx, dy) == pytest.approx((1.0 + 0.9, 0.5))
    assert pose.take_pull() == (0.0, 0.0)
