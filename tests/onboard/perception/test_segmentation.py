"""Water segmentation: the network's layout, auto-labels against WaSR, CutMix, a few
training steps end to end with a checkpoint and resume, ONNX equal to torch."""

from __future__ import annotations

import importlib.util
import json
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from onboard.perception.segmentation.autolabel import auto_label, sam_labels, water_score
from onboard.perception.segmentation.model import ModelConfig, WaterSegNet
from onboard.perception.segmentation.refine import RefineParameters, refine
from onboard.perception.segmentation.runtime import DEFAULT_MODEL, WaterSegmenter
from onboard.perception.segmentation.scales import averaged, check_scales
from onboard.perception.segmentation.train import (
    Example,
    TrainConfig,
    _chop,
    _geometry,
    consistent_auto_labels,
    cutmix,
    evaluate,
    export_onnx,
    iou,
    leave_one_out,
    load_examples,
    probabilities,
    split_hardest,
    train,
)
from tests.fixtures import FIXTURES

WASR = FIXTURES / "maritime" / "wasr_examples"


@pytest.fixture(scope="module")
def wasr_examples():
    return load_examples([WASR], (512, 384))


def test_the_encoder_has_torchvision_resnet18_names():
    keys = set(WaterSegNet(ModelConfig(width=1.0)).state_dict())
    for key in (
        "conv1.weight",
        "bn1.running_mean",
        "layer1.0.conv1.weight",
        "layer1.1.bn2.weight",
        "layer2.0.downsample.0.weight",
        "layer2.0.downsample.1.running_var",
        "layer4.1.conv2.weight",
    ):
        assert key in keys
    shapes = WaterSegNet(ModelConfig(width=1.0)).state_dict()
    assert tuple(shapes["layer4.1.conv2.weight"].shape) == (512, 512, 3, 3)
    logits = WaterSegNet().eval()(torch.rand(2, 3, 96, 128))
    assert logits.shape == (2, 2, 96, 128)


def test_iou_is_true_positives_over_the_union():
    truth = np.zeros((4, 4), bool)
    truth[2:] = True
    predicted = np.zeros((4, 4), bool)
    predicted[1:3] = True
    assert iou(predicted, truth) == pytest.approx(4 / (8 + 8 - 4))
    assert iou(truth, truth) == 1.0
    assert iou(np.zeros((2, 2), bool), np.zeros((2, 2), bool)) == 1.0


def test_auto_labels_agree_with_wasr_on_real_images(wasr_examples):
    scores = [iou(auto_label(e.image), e.water) for e in wasr_examples]
    assert min(scores) > 0.9, scores


def test_the_water_score_favours_big_low_masks():
    low, high = np.zeros((100, 100), bool), np.zeros((100, 100), bool)
    low[60:, :] = True
    high[:40, :] = True
    assert water_score(low) > 3 * water_score(high)


def test_cutmix_pastes_labels_with_their_pixels():
    rng = np.random.default_rng(0)
    a = (np.zeros((40, 60, 3), np.float32), np.zeros((40, 60), bool))
    b = (np.full((40, 60, 3), 0.5, np.float32), np.ones((40, 60), bool))
    image, water = cutmix(a, b, rng)
    pasted = image[..., 0] > 0
    assert pasted.any() and (pasted == water).all()
    assert 0.0625 * 0.99 <= water.mean() <= 0.25 * 1.01  # a quarter to a half of each side
    assert len(np.unique(image[pasted])) == 1  # one exposure multiplier for the box


def test_a_labelled_folder_yields_only_its_labelled_images(tmp_path):
    import cv2

    frame = np.zeros((48, 64, 3), np.uint8)
    mask = np.zeros((48, 64, 3), np.uint8)
    mask[24:] = (222, 168, 51)  # WaSR's water colour, in OpenCV's BGR
    cv2.imwrite(str(tmp_path / "image_0.png"), frame)
    cv2.imwrite(str(tmp_path / "mask_0.png"), mask)
    cv2.imwrite(str(tmp_path / "renders.jpg"), frame)  # the renderer's contact sheet
    (example,) = load_examples([tmp_path], (64, 48))
    assert example.source == "render" and example.water[24:].all() and not example.water[:24].any()


def test_auto_labels_that_disagree_with_their_neighbouring_frames_are_left_out():
    frames = []
    for k in range(12):
        water = np.zeros((40, 60), bool)
        water[20 + k // 4 :] = True  # the waterline drifts slowly, as from a moving boat
        frames.append(Example(f"seq/{k:05d}", np.zeros((40, 60, 3), np.uint8), water, "auto"))
    frames[5].water[:] = False
    frames[5].water[30:, :10] = True  # the heuristic took a corner patch for the river
    labelled = Example("wasr/image_1", frames[0].image, ~frames[0].water, "wasr")
    kept, dropped = consistent_auto_labels([*frames, labelled])
    assert dropped == ["seq/00005"]
    assert labelled in kept and len(kept) == 12
    # Unrelated images are not a sequence: nothing is dropped.
    rng = np.random.default_rng(0)
    scattered = [
        Example(f"misc/{k}", frames[0].image, rng.random((40, 60)) < 0.5, "auto") for k in range(9)
    ]
    assert consistent_auto_labels(scattered)[1] == []


def test_geometric_augmentation_moves_labels_with_their_pixels():
    rng = np.random.default_rng(1)
    water = np.zeros((60, 80), bool)
    water[30:] = True
    water[40:50, 10:30] = False  # an obstacle in the water
    image = np.where(water[..., None], 1.0, 0.0).astype(np.float32).repeat(3, axis=-1)
    for _ in range(20):
        moved, labels = _geometry(image, water, rng)
        agree = (moved[..., 0] > 0.5) == labels
        assert agree.mean() > 0.97  # only interpolated edge pixels may disagree
        assert 0.2 < labels.mean() < 0.8


def test_chop_changes_only_the_water():
    rng = np.random.default_rng(2)
    water = np.zeros((60, 80), bool)
    water[25:] = True
    image = np.full((60, 80, 3), 0.5, np.float32)
    out = _chop(image, water, rng)
    assert np.array_equal(out[~water], image[~water])
    assert out[water].std() > 0.01  # troughs and crests
    assert np.array_equal(_chop(image, np.zeros_like(water), rng), image)


def test_a_few_training_steps_end_to_end(tmp_path, wasr_examples):
    small = load_examples([WASR], (128, 96))
    training, validation = split_hardest(small, 0.3)
    assert len(validation) == 1 and len(training) == 2
    config = TrainConfig(
        epochs=2, batch=2, cutmix_per_image=2, labelled_weight=1, width=128, height=96
    )
    steps = []
    model, history = train(
        training, validation, config, tmp_path, lambda s, total, loss: steps.append(loss)
    )
    assert len(history) == 2 and len(steps) == 4
    assert all(np.isfinite(steps))
    assert (tmp_path / "checkpoint.pt").exists() and (tmp_path / "model.pt").exists()
    # Resuming after the last epoch has nothing left to do, and keeps the history.
    _, again = train(training, validation, config, tmp_path, resume=True)
    assert again == history
    # The ONNX export gives the same logits as torch.
    onnx = export_onnx(model, tmp_path / "model.onnx", (128, 96), {"note": "test"})
    segmenter = WaterSegmenter(onnx)
    frame = validation[0].image
    batch = (frame.astype(np.float32) / 255.0).transpose(2, 0, 1)[None]
    with torch.no_grad():
        expected = model.eval()(torch.from_numpy(batch)).numpy()
    assert np.allclose(segmenter.logits(np.ascontiguousarray(batch)), expected, atol=1e-4)
    assert segmenter.predict(wasr_examples[0].image).shape == (384, 512)
    segmenter.size = (256, 192)  # the export takes any frame size, not only its own
    assert segmenter.predict(wasr_examples[0].image).shape == (384, 512)
    assert set(evaluate(model, validation)) == {validation[0].name}
    # An export names no test-time scales unless told: one pass. Over several, the boat's
    # onnxruntime and the training's torch average the same sizes, so the figures of
    # `voyageur perception loo` are those of the masks on the boat.
    assert WaterSegmenter(onnx).scales == (1.0,)
    several = WaterSegmenter(onnx, scales=(1.0, 1.5))
    expected_water = probabilities(model, [frame], (1.0, 1.5))[0]
    assert np.allclose(several.probability(frame), expected_water, atol=1e-4)
    single = probabilities(model, [frame], (1.0,))[0]
    assert not np.allclose(single, expected_water, atol=1e-3)
    export_onnx(model, tmp_path / "scaled.onnx", (128, 96), {"scales": [1.0, 1.5]})
    assert WaterSegmenter(tmp_path / "scaled.onnx").scales == (1.0, 1.5)


def test_test_time_scales_average_the_network_over_sizes():
    image = np.zeros((50, 100, 3), np.uint8)

    def width_over_100(frame):  # a "network" whose answer is the width it was run at
        return np.full(frame.shape[:2], frame.shape[1] / 100, np.float32)

    assert np.all(averaged(width_over_100, image, (1.0,)) == 1.0)
    both = averaged(width_over_100, image, (1.0, 2.0))
    assert both.shape == (50, 100) and np.allclose(both, 1.5)
    assert np.allclose(averaged(width_over_100, image, (0.5, 1.5)), 1.0)
    with pytest.raises(ValueError, match="no test-time scales"):
        check_scales([])
    with pytest.raises(ValueError, match="scale 0 is out of range"):
        check_scales([1.0, 0.0])


def test_leave_one_out_scores_each_labelled_image_with_a_model_that_never_saw_it(tmp_path):
    examples = load_examples([WASR], (64, 48))
    config = TrainConfig(
        batch=2, cutmix_per_image=1, labelled_weight=1, width=64, height=48, max_steps=2
    )
    seen = []
    folds = leave_one_out(examples, config, tmp_path, jobs=2, progress=lambda *a: seen.append(a))
    assert [f.name for f in folds] == [e.name for e in examples]
    for fold, held in zip(folds, examples, strict=True):
        assert fold.predicted.shape == (48, 64)
        assert fold.iou == pytest.approx(iou(fold.predicted, held.water))
        state = torch.load(tmp_path / held.name.replace("/", "_") / "checkpoint.pt")
        assert state["step"] == 2
    assert {name for name, _, _ in seen} == {e.name for e in examples}  # progress per fold
    # A second run finds every fold finished and gives the same answer without training.
    again = leave_one_out(examples, config, tmp_path)
    assert [f.iou for f in again] == [f.iou for f in folds]
    # One fold alone is that fold, and a name that is no fold is named back with the choices.
    alone = leave_one_out(examples, config, tmp_path, only=[examples[1].name])
    assert [(f.name, f.iou) for f in alone] == [(folds[1].name, folds[1].iou)]
    with pytest.raises(ValueError, match="no WaSR-labelled image 'wasr_examples/image_9'"):
        leave_one_out(examples, config, tmp_path, only=["wasr_examples/image_9"])
    with pytest.raises(ValueError, match="WaSR masks"):
        leave_one_out([e for e in examples if False], config, tmp_path)


def test_bad_frames_and_missing_models_are_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="voyageur perception train"):
        WaterSegmenter(tmp_path / "nothing.onnx")
    if DEFAULT_MODEL.exists():
        with pytest.raises(ValueError, match="RGB uint8"):
            WaterSegmenter().predict(np.zeros((10, 10), np.float32))
    with pytest.raises(ValueError, match="not a folder"):
        load_examples([tmp_path / "missing"])


def _label_with_sam(
    checkpoint: Path, out: Path, *, without: tuple[str, ...] = ()
) -> subprocess.CompletedProcess[str]:
    """`voyageur perception label --sam` in a fresh interpreter, in which the modules named
    in `without` cannot be imported (as on a machine that lacks them)."""
    command = ["perception", "label", str(WASR), "--sam", str(checkpoint), "--out-dir", str(out)]
    script = (
        "import sys\n"
        f"sys.modules.update(dict.fromkeys({list(without)!r}))\n"
        "from voyageur.cli import main\n"
        f"main({command!r})\n"
    )
    return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)


def test_a_missing_segment_anything_checkpoint_is_named_before_any_labelling(tmp_path):
    done = _label_with_sam(tmp_path / "sam_vit_b.pth", tmp_path / "labels")
    assert done.returncode != 0
    assert "no such checkpoint" in done.stderr and "sam_vit_b.pth" in done.stderr
    assert "Traceback" not in done.stderr
    assert not (tmp_path / "labels").exists(), "nothing written"


@pytest.mark.parametrize(
    ("without", "says"),
    [
        (("segment_anything",), "pip install -e .[sam]"),
        # segment-anything imports torchvision without declaring it: the message names
        # torchvision, not the package the user has just installed.
        (("torchvision",), "Segment Anything needs torchvision"),
    ],
)
def test_segment_anything_proposals_without_what_they_need_say_how_to_get_it(
    tmp_path, without, says
):
    if without == ("torchvision",) and importlib.util.find_spec("segment_anything") is None:
        pytest.skip("segment-anything is not installed here (the dev extra installs it)")
    checkpoint = tmp_path / "sam_vit_b_01ec64.pth"
    checkpoint.write_bytes(b"\0")
    done = _label_with_sam(checkpoint, tmp_path / "labels", without=without)
    assert done.returncode != 0
    assert says in done.stderr and "leave out --sam" in done.stderr
    assert "Traceback" not in done.stderr
    assert not (tmp_path / "labels").exists(), "nothing written"


def test_segment_anything_masks_become_proposals_that_keep_small_masks_and_split_the_rest():
    # Records as SamAutomaticMaskGenerator.generate gives them: the far lake, a buoy on it, a
    # hill and a mast. The generator left out the sky either side of the mast, and the near
    # water under the bow, which it often does with plain water.
    shape = (10, 12)
    lake, buoy, hill, mast = (np.zeros(shape, bool) for _ in range(4))
    lake[4:7] = True
    buoy[5:7, 3:5] = True
    hill[:4, :3] = True
    mast[:4, 6] = True
    masks = [{"segmentation": m, "area": int(m.sum())} for m in (buoy, lake, hill, mast)]
    labels = sam_labels(masks, shape)

    def one_id(region: np.ndarray) -> int:
        ids = np.unique(labels[region])
        assert ids.size == 1, f"one proposal expected, found {ids}"
        return int(ids[0])

    left_sky, right_sky, near_water = (np.zeros(shape, bool) for _ in range(3))
    left_sky[:4, 3:6] = True
    right_sky[:4, 7:] = True
    near_water[7:] = True
    regions = [buoy, lake & ~buoy, hill, mast, left_sky, right_sky, near_water]
    ids = [one_id(r) for r in regions]
    assert len(set(ids)) == len(regions), "the buoy, each mask and each uncovered piece apart"
    assert np.isin(labels, ids).all(), "every pixel is in one of them"
    # The big, low proposal the water heuristic picks is the near water alone. Had the
    # pixels no mask covers been one proposal, it would have been the sky and the near
    # water together, and the label would have called the sky water.
    scores = {i: water_score(labels == i) for i in ids}
    assert max(scores, key=scores.__getitem__) == one_id(near_water)


def test_loo_trains_only_the_folds_asked_for(tmp_path):
    def loo(*folds: str) -> subprocess.CompletedProcess[str]:
        command = ["perception", "loo", str(WASR), "--out-dir", str(tmp_path)]
        command += ["--epochs", "1", "--max-steps", "1"]
        for fold in folds:
            command += ["--fold", fold]
        return subprocess.run(
            [sys.executable, "-m", "voyageur", *command], capture_output=True, text=True
        )

    done = loo("wasr_examples/image_2")
    assert done.returncode == 0, done.stderr
    assert set(json.loads(done.stdout)["folds"]) == {"wasr_examples/image_2"}
    assert not (tmp_path / "wasr_examples_image_1").exists(), "no other fold was trained"
    refused = loo("wasr_examples/image_9")
    assert refused.returncode != 0 and "--fold" in refused.stderr
    assert "wasr_examples/image_1" in refused.stderr, "the message lists the folds there are"
    assert "Traceback" not in refused.stderr


@pytest.mark.skipif(not DEFAULT_MODEL.exists(), reason="no shipped model in this checkout")
def test_eval_runs_the_network_at_the_scales_asked_for(tmp_path):
    def evaluate_at(*scales: str) -> subprocess.CompletedProcess[str]:
        command = ["perception", "eval", str(WASR), "--out-dir", str(tmp_path)]
        for scale in scales:
            command += ["--scale", scale]
        return subprocess.run(
            [sys.executable, "-m", "voyageur", *command], capture_output=True, text=True
        )

    done = evaluate_at("1", "1.4")
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["scales"] == [1.0, 1.4]
    assert set(report["iou"]) == {f"wasr_examples/image_{k}" for k in (1, 2, 3)}
    refused = evaluate_at("9")
    assert refused.returncode != 0 and "--scale" in refused.stderr
    assert "Traceback" not in refused.stderr


@pytest.mark.skipif(not DEFAULT_MODEL.exists(), reason="no shipped model in this checkout")
def test_waterline_reports_which_masks_it_tracked(tmp_path):
    frames = tmp_path / "frames"
    frames.mkdir()
    for source in sorted((WASR.parent / "sequence").glob("*.jpg"))[:6]:
        shutil.copy(source, frames / source.name)

    def run(*options: str) -> subprocess.CompletedProcess[str]:
        command = ["perception", "waterline", str(frames), "--out-dir", str(tmp_path), *options]
        return subprocess.run(
            [sys.executable, "-m", "voyageur", *command], capture_output=True, text=True
        )

    def track(*options: str) -> dict[str, Any]:
        done = run(*options)
        assert done.returncode == 0, done.stderr
        report: dict[str, Any] = json.loads(done.stdout)
        return report

    network, refined = track(), track("--refine-masks")
    assert network["masks"] == "segmentation network"
    assert refined["masks"] == "segmentation network, refined"
    assert network["frames"] == refined["frames"] == 6
    assert (tmp_path / "waterline.png").is_file()
    assert track("--colour-model")["masks"] == "auto-labeller (colour model)"
    # The colour model has no probability to refine and no network to load: asking for
    # either is a mistake the command names, not a report that claims what it skipped.
    for options in (["--refine-masks"], ["--model", str(DEFAULT_MODEL)]):
        refused = run("--colour-model", *options)
        assert refused.returncode != 0
        assert options[0] in refused.stderr and "Traceback" not in refused.stderr


@pytest.mark.skipif(not DEFAULT_MODEL.exists(), reason="no shipped model in this checkout")
def test_the_shipped_model_finds_the_water_in_real_images(wasr_examples):
    segmenter = WaterSegmenter()
    scores = [iou(segmenter.predict(e.image), e.water) for e in wasr_examples]
    # The shipped model trained on these three (each fold of `voyageur perception loo`, in
    # default_model.json, is the figure for an image a model never saw); 0.97-0.99 when it
    # was shipped. A retrained model must not fall below this.
    assert min(scores) > 0.95, scores
    refined = WaterSegmenter(refine=True)
    snapped = [iou(refined.predict(e.image), e.water) for e in wasr_examples]
    assert min(snapped) > 0.95, snapped
    assert refined.predict(wasr_examples[0].image).shape == (384, 512)
    # The harbour sequence: its auto-labels, where they agree with their neighbours.
    sequence = load_examples([WASR.parent / "sequence"], (320, 240))
    kept, _ = consistent_auto_labels(sequence)
    agreement = [iou(segmenter.predict(e.image), e.water) for e in kept]
    assert float(np.median(agreement)) > 0.85, agreement


def test_refinement_snaps_the_mask_to_the_horizon_and_keeps_sure_obstacles():
    rng = np.random.default_rng(0)
    image = np.empty((120, 160, 3), np.uint8)
    image[:60] = (225, 235, 230)  # hazy sky
    image[60:] = (60, 90, 80)  # water
    image = np.clip(image + rng.normal(0, 3, image.shape), 0, 255).astype(np.uint8)
    probability = np.zeros((120, 160), np.float32)
    probability[52:] = 0.9  # the network's water bleeds 8 rows into the sky ...
    probability[90:100, 40:60] = 0.3  # ... and breaks up on a wave trough
    probability[70:74, 100:104] = 0.01  # a buoy it is sure of, water-coloured here
    truth = np.zeros((120, 160), bool)
    truth[60:] = True
    truth[70:74, 100:104] = False
    water = refine(image, probability)
    # Felzenszwalb keeps a row or two of the blurred edge apart; the bleed is gone.
    assert iou(water, truth) > 0.96 > iou(probability > 0.5, truth) + 0.05
    assert not water[70:74, 100:104].any()
    with pytest.raises(ValueError, match="differ in size"):
        refine(image, probability[:60])


def test_refinement_adds_no_water_to_a_segment_the_network_only_partly_calls_water():
    # A band of hazy hills at the horizon, mostly one segment (its edge rows split off),
    # whose lower rows the network calls water: filling it would add water a boat would
    # sail into.
    rng = np.random.default_rng(1)
    image = np.empty((120, 160, 3), np.uint8)
    image[:50] = (225, 235, 230)  # sky
    image[50:60] = (120, 140, 135)  # hazy hills
    image[60:] = (60, 90, 80)  # water
    image = np.clip(image + rng.normal(0, 3, image.shape), 0, 255).astype(np.uint8)
    probability = np.zeros((120, 160), np.float32)
    probability[50:54] = 0.2  # unsure of the band's upper rows ...
    probability[54:] = 0.9  # ... and calls its lower 6 rows water
    water = refine(image, probability)
    assert not water[:54].any()  # nothing the network called land becomes water
    assert water[62:].all()
    # The old rule (fill at the vote's share) filled the whole band.
    filled = refine(image, probability, RefineParameters(fill=0.5))
    assert filled[51:54].all()
    with pytest.raises(ValueError, match="vote <= fill"):
        RefineParameters(vote=0.6, fill=0.5)


def test_train_writes_a_model_the_segmenter_loads_and_names_a_bad_holdout(tmp_path):
    """`voyageur perception train` as a user runs it: a tiny run ends in an ONNX model with
    its report, and an image to hold out that is not there is named, with what names look
    like."""
    from tests.fixtures.cli import voyageur

    small = ("--epochs", "1", "--max-steps", "2", "--size", "64x48", "--threads", "1")
    done = voyageur("perception", "train", str(WASR), "--out-dir", str(tmp_path), *small)
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["trained_on"] + len(report["validation"]) == 3  # the three WaSR images
    assert report["config"]["size"] == [64, 48]
    segmenter = WaterSegmenter(Path(report["onnx"]))
    frame = np.zeros((48, 64, 3), np.uint8)
    assert segmenter.predict(frame).shape == (48, 64)
    assert json.loads((tmp_path / "report.json").read_text())["epochs"] == 1
    refused = voyageur(
        "perception", "train", str(WASR), "--out-dir", str(tmp_path / "b"), *small,
        "--holdout", "wasr_examples/image_9",
    )  # fmt: skip
    assert refused.returncode == 2
    assert "--holdout wasr_examples/image_9: no such image" in refused.stderr
    assert "wasr_examples/image_" in refused.stderr.split("names look like")[1]
