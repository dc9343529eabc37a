"""The MPC tracker: it converges onto a path from an offset and keeps every limit."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely import LineString, Point

from onboard.control.mpc import MPC, MPCParameters, speed_profile


def _sail(path, pose, steps, params=None, current=(0.0, 0.0), told=False, speed=1.0):
    """A unicycle driven exactly by the commands, as the MPC models it, set by a current
    (the controller told of it or not)."""
    mpc = MPC(params)
    x, y, psi = pose
    log = []
    for _ in range(steps):
        v, w = mpc.command(path, (x, y, psi), speed, current if told else (0.0, 0.0))
        log.append((x, y, psi, v, w))
        x += mpc.p.dt_s * (v * math.cos(psi) + current[0])
        y += mpc.p.dt_s * (v * math.sin(psi) + current[1])
        psi += mpc.p.dt_s * w
    return np.array(log), mpc


def test_told_of_a_cross_current_it_heads_up_into_it_and_keeps_to_the_path():
    """A 0.2 m/s current across the path: not told, the boat sails the path's heading and is
    set off it until the error itself turns it; told, it crabs and stays on the line."""
    path = [(0.0, 0.0), (300.0, 0.0)]
    current = (0.0, 0.2)
    blind, _ = _sail(path, (0.0, 0.0, 0.0), 600, current=current, speed=0.6)
    told, _ = _sail(path, (0.0, 0.0, 0.0), 600, current=current, told=True, speed=0.6)
    settled = slice(200, None)
    assert np.abs(told[settled, 1]).max() < 0.1
    assert np.abs(blind[settled, 1]).max() > 2 * np.abs(told[settled, 1]).max()
    # It heads into the current: its bow points a little to the right of the path.
    assert np.median(told[settled, 2]) < -0.15


def test_it_converges_onto_a_straight_path_from_two_metres_off():
    path = [(0.0, 0.0), (200.0, 0.0)]
    log, _ = _sail(path, (0.0, 2.0, 0.0), 300)
    assert abs(log[-1, 1]) < 0.2  # lateral error after 30 s
    assert log[-1, 0] > 20.0  # and it made headway
    assert np.all(np.abs(log[-100:, 2]) < 0.1)  # heading settled along the path


def test_it_follows_a_bend_and_respects_the_limits():
    params = MPCParameters(v_max_mps=1.2, w_max_rps=0.4, a_max_mps2=0.3)
    arc = [(20 * math.sin(t), 20 * (1 - math.cos(t))) for t in np.linspace(0, math.pi, 60)]
    path = [(-10.0, 0.0), *arc]
    log, _ = _sail(path, (-10.0, -1.0, 0.3), 500, params)
    v, w = log[:, 3], log[:, 4]
    assert np.all(v <= 1.2 + 1e-6) and np.all(v >= -1e-6)
    assert np.all(np.abs(w) <= 0.4 + 1e-6)
    assert np.all(np.abs(np.diff(v)) <= 0.3 * 0.1 + 1e-3)
    # On the arc, it stays within half a metre of the 20 m circle.
    on_arc = log[200:, :2]
    radius = np.hypot(on_arc[:, 0], on_arc[:, 1] - 20.0)
    assert np.max(np.abs(radius - 20.0)) < 0.5


def test_the_reference_slows_into_a_sharp_bend_within_the_limits():
    params = MPCParameters()
    s_nodes = np.array([0.0, 10.0, 20.0])
    headings = np.array([0.0, math.pi / 2])  # 90 degrees left at 10 m
    along, allowed = speed_profile(s_nodes, headings, 1.0, params)
    corner = params.w_max_rps * params.turn_within_m / (math.pi / 2)  # 0.38 m/s
    assert allowed[np.searchsorted(along, 9.5)] <= corner + 1e-9
    assert allowed[np.searchsorted(along, 2.0)] == 1.0  # full speed well before it
    assert allowed[-1] == 1.0  # and after it
    # Slowing into it at no more than the acceleration limit: v^2 falls by <= 2 a ds.
    falls = allowed[:-1] ** 2 - allowed[1:] ** 2
    assert falls.max() <= 2 * params.a_max_mps2 * (along[1] - along[0]) + 1e-9


@pytest.mark.parametrize("length_m", [0.0, 0.3, 0.9])
def test_a_path_shorter_than_a_bend_still_gets_a_speed_profile(length_m):
    """A local path under a metre long (the last bit of a leg, a replan from just beside its
    goal) crashed the controller: the bend look-ahead was longer than the path. Found by
    the closed-loop suites (rock_field, seed 2000-2019)."""
    params = MPCParameters()
    s_nodes = np.array([0.0, length_m / 2, length_m])
    headings = np.array([0.0, 0.4])
    along, allowed = speed_profile(s_nodes, headings, 1.0, params)
    assert len(along) == len(allowed) >= 1
    assert np.all(allowed >= 0) and np.all(allowed <= 1.0)
    command = MPC(params).command([(0.0, 0.0), (length_m + 1e-3, 0.0)], (0.0, 0.0, 0.0), 1.0)
    assert all(math.isfinite(c) for c in command)


def test_a_new_path_doubling_back_is_turned_onto_slowly_not_swung_wide():
    """At full speed east, the local path is replaced by one back west beside the boat (a
    replan that doubles back along a wall). Taken at full speed the turn swung the hull
    2 m on past the turning point, and into the wall (rock_field, seed 5010)."""
    mpc = MPC()
    x, y, psi = 0.0, 0.0, 0.0
    east = [(0.0, 0.0), (100.0, 0.0)]
    for _ in range(100):  # 10 s at full speed
        v, w = mpc.command(east, (x, y, psi), 1.0)
        x, y, psi = x + 0.1 * v * math.cos(psi), y + 0.1 * v * math.sin(psi), psi + 0.1 * w
    assert v > 0.9
    turn_x = x
    back = [(x, y + 1.0), (x - 30.0, y + 1.0)]
    furthest = x
    for _ in range(150):
        v, w = mpc.command(back, (x, y, psi), 1.0)
        x, y, psi = x + 0.1 * v * math.cos(psi), y + 0.1 * v * math.sin(psi), psi + 0.1 * w
        furthest = max(furthest, x)
    assert furthest - turn_x < 1.2  # 2.0 m before
    assert x < turn_x - 3.0  # and it is on its way back


def test_turning_round_it_swings_to_the_clear_side_when_told_of_one():
    """A path back the way the boat came, a little to its right: the short way round is to
    the right, but with a wall on the right it turns left."""
    path = [(0.0, -0.5), (-30.0, -1.0)]
    short = MPC().command(path, (0.0, 0.0, 0.0), 1.0)
    away = MPC().command(path, (0.0, 0.0, 0.0), 1.0, clear_side=1.0)
    assert short[1] < 0 < away[1]


def test_it_slows_into_a_sharp_bend_instead_of_cutting_its_corner():
    # A local path round an obstacle: 90 degrees left at (10, 0). At a steady reference
    # speed the boat took the corner at 0.35 m/s, 0.35 m off the path on its inside.
    path = [(0.0, 0.0), (10.0, 0.0), (10.0, 10.0)]
    log, _ = _sail(path, (0.0, 0.0, 0.0), 250)
    at_corner = log[np.hypot(log[:, 0] - 10.0, log[:, 1]) < 1.5]
    assert at_corner[:, 3].min() < 0.2  # it slowed for the bend ...
    line = LineString(path)
    assert max(line.distance(Point(p)) for p in log[:, :2]) < 0.3  # ... and kept to the path
    assert log[:100, 3].max() > 0.9  # at full speed on the straight before it
    assert log[-1, 1] > 5.0  # and went on up the second leg


def test_no_path_or_no_speed_means_stop():
    mpc = MPC()
    assert mpc.command([(0.0, 0.0)], (0.0, 0.0, 0.0), 1.0) == (0.0, 0.0)
    assert mpc.command([(0.0, 0.0), (10.0, 0.0)], (0.0, 0.0, 0.0), 0.0) == (0.0, 0.0)


@pytest.mark.parametrize("heading", [math.pi - 0.1, -math.pi + 0.1])
def test_headings_near_the_wrap_do_not_spin_the_boat(heading):
    path = [(0.0, 0.0), (-100.0, 0.0)]  # westward: heading +-pi
    log, _ = _sail(path, (0.0, 0.5, heading), 100)
    turned = np.sum(np.abs(np.diff(log[:, 2])))
    assert turned < 1.0  # a small correction, never a turn the long way round
    assert log[-1, 0] < -5.0 and abs(log[-1, 1]) < 0.3
