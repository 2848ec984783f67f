"""The camera's mounting refined from the drive's own video (``process --refine-mounting``, the
daemon's ``processing.perception.refine_mounting``).

camera.json holds a mounting measured once, or a fleet's nominal one.  A camera that has moved since
is off by tenths of a degree and centimetres, and every boundary seen far to the side moves with it:
on the simulator, 0.16-0.44° of pitch and 2 cm of height cost 0.22-0.36 m of lateral RMS, and
narrowed the fused outer lanes by 4-11 cm (docs/perception.md).  Pitch and yaw come from the
vanishing point of frames spread over the drive, and, given the roads' lane width, the height from the
host lane (:func:`edge_agent.pipeline.vanishing.estimate_from_frames`).  The yaw is then corrected by
the host boundaries' heading at the car: a car keeps its lane, so over a drive that heading averages
to zero, also on curves, where the vanishing point moves sideways (on the demo's 16 drives of about
40 s, a gentle straight into a curve, the vanishing point alone left the yaw 0.18° off on average,
RMS 0.20°; with the headings, RMS 0.07°).  Over a few seconds a car's heading within its lane does
not average out (0.05-0.13° off on the simulator's 5-8 s drives, where the vanishing point was
within 0.08°), so a video shorter than ``MIN_HEADING_S`` keeps the vanishing point's yaw.  A result
far from the camera
file (more than ``MAX_CHANGE_DEG`` of pitch or yaw, or the height off by more than a quarter) is a
misreading of this drive rather than a moved camera: the camera file is kept, and the note says why.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from edge_agent.errors import ConfigError
from edge_agent.geo.camera import CameraModel
from edge_agent.pipeline.birdseye import Roi
from edge_agent.pipeline.boundary_set import weighted_median
from edge_agent.pipeline.detect_classical import ClassicalConfig, ClassicalDetector
from edge_agent.pipeline.vanishing import VanishingOptions, estimate_from_frames
from edge_agent.sources.video import VideoSource

SAMPLES = 30  # frames spread over the drive, as `calibrate vanishing VIDEO` takes by default
MAX_CHANGE_DEG = 3.0
MAX_HEIGHT_RATIO = 1.25
HEADING_ROUNDS = 2  # the fits move with the camera, so the heading is measured again once
HOST_OFFSET_M = 2.6  # a boundary this close either side is the host lane's
MIN_HOST_LINES = 10  # confident host boundaries the heading needs (a few frames of one drive)
MIN_HEADING_S = 20.0  # video seconds over which the host lines' heading is taken to average out


@dataclass(frozen=True)
class MountingRefinement:
    camera: CameraModel  # the camera perception uses: refined, or the camera file's
    refined: bool
    note: str  # one line for the log


def refine_mounting(
    video: VideoSource, camera: CameraModel, lane_width_m: float | None, roi: Roi | None = None
) -> MountingRefinement:
    """``camera`` with the pitch, yaw (and, with ``lane_width_m``, height) that the video shows, or
    unchanged, with the reason, when the video shows none or an implausible one.  ``roi`` is the
    detector's (a mask hides the bonnet from the lane-width measurement too)."""
    sampled = video.sample(SAMPLES)
    frames = [image for _, image in sampled]
    config = ClassicalConfig(roi=roi or Roi())
    try:
        found = estimate_from_frames(frames, camera, VanishingOptions(lane_width_m=lane_width_m, detector=config))
    except ConfigError as exc:
        return MountingRefinement(camera, False, f"mounting kept from the camera file: {exc}")
    new, yaw = yaw_from_headings(frames, found.camera, config, sampled[-1][0] / video.fps)
    ratio = new.height_m / camera.height_m
    seen = f"pitch {new.pitch_deg:.2f}°, yaw {new.yaw_deg:.2f}°, height {new.height_m:.3f} m"
    if (
        max(abs(new.pitch_deg - camera.pitch_deg), abs(new.yaw_deg - camera.yaw_deg)) > MAX_CHANGE_DEG
        or not 1.0 / MAX_HEIGHT_RATIO <= ratio <= MAX_HEIGHT_RATIO
    ):
        return MountingRefinement(
            camera, False, f"mounting kept from the camera file: the video shows {seen}, too far from it to trust"
        )
    if lane_width_m is None:
        height = "height from the camera file"
    elif found.lane_width_m is None:
        height = "height from the camera file: no frame shows both boundaries of the host lane"
    else:
        height = f"host lane {found.lane_width_m:.2f} m"
    note = (
        f"mounting from {len(sampled)} frames of the video: {seen} (camera file {camera.pitch_deg:.2f}°, "
        f"{camera.yaw_deg:.2f}°, {camera.height_m:.3f} m; {height}; {yaw})"
    )
    return MountingRefinement(new, True, note)


def yaw_from_headings(
    frames: Sequence[npt.NDArray[np.uint8]], camera: CameraModel, config: ClassicalConfig, seconds: float
) -> tuple[CameraModel, str]:
    """``camera`` with its yaw corrected by the host lines' heading in ``frames``, spread over
    ``seconds`` of video, and where the yaw came from (the vanishing point's is kept for a video
    shorter than ``MIN_HEADING_S``, or one with too few confident host lines)."""
    if seconds < MIN_HEADING_S:
        return (
            camera,
            f"yaw from the vanishing point: {seconds:.0f} s of video is too short for the host lines' heading",
        )
    for _ in range(HEADING_ROUNDS):
        heading = host_heading(frames, camera, config)
        if heading is None:
            return camera, "yaw from the vanishing point: too few confident host lines for their heading"
        camera = camera.with_changes(yaw_deg=camera.yaw_deg - math.degrees(math.atan(heading)))
    return camera, "yaw from the host lines' heading"


def host_heading(frames: Sequence[npt.NDArray[np.uint8]], camera: CameraModel, config: ClassicalConfig) -> float | None:
    """The median heading at the car (``b``, rad), weighted by the stretch of road each spans, of the
    confident host-lane boundaries in ``frames``; None with fewer than ``MIN_HOST_LINES`` of them."""
    detector = ClassicalDetector(camera, config)
    heads, lengths = [], []
    for image in frames:
        for b in detector.detect(image, np.random.default_rng(0)):
            if b.confidence >= 0.75 and abs(b.c) < HOST_OFFSET_M:
                heads.append(b.b)
                lengths.append(b.x_max - b.x_min)
    return weighted_median(heads, lengths) if len(heads) >= MIN_HOST_LINES else None
