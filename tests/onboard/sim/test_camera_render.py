"""The rendered camera: its mask and depth are exact, so perception can be checked against it."""

from __future__ import annotations

import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from onboard.perception.segmentation.train import load_examples
from onboard.perception.waterline import project_with_depth, waterline_rows
from onboard.sim.camera import Frame, Look, RenderedCamera
from onboard.sim.world import Obstacle

CAMERA = RenderedCamera(width=320, height=240)


def _render(obstacles: list[Obstacle], look: Look | None = None, seed: int = 0) -> Frame:
    return CAMERA.render((0.0, 0.0, 0.0), obstacles, look or Look(), np.random.default_rng(seed))


def test_a_rock_ahead_comes_back_where_it_is_through_waterline_and_depth() -> None:
    rock = Obstacle(15.0, 2.0, 1.0, "rock")
    frame = _render([rock])
    rows = waterline_rows(frame.water)
    pts, obstacle = project_with_depth(rows, frame.depth_m, CAMERA.intrinsics)
    assert obstacle.sum() >= 5, "the rock's columns see an obstacle within range"
    # Camera frame (x right, z ahead) -> world (x ahead, y left).
    world = np.column_stack([pts[obstacle, 2], -pts[obstacle, 0]])
    gaps = np.hypot(*(world - [rock.x, rock.y]).T) - rock.radius_m
    # The waterline pixel is the last water row, in front of the rock by under one row's
    # footprint on the water (z^2 / (f h) along the axis).
    k, z = CAMERA.intrinsics, pts[obstacle, 2]
    footprint = z**2 / (k.fy * CAMERA.height_m) * np.hypot(1.0, pts[obstacle, 0] / z)
    assert (gaps >= -0.02).all(), "no waterline point lies inside the rock"
    assert (gaps <= footprint + 0.02).all(), "every waterline point is at the rock's edge"
    # The rock spans its angular width, 2 asin(r / d), but for its low grazing edges (fewer
    # than the tracker's s = 5 dry pixels tall).
    width_rad = 2 * math.asin(rock.radius_m / math.hypot(rock.x, rock.y))
    expected = width_rad / CAMERA.hfov_rad * CAMERA.width
    assert 0.8 * expected <= obstacle.sum() <= expected + 2


def test_open_water_depth_follows_the_water_plane_and_the_sky_has_none() -> None:
    frame = _render([])
    k = CAMERA.intrinsics
    v = np.arange(CAMERA.height)
    column = frame.depth_m[:, CAMERA.width // 2]
    water = frame.water[:, CAMERA.width // 2]
    plane = CAMERA.height_m * k.fy / np.maximum(v - frame.horizon_row, 1e-9)
    near = water & (plane < CAMERA.max_depth_m)
    assert near.sum() > 50
    np.testing.assert_allclose(column[near], plane[near], rtol=1e-5)
    assert not frame.water[: int(frame.horizon_row)].any(), "no water above the horizon"
    assert (frame.depth_m[: int(frame.horizon_row) - 20] == 0).all(), "the sky has no depth"
    assert frame.water[-1].all(), "the bottom row is water on an open lake"


def test_looks_change_the_pixels_not_the_labels() -> None:
    log = [Obstacle(12.0, x, 0.4, "log") for x in np.linspace(-2.0, 2.0, 7)]
    rng = np.random.default_rng(4)
    looks = [Look.random(rng) for _ in range(4)]
    same_shore = {"pitch_rad": 0.0, "far_shore_m": 150.0, "far_height_m": 12.0, "hills": 0.0}
    looks = [Look(**{**vars(look), **same_shore}) for look in looks]
    frames = [_render(log, look, seed=i) for i, look in enumerate(looks)]
    for f in frames[1:]:
        assert (f.water == frames[0].water).all()
    means = [float(f.rgb.mean()) for f in frames]
    assert max(means) - min(means) > 10, "exposure, sky and water colours vary"
    again = _render(log, looks[0], seed=0)
    assert (again.rgb == frames[0].rgb).all(), "a seed renders the same frame"


def test_clouds_change_the_sky_and_its_reflection_not_the_labels() -> None:
    clear, cloudy = _render([]), _render([], Look(clouds=0.6))
    assert (clear.water == cloudy.water).all()
    grey = [cv2.cvtColor(f.rgb, cv2.COLOR_RGB2GRAY).astype(float) for f in (clear, cloudy)]
    change = np.abs(grey[1] - grey[0])
    horizon = int(clear.horizon_row)
    assert change[: horizon - 5].mean() > 10, "clouds over the sky"
    # The calm water mirrors them: the near-horizon water changes more than the foreground.
    assert change[horizon + 5 : horizon + 30].mean() > change[-30:].mean()


def test_a_distant_coast_is_a_thin_hazy_band_of_hills_labelled_not_water() -> None:
    coast = Look(far_shore_m=2500.0, far_height_m=45.0, hills=0.5, haze=0.4, haze_tone=0.8)
    frame = _render([], coast)
    horizon = int(frame.horizon_row)
    assert not frame.water[:horizon].any(), "the coast and the sky are not water"
    grey = cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2GRAY).astype(float)
    columns = range(0, CAMERA.width, 8)
    sky = np.array([grey[horizon - 25 : horizon - 15, c].mean() for c in columns])
    heights = []
    for sky_grey, c in zip(sky, columns, strict=True):
        row = int(np.argmax(frame.water[:, c])) - 1  # up from the waterline
        while row > 0 and grey[row, c] < sky_grey - 10:  # the hills are darker than the sky
            row -= 1
        heights.append(int(np.argmax(frame.water[:, c])) - 1 - row)
    assert 1 <= min(heights) < max(heights) <= 12, "a low band whose height rises and falls"


def test_an_open_horizon_has_water_right_up_to_it_where_the_far_shore_is_missing() -> None:
    # A near shore, whose waterline is rows below the horizon.
    shore, part, open_sea = (
        _render([], Look(open_sky=s, far_shore_m=40.0)) for s in (0.0, 0.5, 1.0)
    )
    first = [np.argmax(f.water, axis=0) for f in (shore, part, open_sea)]
    edge = math.floor(open_sea.horizon_row) + 1  # the first row below the horizon
    assert (first[2] == edge).all(), "open sea: water from the horizon row down, every column"
    assert (first[0] > edge).all(), "a far shore everywhere stands between water and sky"
    open_cols = first[1] == edge
    assert 0.35 <= open_cols.mean() <= 0.65, "half the horizon open"
    runs = np.count_nonzero(np.diff(open_cols.astype(int)))
    assert 1 <= runs <= 8, "in a few stretches, not column by column"


def test_calm_water_mirrors_the_sky_at_the_horizon_and_not_at_the_bow() -> None:
    plain = _render([], Look(open_sky=1.0))
    mirror = _render([], Look(open_sky=1.0, mirror=1.0))
    assert (plain.water == mirror.water).all(), "a mirror changes no label"
    grey = [cv2.cvtColor(f.rgb, cv2.COLOR_RGB2GRAY).astype(float) for f in (plain, mirror)]
    horizon = math.floor(plain.horizon_row) + 1
    sky = grey[0][horizon - 4 : horizon - 1].mean()
    near_horizon = [g[horizon : horizon + 3].mean() for g in grey]
    assert abs(near_horizon[1] - sky) < 0.3 * abs(near_horizon[0] - sky), (
        "at grazing angles the water takes the sky's colour"
    )
    at_bow = abs(grey[1][-20:].mean() - grey[0][-20:].mean())
    assert at_bow < 0.1 * abs(near_horizon[1] - near_horizon[0]), "looking down, little mirror"


def test_varied_looks_add_clouds_and_coasts_and_leave_the_default_looks_alone() -> None:
    plain = [Look.random(np.random.default_rng(k)) for k in range(40)]
    varied = [Look.random(np.random.default_rng(k), varied=True) for k in range(40)]
    assert all(p.clouds == 0 and p.hills == 0 for p in plain)
    assert 10 <= sum(v.clouds > 0 for v in varied) <= 35
    coasts = [v for v in varied if v.far_shore_m > 500]
    assert 5 <= len(coasts) <= 30 and all(v.hills > 0 and v.haze_max < 1 for v in coasts)
    assert all(v.open_sky == 0 and v.mirror == 0 for v in plain + varied)
    for p, v in zip(plain, varied, strict=True):  # the same day, with the extras on top
        assert (p.sky_top, p.water, p.exposure) == (v.sky_top, v.water, v.exposure)


def test_open_horizons_come_on_top_of_the_other_looks() -> None:
    for varied in (False, True):
        before = [Look.random(np.random.default_rng(k), varied) for k in range(40)]
        after = [Look.random(np.random.default_rng(k), varied, True) for k in range(40)]
        assert 4 <= sum(v.open_sky > 0 for v in after) <= 25
        assert 8 <= sum(v.mirror > 0 for v in after) <= 32
        for b, a in zip(before, after, strict=True):
            assert replace(a, open_sky=0.0, mirror=0.0) == b, "the same day, with open water"


def test_colour_casts_tint_most_days_and_come_on_top_of_the_other_looks() -> None:
    before = [Look.random(np.random.default_rng(k), True, True) for k in range(40)]
    after = [Look.random(np.random.default_rng(k), True, True, True) for k in range(40)]
    tinted = [a.cast for a in after if a.cast != (1.0, 1.0, 1.0)]
    assert 16 <= len(tinted) <= 34, "most days, not all"
    assert all(0.75 <= g <= 1.25 for cast in tinted for g in cast)
    for b, a in zip(before, after, strict=True):
        assert replace(a, cast=(1.0, 1.0, 1.0)) == b, "the same day, with a tint"


def test_rough_water_comes_on_top_of_the_other_looks_half_the_days() -> None:
    before = [Look.random(np.random.default_rng(k), True, True, True) for k in range(40)]
    after = [Look.random(np.random.default_rng(k), True, True, True, True) for k in range(40)]
    rough = [a.rough for a in after if a.rough > 0]
    assert 10 <= len(rough) <= 30 and all(0.6 <= r <= 1.0 for r in rough)
    for b, a in zip(before, after, strict=True):
        assert replace(a, rough=0.0) == b, "the same day, with a breeze"


def test_rough_water_shows_no_dark_reflection_under_the_shore() -> None:
    look = Look(noise=0.0, glare=0.0, reflection=0.8, far_shore_m=80.0)
    calm, rough = _render([], look), _render([], replace(look, rough=1.0))
    assert (calm.water == rough.water).all(), "a breeze changes no label"
    grey = [cv2.cvtColor(f.rgb, cv2.COLOR_RGB2GRAY).astype(float) for f in (calm, rough)]
    first = np.argmax(calm.water, axis=0)  # each column's waterline
    cols = np.arange(CAMERA.width)
    shore = np.mean([grey[0][first - 1 - k, cols].mean() for k in range(3)])
    under = [np.mean([g[first + k, cols].mean() for k in range(3)]) for g in grey]
    assert abs(under[0] - shore) < 40, "calm water mirrors the dark shore right under it"
    assert under[1] > shore + 40, "rough water under the shore is bright with the sky's glow"


def test_a_colour_cast_scales_each_channel_and_changes_no_label() -> None:
    rock = [Obstacle(15.0, 2.0, 1.0, "rock")]
    look = Look(noise=0.0, exposure=0.8)
    plain, green = _render(rock, look), _render(rock, replace(look, cast=(0.8, 1.2, 1.0)))
    assert (plain.water == green.water).all()
    unclipped = (plain.rgb > 5).all(axis=2) & (green.rgb < 250).all(axis=2)
    ratio = green.rgb[unclipped].astype(float).mean(axis=0) / plain.rgb[unclipped].mean(axis=0)
    assert ratio == pytest.approx([0.8, 1.2, 1.0], abs=0.02)


def test_bow_down_pitch_raises_the_horizon() -> None:
    level, bow_down = _render([]), _render([], Look(pitch_rad=0.05))
    assert bow_down.horizon_row < level.horizon_row - 5
    assert bow_down.water.sum() > level.water.sum()


def test_render_command_writes_frames_the_trainer_reads(tmp_path: Path) -> None:
    out = tmp_path / "renders"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "voyageur",
            "sim",
            "render",
            "--frames",
            "3",
            "--size",
            "160x120",
            "--out-dir",
            str(out),
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    assert '"frames": 3' in done.stdout
    depth = cv2.imread(str(out / "depth_1.png"), cv2.IMREAD_UNCHANGED)
    assert depth is not None
    assert depth.dtype == np.uint16 and depth.shape == (120, 160)
    examples = load_examples([out], size=(160, 120))
    assert [e.source for e in examples] == ["render"] * 3
    for e in examples:
        assert 0.2 < e.water.mean() < 0.9
        assert e.water[-1].mean() > 0.5, "the boat floats: the bottom of a frame is mostly water"


def test_render_command_names_a_bad_size() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "voyageur", "sim", "render", "--size", "wide"],
        capture_output=True,
        text=True,
    )
    assert done.returncode != 0
    assert "WIDTHxHEIGHT" in done.stderr


@pytest.mark.parametrize("kind", ["rock", "log", "weeds"])
def test_every_visible_kind_cuts_the_water(kind: str) -> None:
    frame = _render([Obstacle(10.0, 0.0, 1.0, kind)])
    centre = frame.water[:, CAMERA.width // 2]
    rows = np.flatnonzero(~centre[int(frame.horizon_row) + 1 :])
    assert len(rows) > 0, f"a {kind} 10 m ahead shows above the water"
