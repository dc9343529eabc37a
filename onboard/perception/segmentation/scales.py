"""Test-time scales: run the network at several sizes and average its water probability.

Training zooms every sample by 1 to 1.6 (`train._geometry`), so the network learns a scene at
those apparent sizes. Run at the training size only, it sees the far shore smaller than it
ever learnt it, and its answer swings from one size to the next: a held-out image's IoU moves
by up to 0.2 between neighbouring scales. The mean over two or more sizes is steadier. Each
scale costs that scale squared in time, so the default (1 and 1.2) costs 2.4 single passes,
inside the 50 ms budget at 320 x 240 where four scales (1 to 1.6, seven passes) are not. Of
the grids tried that keep the input size, it gains the most per pass over the leave-one-out
folds (`docs/benchmarks.md`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import cv2
import numpy as np
import numpy.typing as npt

__all__ = ["DEFAULT_SCALES", "averaged", "check_scales"]

DEFAULT_SCALES = (1.0, 1.2)
MAX_SCALE = 4.0


def check_scales(scales: Iterable[float]) -> tuple[float, ...]:
    """The scales as a tuple, or a ValueError that says what is wrong with them."""
    chosen = tuple(float(s) for s in scales)
    if not chosen:
        raise ValueError("no test-time scales: give at least one, such as 1.0")
    bad = [s for s in chosen if not 0.25 <= s <= MAX_SCALE]
    if bad:
        raise ValueError(
            f"test-time scale {bad[0]:g} is out of range: each is a multiple of the "
            f"network's input size between 0.25 and {MAX_SCALE:g} (1.0 is the input size)"
        )
    return chosen


def averaged(
    run: Callable[[npt.NDArray[np.uint8]], npt.NDArray[np.float32]],
    image: npt.NDArray[np.uint8],
    scales: Iterable[float],
) -> npt.NDArray[np.float32]:
    """The mean of `run` (an image's water probability, at that image's size) over the image
    resized by each scale, each brought back to the image's size."""
    h, w = image.shape[:2]
    total = np.zeros((h, w), np.float64)
    chosen = check_scales(scales)
    for scale in chosen:
        size = (max(1, round(w * scale)), max(1, round(h * scale)))
        if size == (w, h):
            total += run(image)
            continue
        grow = cv2.INTER_LINEAR if scale > 1 else cv2.INTER_AREA
        probability = run(np.asarray(cv2.resize(image, size, interpolation=grow), np.uint8))
        shrink = cv2.INTER_AREA if scale > 1 else cv2.INTER_LINEAR
        total += cv2.resize(probability, (w, h), interpolation=shrink)
    mean: npt.NDArray[np.float32] = (total / len(chosen)).astype(np.float32)
    return mean
