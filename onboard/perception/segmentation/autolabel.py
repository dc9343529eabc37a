"""Water labels without hand work (seed paper Section V-B1).

An image is cut into mask proposals, from Segment Anything when a checkpoint is given
(`segment-anything`, optional) or else from Felzenszwalb's graph-based over-segmentation.
Water is the proposal maximising A(m) / (d(m) + 1): its area over the vertical distance of
its centroid from the image bottom (+1), since from a boat the water is big and low. False
positives are then filtered: only the part of the mask connected to the image bottom is
kept; proposals that touch it and match its colour are merged in (waves and glare split the
water into several); holes smaller than an obstacle could be are filled.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy import ndimage
from skimage.color import rgb2lab
from skimage.segmentation import felzenszwalb
from skimage.transform import resize

__all__ = [
    "LabelParameters",
    "auto_label",
    "proposals",
    "sam_generator",
    "sam_labels",
    "water_score",
]

Mask = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class LabelParameters:
    work_width: int = 256  # over-segmentation runs at this width, labels come back full size
    scale: float = 600.0
    sigma: float = 0.8
    min_size: int = 80
    merge_colour: float = 10.0  # Lab distance (CIE76) for merging a neighbour into the water
    min_hole: float = 0.002  # holes below this fraction of the image are filled (speckle)


def proposals(
    image: npt.NDArray[np.uint8], params: LabelParameters, sam: Path | None = None
) -> npt.NDArray[np.int64]:
    """A label image of mask proposals (segment ids) at the working resolution."""
    h, w = image.shape[:2]
    size = (round(h * params.work_width / w), params.work_width)
    small = resize(image, size, anti_aliasing=True)  # type: ignore[no-untyped-call]
    if sam is not None:
        return _sam_proposals((small * 255).astype(np.uint8), sam)
    segments: npt.NDArray[np.int64] = felzenszwalb(
        small, scale=params.scale, sigma=params.sigma, min_size=params.min_size
    )
    return segments


@lru_cache(maxsize=1)
def sam_generator(checkpoint: Path) -> Any:
    """Segment Anything's mask generator, loaded once per checkpoint (it is hundreds of MB).

    Each way this can fail says what to install or which file to give: the package, its
    torchvision (which segment-anything imports without declaring it), a torchvision built
    for another torch, and a file that is not a checkpoint of the model its name says.
    """
    if not checkpoint.is_file():
        raise FileNotFoundError(
            f"--sam {checkpoint}: no such checkpoint; give the path of a Segment Anything "
            "checkpoint (sam_vit_b_01ec64.pth, ...), or leave out --sam"
        )
    generator, registry = _import_segment_anything()
    kind = next((k for k in ("vit_h", "vit_l", "vit_b") if k in checkpoint.name), "vit_b")
    try:
        model = registry[kind](checkpoint=str(checkpoint))
    except Exception as exc:  # torch.load's and load_state_dict's many kinds of refusal
        if isinstance(exc, RuntimeError) and "state_dict" in str(exc):
            why = f"it holds the weights of another model than {kind}"
        else:
            why = "it cannot be read as a PyTorch checkpoint (cut short? download it again)"
        raise RuntimeError(
            f"--sam {checkpoint}: not a Segment Anything {kind} checkpoint: {why}. The "
            "model is chosen by the file's name (vit_h, vit_l or vit_b in it, vit_b "
            "otherwise), so keep the name it was downloaded with, e.g. sam_vit_b_01ec64.pth"
        ) from exc
    return generator(model)


def _import_segment_anything() -> tuple[Any, Any]:
    import torch

    try:
        from segment_anything import SamAutomaticMaskGenerator, sam_model_registry
    except ModuleNotFoundError as exc:
        if (exc.name or "").split(".")[0] == "segment_anything":
            raise RuntimeError(
                "Segment Anything proposals need `pip install -e .[sam]` (segment-anything "
                "and its torchvision); leave out --sam to use the built-in over-segmentation"
            ) from exc
        how = (
            f"or install the torchvision built for this torch ({torch.__version__})"
            if (exc.name or "").split(".")[0] == "torchvision"
            else "or install that module"
        )
        raise RuntimeError(
            f"Segment Anything needs {exc.name}, which is not installed: `pip install -e "
            f".[sam]` brings it, {how}; leave out --sam to use the built-in over-segmentation"
        ) from exc
    except Exception as exc:  # a torchvision built for another torch fails as it registers
        raise RuntimeError(
            f"Segment Anything could not be loaded: {type(exc).__name__}: {exc}. Its "
            f"torchvision must be the build made for this torch ({torch.__version__}): a CPU "
            "build of torch needs the CPU build of torchvision from the same place; leave "
            "out --sam to use the built-in over-segmentation"
        ) from exc
    return SamAutomaticMaskGenerator, sam_model_registry


def _sam_proposals(image: npt.NDArray[np.uint8], checkpoint: Path) -> npt.NDArray[np.int64]:
    return sam_labels(sam_generator(checkpoint).generate(image), image.shape[:2])


def sam_labels(masks: list[dict[str, Any]], shape: tuple[int, ...]) -> npt.NDArray[np.int64]:
    """A label image of proposals from Segment Anything's mask records (`segmentation`, a
    boolean image, and `area`). The larger masks are drawn first, so a mask inside another
    (a buoy on the water) keeps its own id. The pixels no mask covers are not one proposal
    but one for each connected region: the automatic generator leaves out much of a plain
    sky or a calm lake, and the water must not win by taking the sky's leftovers with it."""
    labels = np.zeros(shape, dtype=np.int64)
    for i, m in enumerate(sorted(masks, key=lambda m: -int(m["area"])), start=1):
        labels[m["segmentation"]] = i
    uncovered, _ = ndimage.label(labels == 0)
    labels[uncovered > 0] = uncovered[uncovered > 0] + len(masks)
    return labels


def water_score(mask: Mask) -> float:
    """A(m) / (d(m) + 1): area over the centroid's height above the bottom, in pixels."""
    rows = np.nonzero(mask)[0]
    if rows.size == 0:
        return 0.0
    distance = mask.shape[0] - 1 - float(rows.mean())
    return float(rows.size / (distance + 1.0))


def auto_label(
    image: npt.NDArray[np.uint8], params: LabelParameters | None = None, sam: Path | None = None
) -> Mask:
    """The water mask of an RGB image (H, W, 3), full size."""
    p = params or LabelParameters()
    segments = proposals(image, p, sam)
    ids = np.unique(segments)
    scores = [water_score(segments == i) for i in ids]
    water = segments == ids[int(np.argmax(scores))]
    lab = rgb2lab(resize(image, segments.shape, anti_aliasing=True))  # type: ignore[no-untyped-call]
    reference = lab[water].mean(axis=0)
    # Merge neighbours of the water's colour, growing until nothing more joins.
    for _ in range(4):
        ring = ndimage.binary_dilation(water, iterations=2) & ~water
        grown = False
        for i in np.unique(segments[ring]):
            part = segments == i
            if np.linalg.norm(lab[part].mean(axis=0) - reference) < p.merge_colour:
                water |= part
                grown = True
        if not grown:
            break
    # Keep what is connected to the bottom of the image; fill speckle holes.
    components, _ = ndimage.label(water)
    bottom = set(np.unique(components[-1][components[-1] > 0]))
    if bottom:
        water = np.isin(components, list(bottom))
    holes, n = ndimage.label(~water)
    if n:
        sizes = ndimage.sum(np.ones_like(holes), holes, index=np.arange(1, n + 1))
        touches_edge = set(np.unique(np.concatenate([holes[0], holes[:, 0], holes[:, -1]])))
        for k, size in enumerate(sizes, start=1):
            if size < p.min_hole * water.size and k not in touches_edge:
                water[holes == k] = True
    full: Mask = resize(water.astype(float), image.shape[:2], order=0) > 0.5  # type: ignore[no-untyped-call]
    return full
