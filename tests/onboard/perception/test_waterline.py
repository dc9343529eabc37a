"""The waterline tracker: per-column scan, RANSAC spatial filter, gated Kalman, projection."""

from __future__ import annotations

import math

import numpy as np
import pytest

from onboard.perception.segmentation.autolabel import auto_label
from onboard.perception.segmentation.train import read_rgb
from onboard.perception.waterline import (
    CameraIntrinsics,
    WaterlineTracker,
    project_on_water,
    project_with_depth,
    ransac_filter,
    waterline_rows,
)
from tests.fixtures import FIXTURES

SEQUENCE = FIXTURES / "maritime" / "sequence"


def _mask(h=100, w=40, line=60):
    water = np.zeros((h, w), dtype=bool)
    water[line:] = True
    return water


def test_the_scan_stops_at_the_first_run_of_five_dry_pixels():
    water = _mask()
    water[70:73, :10] = False  # a 3-pixel glint: shorter than s, skipped
    water[40:60, 20:25] = True  # water going further up in some columns
    water[:, 30] = True  # open water to the top
    water[95:, 35:] = False  # the bow in view: no water at the bottom
    rows = waterline_rows(water, s=5)
    assert (rows[:10] == 60).all()
    assert (rows[20:25] == 40).all()
    assert rows[30] == 0
    assert (rows[35:] == 100).all()


def test_ransac_replaces_a_lone_spike_but_follows_a_step():
    rows = np.full(128, 80.0)
    rows[64:] = 40.0  # the waterline steps up along a moored boat
    rows[20] = 10.0  # one column of glare
    filtered, inliers = ransac_filter(rows)
    assert not inliers[20] and filtered[20] == 80.0
    assert (filtered[70:] == 40.0).all() and (filtered[:15] == 80.0).all()


def test_the_gate_drops_a_one_frame_jump_and_adopts_a_lasting_one():
    tracker = WaterlineTracker(reset_after=3)
    for _ in range(5):
        tracker.update(_mask(line=60))
    jumped = tracker.update(_mask(line=20))  # one frame of nonsense
    assert np.allclose(jumped, 60.0, atol=1.0)
    assert tracker.rejected == 40
    for _ in range(3):
        rows = tracker.update(_mask(line=20))  # an obstacle that stays
    assert np.allclose(rows, 20.0, atol=1.0)


def test_projection_on_the_water_plane_and_the_horizon():
    k = CameraIntrinsics.from_fov(640, 480, math.radians(90))
    # Camera 1 m up, level: the row 20 px below the centre meets the water 16 m ahead.
    rows = np.full(640, k.cy + 20.0)
    rows[:10] = k.cy - 5  # above the horizon: open water
    points, obstacle = project_on_water(rows, k, height_m=1.0, max_range_m=40)
    assert points[320, 0] == pytest.approx(k.fy / 20.0)
    assert abs(points[320, 1]) < 0.1
    assert not obstacle[:10].any() and obstacle[10:].all()
    assert points[600, 1] < 0 < points[40, 1]  # right of the image is right of the boat


def test_projection_with_a_depth_image():
    k = CameraIntrinsics(100.0, 100.0, 50.0, 40.0)
    depth = np.full((80, 100), 30.0)
    depth[50:, :] = 8.0
    pts, obstacle = project_with_depth(np.full(100, 55.0), depth, k, max_range_m=20)
    assert np.allclose(pts[:, 2], 8.0) and obstacle.all()
    assert pts[50, 0] == pytest.approx(0.0)
    _, far = project_with_depth(np.full(100, 10.0), depth, k, max_range_m=20)
    assert not far.any()


def test_on_the_real_sequence_tracking_steadies_the_waterline():
    frames = sorted(SEQUENCE.glob("*.jpg"))[10:22]
    tracker = WaterlineTracker()
    raw, tracked = [], []
    for path in frames:
        image = read_rgb(path)
        water = auto_label(image)
        raw.append(waterline_rows(water))
        tracked.append(tracker.update(water))
    jitter_raw = np.abs(np.diff(np.asarray(raw, float), axis=0)).mean()
    jitter_tracked = np.abs(np.diff(np.asarray(tracked), axis=0)).mean()
    assert jitter_tracked < 0.5 * jitter_raw
    # And it stays on the waterline: the median column is within 10 px of the raw one.
    assert np.median(np.abs(np.asarray(tracked) - np.asarray(raw))) < 10
