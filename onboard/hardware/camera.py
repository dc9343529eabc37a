"""Camera frames (and depth, when there is any) from any source OpenCV can open.

`CameraSource("rtsp://...")`, `CameraSource(0)` (a V4L2 device), `CameraSource("clip.mp4")`
or `CameraSource("frames/%05d.jpg")` (an image sequence) all give RGB frames; a depth source
(16-bit PNGs in millimetres, as stereo and RGB-D cameras write them) may run beside it, frame
for frame, for the waterline's projection to 3-D.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

__all__ = ["CameraSource", "Frame"]


@dataclass(frozen=True)
class Frame:
    index: int
    rgb: npt.NDArray[np.uint8]
    depth_m: npt.NDArray[np.float64] | None = None  # metres; NaN where there is no depth


class CameraSource:
    def __init__(self, source: str | int, depth: str | None = None) -> None:
        self.capture = cv2.VideoCapture(source)
        if not self.capture.isOpened():
            raise OSError(
                f"{source!r}: OpenCV cannot open it (a device number, a file, an image "
                "pattern such as frames/%05d.jpg, or a stream URL)"
            )
        self.depth = None
        if depth is not None:
            self.depth = cv2.VideoCapture(depth, cv2.CAP_IMAGES)
            if not self.depth.isOpened():
                raise OSError(f"{depth!r}: no depth images there (16-bit PNG, millimetres)")
            self.depth.set(cv2.CAP_PROP_CONVERT_RGB, 0)
        self.index = 0

    def read(self) -> Frame | None:
        """The next frame, or None at the end of a file or sequence."""
        ok, bgr = self.capture.read()
        if not ok:
            return None
        depth_m = None
        if self.depth is not None:
            ok_d, raw = self.depth.read()
            if ok_d:
                mm = raw.astype(np.float64) if raw.ndim == 2 else raw[..., 0].astype(np.float64)
                depth_m = np.where(mm > 0, mm / 1000.0, np.nan)
        frame = Frame(self.index, np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)), depth_m)
        self.index += 1
        return frame

    def __iter__(self) -> Iterator[Frame]:
        while (frame := self.read()) is not None:
            yield frame

    def close(self) -> None:
        self.capture.release()
        if self.depth is not None:
            self.depth.release()
