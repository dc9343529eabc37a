"""A real on-water camera frame shipped with the package, for benchmarks and smoke checks.

`frame_1.jpg` is `image_1.jpg` of the WaSR examples (bborja/wasr_network, Apache-2.0), 512 x
384; the tests' `tests/fixtures/maritime/` holds the rest with their labels.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

__all__ = ["sample_frame"]


def sample_frame() -> Path:
    """The shipped frame's path."""
    return Path(str(resources.files(__name__) / "frame_1.jpg"))
