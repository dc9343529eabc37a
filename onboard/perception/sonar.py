"""Obstacles in Ping360 scans (seed paper Section V-B2).

A scan is one beam: a 1-D vector of echo intensities (0-255) from the transducer outwards.
The detector drops the returns closer than the minimum range (the transducer's ring-down and
the boat's own wake), smooths with a moving average, and takes the first local maximum above
the peak threshold behind which the mean intensity falls below the shadow threshold: a solid
object reflects the sound and hides what lies behind it, while weeds, fish and bubbles echo
without casting an acoustic shadow. A detection is kept only when it persists over `n`
consecutive scans whose smoothed profiles are alike (cosine similarity) and whose hits lie
close together.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

__all__ = ["Detection", "SonarParameters", "SonarSweep", "SonarTracker", "detect"]


@dataclass(frozen=True)
class SonarParameters:
    min_range_m: float = 2.5
    smoothing_bins: int = 5
    peak_threshold: float = 50.0
    shadow_threshold: float = 5.0
    shadow_length_m: float = 2.0  # how far behind the peak the shadow is measured
    persistence: int = 2
    min_similarity: float = 0.9
    max_jump_m: float = 1.5  # hits of one obstacle in consecutive scans lie this close


@dataclass(frozen=True)
class Detection:
    range_m: float
    angle_rad: float  # the beam's bearing relative to the boat's heading
    intensity: float

    def xy(self) -> tuple[float, float]:
        """The hit in the boat's frame (x ahead, y to the left), metres."""
        return self.range_m * math.cos(self.angle_rad), self.range_m * math.sin(self.angle_rad)


def _smooth(profile: npt.NDArray[np.float64], bins: int) -> npt.NDArray[np.float64]:
    if bins <= 1:
        return profile
    kernel = np.ones(bins) / bins
    smoothed: npt.NDArray[np.float64] = np.convolve(profile, kernel, mode="same")
    return smoothed


def detect(
    profile: npt.ArrayLike,
    max_range_m: float,
    angle_rad: float = 0.0,
    params: SonarParameters | None = None,
) -> tuple[Detection | None, npt.NDArray[np.float64]]:
    """The obstacle in one scan, if any, and the smoothed profile (for persistence checks)."""
    p = params or SonarParameters()
    raw = np.asarray(profile, dtype=np.float64)
    if raw.ndim != 1 or raw.size < 3:
        raise ValueError(f"a scan is a 1-D intensity vector; got shape {raw.shape}")
    bin_m = max_range_m / raw.size
    smoothed = _smooth(raw, p.smoothing_bins)
    first = math.ceil(p.min_range_m / bin_m)
    smoothed[:first] = 0.0  # too close: ring-down and wake
    shadow_bins = max(1, round(p.shadow_length_m / bin_m))
    inner = smoothed[1:-1]
    peaks = np.flatnonzero(
        (inner >= smoothed[:-2]) & (inner > smoothed[2:]) & (inner > p.peak_threshold)
    )
    for i in peaks + 1:
        if i < first:
            continue
        behind = smoothed[i + shadow_bins // 2 + 1 : i + shadow_bins // 2 + 1 + shadow_bins]
        if behind.size == 0:
            break  # at the end of the range: no room to see a shadow
        if behind.mean() < p.shadow_threshold:
            return Detection((i + 0.5) * bin_m, angle_rad, float(smoothed[i])), smoothed
    return None, smoothed


@dataclass
class SonarTracker:
    """Confirms detections that persist over consecutive, alike scans."""

    params: SonarParameters = field(default_factory=SonarParameters)
    last_raw: Detection | None = None  # the last scan's detection, confirmed or not
    _run: list[tuple[Detection, npt.NDArray[np.float64]]] = field(default_factory=list)

    def update(
        self, profile: npt.ArrayLike, max_range_m: float, angle_rad: float = 0.0
    ) -> Detection | None:
        """Feed a scan; the detection once it has persisted, else None."""
        found, smoothed = detect(profile, max_range_m, angle_rad, self.params)
        self.last_raw = found
        if found is None:
            self._run.clear()
            return None
        if self._run:
            last, last_profile = self._run[-1]
            if not (self._alike(last_profile, smoothed) and self._near(last, found)):
                self._run.clear()
        self._run.append((found, smoothed))
        return found if len(self._run) >= self.params.persistence else None

    def beam(
        self, profile: npt.ArrayLike, max_range_m: float, angle_rad: float = 0.0
    ) -> tuple[float | None, float]:
        """Feed a scan; what the grid takes from it: the range of a confirmed obstacle (or
        None), and how far the beam is clear (to a metre short of where anything seen, even
        unconfirmed, began)."""
        found = self.update(profile, max_range_m, angle_rad)
        raw = self.last_raw
        clear = max_range_m if raw is None else max(0.0, raw.range_m - 1.0)
        return (None if found is None else found.range_m), clear

    def _alike(self, a: npt.NDArray[np.float64], b: npt.NDArray[np.float64]) -> bool:
        if a.shape != b.shape:
            return False
        norm = float(np.linalg.norm(a) * np.linalg.norm(b))
        return norm > 0 and float(a @ b) / norm > self.params.min_similarity

    def _near(self, a: Detection, b: Detection) -> bool:
        return math.dist(a.xy(), b.xy()) <= self.params.max_jump_m


@dataclass
class SonarSweep:
    """A Ping360 sweeping a sector ahead, one beam per call."""

    sector_rad: float = math.radians(120.0)
    step_rad: float = math.radians(1.8)  # 2 of the Ping360's 400 gradian steps
    max_range_m: float = 20.0
    _angle: float = 0.0
    _direction: float = 1.0

    def next_angle(self) -> float:
        """The next beam's bearing relative to the bow (back and forth across the sector)."""
        half = self.sector_rad / 2
        angle = self._angle
        nxt = angle + self._direction * self.step_rad
        if abs(nxt) > half:
            self._direction = -self._direction
            nxt = angle + self._direction * self.step_rad
        self._angle = nxt
        return angle
