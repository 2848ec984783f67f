"""Reading a recorded drive's video: any file OpenCV reads, frame by frame, in order.

- A file that cannot be opened, or that yields no frame, is a :class:`SourceError` naming it.
- A frame that fails to decode in the middle of the stream is skipped and counted (``skipped``);
  frame indices keep counting it, so ``index / fps`` stays the capture time of every frame.  OpenCV
  reports such a frame as one failed read followed by good ones.
- The stream ends when reads keep failing (``end_failures`` in a row).  If that happens well before
  the container's frame count, the file is truncated: SourceError, after the good frames were given.
- With a camera, frames of another size than the camera file describes are a SourceError.
- ``luma=True`` gives single-channel brightness frames instead of BGR.  Where the decoder's own luma
  plane can be had (planar YUV, as nearly every camera and encoder writes), it is taken as decoded and
  the colour conversion, a quarter or more of the decoding time of a large frame, is skipped; its
  black and white levels are in ``luma_levels`` (16..235 for studio-range video).  Whether the plane is
  luma is not taken on trust: the first frame is decoded both ways and the plane must match the BGR
  frame's brightness.  Otherwise each BGR frame is converted (levels 0..255).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from edge_agent.errors import SourceError
from edge_agent.geo.camera import CameraModel
from edge_agent.pipeline.birdseye import FULL_RANGE

Image = npt.NDArray[np.uint8]
# What commands that take images or a video read as a video (case aside).
VIDEO_SUFFIXES = (".mp4", ".mov", ".avi", ".mkv", ".m4v", ".webm")


def is_video_path(path: str | Path) -> bool:
    return Path(path).suffix.lower() in VIDEO_SUFFIXES


class VideoSource:
    """Frames of one video file; iterate for ``(frame_index, image_bgr)``."""

    def __init__(self, path: str | Path, camera: CameraModel | None = None, *, end_failures: int = 30) -> None:
        self.path = Path(path)
        self.camera = camera
        self.end_failures = max(1, end_failures)
        if not self.path.is_file():
            raise SourceError(f"video {self.path}: no such file")
        cap = cv2.VideoCapture(str(self.path))
        try:
            if not cap.isOpened():
                raise SourceError(f"video {self.path}: cannot be opened (not a video OpenCV reads, or truncated)")
            self.fps = float(cap.get(cv2.CAP_PROP_FPS)) or (camera.fps if camera else 30.0)
            count = cap.get(cv2.CAP_PROP_FRAME_COUNT)
            self.frame_count: int | None = int(count) if count and count > 0 and math.isfinite(count) else None
            self.width = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
            self.height = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
            ok, _ = cap.read()
            if not ok:
                raise SourceError(f"video {self.path}: no frame could be decoded")
        finally:
            cap.release()
        if not (self.fps > 0 and math.isfinite(self.fps)):
            self.fps = camera.fps if camera else 30.0
        if camera is not None and (self.width, self.height) != (camera.width, camera.height):
            raise SourceError(
                f"video {self.path} is {self.width}x{self.height} px but the camera file describes "
                f"{camera.width}x{camera.height} px"
            )
        self.skipped = 0
        self.frames_read = 0

    @functools.cached_property
    def _plane_levels(self) -> tuple[int, int] | None:
        """The levels of the decoder's own luma plane; None: its first plane is not luma (probed once)."""
        return _probe_luma_plane(self.path, (self.height, self.width))

    @property
    def luma_levels(self) -> tuple[int, int]:
        """Black and white of the frames ``read(luma=True)`` gives (0..255 when they are converted from BGR)."""
        levels = self._plane_levels
        return levels if levels is not None else FULL_RANGE

    def __iter__(self) -> Iterator[tuple[int, Image]]:
        return self.read(0)

    def read(self, start: int = 0, stop: int | None = None, *, luma: bool = False) -> Iterator[tuple[int, Image]]:
        """Frames ``start..stop-1`` (indices as in a full read), BGR or (``luma``) brightness.  Earlier
        frames are decoded and dropped (``grab``), which is exact in every container, unlike seeking."""
        native = luma and self._plane_levels is not None
        convert = luma and not native
        cap = cv2.VideoCapture(str(self.path))
        if not cap.isOpened():
            raise SourceError(f"video {self.path}: cannot be opened")
        if native:
            cap.set(cv2.CAP_PROP_CONVERT_RGB, 0.0)
        self.skipped = 0
        self.frames_read = 0
        index = 0
        failures = 0
        try:
            while index < start:
                if cap.grab():
                    index += 1
                    failures = 0
                    continue
                failures += 1
                if failures >= self.end_failures:
                    break
                index += 1  # a frame that fails to decode still takes its place in the stream
            failures = 0
            while stop is None or index < stop:
                ok, frame = _read_plane(cap) if native else cap.read()
                if not ok or frame is None:
                    failures += 1
                    if failures >= self.end_failures:
                        break
                    continue
                # Failed reads followed by a good one were frames lost in the middle of the stream.
                self.skipped += failures
                index += failures
                failures = 0
                if frame.shape[:2] != (self.height, self.width) or (native and frame.ndim != 2):
                    self.skipped += 1
                    index += 1
                    continue
                self.frames_read += 1
                if convert:
                    frame = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
                yield index, np.asarray(frame, dtype=np.uint8)
                index += 1
        finally:
            cap.release()
        if stop is None:
            self._check_complete(index)

    def sample(self, n: int) -> list[tuple[int, Image]]:
        """``n`` BGR frames spread evenly over the video, first and last included (all of them when it
        has no more), in one pass: the frames between are grabbed, not converted.  Without a frame
        count in the container, see :meth:`_sample_uncounted`."""
        if n < 1:
            raise SourceError(f"video {self.path}: at least one frame must be sampled, got {n}")
        if self.frame_count is None:
            return self._sample_uncounted(n)
        wanted = set(np.linspace(0, self.frame_count - 1, min(n, self.frame_count)).round().astype(np.int64).tolist())
        cap = cv2.VideoCapture(str(self.path))
        if not cap.isOpened():
            raise SourceError(f"video {self.path}: cannot be opened")
        out: list[tuple[int, Image]] = []
        index, failures, last = 0, 0, max(wanted)
        try:
            while index <= last:
                if not cap.grab():
                    failures += 1
                    if failures >= self.end_failures:
                        break  # the end, or the container's count overstates the stream: take what there is
                    index += 1  # a frame that fails to decode still takes its place (as in read)
                    continue
                failures = 0
                if index in wanted:
                    ok, frame = cap.retrieve()
                    if ok and frame is not None and frame.shape[:2] == (self.height, self.width):
                        out.append((index, np.asarray(frame, dtype=np.uint8)))
                index += 1
        finally:
            cap.release()
        if not out:
            raise SourceError(f"video {self.path}: none of the sampled frames could be decoded")
        return out

    def _sample_uncounted(self, n: int) -> list[tuple[int, Image]]:
        """``sample`` of a stream whose length is not known until its end: every ``step``-th frame is
        kept, and the step doubles whenever more than ``2n`` are held, so a long drive never sits in
        memory whole; then ``n`` of those, spread evenly."""
        kept: list[tuple[int, Image]] = []
        step = 1
        for index, image in self.read():
            if index % step:
                continue
            kept.append((index, image))
            if len(kept) > 2 * n:
                kept, step = kept[::2], step * 2
        if not kept:
            raise SourceError(f"video {self.path}: none of the sampled frames could be decoded")
        keep = np.unique(np.linspace(0, len(kept) - 1, min(n, len(kept))).round().astype(np.int64))
        return [kept[int(i)] for i in keep]

    def _check_complete(self, seen: int) -> None:
        if self.frame_count is None:
            return
        tolerance = max(2, round(0.02 * self.frame_count))
        if seen < self.frame_count - tolerance:
            raise SourceError(
                f"video {self.path} is truncated or damaged: decoding stopped after frame {seen} of {self.frame_count}"
            )

    def frames(
        self, start: int = 0, stop: int | None = None, *, luma: bool = False
    ) -> Iterator[tuple[int, float, Image]]:
        """``(frame_index, t_seconds, image)`` with t = index / fps, the input of perception."""
        for index, image in self.read(start, stop, luma=luma):
            yield index, index / self.fps, image


# Studio-range (BT.601/709 "limited") and full-range ("JPEG") luma: the decoder's plane is one of these.
_STANDARD_LEVELS = ((16, 235), FULL_RANGE)


def _read_plane(cap: cv2.VideoCapture) -> tuple[bool, npt.NDArray[Any] | None]:
    """``cap.read()`` of an unconverted capture, without OpenCV's warning that it hands over a YUV plane
    unconverted (that is what was asked for).  The warning is "reported once", but only once it has been
    shown, so it is held back on every read, not just the first."""
    level = cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
    try:
        ok, frame = cap.read()
    finally:
        cv2.utils.logging.setLogLevel(level)
    return (True, np.asarray(frame)) if ok and frame is not None else (False, None)


def _probe_luma_plane(path: Path, shape: tuple[int, int]) -> tuple[int, int] | None:
    """The black and white levels of the decoder's unconverted first plane, if it is the luma of the
    frame; None if it is not (packed RGB, palette, an unknown layout) or cannot be read.

    OpenCV hands over the first plane of a format it does not convert as an 8-bit image; the plane is
    accepted as luma when the BGR frame's brightness is an affine function of it (to a grey level)."""
    bgr_cap, raw_cap = cv2.VideoCapture(str(path)), cv2.VideoCapture(str(path))
    try:
        raw_cap.set(cv2.CAP_PROP_CONVERT_RGB, 0.0)
        ok_bgr, bgr = bgr_cap.read()
        ok_raw, raw = _read_plane(raw_cap)
    finally:
        bgr_cap.release()
        raw_cap.release()
    if not (ok_bgr and ok_raw) or raw is None or raw.ndim != 2 or raw.shape != shape or raw.dtype != np.uint8:
        return None
    grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)[::4, ::4].ravel().astype(np.float64)
    plane = raw[::4, ::4].ravel().astype(np.float64)
    if np.ptp(plane) < 32:  # a flat frame cannot tell the levels
        return None
    gain, offset = np.polyfit(plane, grey, 1)
    if not np.sqrt(np.mean((gain * plane + offset - grey) ** 2)) < 1.5 or not 0.8 < gain < 1.4:
        return None
    black, white = -offset / gain, (255.0 - offset) / gain
    for levels in _STANDARD_LEVELS:
        if abs(black - levels[0]) < 4 and abs(white - levels[1]) < 4:
            return levels
    return None
