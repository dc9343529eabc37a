"""The segmentation network on the boat: ONNX export, and inference with onnxruntime.

`WaterSegmenter` takes camera frames of any size (RGB, uint8), runs the model at its input
size (320 x 240 by default) on one CPU thread and returns the water mask at the frame's size,
for the waterline tracker. Without a path it loads the model shipped in the package,
trained by `voyageur perception train` (its figures are in `default_model.json`). The model's
JSON names the test-time scales it was scored with (`scales.py`); a model without them runs
once, at its input size.

On the Jetson the same ONNX file goes through TensorRT:
`trtexec --onnx=default_model.onnx --fp16 --saveEngine=water.engine` and onnxruntime's
`TensorrtExecutionProvider` (or the engine directly); nothing else changes.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from onboard.perception.segmentation.refine import refine
from onboard.perception.segmentation.scales import averaged, check_scales

__all__ = ["DEFAULT_MODEL", "WaterSegmenter", "model_info"]

DEFAULT_MODEL = Path(str(resources.files("onboard.perception.segmentation") / "default_model.onnx"))


def model_info(path: Path = DEFAULT_MODEL) -> dict[str, Any]:
    meta = path.with_suffix(".json")
    info: dict[str, Any] = json.loads(meta.read_text(encoding="utf-8")) if meta.exists() else {}
    return info


class WaterSegmenter:
    """`refine=True` snaps each mask to the frame's colour edges (`refine.refine`): better
    masks on water the network never saw, for tens of milliseconds more per frame. `scales`
    overrides the test-time scales the model's JSON names."""

    def __init__(
        self,
        path: Path | None = None,
        threads: int = 1,
        refine: bool = False,
        scales: Sequence[float] | None = None,
    ) -> None:
        import onnxruntime as ort

        self.path = Path(path) if path is not None else DEFAULT_MODEL
        if not self.path.exists():
            raise FileNotFoundError(
                f"{self.path}: no segmentation model there; train one with "
                "`voyageur perception train` or leave the path out for the shipped model"
            )
        options = ort.SessionOptions()
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
        self.session = ort.InferenceSession(
            str(self.path), options, providers=["CPUExecutionProvider"]
        )
        info = model_info(self.path)
        self.size = tuple(info.get("input_size", (320, 240)))
        self.scales = check_scales(scales if scales is not None else info.get("scales", (1.0,)))
        self.refine = refine

    def logits(self, batch: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
        out: npt.NDArray[np.float32] = self.session.run(["logits"], {"image": batch})[0]
        return out

    def probability(self, frame: npt.NDArray[np.uint8]) -> npt.NDArray[np.float32]:
        """The water probability of an RGB frame (H, W, 3), at the network's input size:
        the mean over the test-time scales."""
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise ValueError(
                f"a frame is an RGB uint8 array (H, W, 3); got {frame.dtype} {frame.shape}"
            )
        return averaged(self._probability_at, self._resized(frame), self.scales)

    def _probability_at(self, image: npt.NDArray[np.uint8]) -> npt.NDArray[np.float32]:
        batch = (image.astype(np.float32) / 255.0).transpose(2, 0, 1)[None]
        logits = self.logits(np.ascontiguousarray(batch))[0]
        # Softmax over two classes is the logistic function of their difference.
        margin = np.clip(logits[0] - logits[1], -60.0, 60.0)
        water: npt.NDArray[np.float32] = (1.0 / (1.0 + np.exp(margin))).astype(np.float32)
        return water

    def predict(self, frame: npt.NDArray[np.uint8]) -> npt.NDArray[np.bool_]:
        """The water mask of an RGB frame (H, W, 3), at the frame's size."""
        probability = self.probability(frame)
        if self.refine:
            water = refine(self._resized(frame), probability).astype(np.uint8)
        else:
            water = (probability > 0.5).astype(np.uint8)
        h, w = frame.shape[:2]
        if (w, h) != self.size:
            water = np.asarray(cv2.resize(water, (w, h), interpolation=cv2.INTER_NEAREST))
        mask: npt.NDArray[np.bool_] = water.astype(bool)
        return mask

    def _resized(self, frame: npt.NDArray[np.uint8]) -> npt.NDArray[np.uint8]:
        h, w = frame.shape[:2]
        if (w, h) == self.size:
            return frame
        return np.asarray(cv2.resize(frame, self.size, interpolation=cv2.INTER_AREA), np.uint8)
