"""The Jetson's perception node (`voyageur onboard jetson`).

Three loops, each on its own thread and rate, each publishing over Zenoh to the Atom PC:

- camera (5 Hz): a frame from any OpenCV source (with depth when there is a depth source),
  the water segmentation network, the waterline tracker, and its projection into the boat's
  frame (with the depth image, else onto the water plane); published as a `WaterlineScan`
  with the points where obstacles meet the water and the far ends of open columns;
- sonar (20 Hz): the Ping360 swept back and forth across the sector ahead, each beam
  through the detector and its persistence test; published as a `SonarReturn`;
- echosounder (2 Hz): the Ping1D's depth as a `DepthSounding`.

A device that fails is reopened after a pause; the other loops go on. Nothing here keeps the
boat going or stops it: the Atom's local stack decides what to make of missing perception.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from onboard.comms.topics import TOPICS
from onboard.perception.waterline import (
    CameraIntrinsics,
    WaterlineTracker,
    project_on_water,
    project_with_depth,
)
from onboard.rate import RateLoop
from shared.messages import DepthSounding, SonarReturn, WaterlineScan
from shared.zenoh_link import ZenohTls, zenoh_config

__all__ = ["PerceptionNode", "PerceptionOptions"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PerceptionOptions:
    boat: str
    camera: str | None = None  # an OpenCV source: device number, file, image pattern, URL
    depth: str | None = None  # 16-bit depth PNGs (millimetres) beside the camera
    ping360: str | None = None  # udp:HOST:PORT or a serial device
    ping1d: str | None = None
    model: Path | None = None  # None: the shipped segmentation model
    refine_masks: bool = False  # snap masks to the frame's edges (segmentation.refine)
    hfov_deg: float = 80.0
    camera_height_m: float = 0.8
    camera_pitch_rad: float = 0.0
    max_range_m: float = 20.0
    columns: int = 80  # waterline points published per frame
    camera_hz: float = 5.0
    sonar_hz: float = 20.0
    depth_hz: float = 2.0
    sector_deg: float = 120.0
    step_deg: float = 1.8
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    mode: str = "peer"
    retry_s: float = 1.0
    tls_dir: Path | None = None  # the boat's keys: this node speaks as `jetson`


@dataclass
class Counters:
    frames: int = 0
    beams: int = 0
    detections: int = 0
    soundings: int = 0
    errors: dict[str, str] = field(default_factory=dict)


class PerceptionNode:
    def __init__(self, options: PerceptionOptions) -> None:
        if not (options.camera or options.ping360 or options.ping1d):
            raise ValueError("the Jetson needs a sensor: --camera, --ping360 and/or --ping1d")
        self.options = options
        self.counters = Counters()
        self._stop = threading.Event()
        self._began = time.monotonic()
        self.session = zenoh.open(
            zenoh_config(
                list(options.listen),
                list(options.connect),
                options.mode,
                ZenohTls(options.tls_dir, "jetson") if options.tls_dir is not None else None,
            )
        )
        keys = {name: TOPICS[name].expr(options.boat) for name in ("waterline", "sonar", "depth")}
        self.publishers = {name: self.session.declare_publisher(k) for name, k in keys.items()}
        self._threads: list[threading.Thread] = []

    def _now(self) -> float:
        return time.monotonic() - self._began

    # The loops

    def _camera_loop(self) -> None:
        from onboard.hardware.camera import CameraSource
        from onboard.perception.segmentation.runtime import WaterSegmenter

        o = self.options
        assert o.camera is not None
        segmenter = WaterSegmenter(o.model, refine=o.refine_masks)
        tracker = WaterlineTracker()
        loop = RateLoop(o.camera_hz)
        source: CameraSource | None = None
        while not self._stop.is_set():
            loop.wait()
            try:
                if source is None:
                    source = CameraSource(
                        int(o.camera) if o.camera.isdigit() else o.camera, o.depth
                    )
                frame = source.read()
                if frame is None:  # the end of a file or sequence, or a dropped stream
                    source.close()
                    source = None
                    continue
                self._publish_waterline(frame.index, frame.rgb, frame.depth_m, segmenter, tracker)
            except (OSError, ValueError) as exc:
                self._failed("camera", exc)
                source = None

    def _publish_waterline(
        self,
        index: int,
        rgb: np.ndarray[Any, Any],
        depth_m: np.ndarray[Any, Any] | None,
        segmenter: Any,
        tracker: WaterlineTracker,
    ) -> None:
        o = self.options
        tic = time.perf_counter()
        water = segmenter.predict(rgb)
        segmented = time.perf_counter()
        rows = tracker.update(water)
        h, w = water.shape
        k = CameraIntrinsics.from_fov(w, h, math.radians(o.hfov_deg))
        if depth_m is not None:
            pts, obstacle = project_with_depth(rows, np.nan_to_num(depth_m), k, o.max_range_m)
            ahead, left = pts[:, 2], -pts[:, 0]
        else:
            flat, obstacle = project_on_water(
                rows, k, o.camera_height_m, o.camera_pitch_rad, o.max_range_m
            )
            ahead, left = flat[:, 0], flat[:, 1]
        cols = np.linspace(0, w - 1, min(o.columns, w)).round().astype(int)
        bearing = -np.arctan((cols - k.cx) / k.fx)
        far = np.column_stack([o.max_range_m * np.cos(bearing), o.max_range_m * np.sin(bearing)])
        hit = obstacle[cols]
        message = WaterlineScan(
            time_s=self._now(),
            frame_index=index,
            obstacle_points_m=[
                (float(a), float(b)) for a, b in zip(ahead[cols][hit], left[cols][hit], strict=True)
            ],
            free_points_m=[(float(a), float(b)) for a, b in far[~hit]],
            water_fraction=float(water.mean()),
            segment_ms=(segmented - tic) * 1e3,
            track_ms=(time.perf_counter() - segmented) * 1e3,
        )
        self.publishers["waterline"].put(message.model_dump_json().encode())
        self.counters.frames += 1

    def _sonar_loop(self) -> None:
        from onboard.hardware.ping import DeviceError, Ping360Scanner
        from onboard.perception.sonar import SonarSweep, SonarTracker

        o = self.options
        assert o.ping360 is not None
        tracker = SonarTracker()
        loop = RateLoop(o.sonar_hz)
        sweep = SonarSweep(math.radians(o.sector_deg), math.radians(o.step_deg))
        scanner: Ping360Scanner | None = None
        while not self._stop.is_set():
            loop.wait()
            angle = sweep.next_angle()
            try:
                if scanner is None:
                    scanner = Ping360Scanner(o.ping360)
                beam = scanner.scan(angle)
            except (DeviceError, OSError) as exc:
                self._failed("ping360", exc)
                scanner = None
                continue
            obstacle_range_m, clear_to_m = tracker.beam(
                beam.profile, beam.max_range_m, beam.angle_rad
            )
            message = SonarReturn(
                time_s=self._now(),
                angle_rad=beam.angle_rad,
                max_range_m=beam.max_range_m,
                obstacle_range_m=obstacle_range_m,
                clear_to_m=clear_to_m,
            )
            self.publishers["sonar"].put(message.model_dump_json().encode())
            self.counters.beams += 1
            self.counters.detections += obstacle_range_m is not None

    def _depth_loop(self) -> None:
        from onboard.hardware.ping import DeviceError, EchoSounder

        o = self.options
        assert o.ping1d is not None
        loop = RateLoop(o.depth_hz)
        sounder: EchoSounder | None = None
        while not self._stop.is_set():
            loop.wait()
            try:
                if sounder is None:
                    sounder = EchoSounder(o.ping1d)
                depth = sounder.depth()
            except (DeviceError, OSError) as exc:
                self._failed("ping1d", exc)
                sounder = None
                continue
            message = DepthSounding(time_s=self._now(), depth_m=depth)
            self.publishers["depth"].put(message.model_dump_json().encode())
            self.counters.soundings += 1

    def _failed(self, device: str, exc: Exception) -> None:
        if self.counters.errors.get(device) != str(exc):
            log.warning("%s: %s (retrying every %.0f s)", device, exc, self.options.retry_s)
        self.counters.errors[device] = str(exc)
        self._stop.wait(self.options.retry_s)

    # Running

    def start(self) -> None:
        o = self.options
        loops = [
            (o.camera, self._camera_loop, "camera"),
            (o.ping360, self._sonar_loop, "ping360"),
            (o.ping1d, self._depth_loop, "ping1d"),
        ]
        for wanted, target, name in loops:
            if wanted:
                thread = threading.Thread(target=target, name=f"perception-{name}", daemon=True)
                thread.start()
                self._threads.append(thread)

    def run(self, max_wall_s: float | None = None) -> dict[str, Any]:
        """Run until stopped (Ctrl-C, SIGTERM) or `max_wall_s`; what was published."""
        self.start()
        try:
            self._stop.wait(max_wall_s)
        except KeyboardInterrupt:
            pass
        finally:
            self.close()
        c = self.counters
        return {
            "frames": c.frames,
            "beams": c.beams,
            "detections": c.detections,
            "soundings": c.soundings,
            "errors": c.errors,
            "wall_s": round(self._now(), 1),
        }

    def close(self) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=5.0)
        for publisher in self.publishers.values():
            publisher.undeclare()  # type: ignore[no-untyped-call]
        self.session.close()  # type: ignore[no-untyped-call]
