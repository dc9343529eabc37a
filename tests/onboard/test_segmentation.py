"""Water segmentation: the network's layout, auto-labels against WaSR, CutMix, a few
training steps end to end with a checkpoint and resume, ONNX equal to torch."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from onboard.perception.segmentation.autolabel import auto_label, water_score
from onboard.perception.segmentation.model import ModelConfig, WaterSegNet
from onboard.perception.segmentation.runtime import DEFAULT_MODEL, WaterSegmenter, export_onnx
from onboard.perception.segmentation.train import (
    TrainConfig,
    cutmix,
    evaluate,
    iou,
    load_examples,
    split_hardest,
    train,
)

WASR = Path(__file__).resolve().parents[1] / "fixtures" / "maritime" / "wasr_examples"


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


def test_bad_frames_and_missing_models_are_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="voyageur perception train"):
        WaterSegmenter(tmp_path / "nothing.onnx")
    if DEFAULT_MODEL.exists():
        with pytest.raises(ValueError, match="RGB uint8"):
            WaterSegmenter().predict(np.zeros((10, 10), np.float32))
    with pytest.raises(ValueError, match="not a folder"):
        load_examples([tmp_path / "missing"])


@pytest.mark.skipif(not DEFAULT_MODEL.exists(), reason="no shipped model in this checkout")
def test_the_shipped_model_finds_the_water_in_real_images_it_never_saw(wasr_examples):
    segmenter = WaterSegmenter()
    scores = [iou(segmenter.predict(e.image), e.water) for e in wasr_examples]
    # Trained on a harbour sequence only; these open-water images are new to it (0.78-0.86
    # when it was shipped). A retrained model must not fall below that.
    assert min(scores) > 0.75, scores
