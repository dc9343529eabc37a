"""A rendered camera for the simulated lake: RGB frames with their exact water mask and depth.

The boat's camera looks out over flat water from `height_m` above it. Each image column is a
ray in the water plane; it meets the nearest visible obstacle (rocks, a log, weeds, the shore)
and, behind everything, the far shore. A thing at range z along the optical axis
and `h` metres tall stands between rows `horizon + f (H_cam - h) / z` and
`horizon + f H_cam / z`, its waterline; rows below a column's nearest waterline are water,
at depth `f H_cam / (v - horizon)`. So the mask and the depth image are exact, and the
waterline tracker's projection (`onboard.perception.waterline.project_with_depth`) must
give back the obstacle's position.

The looks vary the way the seed paper's field days did: sky and water colours, the sun's
glare on the water, reflections of the shore (mirrored about each column's waterline and
broken up by ripples), haze, the camera's exposure and sensor noise, and the boat's pitch
moving the horizon. With `varied` looks (`voyageur sim render --varied-skies`) there are
clouds too, and some days the far shore is not a tree line a few hundred metres off but a
coast kilometres away: a low band of hills that the haze has turned nearly the colour of the
water below it. With `open_horizons` (`--open-horizons`), some days part of the horizon, or
all of it, is open water meeting the sky, and calm water mirrors what is above it at grazing
angles, as Fresnel's law has it, until water and sky are nearly one colour at the horizon.
With `colour_casts` (`--colour-casts`), most days the whole frame takes a tint, the way a
camera's white balance goes wrong under a hazy or overcast sky (the real camera of
`tests/fixtures/maritime/wasr_examples` turns a blue sky green), so that a colour alone
never says water.
With `rough_water` (`--rough-water`), half the days a breeze roughens the water so that it
no longer mirrors the shore: far off it takes the glow of the sky instead, and a dark shore
meets bright water with no dark reflection beneath it.
The default looks are the ones the shipped segmentation model was trained on, so that its
recipe still reproduces it. Everything is numpy over whole columns and rows, no per-pixel
Python.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from onboard.perception.waterline import CameraIntrinsics
from onboard.sim.sensors import first_circle
from onboard.sim.world import Obstacle

__all__ = ["HEIGHTS_M", "Frame", "Look", "RenderedCamera", "render_dataset"]

Array = npt.NDArray[np.float64]
Land = Callable[[Array, Array], npt.NDArray[np.bool_]]  # (x, y) arrays -> land?

# How far each kind of obstacle stands out of the water; "shallow" rocks stay under it.
HEIGHTS_M = {"rock": 0.8, "log": 0.2, "weeds": 0.35, "shore": 7.0, "blockage": 0.5}
_COLOURS = {
    "rock": (0.42, 0.40, 0.37),
    "log": (0.33, 0.24, 0.16),
    "weeds": (0.20, 0.32, 0.12),
    "shore": (0.16, 0.26, 0.12),
    "blockage": (0.38, 0.36, 0.30),
}
SKY, WATER, LAND, OBSTACLE = 0, 1, 2, 3


@dataclass(frozen=True)
class Frame:
    rgb: npt.NDArray[np.uint8]  # H x W x 3
    water: npt.NDArray[np.bool_]  # H x W, exact
    depth_m: npt.NDArray[np.float32]  # H x W along the optical axis; 0 where unknown (sky, far)
    horizon_row: float


@dataclass(frozen=True)
class Look:
    """One day's light and water."""

    sky_top: tuple[float, float, float] = (0.35, 0.55, 0.85)
    sky_horizon: tuple[float, float, float] = (0.80, 0.86, 0.92)
    water: tuple[float, float, float] = (0.10, 0.20, 0.24)
    trees: tuple[float, float, float] = (0.13, 0.23, 0.10)
    sun_bearing_rad: float = 0.4  # world bearing of the sun (counter-clockwise from x)
    sun_elevation_rad: float = 0.5
    glare: float = 0.5
    reflection: float = 0.55
    ripple_px: float = 2.0
    haze: float = 0.25
    exposure: float = 1.0
    noise: float = 0.015
    pitch_rad: float = 0.0  # bow down moves the horizon up
    far_shore_m: float = 150.0
    far_height_m: float = HEIGHTS_M["shore"] + 5.0  # the trees, or a distant coast's hills
    hills: float = 0.0  # how much the far shore's height rises and falls along the horizon
    haze_tone: float = 1.0  # distant land fades to this share of the horizon sky's colour
    haze_max: float = 1.0  # and at most this far (a coast stays a band, however distant)
    clouds: float = 0.0  # the share of the sky under cloud
    open_sky: float = 0.0  # the share of the horizon with no far shore: water meets the sky
    mirror: float = 0.0  # how much calm water mirrors what stands above it at grazing angles
    cast: tuple[float, float, float] = (1.0, 1.0, 1.0)  # the white balance's gain on R, G, B
    rough: float = 0.0  # how much a breeze breaks the shore's reflection into the sky's glow

    @classmethod
    def random(
        cls,
        rng: np.random.Generator,
        varied: bool = False,
        open_horizons: bool = False,
        colour_casts: bool = False,
        rough_water: bool = False,
    ) -> Look:
        """A day's look; `varied` adds clouds and distant coasts, `open_horizons` stretches
        of open water meeting the sky and a mirror-calm surface, `colour_casts` a tint over
        the whole frame, `rough_water` (half the days) water that reflects the sky's glow
        instead of the shore. Each set is drawn after the ones before it, so that the looks
        of a seed without it stay the same."""

        def jitter(c: tuple[float, float, float], s: float) -> tuple[float, float, float]:
            out = np.clip(np.asarray(c) * rng.uniform(1 - s, 1 + s, 3), 0.0, 1.0)
            return (float(out[0]), float(out[1]), float(out[2]))

        overcast = rng.random() < 0.35
        top = (0.62, 0.64, 0.68) if overcast else (0.30, 0.50, 0.85)
        look = cls(
            sky_top=jitter(top, 0.15),
            sky_horizon=jitter((0.82, 0.84, 0.86) if overcast else (0.78, 0.85, 0.93), 0.08),
            water=jitter((0.09, 0.18, 0.22), 0.35),
            trees=jitter((0.13, 0.22, 0.10), 0.35),
            sun_bearing_rad=float(rng.uniform(-math.pi, math.pi)),
            sun_elevation_rad=float(rng.uniform(0.1, 1.0)),
            glare=0.1 if overcast else float(rng.uniform(0.2, 1.0)),
            reflection=float(rng.uniform(0.3, 0.8)),
            ripple_px=float(rng.uniform(0.5, 4.0)),
            haze=float(rng.uniform(0.05, 0.5)),
            exposure=float(np.exp(rng.normal(0.0, 0.3))),
            noise=float(rng.uniform(0.005, 0.03)),
            pitch_rad=float(rng.normal(0.0, 0.02)),
            far_shore_m=float(rng.uniform(60.0, 400.0)),
        )
        if varied:
            look = cls._varied(look, rng)
        if open_horizons:
            # Calm water seen at a grazing angle is a mirror (Fresnel): towards the horizon
            # it takes the colour of what is above it, until a faint line parts water and sky.
            look = replace(
                look,
                mirror=float(rng.uniform(0.5, 1.0)) if rng.random() < 0.5 else 0.0,
                open_sky=float(rng.uniform(0.3, 1.0)) if rng.random() < 0.3 else 0.0,
            )
        if colour_casts and rng.random() < 0.6:
            gains = rng.uniform(0.75, 1.25, 3)
            look = replace(look, cast=(float(gains[0]), float(gains[1]), float(gains[2])))
        if rough_water and rng.random() < 0.5:
            look = replace(look, rough=float(rng.uniform(0.6, 1.0)))
        return look

    @staticmethod
    def _varied(look: Look, rng: np.random.Generator) -> Look:
        clouds = float(rng.uniform(0.2, 0.9)) if rng.random() < 0.6 else 0.0
        if rng.random() >= 0.4:  # a tree line
            return replace(look, clouds=clouds)
        far_shore_m = float(rng.uniform(600.0, 4000.0))
        return replace(
            look,
            clouds=clouds,
            far_shore_m=far_shore_m,
            far_height_m=far_shore_m * float(rng.uniform(0.006, 0.03)),
            hills=float(rng.uniform(0.2, 0.6)),
            haze_tone=float(rng.uniform(0.65, 0.95)),
            haze_max=0.92,
        )


@dataclass(frozen=True)
class _Scene:
    """A frame's geometry: what each pixel shows (`kind`) and how far it is (`depth`), the
    horizon and waterline rows, and the obstacles the columns see."""

    fy: float
    u: Array  # column indices
    rows: Array  # row indices, as a column vector
    bearings: Array  # of each column
    horizon: float
    kind: npt.NDArray[np.int8]
    depth: npt.NDArray[np.float32]
    waterline: Array  # of each column: where the water meets what stands above it
    closer: npt.NDArray[np.bool_]  # columns where an obstacle stands before the far shore
    index: npt.NDArray[np.intp]  # of each column's obstacle in `visible` (-1: none)
    visible: list[Obstacle]


@dataclass(frozen=True)
class RenderedCamera:
    width: int = 640
    height: int = 480
    hfov_rad: float = math.radians(80.0)
    height_m: float = 0.8  # the lens above the water
    max_depth_m: float = 40.0  # a stereo camera's useful range; farther depth reads 0

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return CameraIntrinsics.from_fov(self.width, self.height, self.hfov_rad)

    def render(
        self,
        pose: tuple[float, float, float],
        obstacles: Sequence[Obstacle],
        look: Look,
        rng: np.random.Generator,
        land: Land | None = None,
    ) -> Frame:
        """The frame the camera sees from the boat's pose (x, y, heading): what each pixel
        shows, then the colours above the water, then the water mirroring them."""
        scene = self._geometry(pose, obstacles, look, rng, land)
        colour, texture = self._above_water(scene, look, rng)
        colour = self._water(scene, look, colour, texture)
        f32 = np.float32
        colour *= (look.exposure * 255.0 * np.asarray(look.cast)).astype(f32)
        colour += rng.standard_normal(colour.shape, dtype=f32) * f32(look.noise * 255.0)
        rgb = np.clip(colour, 0, 255).astype(np.uint8)
        h, w = scene.kind.shape
        water = scene.kind == WATER
        z_water = self.height_m * scene.fy / np.maximum(scene.rows - scene.horizon, 1e-6)
        depth = np.where(water, np.broadcast_to(z_water, (h, w)), scene.depth).astype(np.float32)
        depth[(depth > self.max_depth_m) | (scene.kind == SKY)] = 0.0
        return Frame(rgb, water, depth, float(scene.horizon))

    def _geometry(
        self,
        pose: tuple[float, float, float],
        obstacles: Sequence[Obstacle],
        look: Look,
        rng: np.random.Generator,
        land: Land | None,
    ) -> _Scene:
        """What each pixel shows (sky, water, land, an obstacle) and how far it is."""
        x, y, heading = pose
        k = self.intrinsics
        w, h = self.width, self.height
        u = np.arange(w, dtype=float)
        tan_u = (u - k.cx) / k.fx
        bearings = heading - np.arctan(tan_u)  # image right is clockwise
        secant = np.sqrt(1.0 + tan_u**2)
        horizon = k.cy - k.fy * math.tan(look.pitch_rad)

        # The far shore: from the land map when there is one, else a wavy tree line.
        if land is not None:
            far = self._march(x, y, bearings, land, look.far_shore_m)
        else:
            phase = (x + 3 * y) * 0.01
            far = look.far_shore_m * (1.0 + 0.25 * np.sin(2.0 * bearings + phase))
        far_height = np.full(w, look.far_height_m)
        if look.hills > 0:
            far_height *= 1.0 + look.hills * self._ridge(rng, bearings)
        visible = [o for o in obstacles if o.kind in HEIGHTS_M]
        near, index, central = first_circle(x, y, bearings, visible)

        rows = np.arange(h, dtype=float)[:, None]
        kind = np.broadcast_to(np.where(rows > horizon, WATER, SKY), (h, w)).astype(np.int8)
        depth = np.zeros((h, w), dtype=np.float32)

        def face(z: Array, tall: Array, cols: npt.NDArray[np.bool_], code: int) -> Array:
            top = horizon + k.fy * (self.height_m - tall) / z
            bottom = horizon + k.fy * self.height_m / z
            inside = cols[None, :] & (rows >= np.floor(top)[None, :]) & (rows <= bottom[None, :])
            kind[inside] = code
            depth[inside] = np.broadcast_to(z[None, :], (h, w))[inside]
            return bottom

        z_far = far / secant
        shore = np.ones(w, dtype=bool)
        if look.open_sky >= 1.0:  # open water all along the horizon
            shore[:] = False
        elif look.open_sky > 0:  # open water where a random ridge line is lowest
            gaps = self._ridge(rng, bearings)
            shore = gaps > np.quantile(gaps, look.open_sky)
        waterline = np.where(shore, face(z_far, far_height, shore, LAND), horizon)
        hit = index >= 0
        if hit.any():
            tall = np.array([HEIGHTS_M[o.kind] for o in visible])[np.maximum(index, 0)]
            tall = tall * (0.35 + 0.65 * central)  # domed, not cylinders
            z_near = np.where(hit, near, 1.0) / secant
            closer = hit & (z_near < z_far)
            bottom = face(np.maximum(z_near, 0.05), tall, closer, OBSTACLE)
            waterline = np.where(closer, bottom, waterline)
        else:
            closer = hit
        return _Scene(
            fy=k.fy,
            u=u,
            rows=rows,
            bearings=bearings,
            horizon=horizon,
            kind=kind,
            depth=depth,
            waterline=waterline,
            closer=closer,
            index=index,
            visible=visible,
        )

    def _above_water(
        self, scene: _Scene, look: Look, rng: np.random.Generator
    ) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
        """Colours above the water (sky, the tree line, obstacles; float32 throughout), and
        the texture the water reuses."""
        f32 = np.float32
        h, w = scene.kind.shape
        rows = scene.rows
        sun_off = np.angle(np.exp(1j * (scene.bearings - look.sun_bearing_rad))).astype(f32)
        elevation = np.arctan((scene.horizon - rows) / scene.fy).astype(f32)  # of each row, up
        t = np.clip(elevation / 0.6, 0.0, 1.0)
        sky_h, sky_t = np.asarray(look.sky_horizon, f32), np.asarray(look.sky_top, f32)
        glow = np.exp(-(sun_off[None, :] ** 2 + (elevation - look.sun_elevation_rad) ** 2) / 0.05)
        colour = (sky_h + t[..., None] * (sky_t - sky_h)) + (0.4 * look.glare) * glow[..., None]
        if look.clouds > 0:
            colour = self._clouds(colour, look.clouds, elevation, sky_h, rng)
        texture = self._texture(rng, h, w)
        is_land, is_obstacle = scene.kind == LAND, scene.kind == OBSTACLE
        trees = np.asarray(look.trees, f32) * (0.55 + 0.6 * texture)[..., None]
        haze = 1.0 - np.exp(-scene.depth / f32(400.0 * (1.0 - look.haze)))
        # Far land fades towards the sky at the horizon (a distant coast: to a veil a little
        # darker, and never wholly).
        veil = f32(look.haze_tone) * sky_h
        trees += np.minimum(haze, f32(look.haze_max))[..., None] * (veil - trees)
        colour = np.where(is_land[..., None], trees, colour)
        if scene.closer.any():
            by_kind = np.array([_COLOURS[o.kind] for o in scene.visible], f32)
            obstacle = (
                by_kind[np.maximum(scene.index, 0)][None, :, :] * (0.6 + 0.5 * texture)[..., None]
            )
            colour = np.where(is_obstacle[..., None], obstacle, colour)
        return colour, texture

    def _water(
        self,
        scene: _Scene,
        look: Look,
        colour: npt.NDArray[np.float32],
        texture: npt.NDArray[np.float32],
    ) -> npt.NDArray[np.float32]:
        """The water: its own colour, reflections of what stands above it, the sun's glare."""
        f32 = np.float32
        h, w = scene.kind.shape
        rows, u, horizon = scene.rows, scene.u, scene.horizon
        sun_off = np.angle(np.exp(1j * (scene.bearings - look.sun_bearing_rad))).astype(f32)
        sky_h = np.asarray(look.sky_horizon, f32)
        ripple = look.ripple_px * np.sin(rows * 0.9 + 7.0 * texture[:, :1] + u[None, :] * 0.05)
        mirror_r = (2 * scene.waterline[None, :] - rows).clip(0, h - 1).astype(f32)
        mirror_c = (u[None, :] + ripple).clip(0, w - 1).astype(f32)
        reflected = np.asarray(cv2.remap(colour, mirror_c, mirror_r, cv2.INTER_NEAREST), f32)
        if look.rough > 0:  # each wavelet mirrors a patch of sky, and together the sky's glow
            reflected = reflected + f32(look.rough) * (sky_h - reflected)
        below = np.clip((rows - horizon) / (h - horizon), 0.0, 1.0).astype(f32)
        fresnel = (look.reflection * (1.0 - 0.7 * below))[..., None]
        base = np.asarray(look.water, f32) * (0.85 + 0.3 * texture)[..., None]
        sea = base + fresnel * (0.8 * reflected - base)
        streak = np.exp(-(sun_off[None, :] ** 2) / (0.02 + 0.2 * below)) * (1.0 - below)
        sparkle = streak * look.glare * (0.3 + 1.5 * (texture > 0.75))
        sea += sparkle[..., None]
        if look.mirror > 0:  # Schlick's Fresnel term: all mirror at the horizon, little below
            grazing = np.clip((rows - horizon) / scene.fy, 0.0, 1.0).astype(f32)  # cos incidence
            schlick = 0.02 + 0.98 * (1.0 - grazing) ** 5
            sea += (f32(look.mirror) * schlick)[..., None] * (reflected - sea)
        water: npt.NDArray[np.float32] = np.where((scene.kind == WATER)[..., None], sea, colour)
        return water

    @staticmethod
    def _march(x: float, y: float, bearings: Array, land: Land, max_m: float) -> Array:
        """Range along each bearing to the first land (max_m when none), to 0.5 m."""
        steps = np.concatenate([np.arange(0.5, 20.0, 0.5), np.geomspace(20.0, max_m, 120)])
        xs = x + np.cos(bearings)[:, None] * steps[None, :]
        ys = y + np.sin(bearings)[:, None] * steps[None, :]
        dry = land(xs.ravel(), ys.ravel()).reshape(xs.shape)
        first = np.where(dry.any(axis=1), np.argmax(dry, axis=1), len(steps) - 1)
        out: Array = steps[first]
        return out

    @staticmethod
    def _ridge(rng: np.random.Generator, bearings: Array) -> Array:
        """A hill line in [-1, 1] along the horizon: a few sines of random phase."""
        out = np.zeros_like(bearings)
        for cycles, weight in ((2, 0.5), (5, 0.3), (13, 0.2)):
            out += weight * np.sin(cycles * bearings + rng.uniform(0.0, 2.0 * math.pi))
        return out

    @staticmethod
    def _clouds(
        sky: npt.NDArray[np.float32],
        cover: float,
        elevation: npt.NDArray[np.float32],
        horizon_colour: npt.NDArray[np.float32],
        rng: np.random.Generator,
    ) -> npt.NDArray[np.float32]:
        """Clouds over the sky: soft blotches, wide and flat, flattest towards the horizon,
        grey with their own light and shade, tinted like the haze at the horizon."""
        h, w = sky.shape[:2]
        field = np.zeros((h, w), np.float32)
        for ny, nx, weight in ((3, 4, 0.55), (8, 12, 0.3), (20, 40, 0.15)):
            small = rng.random((ny, nx)).astype(np.float32)
            field += weight * cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
        # Squash the field towards the horizon: a cloud far off is a thin streak.
        v = np.clip(np.sqrt(np.clip(elevation, 0.0, None) / 0.6), 0.0, 1.0)[:, 0]
        rows = np.clip(v * (h - 1), 0, h - 1).astype(np.float32)
        grid_c, grid_r = np.meshgrid(np.arange(w, dtype=np.float32), rows)
        field = np.asarray(cv2.remap(field, grid_c, grid_r, cv2.INTER_LINEAR), np.float32)
        threshold = np.quantile(field, 1.0 - cover)
        amount = np.clip((field - threshold) / 0.08, 0.0, 1.0)[..., None]
        shade = (0.85 + 0.2 * (field - field.mean()) / (field.std() + 1e-6)).clip(0.6, 1.05)
        grey = horizon_colour.mean() * shade[..., None] * (0.6 + 0.4 * horizon_colour)
        out: npt.NDArray[np.float32] = (sky + amount * (grey - sky)).astype(np.float32)
        return out

    @staticmethod
    def _texture(rng: np.random.Generator, h: int, w: int) -> npt.NDArray[np.float32]:
        """Blotchy noise in [0, 1] at a few scales (foliage, rock, water)."""
        out = np.zeros((h, w), np.float32)
        for cells, weight in ((8, 0.5), (32, 0.3), (128, 0.2)):
            small = rng.random((max(2, h * cells // w), cells)).astype(np.float32)
            out += weight * cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)
        return out


def _scene(rng: np.random.Generator) -> tuple[tuple[float, float, float], list[Obstacle]]:
    """A boat's pose before one of the scenario suites' obstacles (rocks, logs, weeds,
    shore, a rock wall), looking roughly along its path."""
    from onboard.sim.scenarios import SCENARIOS

    names = sorted(n for n in SCENARIOS if n != "snag")
    name = names[int(rng.integers(len(names)))]
    scenario = SCENARIOS[name](int(rng.integers(1_000_000)))
    x = float(rng.uniform(5.0, 55.0))
    pose = (x, float(rng.normal(0.0, 3.0)), float(rng.normal(0.0, 0.5)))
    return pose, scenario.obstacles


def render_dataset(
    out_dir: Path,
    frames: int,
    seed: int = 0,
    size: tuple[int, int] = (640, 480),
    progress: Callable[[int], None] | None = None,
    varied: bool = False,
    open_horizons: bool = False,
    colour_casts: bool = False,
    rough_water: bool = False,
) -> dict[str, object]:
    """`frames` rendered frames with exact labels, in the layout the segmentation trainer
    reads: image_K.png (RGB), mask_K.png (water in WaSR's colour), depth_K.png (uint16,
    millimetres along the optical axis, 0 unknown); and a contact sheet of the first few."""
    out_dir.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    camera = RenderedCamera(width=size[0], height=size[1])
    water_colour = np.array([222, 168, 51], np.uint8)  # WaSR's water, as BGR
    sheet: list[npt.NDArray[np.uint8]] = []
    water_share = []
    for k in range(1, frames + 1):
        pose, obstacles = _scene(rng)
        look = Look.random(rng, varied, open_horizons, colour_casts, rough_water)
        frame = camera.render(pose, obstacles, look, rng)
        mask = np.zeros((*frame.water.shape, 3), np.uint8)
        mask[frame.water] = water_colour
        depth_mm = np.clip(frame.depth_m * 1000.0, 0, 65535).astype(np.uint16)
        bgr = cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR)
        for name, image in (("image", bgr), ("mask", mask), ("depth", depth_mm)):
            path = out_dir / f"{name}_{k}.png"
            tmp = out_dir / f".{name}_{k}.tmp.png"  # a crash leaves no half-written frame
            if not cv2.imwrite(str(tmp), image):
                raise OSError(f"could not write {path}")
            tmp.replace(path)
        water_share.append(float(frame.water.mean()))
        if len(sheet) < 12:
            small = cv2.resize(bgr, (320, 240), interpolation=cv2.INTER_AREA)
            overlay = small.copy()
            overlay[cv2.resize(frame.water.astype(np.uint8), (320, 240)) > 0] = water_colour
            sheet.append(np.vstack([small, cv2.addWeighted(small, 0.5, overlay, 0.5, 0)]))
        if progress is not None:
            progress(k)
    rows = [np.hstack(sheet[i : i + 4]) for i in range(0, len(sheet) - len(sheet) % 4, 4)]
    contact = out_dir / "renders.jpg"
    if rows:
        cv2.imwrite(str(contact), np.vstack(rows))
    return {
        "frames": frames,
        "size": list(size),
        "seed": seed,
        "varied_skies": varied,
        "open_horizons": open_horizons,
        "colour_casts": colour_casts,
        "rough_water": rough_water,
        "out_dir": str(out_dir),
        "water_fraction_mean": round(float(np.mean(water_share)), 3),
        "contact_sheet": str(contact) if rows else None,
    }
