"""`voyageur perception`: label, train, evaluate, export and benchmark the water segmentation."""

from __future__ import annotations

import statistics
import time
from pathlib import Path
from typing import Annotated, Any

import typer

from shared.errors import VoyageurError
from voyageur.console import command_group, frame_size, print_json, progress_bar, write_json

__all__ = ["Scales", "app"]

app = command_group("Camera water segmentation: auto-labels, training, evaluation, the waterline.")

Folders = Annotated[
    list[Path],
    typer.Argument(
        help="Folders of on-water camera images (JPEG or PNG; a WaSR mask beside an image is "
        "its label).",
        show_default=False,
    ),
]


def _examples(  # type: ignore[no-untyped-def]
    folders: list[Path], size: tuple[int, int], cache: Path, sam: Path | None = None
):
    from onboard.perception.segmentation.train import load_examples

    if sam is not None:  # a wrong path or a missing package fails now, not mid-way
        from onboard.perception.segmentation.autolabel import sam_generator

        try:
            sam_generator(sam)
        except (FileNotFoundError, RuntimeError) as exc:
            raise VoyageurError(str(exc)) from exc
    try:
        with progress_bar() as bar:
            task = bar.add_task("loading and labelling images", total=None)
            return load_examples(folders, size, cache, lambda _: bar.advance(task), sam)
    except ValueError as exc:
        raise VoyageurError(str(exc)) from exc


def _training_examples(  # type: ignore[no-untyped-def]
    folders: list[Path],
    size: tuple[int, int],
    cache: Path,
    drop_inconsistent: bool,
    sam: Path | None = None,
):
    """The examples to train on, and the auto-labelled frames left out as inconsistent."""
    from onboard.perception.segmentation.train import consistent_auto_labels

    examples = _examples(folders, size, cache, sam)
    return consistent_auto_labels(examples) if drop_inconsistent else (examples, [])


LabelledWeight = Annotated[
    int, typer.Option(min=1, max=1000, help="Samples of a WaSR image per auto-labelled one.")
]
DropInconsistent = Annotated[
    bool,
    typer.Option(
        help="Leave out auto-labels that disagree with their neighbouring frames "
        "(`voyageur perception label` lists them)."
    ),
]
Scales = Annotated[
    list[float] | None,
    typer.Option(
        "--scale",
        min=0.25,
        max=4.0,
        help="A test-time scale (repeat for several): the network runs at its input size "
        "times each, and its water probability is averaged [train, loo: 1 and 1.2; "
        "eval, bench: the model's own].",
    ),
]
Sam = Annotated[
    Path | None,
    typer.Option(
        "--sam",
        help="A Segment Anything checkpoint (sam_vit_b_01ec64.pth, ...): auto-label from its "
        "mask proposals instead of the over-segmentation's (after `pip install -e .[sam]`).",
    ),
]


@app.command("label")
def label(
    folders: Folders,
    out_dir: Annotated[Path, typer.Option(help="Masks (PNG) and a contact sheet.")] = Path(
        "artifacts/segmentation/labels"
    ),
    sam: Sam = None,
) -> None:
    """Auto-label images (water = the proposal maximising area / (height + 1), filtered)."""
    from onboard.perception.segmentation.train import consistent_auto_labels, iou

    examples = _examples(folders, (512, 384), out_dir, sam)
    wasr = [e for e in examples if e.source == "wasr"]
    agreement = {}
    if wasr:
        from onboard.perception.segmentation.autolabel import auto_label

        agreement = {e.name: round(iou(auto_label(e.image, sam=sam), e.water), 4) for e in wasr}
    sheet = _contact_sheet(examples, out_dir / "labels.jpg")
    _, dropped = consistent_auto_labels(examples)
    print_json(
        {
            "images": len(examples),
            "auto_labelled": sum(e.source == "auto" for e in examples),
            "inconsistent_with_their_neighbours": dropped,
            "auto_label_iou_vs_wasr": agreement,
            "contact_sheet": str(sheet),
        }
    )


def _contact_sheet(examples, out: Path, masks=None, columns: int = 6) -> Path:  # type: ignore[no-untyped-def]
    import cv2
    import numpy as np

    tiles = []
    for k, e in enumerate(examples[:24]):
        water = e.water if masks is None else masks[k]
        tile = e.image.copy()
        tile[water] = (0.55 * tile[water] + 0.45 * np.array([40, 120, 255])).astype(np.uint8)
        if masks is not None:  # the label's outline over the prediction, in yellow
            outline, _ = cv2.findContours(
                e.water.astype(np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE
            )
            cv2.drawContours(tile, outline, -1, (255, 220, 0), 1)
        tiles.append(cv2.resize(tile, (256, 192)))
    while len(tiles) % columns:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.hstack(tiles[i : i + columns]) for i in range(0, len(tiles), columns)]
    out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out), cv2.cvtColor(np.vstack(rows), cv2.COLOR_RGB2BGR))
    return out


@app.command("train")
def train_command(
    folders: Folders,
    out_dir: Annotated[Path, typer.Option(help="Checkpoints, model, ONNX, plots.")] = Path(
        "artifacts/segmentation"
    ),
    epochs: Annotated[int, typer.Option(min=1, max=1000)] = 8,
    batch: Annotated[int, typer.Option(min=1, max=256)] = 8,
    lr: Annotated[float, typer.Option(min=1e-6, max=1.0)] = 3e-3,
    size: Annotated[str, typer.Option(help="Training size, WIDTHxHEIGHT.")] = "320x240",
    width: Annotated[float, typer.Option(min=0.125, max=2.0, help="ResNet-18 width.")] = 0.25,
    holdout_share: Annotated[
        float,
        typer.Option(min=0.0, max=0.9, help="Share of the images held out: the hardest ones."),
    ] = 0.15,
    holdout: Annotated[
        list[str] | None, typer.Option(help="Also hold out this image, folder/stem (repeatable).")
    ] = None,
    labelled_weight: LabelledWeight = 10,
    drop_inconsistent: DropInconsistent = False,
    sam: Sam = None,
    max_steps: Annotated[int | None, typer.Option(min=1, help="Stop after this many.")] = None,
    seed: int = 0,
    resume: Annotated[bool, typer.Option(help="Go on from checkpoint.pt.")] = False,
    threads: Annotated[int | None, typer.Option(min=1, help="Torch CPU threads.")] = None,
    scales: Scales = None,
) -> None:
    """Train the water segmentation network with colour jitter and CutMix; export ONNX."""
    import torch

    from onboard.perception.segmentation.model import ModelConfig
    from onboard.perception.segmentation.scales import DEFAULT_SCALES
    from onboard.perception.segmentation.train import (
        TrainConfig,
        evaluate,
        export_onnx,
        plot_history,
        train,
    )

    if threads is not None:
        torch.set_num_threads(threads)
    w, h = frame_size(size, "--size")
    examples, dropped = _training_examples(
        folders, (w, h), out_dir / "labels", drop_inconsistent, sam
    )
    training, validation = _held_out(examples, holdout_share, holdout or [])
    config = TrainConfig(
        epochs=epochs,
        batch=batch,
        lr=lr,
        width=w,
        height=h,
        seed=seed,
        labelled_weight=labelled_weight,
        model=ModelConfig(width=width),
        max_steps=max_steps,
        scales=tuple(scales) if scales else DEFAULT_SCALES,
    )
    with progress_bar(counted=True) as bar:
        task = bar.add_task("training", total=None)

        def report(step: int, total: int, loss: float) -> None:
            bar.update(task, completed=step, total=total, description=f"training, loss {loss:.3f}")

        model, history = train(training, validation, config, out_dir, report, resume=resume)
    scores = evaluate(model, validation, config.scales) if validation else {}
    figure = plot_history(history, out_dir / "training.png")
    info = {
        "trained_on": len(training),
        "labels_left_out": dropped,
        "validation": {k: round(v, 4) for k, v in scores.items()},
        "validation_mean_iou": round(statistics.fmean(scores.values()), 4) if scores else None,
        "epochs": len(history),
        "scales": list(config.scales),
        "config": {
            "epochs": epochs,
            "lr": lr,
            "size": [w, h],
            "width": width,
            "labelled_weight": labelled_weight,
            "seed": seed,
        },
    }
    onnx = export_onnx(model, out_dir / "model.onnx", (w, h), info)
    write_json(out_dir / "report.json", info)
    print_json({**info, "onnx": str(onnx), "plot": str(figure)})


def _held_out(  # type: ignore[no-untyped-def]
    examples, share: float, names: list[str]
):
    """(training, validation): the hardest `share` of the images and those `names`d held
    out; a name that is no image, or nothing left to train on, is one clear line."""
    from onboard.perception.segmentation.train import split_hardest

    known = {e.name for e in examples}
    missing = sorted(set(names) - known)
    if missing:
        raise VoyageurError(
            f"--holdout {', '.join(missing)}: no such image; names look like "
            f"{next(iter(sorted(known)))}"
        )
    training, validation = split_hardest(examples, share, set(names))
    if not training:
        raise VoyageurError("every image is held out; lower --holdout-share")
    return training, validation


@app.command("eval")
def eval_command(
    folders: Folders,
    model: Annotated[
        Path | None, typer.Option(help="ONNX model (default: the shipped one).")
    ] = None,
    out_dir: Annotated[Path, typer.Option(help="Predictions sheet.")] = Path(
        "artifacts/segmentation/eval"
    ),
    refine: Annotated[bool, typer.Option(help="Snap masks to the image's edges.")] = False,
    scales: Scales = None,
) -> None:
    """Water IoU of a model against the labels (WaSR masks, or auto-labels)."""
    from onboard.perception.segmentation.runtime import WaterSegmenter
    from onboard.perception.segmentation.train import iou

    try:
        segmenter = WaterSegmenter(model, refine=refine, scales=scales)
    except FileNotFoundError as exc:
        raise VoyageurError(str(exc)) from exc
    examples = _examples(folders, segmenter.size, out_dir / "labels")
    masks = [segmenter.predict(e.image) for e in examples]
    scores = {e.name: iou(m, e.water) for e, m in zip(examples, masks, strict=True)}
    by_source = {
        source: round(
            statistics.fmean(
                v for e, v in zip(examples, scores.values(), strict=True) if e.source == source
            ),
            4,
        )
        for source in {e.source for e in examples}
    }
    sheet = _contact_sheet(examples, out_dir / "predictions.jpg", masks)
    print_json(
        {
            "model": str(segmenter.path),
            "refined": refine,
            "scales": list(segmenter.scales),
            "mean_iou": by_source,
            "min_iou": round(min(scores.values()), 4),
            "iou": {k: round(v, 4) for k, v in scores.items()},
            "sheet": str(sheet),
        }
    )


@app.command("waterline")
def waterline_command(
    folder: Annotated[
        Path, typer.Argument(help="Consecutive frames, in name order.", show_default=False)
    ],
    model: Annotated[
        Path | None, typer.Option(help="ONNX model for the masks (default: the shipped one).")
    ] = None,
    colour_model: Annotated[
        bool, typer.Option(help="Masks from the auto-labeller instead of the network.")
    ] = False,
    refine_masks: Annotated[
        bool,
        typer.Option(help="Snap the network's masks to the frame's edges, as the Jetson can."),
    ] = False,
    out_dir: Annotated[Path, typer.Option(help="stability.json and figures.")] = Path(
        "artifacts/waterline"
    ),
) -> None:
    """Track the waterline over a sequence; report its temporal stability, with figures."""
    import numpy as np

    from onboard.perception.segmentation.autolabel import auto_label
    from onboard.perception.segmentation.train import read_rgb
    from onboard.perception.waterline import WaterlineTracker, waterline_rows

    frames = sorted(p for p in folder.iterdir() if p.suffix.lower() in {".jpg", ".jpeg", ".png"})
    if len(frames) < 2:
        raise VoyageurError(f"{folder}: a sequence needs at least two frames")
    if colour_model and (refine_masks or model is not None):
        ignored = "--refine-masks" if refine_masks else "--model"
        raise VoyageurError(
            f"--colour-model draws its masks without the network, so {ignored} would do "
            f"nothing; drop {ignored}, or drop --colour-model to track the network's masks"
        )
    segmenter = None
    if not colour_model:
        from onboard.perception.segmentation.runtime import WaterSegmenter

        try:
            segmenter = WaterSegmenter(model, refine=refine_masks)
        except FileNotFoundError as exc:
            raise VoyageurError(f"{exc}; or pass --colour-model") from exc
    tracker = WaterlineTracker()
    raw, filtered, seconds = [], [], []
    last_image = None
    with progress_bar(counted=True) as bar:
        task = bar.add_task("frames", total=len(frames))
        for path in frames:
            image = read_rgb(path)
            water = segmenter.predict(image) if segmenter is not None else auto_label(image)
            began = time.perf_counter()
            raw.append(waterline_rows(water))
            filtered.append(tracker.update(water))
            seconds.append(time.perf_counter() - began)
            last_image = image
            bar.advance(task)
    r, f = np.asarray(raw, dtype=float), np.asarray(filtered)
    report = {
        "frames": len(frames),
        # Named from the segmenter that drew them, so the report cannot claim what it did not do.
        "masks": "auto-labeller (colour model)"
        if segmenter is None
        else "segmentation network" + (", refined" if segmenter.refine else ""),
        "raw_jitter_px": round(float(np.abs(np.diff(r, axis=0)).mean()), 3),
        "filtered_jitter_px": round(float(np.abs(np.diff(f, axis=0)).mean()), 3),
        "raw_jitter_p95_px": round(float(np.percentile(np.abs(np.diff(r, axis=0)), 95)), 2),
        "filtered_jitter_p95_px": round(float(np.percentile(np.abs(np.diff(f, axis=0)), 95)), 2),
        "gated_measurements": tracker.rejected,
        "tracker_ms_per_frame": {
            "median": round(statistics.median(seconds) * 1e3, 2),
            "max": round(max(seconds) * 1e3, 2),
        },
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json(out_dir / "stability.json", report)
    figure = _plot_waterline(r, f, last_image, out_dir / "waterline.png")
    print_json({**report, "figure": str(figure)})


def _plot_waterline(raw, filtered, image, out: Path) -> Path:  # type: ignore[no-untyped-def]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 3.8))
    a.imshow(image)
    cols = np.arange(raw.shape[1])
    a.plot(cols, raw[-1], color="#ffcc00", lw=1, label="raw")
    a.plot(cols, filtered[-1], color="#e74c3c", lw=1.8, label="tracked")
    a.set_title("last frame: waterline")
    a.legend(loc="lower left", fontsize=8)
    a.axis("off")
    b.plot(np.abs(np.diff(raw, axis=0)).mean(axis=1), color="#ffb000", label="raw")
    b.plot(np.abs(np.diff(filtered, axis=0)).mean(axis=1), color="#e74c3c", label="tracked")
    b.set_xlabel("frame")
    b.set_ylabel("mean |row change| (px)")
    b.set_title("temporal stability")
    b.grid(alpha=0.3)
    b.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


@app.command("loo")
def leave_one_out_command(
    folders: Folders,
    out_dir: Annotated[Path, typer.Option(help="One training folder per fold, loo.json.")] = Path(
        "artifacts/segmentation/loo"
    ),
    epochs: Annotated[int, typer.Option(min=1, max=1000)] = 8,
    width: Annotated[float, typer.Option(min=0.125, max=2.0)] = 0.25,
    labelled_weight: LabelledWeight = 10,
    jobs: Annotated[int, typer.Option(min=1, max=64, help="Folds trained at once.")] = 1,
    threads: Annotated[int, typer.Option(min=1, help="Torch CPU threads per fold.")] = 1,
    drop_inconsistent: DropInconsistent = False,
    sam: Sam = None,
    max_steps: Annotated[int | None, typer.Option(min=1)] = None,
    seed: int = 0,
    scales: Scales = None,
    fold: Annotated[
        list[str] | None,
        typer.Option(
            help="Only this fold (repeat for several): the held-out image as folder/stem, "
            "e.g. wasr_examples/image_1. Default: every WaSR-labelled image."
        ),
    ] = None,
) -> None:
    """Leave-one-out water IoU over the WaSR-labelled real images.

    Each is held out in turn, a model trained on everything else, and scored on the image it
    never saw. A cut-off run goes on from each fold's last checkpoint."""
    from onboard.perception.segmentation.model import ModelConfig
    from onboard.perception.segmentation.scales import DEFAULT_SCALES
    from onboard.perception.segmentation.train import TrainConfig, held_out, leave_one_out

    examples, dropped = _training_examples(
        folders, (320, 240), out_dir / "labels", drop_inconsistent, sam
    )
    try:
        labelled = held_out(examples, fold or None)
    except ValueError as exc:
        raise VoyageurError(
            f"{exc} (--fold names one as folder/stem)" if fold else str(exc)
        ) from None
    config = TrainConfig(
        epochs=epochs,
        labelled_weight=labelled_weight,
        seed=seed,
        model=ModelConfig(width=width),
        max_steps=max_steps,
        scales=tuple(scales) if scales else DEFAULT_SCALES,
    )
    with progress_bar(counted=True) as bar:
        tasks = {e.name: bar.add_task(f"fold {e.name}", total=None) for e in labelled}

        def report(name: str, step: int, total: int) -> None:
            bar.update(tasks[name], completed=step, total=total)

        folds = leave_one_out(
            examples, config, out_dir, jobs, threads, report, only=[e.name for e in labelled]
        )
    settings = {
        "epochs": epochs,
        "width": width,
        "labelled_weight": labelled_weight,
        "seed": seed,
        "max_steps": max_steps,
        "scales": list(config.scales),
    }
    report_json = _loo_report(folds, labelled, len(examples) - 1, dropped, settings, out_dir)
    write_json(out_dir / "loo.json", report_json)
    print_json(report_json)


def _loo_report(  # type: ignore[no-untyped-def]
    folds, labelled, trained_on: int, dropped: Any, settings: dict[str, Any], out_dir: Path
) -> dict[str, object]:
    """Each fold's water IoU on its held-out image, network and refined, with a contact
    sheet of the masks (first row the network's, second refined to the images' edges)."""
    scores = {f.name: round(f.iou, 4) for f in folds}
    refined = {f.name: round(f.refined_iou, 4) for f in folds}
    held = {e.name: e for e in labelled}
    shown = [held[f.name] for f in folds]
    sheet = _contact_sheet(
        shown + shown,
        out_dir / "held_out.jpg",
        [f.predicted for f in folds] + [f.refined for f in folds],
        columns=len(folds),
    )
    return {
        "folds": scores,
        "mean_iou": round(statistics.fmean(scores.values()), 4),
        "min_iou": min(scores.values()),
        "refined": {
            "folds": refined,
            "mean_iou": round(statistics.fmean(refined.values()), 4),
            "min_iou": min(refined.values()),
        },
        "trained_on_per_fold": trained_on,
        "labels_left_out": dropped,
        "config": settings,
        "sheet": str(sheet),
    }
