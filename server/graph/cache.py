"""What a graph build found on one water raster, kept on disk for the next build on it.

A scientist plans, drags a target and plans again: eleven of twelve points are where they
were, on the same raster, so the ways between them are too. Per raster and graph parameters
the cache keeps each pair's smoothed sure-water path, each windy crossing's sheltered way
round, and the raster's pinch points (which depend on no point at all); the next build
searches only from the points that moved.

Each entry is exactly what a build without the cache computes: a pair's path is searched from
its smaller pixel and smoothed with its own seed, whatever else the build holds. The file is
replaced atomically; one that cannot be read is ignored (and rewritten), never trusted.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["MAX_PAIRS", "PathCache", "Pinch", "Pixel"]

log = logging.getLogger(__name__)

Pixel = tuple[int, int]
Pair = tuple[Pixel, Pixel]
Pinch = tuple[list[Pixel], float, str]
"""A pinch point's path over uncertain water, its blocking probability, and its kind."""

VERSION = 1
MAX_PAIRS = 20_000
"""Paths kept per raster and kind (the oldest go first): a few MB of JSON at most."""


def _key(pair: Pair) -> str:
    (a, b), (c, d) = pair
    return f"{a},{b},{c},{d}"


def _pair(key: str) -> Pair:
    a, b, c, d = (int(v) for v in key.split(","))
    return (a, b), (c, d)


def _pixels(rows: list[list[int]]) -> list[Pixel]:
    return [(int(r), int(c)) for r, c in rows]


@dataclass
class PathCache:
    """Paths by pixel pair (smaller pixel first, the path running from it) and the pinch
    points; `file` None keeps them in memory for one build."""

    file: Path | None = None
    sure: dict[Pair, list[Pixel]] = field(default_factory=dict)
    around: dict[Pair, list[Pixel]] = field(default_factory=dict)
    pinches: tuple[list[Pinch], int] | None = None  # the kept ones, and candidates seen
    reused: int = 0
    searched: int = 0
    _loaded: tuple[int, int, bool] = field(init=False)

    def __post_init__(self) -> None:
        self._loaded = self._size()

    def _size(self) -> tuple[int, int, bool]:
        return len(self.sure), len(self.around), self.pinches is None

    @classmethod
    def open(cls, folder: str | Path, probability: npt.NDArray[Any], parameters: str) -> PathCache:
        """The cache for this raster and these parameters (a JSON string) in `folder`."""
        digest = hashlib.sha256(np.ascontiguousarray(probability).tobytes())
        digest.update(parameters.encode())
        file = Path(folder) / f"paths-{digest.hexdigest()[:24]}.json"
        try:
            data = json.loads(file.read_text(encoding="utf-8"))
            if data.get("version") != VERSION:
                return cls(file)
            pinches = data.get("pinches")
            return cls(
                file,
                sure={_pair(k): _pixels(v) for k, v in data["sure"].items()},
                around={_pair(k): _pixels(v) for k, v in data["around"].items()},
                pinches=None
                if pinches is None
                else (
                    [(_pixels(p), float(b), str(kind)) for p, b, kind in pinches["kept"]],
                    int(pinches["candidates"]),
                ),
            )
        except FileNotFoundError:
            return cls(file)
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
            log.warning("ignoring the unreadable graph cache %s (%s); it is rebuilt", file, exc)
            return cls(file)

    def save(self) -> None:
        """Write the file in one step (a crash leaves the old one or none, never half), when
        the build added to it: a re-plan that found everything here writes nothing."""
        if self.file is None or self._size() == self._loaded:
            return
        data = {
            "version": VERSION,
            "sure": {_key(k): v for k, v in list(self.sure.items())[-MAX_PAIRS:]},
            "around": {_key(k): v for k, v in list(self.around.items())[-MAX_PAIRS:]},
            "pinches": None
            if self.pinches is None
            else {"kept": self.pinches[0], "candidates": self.pinches[1]},
        }
        self.file.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.file.with_name(f".{self.file.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(data, separators=(",", ":")), encoding="utf-8")
        os.replace(tmp, self.file)
        self._loaded = self._size()

    @staticmethod
    def oriented(paths: dict[Pair, list[Pixel]], a: Pixel, b: Pixel) -> list[Pixel]:
        """The stored path between a and b, running from a."""
        return list(paths[(a, b)]) if a < b else paths[(b, a)][::-1]
