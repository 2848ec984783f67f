"""A video file seen through the perception pipeline: a ``PerceptionSource`` for processing.

The video is read by :mod:`edge_agent.sources.video` and perceived by
:mod:`edge_agent.pipeline.perception`; this adapter gives them the chunked interface that
:func:`edge_agent.processing.process_recording` consumes.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterator
from pathlib import Path

from edge_agent.errors import ConfigError, SourceError, os_reason
from edge_agent.geo.camera import CameraModel
from edge_agent.pipeline.types import FramePerception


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


WARMUP_FRAMES = 60  # perception frames run before a resumed chunk, so its tracks are confirmed


class VideoPerception:
    """The perception pipeline over a video file, as a :class:`PerceptionSource`.

    Chunks asked for in order share one decoder and one tracker (a chunk's first frame is the
    previous chunk's last one, which is kept).  A first request past the start (a resume) decodes
    the earlier frames without perceiving them and runs perception on the ``WARMUP_FRAMES`` before
    ``start`` so that tracks are confirmed when the chunk begins; their output is dropped.
    """

    def __init__(self, video: Path, camera: CameraModel, camera_name: str = "the camera") -> None:
        from edge_agent.sources.video import VideoSource

        self._video = VideoSource(video, camera)
        self._camera = camera
        self._camera_name = camera_name  # e.g. "camera file cam.json", for errors of the camera itself
        self._path = video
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
        return file_fingerprint(self._path)

    @property
    def frames_skipped(self) -> int:
        return self._video.skipped

    def _open(self, start: int) -> None:
        warm = max(0, start - WARMUP_FRAMES)
        from edge_agent.pipeline.perception import Perception, PerceptionConfig

        try:
            perception = Perception(self._camera, PerceptionConfig(luma_levels=self._video.luma_levels))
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
