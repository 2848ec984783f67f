"""A video file seen through the perception pipeline: a ``PerceptionSource`` for processing.

The video is read by :mod:`edge_agent.sources.video` and perceived by
:mod:`edge_agent.pipeline.perception`; this adapter gives them the chunked interface that
:func:`edge_agent.processing.process_recording` consumes.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from edge_agent.errors import ConfigError, SourceError, check_range, os_reason
from edge_agent.geo.camera import CameraModel
from edge_agent.pipeline.birdseye import Roi
from edge_agent.pipeline.types import FramePerception

if TYPE_CHECKING:
    from edge_agent.sources.mounting import MountingRefinement


def file_fingerprint(*paths: Path) -> str:
    """Paths, sizes and modification times: what a checkpoint must match to be resumed."""
    parts = []
    for p in paths:
        try:
            st = p.stat()
        except OSError as exc:
            raise SourceError(f"{p}: {os_reason(exc)}") from None
        parts.append(f"{p.resolve()}:{st.st_size}:{st.st_mtime_ns}")
    return hashlib.sha256("|".join(parts).encode()).hexdigest()[:32]


@dataclass(frozen=True)
class DetectorNames:
    """What the detector's (and the mounting refinement's) choices are called in errors: options on the
    command line, settings elsewhere."""

    threshold: str
    batch_size: str
    model: str
    card: str
    rows: str
    mask: str
    refine: str
    lane_width: str


SETTING_NAMES = DetectorNames(
    "detection threshold", "batch size", "its model", "a model card", "the ROI rows", "a mask",
    "refine_mounting", "lane_width_m",
)  # fmt: skip


def check_mounting_choices(refine: bool, lane_width_m: float | None, names: DetectorNames = SETTING_NAMES) -> None:
    """ConfigError, naming the choice, for a lane width out of range or without the mounting
    refinement it is for."""
    from edge_agent.pipeline.vanishing import LANE_WIDTH_RANGE_M

    if lane_width_m is None:
        return
    check_range(lane_width_m, names.lane_width, LANE_WIDTH_RANGE_M, "m")
    if not refine:
        raise ConfigError(f"{names.lane_width} sets the height the mounting refinement finds: it needs {names.refine}")


def check_detector_choices(
    threshold: float,
    batch_size: int,
    *,
    model: bool,
    onnx: bool,
    card: bool,
    rows: bool,
    mask: bool,
    names: DetectorNames = SETTING_NAMES,
) -> None:
    """ConfigError, naming the choice, for a threshold or batch size out of range, a card without a
    model, or ROI rows or a mask with the onnx detector (a model reads the crop its card gives)."""
    check_range(threshold, names.threshold, (0.0, 1.0))
    if batch_size < 1:
        raise ConfigError(f"{names.batch_size} must be at least 1, got {batch_size}")
    if card and not model:
        raise ConfigError(f"{names.card} needs {names.model}")
    if onnx and rows:
        raise ConfigError(
            f"{names.rows} bound what the classical detector reads; a model reads the crop of its card (input.roi)"
        )
    if onnx and mask:
        raise ConfigError(f"{names.mask} hides pixels from the classical detector; a model reads the crop of its card")


@dataclass(frozen=True)
class PerceptionSettings:
    """What the user chooses about the perception of a recorded drive (``process``, the daemon).

    ``model``, an ONNX export (CLRNet, UFLDv2, LaneATT) with its ``card`` (default: the card next to
    it), selects the onnx detector; without one the classical detector runs.  ``threshold`` is the
    detection threshold (0.75, as the thesis) and ``batch_size`` the frames per model run.
    ``roi_top_px``/``roi_bottom_px`` bound the image rows the classical detector reads (the sky
    above, the bonnet below), and ``mask``, an image the size of the frames, hides any other pixels
    from it (black: the bonnet's arc, a burnt-in timestamp; :mod:`edge_agent.sources.image_mask`).  A
    model reads the crop its card gives, so none of them can go with one.  ``refine_mounting`` takes
    the camera's pitch and yaw, and with ``lane_width_m`` (the roads' lanes, m) its height, from the
    drive's own video instead of the camera file (:mod:`edge_agent.sources.mounting`).
    """

    model: Path | None = None
    card: Path | None = None
    threshold: float = 0.75
    batch_size: int = 1
    roi_top_px: float | None = None
    roi_bottom_px: float | None = None
    mask: Path | None = None
    refine_mounting: bool = False
    lane_width_m: float | None = None

    def __post_init__(self) -> None:
        check_detector_choices(
            self.threshold, self.batch_size, model=self.model is not None, onnx=self.model is not None,
            card=self.card is not None, rows=self.roi_top_px is not None or self.roi_bottom_px is not None,
            mask=self.mask is not None,
        )  # fmt: skip
        check_mounting_choices(self.refine_mounting, self.lane_width_m)

    def roi(self, camera: CameraModel) -> Roi:
        """The classical detector's ROI for frames of ``camera`` (the mask file read and checked)."""
        from edge_agent.sources.image_mask import read_mask

        mask = None if self.mask is None else read_mask(self.mask, (camera.width, camera.height))
        try:
            return Roi.image_rows(camera.width, camera.height, self.roi_top_px, self.roi_bottom_px, mask)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None

    def fingerprint(self) -> str:
        """The settings and the model's or the mask's files: a checkpoint must match them to be resumed."""
        fields: dict[str, Any] = {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(self).items()}
        if self.model is not None:
            from edge_agent.sources.model import find_card

            card = self.card if self.card is not None else find_card(self.model)
            fields["files"] = file_fingerprint(self.model, card)
        if self.mask is not None:
            fields["mask_file"] = file_fingerprint(self.mask)
        return hashlib.sha256(json.dumps(fields, sort_keys=True).encode()).hexdigest()[:16]


WARMUP_FRAMES = 60  # perception frames run before a resumed chunk, so its tracks are confirmed


class VideoPerception:
    """The perception pipeline over a video file, as a :class:`PerceptionSource`.

    Chunks asked for in order share one decoder and one tracker (a chunk's first frame is the
    previous chunk's last one, which is kept).  A first request past the start (a resume) decodes
    the earlier frames without perceiving them and runs perception on the ``WARMUP_FRAMES`` before
    ``start`` so that tracks are confirmed when the chunk begins; their output is dropped.
    """

    def __init__(
        self,
        video: Path,
        camera: CameraModel,
        camera_name: str = "the camera",
        settings: PerceptionSettings | None = None,
    ) -> None:
        from edge_agent.sources.video import VideoSource

        self._settings = settings or PerceptionSettings()
        self._camera = camera
        self._camera_name = camera_name  # e.g. "camera file cam.json", for errors of the camera itself
        self._roi = self._settings.roi(camera)
        self._model = None
        if self._settings.model is not None:
            from edge_agent.sources.model import load_lane_model

            # Loaded (and checked against its card) once, before any frame: a bad model fails up front.
            self._model = load_lane_model(self._settings.model, self._settings.card)
        self._video = VideoSource(video, camera)
        self._path = video
        self._refined: MountingRefinement | None = None  # see _perception_camera
        count = self._video.frame_count
        self._n = count if count is not None else sum(1 for _ in self._video)
        self._iter: Iterator[FramePerception] | None = None
        self._last: FramePerception | None = None
        self._next = 0  # index of the next frame the open iterator yields

    @property
    def n_frames(self) -> int:
        return self._n

    @property
    def fps(self) -> float:
        return float(self._video.fps)

    @property
    def fingerprint(self) -> str:
        return file_fingerprint(self._path) + ":" + self._settings.fingerprint()

    @property
    def frames_skipped(self) -> int:
        return self._video.skipped

    @property
    def mounting(self) -> str | None:
        return None if self._refined is None else self._refined.note

    def _perception_camera(self) -> CameraModel:
        """The camera file's camera, or with ``refine_mounting`` the one the video shows.  Worked out at
        the first frame asked for, once: by then ``process_recording`` has read the GNSS log and the
        roads, so a bad one fails before the video has been grabbed through."""
        if not self._settings.refine_mounting:
            return self._camera
        if self._refined is None:
            from edge_agent.sources.mounting import refine_mounting

            self._refined = refine_mounting(self._video, self._camera, self._settings.lane_width_m, self._roi)
        return self._refined.camera

    def _open(self, start: int) -> None:
        warm = max(0, start - WARMUP_FRAMES)
        from edge_agent.pipeline.perception import Perception, PerceptionConfig

        s = self._settings
        config = PerceptionConfig(
            detector="classical" if self._model is None else "onnx",
            roi=self._roi,
            detection_threshold=s.threshold,
            batch_size=s.batch_size,
            luma_levels=self._video.luma_levels,
        )
        session, card = (None, None) if self._model is None else (self._model.session, self._model.card)
        camera = self._perception_camera()
        try:
            perception = Perception(camera, config, session=session, card=card)
        except ConfigError as exc:  # a camera that sees no road: say which file describes it
            raise ConfigError(f"{self._camera_name}: {exc}") from None
        # The classical detector reads brightness only: the decoder's luma plane, without colour conversion.
        self._iter = perception.run(self._video.frames(warm, luma=perception.takes_luma))
        self._next = warm
        self._last = None

    def frames(self, start: int, stop: int) -> Iterator[FramePerception]:
        if self._last is not None and self._last.frame_index == start and start < stop:
            yield self._last
            start += 1
        if self._iter is None or start < self._next:
            self._open(start)
        assert self._iter is not None
        for fp in self._iter:
            self._next = fp.frame_index + 1
            self._last = fp
            if fp.frame_index >= start:
                yield fp
            if self._next >= stop:
                return
