"""Snap the network's water mask to the image's own edges.

The network sees a few labelled images; where water meets a hazy sky or a wave trough darkens
it, its mask bleeds or breaks up along no edge in the image. Felzenszwalb's graph-based
over-segmentation cuts the frame along its colour edges; each segment takes the network's
majority vote, so the mask follows the horizon and the shore, and mottled water in one
segment becomes one piece. Pixels the network is sure are not water stay so whatever their
segment votes: a buoy inside a water segment remains an obstacle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from skimage.segmentation import felzenszwalb

__all__ = ["RefineParameters", "refine"]


@dataclass(frozen=True)
class RefineParameters:
    scale: float = 300.0  # Felzenszwalb's scale: larger, fewer and bigger segments
    sigma: float = 0.8
    min_size: int = 20  # pixels, at the network's input size
    vote: float = 0.5  # a segment is water when more than this share of it is
    sure_not_water: float = 0.05  # below this water probability a pixel keeps its own class


def refine(
    image: npt.NDArray[np.uint8],
    probability: npt.NDArray[np.float32],
    params: RefineParameters | None = None,
) -> npt.NDArray[np.bool_]:
    """The water mask of an RGB image (H, W, 3) given the network's water probability
    (H, W) at the same size."""
    if image.shape[:2] != probability.shape:
        raise ValueError(
            f"image {image.shape[:2]} and probability {probability.shape} differ in size; "
            "resize the image to the network's input size first"
        )
    p = params or RefineParameters()
    segments = felzenszwalb(image, scale=p.scale, sigma=p.sigma, min_size=p.min_size).ravel()
    count = np.bincount(segments)
    share = np.bincount(segments, weights=(probability > 0.5).ravel()) / np.maximum(count, 1)
    water: npt.NDArray[np.bool_] = (share[segments] > p.vote).reshape(probability.shape)
    water &= probability >= p.sure_not_water
    return water
