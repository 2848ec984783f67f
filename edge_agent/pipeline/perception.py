"""Perception: frames in, tracked lane boundaries in the vehicle frame out (one FramePerception per frame).

The composition of the stages, in one place:

    frame ─► detector ─► boundaries (vehicle frame, confidence) ─► threshold ─► tracker ─► FramePerception

- ``classical`` (default, no weights): candidates of the last ``accumulate_frames`` frames are pooled
  (dashes fill in as the car moves; the pooling spans 0.1 s, too short for the boundaries to move
  sideways noticeably).  Every ``full_search_every`` frames a full search (with the previous road shape
  as a prior) looks for boundaries away from the tracked ones; on the other frames the tracks are
  refitted to the points around them (:mod:`edge_agent.pipeline.guided`) and the refits go to the
  tracker as arrays that already know their track.  Frames are therefore tracked one by one.
- ``onnx``: an injected session and its card (:class:`OnnxLaneDetector`), ``batch_size`` frames per run;
  each decoded lane is projected to the road and fitted (:mod:`edge_agent.pipeline.ground_fit`).

Detections below ``detection_threshold`` (0.75 by default, as the thesis) are dropped before tracking.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
import numpy.typing as npt

from edge_agent.errors import ConfigError
from edge_agent.geo.camera import CameraModel
from edge_agent.pipeline.birdseye import FULL_RANGE, Roi
from edge_agent.pipeline.boundary_set import Fitted, to_boundaries
from edge_agent.pipeline.candidates import Candidates
from edge_agent.pipeline.detect_classical import ClassicalConfig, ClassicalDetector
from edge_agent.pipeline.fill_in import road_shape
from edge_agent.pipeline.ground_fit import lanes_to_boundaries
from edge_agent.pipeline.guided import MEASUREMENT_COLUMNS, Refits, refit
from edge_agent.pipeline.onnx.card import ModelCard
from edge_agent.pipeline.onnx.detector import OnnxLaneDetector, SessionLike
from edge_agent.pipeline.parabola import classify_line_type, curvature_weight
from edge_agent.pipeline.tracker import LaneTracker, TrackerConfig
from edge_agent.pipeline.types import FramePerception, ParabolicBoundary

Image = npt.NDArray[np.uint8]
FrameInput = tuple[int, float, Image]  # (frame index, time in s, BGR or, classical, luma image)
_CONFIDENCE = MEASUREMENT_COLUMNS.index("confidence")


@dataclass(frozen=True)
class PerceptionConfig:
    detector: Literal["classical", "onnx"] = "classical"
    roi: Roi = field(default_factory=Roi)
    detection_threshold: float = 0.75
    batch_size: int = 1
    accumulate_frames: int = 3
    full_search_every: int = 10  # classical: frames between full searches; in between, fit around the tracks
    noise_every: int = 10  # classical: frames between measurements of the image noise (detection thresholds)
    detect_every: int = 1  # classical: detect on every n-th frame only; the others report the tracks' prediction
    # classical: black and white of single-channel (luma) frames; a decoder's own luma plane is 16..235
    # (VideoSource.luma_levels tells).  BGR frames are always 0..255.
    luma_levels: tuple[int, int] = FULL_RANGE
    classical: ClassicalConfig = field(default_factory=ClassicalConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    seed: int = 0

    def __post_init__(self) -> None:
        if self.detector not in ("classical", "onnx"):
            raise ConfigError(f"detector must be classical or onnx, got {self.detector!r}")
        if not 0.0 <= self.detection_threshold <= 1.0:
            raise ConfigError(f"detection threshold {self.detection_threshold} is outside 0..1")
        if (
            min(self.batch_size, self.accumulate_frames, self.full_search_every, self.noise_every, self.detect_every)
            < 1
        ):
            raise ConfigError("batch size and accumulated frames must be at least 1")


@dataclass(frozen=True)
class _Refit:
    """The guided refit of one frame, with the tracker rows its boundaries belong to."""

    tracks: npt.NDArray[np.int64]
    refits: Refits

    def boundaries(self) -> list[ParabolicBoundary]:
        return self.refits.boundaries()


class Perception:
    """Stateful over one recording: feed frames in order (``run`` or ``step``)."""

    def __init__(
        self,
        camera: CameraModel,
        config: PerceptionConfig | None = None,
        *,
        session: SessionLike | None = None,
        card: ModelCard | None = None,
    ) -> None:
        self.camera = camera
        self.config = config or PerceptionConfig()
        self._rng = np.random.default_rng(self.config.seed)
        self._frame_rng = self._rng
        self.tracker = LaneTracker(self.config.tracker)
        self._pool: deque[Candidates] = deque(maxlen=self.config.accumulate_frames)
        self._shape: tuple[float, float, float] | None = None
        self._frames_seen = 0  # frames detected
        self._offered = 0  # frames offered (detected or not)
        self._classical: ClassicalDetector | None = None
        self._onnx: OnnxLaneDetector | None = None
        if self.config.detector == "onnx":
            if session is None or card is None:
                raise ConfigError("the onnx detector needs a model session and its card")
            self._onnx = OnnxLaneDetector(session, card, self.config.batch_size)
        else:
            classical = replace(self.config.classical, roi=self.config.roi, luma_levels=self.config.luma_levels)
            self._classical = ClassicalDetector(camera, classical)

    # ------------------------------------------------------------------ frames
    @property
    def takes_luma(self) -> bool:
        """Whether single-channel luma frames will do (the classical detector reads brightness only):
        a video source can then skip the decoder's colour conversion."""
        return self._classical is not None

    def _check(self, image: Image) -> None:
        luma = image.ndim == 2 and self.takes_luma
        if not luma and (image.ndim != 3 or image.shape[2] != 3):
            need = "a BGR or a luma frame" if self.takes_luma else "a BGR frame"
            raise ConfigError(f"expected {need}, got an array of shape {image.shape}")
        if image.shape[:2] != (self.camera.height, self.camera.width):
            raise ConfigError(
                f"frame is {image.shape[1]}x{image.shape[0]} px but the camera file describes "
                f"{self.camera.width}x{self.camera.height} px"
            )

    def detect(self, images: list[Image]) -> list[list[ParabolicBoundary] | None]:
        """Per-frame detections (vehicle frame), before thresholding and tracking; None: frame skipped."""
        for image in images:
            self._check(image)
        if self._onnx is not None:
            fit = self.config.classical.fit
            return [
                lanes_to_boundaries(self.camera, lanes, self.config.roi, fit, self._rng)
                for lanes in self._onnx.detect(images)
            ]
        out: list[list[ParabolicBoundary] | None] = []
        for image in images:
            found = self._classical_frame(image)
            out.append(found.boundaries() if isinstance(found, _Refit) else found)
        return out

    def _classical_frame(self, image: Image, index: int | None = None) -> list[ParabolicBoundary] | _Refit | None:
        """One frame of the classical detector: boundaries (full search), refits of the tracks, or None
        (a frame ``detect_every`` skips).

        The full search's random draws depend on the frame (its ``index``, else the count of frames
        offered) and the seed only, not on the searches before: a recording resumed in the middle
        draws what an uninterrupted run drew for the same frame.
        """
        assert self._classical is not None
        self._frame_rng = np.random.default_rng([self.config.seed, self._offered if index is None else index])
        if self._offered % self.config.detect_every != 0:
            self._offered += 1
            return None
        self._offered += 1
        reuse = self._frames_seen % self.config.noise_every != 0
        self._pool.append(self._classical.candidates(image, reuse_noise=reuse))
        pooled = Candidates.concatenate(list(self._pool))
        found = self._fit(pooled)
        self._frames_seen += 1
        return found

    def _fit(self, pooled: Candidates) -> list[ParabolicBoundary] | _Refit:
        """A full search every ``full_search_every`` frames (or with nothing tracked), else a guided refit.

        With tracks, a full search refits them as the guided refit does, and searches the points away
        from them for new boundaries (the tracked ones act as known boundaries of the lane-width prior).
        The solid/dashed classification is only needed now and then (the tracker votes over frames),
        so it runs on the full-search frames only.
        """
        assert self._classical is not None
        det = self._classical
        predicted, rows = self.tracker.predicted_with_rows(min_hits=1)
        full = self._frames_seen % self.config.full_search_every == 0 or self.tracker.n_confirmed == 0
        fit_cfg = det.config.fit
        pts = det.point_set(pooled)
        if not len(predicted):
            fits = det.fit_supported(pooled, self._frame_rng, self._shape)
            if fits and det.last_shape is not None:
                self._shape = det.last_shape
            return to_boundaries(fits, det.config.boundary_set, sigma=det.row_sigma)
        corridor, cw = det.config.search.corridor, curvature_weight(fit_cfg)
        refits = refit(pts, predicted, fit_cfg, corridor, cw, det.config.boundary_set, det.row_sigma)
        if not full:
            return _Refit(rows[refits.rows], refits)
        supports = refits.supports(pts)
        known = [Fitted(m[2::-1].copy(), support) for m, support in zip(refits.measurements, supports, strict=True)]
        lateral = (predicted[:, 0:1] * pts.x + predicted[:, 1:2]) * pts.x + predicted[:, 2:3]
        free = np.abs(pts.y - lateral).min(axis=0) >= corridor
        new = det.fit_supported(pooled.subset(free), self._frame_rng, self._shape, known=known)
        self._shape = road_shape(known, self._shape or (0.0, 0.0, 0.0))
        tracked = [
            replace(b, line_type=classify_line_type(support))
            for b, support in zip(refits.boundaries(), supports, strict=True)
        ]
        return tracked + to_boundaries(new, det.config.boundary_set, sigma=det.row_sigma)

    def step(self, index: int, t: float, image: Image) -> FramePerception:
        if self._classical is None:
            return self._track(index, t, self.detect([image])[0])
        self._check(image)
        found = self._classical_frame(image, index)
        if not isinstance(found, _Refit):
            return self._track(index, t, found)
        # Refits of the tracks go to the tracker as arrays: each already knows its track.
        keep = found.refits.measurements[:, _CONFIDENCE] >= self.config.detection_threshold
        refits = found.refits
        tracked, lane_change = self.tracker.update_refits(
            t, found.tracks[keep], refits.measurements[keep], refits.spread[keep]
        )
        return FramePerception(frame_index=index, t=t, boundaries=tracked, lane_change=lane_change)

    def _track(self, index: int, t: float, detections: list[ParabolicBoundary] | None) -> FramePerception:
        if detections is None:
            tracked, lane_change = self.tracker.update(t, [], observed=False)
            return FramePerception(frame_index=index, t=t, boundaries=tracked, lane_change=lane_change)
        kept = [b for b in detections if b.confidence >= self.config.detection_threshold]
        tracked, lane_change = self.tracker.update(t, kept)
        return FramePerception(frame_index=index, t=t, boundaries=tracked, lane_change=lane_change)

    def run(self, frames: Iterable[FrameInput]) -> Iterator[FramePerception]:
        """One FramePerception per frame, in order; frames are detected ``batch_size`` at a time."""
        batch: list[FrameInput] = []
        for frame in frames:
            batch.append(frame)
            if len(batch) >= self.config.batch_size:
                yield from self._flush(batch)
                batch = []
        if batch:
            yield from self._flush(batch)

    def _flush(self, batch: list[FrameInput]) -> Iterator[FramePerception]:
        if self._classical is not None:
            # The classical detector fits around the tracks, so each frame is tracked before the next.
            for index, t, image in batch:
                yield self.step(index, t, image)
            return
        detections = self.detect([image for _, _, image in batch])
        for (index, t, _), dets in zip(batch, detections, strict=True):
            yield self._track(index, t, dets)
