"""What a lake study is asked to do: which lakes, which imagery, which targets, which limits."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import ConfigDict, Field, model_validator

from server.graph.build import GraphParameters
from shared.inputs import StrictInput

__all__ = ["BUNDLED_SETS", "LakeImagery", "LakeStudySpec"]

BUNDLED_SETS = {
    "natural-earth-north-america": "natural_earth_lakes_north_america.geojson",
}
"""Named outline sets shipped in `shared.data` (Natural Earth, public domain)."""


class _Closed(StrictInput):
    # Strict: no true/false for a number, no "3" for a count.
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


class StudyGraph(GraphParameters):
    """The lake graph's parameters, strictly typed as the rest of a study."""

    model_config = ConfigDict(extra="forbid", strict=True)


class LakeImagery(_Closed):
    """Which scenes each lake's water probability comes from.

    `synthetic` renders Sentinel-2-like scenes from the outline itself (seasonal low water that
    closes the passages beside its islands, clouds) as a local STAC catalogue, so a study runs
    offline through the same code path; `stac` searches a STAC API over the outline's box."""

    source: Literal["synthetic", "stac"] = "synthetic"
    stac_url: str | None = Field(default=None, max_length=500, description="for source stac")
    years: list[Annotated[int, Field(strict=True, ge=2015, le=2100)]] = Field(
        default_factory=lambda: [2018, 2019, 2020, 2021, 2022],
        min_length=1,
        max_length=30,
        description="Sentinel-2 years (from 2015)",
    )
    month: int = Field(strict=True, default=6, ge=1, le=12)
    day: int = Field(strict=True, default=1, ge=1, le=28)
    days: int = Field(strict=True, default=30, ge=1, le=366)
    max_cloud_cover: float = Field(default=30.0, ge=0, le=100)
    min_valid_fraction: float = Field(default=0.5, ge=0, le=1)
    resolution_m: float = Field(
        default=20.0, ge=10, le=60, description="the analysis grid; 20 m keeps a study fast"
    )
    scenes: int = Field(strict=True, default=10, ge=2, le=60, description="synthetic scenes")


class LakeStudySpec(_Closed):
    """A lake study: outlines, the filter on their size, imagery, targets, solver limits."""

    lakes: str | dict[str, Any] = Field(
        default="natural-earth-north-america",
        description="a bundled set's name or a GeoJSON FeatureCollection of lake polygons",
    )
    min_km: float = Field(1.0, gt=0, le=100, description="the smallest bbox side kept, km")
    max_km: float = Field(10.0, gt=0, le=100, description="the largest bbox side kept, km")
    max_lakes: int | None = Field(
        default=None, strict=True, ge=1, description="only the first N lakes that pass"
    )
    imagery: LakeImagery = Field(default_factory=LakeImagery)
    target_sets: int = Field(5, strict=True, ge=1, le=20, description="target sets per lake")
    min_targets: int = Field(2, strict=True, ge=1, le=15)
    max_targets: int = Field(10, strict=True, ge=1, le=15)
    min_spacing_m: float = Field(200.0, ge=0, description="between targets and the start")
    time_limit_s: float = Field(30.0, gt=0, le=3600, description="PCCTP-AO* per target set")
    graph: StudyGraph = Field(default_factory=StudyGraph)
    seed: int = Field(0, strict=True, ge=0, description="the same seed, the same targets")

    @model_validator(mode="after")
    def _ranges(self) -> LakeStudySpec:
        if self.min_km > self.max_km:
            raise ValueError(f"min_km {self.min_km:g} is above max_km {self.max_km:g}")
        if self.min_targets > self.max_targets:
            raise ValueError(
                f"min_targets {self.min_targets} is above max_targets {self.max_targets}"
            )
        if isinstance(self.lakes, str) and self.lakes not in BUNDLED_SETS:
            raise ValueError(
                f"no bundled lake set {self.lakes!r}; the sets are {', '.join(BUNDLED_SETS)}, "
                "or give a GeoJSON FeatureCollection"
            )
        return self

    def target_counts(self) -> list[int]:
        """How many targets each set has: spread evenly from min to max (2, 4, 6, 8, 10)."""
        n, lo, hi = self.target_sets, self.min_targets, self.max_targets
        if n == 1:
            return [hi]
        return [lo + round(i * (hi - lo) / (n - 1)) for i in range(n)]
