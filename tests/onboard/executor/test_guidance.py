"""The waterway the executor hands the local stack: the rest of the leg from where the boat is."""

from __future__ import annotations

import math

import pytest

from onboard.executor.core import _from_nearest


def test_midway_along_a_long_segment_the_corner_ahead_is_kept():
    """A long first segment bends at a corner, and the vertex after the corner lies nearer the
    boat than the corner does: the rest of the leg still goes round the corner (it once began
    at that later vertex, and the boat cut the corner, 135 m over the demo lake's shore)."""
    leg = [(0.0, 0.0), (-300.0, 1000.0), (0.0, 1050.0)]
    here = (-60.0, 700.0)
    assert math.dist(here, leg[2]) < math.dist(here, leg[1])  # the trap
    rest = _from_nearest(leg, here)
    assert rest[1:] == leg[1:]
    # It starts at the boat's foot on the first segment: straight across to it, no shortcut.
    (ax, ay), (bx, by) = leg[0], leg[1]
    cross = abs((bx - ax) * (ay - rest[0][1]) - (ax - rest[0][0]) * (by - ay))
    assert cross == pytest.approx(0.0, abs=1e-6)


def test_at_the_end_of_a_leg_only_its_end_is_left():
    leg = [(0.0, 0.0), (10.0, 0.0)]
    assert _from_nearest(leg, (10.0, 3.0)) == [(10.0, 0.0)]
