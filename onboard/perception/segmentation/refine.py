"""Snap the network's water mask to the image's own edges.

The network sees a few labelled images; where water meets a hazy sky or a wave trough darkens
it, its mask bleeds or breaks up along no edge in the image. Felzenszwalb's graph-based
over-segmentation cuts the frame along its colour edges, and each segment's share of the
network's water decides what happens in it:

- a segment mostly not water loses the network's water in it: the bleed into the sky goes;
- a segment nearly all water becomes water whole: mottled water and wave troughs become one
  piece;
- in between, the network's own mask stands. Such a segment straddles an edge the
  over-segmentation missed (a band of hazy hills one colour with the water below it), and
  filling it would add water where there is none: the one error a boat cannot afford.

Pixels the network is sure are not water stay so whatever their segment: a buoy inside a water
segment remains an obstacle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from skimage.segmentation import felzenszwalb

__all__ = ["RefineParameters", "refine"]


@dataclass(frozen=True)
class RefineParameters:
    scale: float = 200.0  # Felzenszwalb's scale: larger, fewer and bigger segments
    sigma: float = 0.8
    min_size: int = 20  # pixels, at the network's input size
    vote: float = 0.5  # a segment with no more than this share of water loses its water
    fill: float = 0.9  # a segment with more than this share of water is water whole
    sure_not_water: float = 0.05  # below this water probability a pixel keeps its own class

    def __post_init__(self) -> None:
        if not 0.0 <= self.vote <= self.fill <= 1.0:
            raise ValueError(
                f"refinement shares vote={self.vote} and fill={self.fill}: "
                "need 0 <= vote <= fill <= 1 (a segment is filled only when it also keeps "
                "its water)"
            )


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
    network = probability > 0.5
    segments = felzenszwalb(image, scale=p.scale, sigma=p.sigma, min_size=p.min_size).ravel()
    count = np.bincount(segments)
    share = np.bincount(segments, weights=network.ravel()) / np.maximum(count, 1)
    per_pixel = share[segments].reshape(probability.shape)
    water: npt.NDArray[np.bool_] = (network & (per_pixel > p.vote)) | (
        (per_pixel > p.fill) & (probability >= p.sure_not_water)
    )
    return water
