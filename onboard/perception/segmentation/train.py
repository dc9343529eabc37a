"""Training and evaluation data, augmentation, CutMix, the training loop, IoU.

Examples are real images with a water mask: WaSR's predictions for the WaSR examples, and
auto-labels (`autolabel.auto_label`) for unlabelled frames, cached beside the output. The
hardest images (the most water boundary per image width: shores, obstacles, glare) are held
out for validation. Each epoch draws `cutmix_per_image` samples per training image: the image
colour-jittered and flipped, with a box from another image pasted in under a random exposure
multiplier (seed paper Section V-B1). The metric is the water class's IoU,
n_tp / (n_g + n_p - n_tp), of the network's mean over the test-time scales (`scales.py`).
"""

from __future__ import annotations

import itertools
import json
import math
import multiprocessing
import os
import queue
import time
from collections.abc import Callable, Iterable
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt
import torch
import torch.nn.functional as F

from onboard.perception.segmentation.autolabel import auto_label
from onboard.perception.segmentation.model import ModelConfig, WaterSegNet
from onboard.perception.segmentation.refine import refine
from onboard.perception.segmentation.scales import DEFAULT_SCALES, averaged

__all__ = [
    "Example",
    "TrainConfig",
    "consistent_auto_labels",
    "cutmix",
    "evaluate",
    "export_onnx",
    "held_out",
    "iou",
    "leave_one_out",
    "load_examples",
    "plot_history",
    "probabilities",
    "read_rgb",
    "segmentation_loss",
    "split_hardest",
    "train",
]

WASR_WATER = (51, 168, 222)
IMAGE_SUFFIXES = {".jpg", ".jpeg", ".png"}


@dataclass
class Example:
    name: str
    image: npt.NDArray[np.uint8]  # RGB (H, W, 3) at the training size
    water: npt.NDArray[np.bool_]  # (H, W)
    source: str  # "wasr", "render" (the simulator's exact mask) or "auto"


@dataclass(frozen=True)
class TrainConfig:
    epochs: int = 8
    batch: int = 8
    lr: float = 3e-3
    width: int = 320
    height: int = 240
    cutmix_per_image: int = 10
    labelled_weight: int = 10  # WaSR-labelled images get this many times more samples
    holdout_fraction: float = 0.15
    seed: int = 0
    model: ModelConfig = field(default_factory=ModelConfig)
    max_steps: int | None = None  # stop early (CI proves the pipeline in a few steps)
    scales: tuple[float, ...] = DEFAULT_SCALES  # test-time scales for scoring and export


def read_rgb(path: Path) -> npt.NDArray[np.uint8]:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise ValueError(f"{path}: not an image OpenCV can read")
    return np.asarray(cv2.cvtColor(image, cv2.COLOR_BGR2RGB), dtype=np.uint8)


def load_examples(
    folders: Iterable[Path],
    size: tuple[int, int] = (320, 240),
    cache: Path | None = None,
    progress: Callable[[str], None] | None = None,
    sam: Path | None = None,
) -> list[Example]:
    """Every image under the folders, with its label: a WaSR mask beside it
    (`image_K.jpg` + `wasr_mask_K.png`), an exact mask from the simulator's camera
    (`image_K.png` + `mask_K.png`, `voyageur sim render`), or else an auto-label (cached as
    PNG in `cache`), from Segment Anything's proposals when `sam` names its checkpoint."""
    out: list[Example] = []
    for folder in folders:
        folder = Path(folder)
        if not folder.is_dir():
            raise ValueError(f"{folder}: not a folder of images")
        images = sorted(
            p
            for p in folder.iterdir()
            if p.suffix.lower() in IMAGE_SUFFIXES
            and not p.name.startswith(("wasr_mask", "mask_", "depth_"))
        )
        if not images:
            raise ValueError(f"{folder}: no .jpg or .png images in it")
        if any(_label_of(p) is not None for p in images):
            # A labelled set: only its image_K files are examples (not, say, the contact
            # sheet `voyageur sim render` writes beside its frames).
            images = [p for p in images if p.name.startswith("image_")]
        for path in images:
            rgb = read_rgb(path)
            label = _label_of(path)
            if label is not None:
                source, mask_path = label
                water = np.all(read_rgb(mask_path) == WASR_WATER, axis=-1)
            else:
                water = _cached_label(rgb, path, cache, sam)
                source = "auto"
            name = f"{folder.name}/{path.stem}"
            image = np.asarray(cv2.resize(rgb, size, interpolation=cv2.INTER_AREA), np.uint8)
            small = cv2.resize(water.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST)
            out.append(Example(name, image, small.astype(bool), source))
            if progress is not None:
                progress(name)
    return out


def consistent_auto_labels(
    examples: list[Example], window: int = 3, min_iou: float = 0.6
) -> tuple[list[Example], list[str]]:
    """(kept, dropped names): auto-labels of a camera sequence that disagree with their
    neighbours are dropped. Each folder's auto-labelled frames, in name order, count as a
    sequence when neighbouring labels mostly agree (median IoU >= 0.7); a frame whose label
    has IoU < `min_iou` with the pixel-wise majority of the `window` frames either side is
    a false positive of the heuristic (it took a patch beside the boat for the whole river,
    say) and is left out. Folders of unrelated images, and every other label, are kept."""
    dropped: set[str] = set()
    folders: dict[str, list[Example]] = {}
    for e in examples:
        if e.source == "auto":
            folders.setdefault(e.name.rsplit("/", 1)[0], []).append(e)
    for frames in folders.values():
        frames.sort(key=lambda e: e.name)
        if len(frames) < 2 * window + 1:
            continue
        adjacent = [iou(a.water, b.water) for a, b in itertools.pairwise(frames)]
        if float(np.median(adjacent)) < 0.7:
            continue  # not a sequence
        stack = np.stack([e.water for e in frames])
        for k, e in enumerate(frames):
            around = np.r_[max(0, k - window) : k, k + 1 : min(len(frames), k + window + 1)]
            majority = stack[around].mean(axis=0) > 0.5
            if iou(e.water, majority) < min_iou:
                dropped.add(e.name)
    return [e for e in examples if e.name not in dropped], sorted(dropped)


def _label_of(path: Path) -> tuple[str, Path] | None:
    """("wasr", its WaSR mask) or ("render", the simulator's exact mask), if `path` is an
    `image_K` with one beside it."""
    if not path.name.startswith("image_"):
        return None
    for source, prefix in (("wasr", "wasr_mask_"), ("render", "mask_")):
        mask = path.with_name(path.name.replace("image_", prefix, 1)).with_suffix(".png")
        if mask.exists():
            return source, mask
    return None


def _cached_label(
    rgb: npt.NDArray[np.uint8], path: Path, cache: Path | None, sam: Path | None = None
) -> npt.NDArray[np.bool_]:
    if cache is None:
        return auto_label(rgb, sam=sam)
    # Labels from Segment Anything are cached apart from the over-segmentation's.
    folder = cache if sam is None else cache / f"sam-{sam.stem}"
    target = folder / path.parent.name / f"{path.stem}.png"
    if target.exists():
        return np.asarray(read_rgb(target)[..., 0] > 127)
    water = auto_label(rgb, sam=sam)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.tmp.png")
    cv2.imwrite(str(tmp), water.astype(np.uint8) * 255)
    os.replace(tmp, target)
    return water


def hardness(water: npt.NDArray[np.bool_]) -> float:
    """Water boundary length per image width: more shore, obstacles and glare, harder."""
    edges = np.count_nonzero(water[1:] != water[:-1]) + np.count_nonzero(
        water[:, 1:] != water[:, :-1]
    )
    return float(edges / water.shape[1])


def split_hardest(
    examples: list[Example], fraction: float, keep: set[str] | None = None
) -> tuple[list[Example], list[Example]]:
    """(train, validation): the hardest `fraction` held out (and any named in `keep`)."""
    ranked = sorted(examples, key=lambda e: hardness(e.water), reverse=True)
    n = max(1, math.ceil(fraction * len(examples))) if fraction > 0 else 0
    held = {e.name for e in ranked[:n]} | (keep or set())
    return [e for e in examples if e.name not in held], [e for e in examples if e.name in held]


def _jitter(image: npt.NDArray[np.float32], rng: np.random.Generator) -> npt.NDArray[np.float32]:
    """Brightness, contrast and saturation, each by up to +-30 %; a white-balance cast (each
    channel by up to +-12 %: one camera's water is green, another's grey); a hue turn of up
    to +-12 degrees; now and then a blur or sensor noise."""
    image = image * rng.uniform(0.7, 1.3)
    image = image * rng.uniform(0.88, 1.12, size=3).astype(np.float32)
    mean = image.mean()
    image = (image - mean) * rng.uniform(0.7, 1.3) + mean
    grey = image.mean(axis=-1, keepdims=True)
    image = (image - grey) * rng.uniform(0.7, 1.3) + grey
    image = np.clip(image, 0.0, 1.0).astype(np.float32)
    if rng.random() < 0.5:
        hsv = cv2.cvtColor(image, cv2.COLOR_RGB2HSV)  # float32: hue in degrees
        hsv[..., 0] = (hsv[..., 0] + rng.uniform(-12.0, 12.0)) % 360.0
        image = np.asarray(cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB), np.float32)
    if rng.random() < 0.2:
        image = np.asarray(cv2.GaussianBlur(image, (0, 0), rng.uniform(0.5, 1.5)), np.float32)
    if rng.random() < 0.3:
        image = image + rng.normal(0.0, rng.uniform(0.005, 0.03), image.shape).astype(np.float32)
    out: npt.NDArray[np.float32] = np.clip(image, 0.0, 1.0).astype(np.float32)
    return out


def _chop(
    image: npt.NDArray[np.float32], water: npt.NDArray[np.bool_], rng: np.random.Generator
) -> npt.NDArray[np.float32]:
    """Wind-driven chop on calm water: dark troughs and bright crests, large near the boat
    and shrinking towards the horizon, as a multiplicative pattern on the water's pixels
    only. Real choppy water is mottled where a harbour's is smooth; without this the
    network learns that texture means land."""
    h, w = water.shape
    rows = np.nonzero(water.any(axis=1))[0]
    if rows.size == 0:
        return image
    top = int(rows[0])
    # Waves are wider than tall in the image: swells ~16 x 24 px, ripples ~4 x 8 px.
    coarse = rng.normal(0.0, 1.0, (max(2, h // 16), max(2, w // 24))).astype(np.float32)
    fine = rng.normal(0.0, 1.0, (max(2, h // 4), max(2, w // 8))).astype(np.float32)
    noise = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)
    detail = cv2.resize(fine, (w, h), interpolation=cv2.INTER_CUBIC)
    depth = np.clip((np.arange(h, dtype=np.float32) - top) / max(1, h - top), 0.0, 1.0)[:, None]
    pattern = depth * noise + (1.0 - depth) * detail  # near: big swells; far: fine ripples
    gain = 1.0 + rng.uniform(0.1, 0.35) * np.tanh(pattern)
    out = image.copy()
    out[water] = np.clip(image[water] * gain[water][:, None], 0.0, 1.0)
    return out


def _geometry(
    image: npt.NDArray[np.float32], water: npt.NDArray[np.bool_], rng: np.random.Generator
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.bool_]]:
    """A mirror, a roll of up to +-6 degrees (the boat rocks), a zoom of 1 to 1.6 and a
    shift that moves the horizon up or down: one affine map for pixels and labels alike."""
    if rng.random() < 0.5:
        image, water = image[:, ::-1], water[:, ::-1]
    h, w = water.shape
    scale = rng.uniform(1.0, 1.6)
    matrix = cv2.getRotationMatrix2D((w / 2, h / 2), rng.uniform(-6.0, 6.0), scale)
    matrix[0, 2] += rng.uniform(-0.5, 0.5) * (scale - 1.0) * w
    matrix[1, 2] += rng.uniform(-0.5, 0.5) * (scale - 1.0) * h + rng.uniform(-0.08, 0.08) * h
    border = cv2.BORDER_REFLECT_101
    moved = cv2.warpAffine(
        np.ascontiguousarray(image), matrix, (w, h), flags=cv2.INTER_LINEAR, borderMode=border
    )
    labels = cv2.warpAffine(
        np.ascontiguousarray(water, dtype=np.uint8),
        matrix,
        (w, h),
        flags=cv2.INTER_NEAREST,
        borderMode=border,
    )
    return moved.astype(np.float32), labels.astype(bool)


def cutmix(
    a: tuple[npt.NDArray[np.float32], npt.NDArray[np.bool_]],
    b: tuple[npt.NDArray[np.float32], npt.NDArray[np.bool_]],
    rng: np.random.Generator,
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.bool_]]:
    """A box of b (a quarter to a half of the image's side lengths) pasted into a, its
    exposure scaled by a random multiplier, labels pasted with it."""
    image, water = a[0].copy(), a[1].copy()
    h, w = water.shape
    bh, bw = round(h * rng.uniform(0.25, 0.5)), round(w * rng.uniform(0.25, 0.5))
    y, x = int(rng.integers(0, h - bh + 1)), int(rng.integers(0, w - bw + 1))
    exposure = rng.uniform(0.5, 1.5)
    image[y : y + bh, x : x + bw] = np.clip(b[0][y : y + bh, x : x + bw] * exposure, 0, 1)
    water[y : y + bh, x : x + bw] = b[1][y : y + bh, x : x + bw]
    return image, water


def _sample(
    examples: list[Example], i: int, rng: np.random.Generator
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.bool_]]:
    def prepared(e: Example) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.bool_]]:
        image, water = _geometry(e.image.astype(np.float32) / 255.0, e.water, rng)
        if rng.random() < 0.4:
            image = _chop(image, water, rng)
        return _jitter(image, rng), water

    other = int(rng.integers(0, len(examples)))
    return cutmix(prepared(examples[i]), prepared(examples[other]), rng)


def _to_tensor(images: list[npt.NDArray[np.float32]]) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(np.stack(images).transpose(0, 3, 1, 2)))


def segmentation_loss(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Cross-entropy plus one minus the soft water IoU of the batch: the metric itself, made
    differentiable, so that the thin horizon band counts as much as it does in the score."""
    water = logits.softmax(dim=1)[:, 1]
    truth = (target == 1).float()
    overlap = (water * truth).sum()
    soft_iou = overlap / (water.sum() + truth.sum() - overlap + 1.0)
    return F.cross_entropy(logits, target) + (1.0 - soft_iou)


def iou(predicted: npt.NDArray[np.bool_], truth: npt.NDArray[np.bool_]) -> float:
    """Water IoU: n_tp / (n_g + n_p - n_tp); 1.0 when neither has water."""
    tp = int(np.count_nonzero(predicted & truth))
    union = int(np.count_nonzero(truth)) + int(np.count_nonzero(predicted)) - tp
    return 1.0 if union == 0 else tp / union


@torch.no_grad()
def probabilities(
    model: WaterSegNet,
    images: list[npt.NDArray[np.uint8]],
    scales: Iterable[float] = DEFAULT_SCALES,
) -> list[npt.NDArray[np.float32]]:
    """The water probability of each image, at its size: the mean over the scales."""
    model.eval()

    def run(image: npt.NDArray[np.uint8]) -> npt.NDArray[np.float32]:
        logits = model(_to_tensor([image.astype(np.float32) / 255.0]))
        water: npt.NDArray[np.float32] = logits.softmax(dim=1)[0, 1].numpy()
        return water

    chosen = tuple(scales)
    return [averaged(run, image, chosen) for image in images]


def predict(
    model: WaterSegNet,
    images: list[npt.NDArray[np.uint8]],
    scales: Iterable[float] = DEFAULT_SCALES,
) -> list[npt.NDArray[np.bool_]]:
    return [p > 0.5 for p in probabilities(model, images, scales)]


def evaluate(
    model: WaterSegNet, examples: list[Example], scales: Iterable[float] = DEFAULT_SCALES
) -> dict[str, float]:
    """Water IoU of each example."""
    masks = predict(model, [e.image for e in examples], scales)
    return {e.name: iou(m, e.water) for e, m in zip(examples, masks, strict=True)}


def _save(path: Path, payload: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save(payload, tmp)
    os.replace(tmp, path)


def train(
    examples: list[Example],
    validation: list[Example],
    config: TrainConfig,
    out_dir: Path,
    progress: Callable[[int, int, float], None] | None = None,
    resume: bool = False,
) -> tuple[WaterSegNet, list[dict[str, float]]]:
    """Train; a checkpoint after every epoch (`checkpoint.pt`, resumable) and the model with
    the best validation IoU (`model.pt`). The history: loss and IoU per epoch."""
    if not examples:
        raise ValueError("no training images: give at least one folder with images")
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    model = WaterSegNet(config.model)
    per_image = np.array(
        [
            config.cutmix_per_image * (config.labelled_weight if e.source == "wasr" else 1)
            for e in examples
        ]
    )
    steps_per_epoch = math.ceil(int(per_image.sum()) / config.batch)
    total = steps_per_epoch * config.epochs
    if config.max_steps is not None:
        total = min(total, config.max_steps)
    optimiser = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=1e-4)
    schedule = torch.optim.lr_scheduler.OneCycleLR(optimiser, config.lr, total_steps=total)
    history: list[dict[str, float]] = []
    start_epoch, step, best = 0, 0, -math.inf  # the best model's score: val IoU, or -loss
    checkpoint = out_dir / "checkpoint.pt"
    if resume and checkpoint.exists():
        state = torch.load(checkpoint, weights_only=False)
        model.load_state_dict(state["model"])
        optimiser.load_state_dict(state["optimiser"])
        schedule.load_state_dict(state["schedule"])
        start_epoch, step, history = state["epoch"], state["step"], state["history"]
        best = state.get("best", -math.inf)
        rng = np.random.default_rng([config.seed, start_epoch])
    for epoch in range(start_epoch, config.epochs):
        if step >= total:  # resumed after the last step: nothing left to do
            break
        model.train()
        order = np.repeat(np.arange(len(examples)), per_image)
        rng.shuffle(order)
        began = time.perf_counter()
        losses: list[float] = []
        for k in range(0, len(order), config.batch):
            if step >= total:
                break
            losses.append(_step(model, examples, order[k : k + config.batch], rng, optimiser))
            schedule.step()
            step += 1
            if progress is not None:
                progress(step, total, losses[-1])
        scores = evaluate(model, validation, config.scales) if validation else {}
        record = {
            "epoch": epoch + 1,
            "loss": float(np.mean(losses)) if losses else math.nan,
            "val_iou": float(np.mean(list(scores.values()))) if scores else math.nan,
            "seconds": time.perf_counter() - began,
        }
        history.append(record)
        score = record["val_iou"] if scores else -record["loss"]
        if score > best:  # the best model first: a checkpoint never claims one not saved
            best = score
            _save(out_dir / "model.pt", {"model": model.state_dict(), "config": asdict(config)})
        _save(
            checkpoint,
            {
                "model": model.state_dict(),
                "optimiser": optimiser.state_dict(),
                "schedule": schedule.state_dict(),
                "epoch": epoch + 1,
                "step": step,
                "history": history,
                "best": best,
                "config": asdict(config),
            },
        )
        if step >= total:
            break
    (out_dir / "history.json").write_text(json.dumps(history, indent=1), encoding="utf-8")
    best_state = torch.load(out_dir / "model.pt", weights_only=False)
    model.load_state_dict(best_state["model"])
    return model, history


def _step(
    model: WaterSegNet,
    examples: list[Example],
    indices: npt.NDArray[np.intp],
    rng: np.random.Generator,
    optimiser: torch.optim.Optimizer,
) -> float:
    """One optimiser step on a batch of augmented samples of `examples`: its loss."""
    batch = [_sample(examples, int(i), rng) for i in indices]
    images = _to_tensor([b[0] for b in batch])
    target = torch.from_numpy(np.stack([b[1] for b in batch]).astype(np.int64))
    loss = segmentation_loss(model(images), target)
    optimiser.zero_grad()
    loss.backward()  # type: ignore[no-untyped-call]
    optimiser.step()
    return float(loss.item())


def plot_history(history: list[dict[str, float]], out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    epochs = [h["epoch"] for h in history]
    fig, ax = plt.subplots(figsize=(6, 3.6))
    ax.plot(epochs, [h["loss"] for h in history], "o-", color="#d35400", label="training loss")
    ax.set_xlabel("epoch")
    ax.set_ylabel("cross-entropy")
    ax2 = ax.twinx()
    ax2.plot(epochs, [h["val_iou"] for h in history], "s-", color="#1f77b4", label="water IoU")
    ax2.set_ylabel("validation water IoU")
    ax2.set_ylim(0, 1)
    fig.legend(loc="center right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


FoldProgress = Callable[[str, int, int], None]


@dataclass(frozen=True)
class Fold:
    """One image held out: the water IoU of the fold's model on it, and its mask, as the
    network drew it and refined to the image's edges (`refine.refine`)."""

    name: str
    iou: float
    predicted: npt.NDArray[np.bool_]
    refined_iou: float
    refined: npt.NDArray[np.bool_]


def _score(model: WaterSegNet, held: Example, scales: tuple[float, ...]) -> Fold:
    probability = probabilities(model, [held.image], scales)[0]
    mask, refined = probability > 0.5, refine(held.image, probability)
    return Fold(held.name, iou(mask, held.water), mask, iou(refined, held.water), refined)


class _Relay:
    """Stands in for the pool's queue when folds run in this process."""

    def __init__(self, progress: FoldProgress | None) -> None:
        self.progress = progress

    def put(self, item: tuple[str, int, int]) -> None:
        if self.progress is not None:
            self.progress(*item)


def _run_fold(
    held: Example,
    rest: list[Example],
    config: TrainConfig,
    out_dir: Path,
    threads: int,
    steps: Any,  # anything with put((name, step, total)): a manager's queue or a _Relay
) -> Fold:
    torch.set_num_threads(threads)

    def report(step: int, total: int, _loss: float) -> None:
        if step % 10 == 0 or step == total:
            steps.put((held.name, step, total))

    # No validation: nothing about the held image steers the fold (no best-epoch choice).
    # `resume` makes a fold that was cut off go on from its last epoch.
    model, _ = train(rest, [], config, out_dir, report, resume=True)
    return _score(model, held, config.scales)


def held_out(examples: list[Example], only: Iterable[str] | None = None) -> list[Example]:
    """The images leave-one-out holds out: every WaSR-labelled one, or those named in
    `only` (folder/stem); a ValueError names what is missing."""
    labelled = [e for e in examples if e.source == "wasr"]
    if not labelled:
        raise ValueError("leave-one-out needs images with WaSR masks (image_K + wasr_mask_K)")
    if only is None:
        return labelled
    wanted = set(only)
    unknown = sorted(wanted - {e.name for e in labelled})
    if unknown:
        raise ValueError(
            f"no WaSR-labelled image {unknown[0]!r} to hold out; the folds are "
            + ", ".join(e.name for e in labelled)
        )
    return [e for e in labelled if e.name in wanted]


def leave_one_out(
    examples: list[Example],
    config: TrainConfig,
    out_dir: Path,
    jobs: int = 1,
    threads: int = 1,
    progress: FoldProgress | None = None,
    only: Iterable[str] | None = None,
) -> list[Fold]:
    """Hold out each WaSR-labelled image in turn (or only those named in `only`), train on
    everything else, and score the model on the image it never saw. Folds run `jobs` at a
    time in their own processes (one fold per core on a small machine), each in
    `out_dir/<image>` with its checkpoints."""
    labelled = held_out(examples, only)
    folds = [
        (held, [e for e in examples if e.name != held.name], out_dir / held.name.replace("/", "_"))
        for held in labelled
    ]
    if jobs == 1:
        relay = _Relay(progress)
        return [
            _run_fold(held, rest, config, fold_dir, threads, relay)
            for held, rest, fold_dir in folds
        ]
    context = multiprocessing.get_context("spawn")  # torch's thread pools do not survive fork
    with context.Manager() as manager, ProcessPoolExecutor(jobs, mp_context=context) as pool:
        steps = manager.Queue()
        futures: list[Future[Fold]] = [
            pool.submit(_run_fold, held, rest, config, fold_dir, threads, steps)
            for held, rest, fold_dir in folds
        ]
        relay = _Relay(progress)
        while not all(f.done() for f in futures) or not steps.empty():
            try:
                relay.put(steps.get(timeout=0.5))
            except queue.Empty:
                continue
        return [f.result() for f in futures]


def export_onnx(
    model: WaterSegNet,
    path: Path,
    size: tuple[int, int] = (320, 240),
    info: dict[str, Any] | None = None,
) -> Path:
    """Write the model as ONNX (input "image": N x 3 x H x W RGB in [0, 1]; output "logits"),
    with `info` beside it as JSON."""
    path.parent.mkdir(parents=True, exist_ok=True)
    width, height = size
    dummy = torch.rand(1, 3, height, width)
    tmp = path.with_name(f".{path.name}.tmp")
    torch.onnx.export(
        model.eval(),
        (dummy,),
        str(tmp),
        input_names=["image"],
        output_names=["logits"],
        dynamic_axes={
            "image": {0: "batch", 2: "height", 3: "width"},
            "logits": {0: "batch", 2: "height", 3: "width"},
        },
        opset_version=17,
        dynamo=False,
    )
    tmp.replace(path)
    meta = {"input_size": [width, height], "classes": ["non-water", "water"], **(info or {})}
    path.with_suffix(".json").write_text(json.dumps(meta, indent=1) + "\n", encoding="utf-8")
    return path
