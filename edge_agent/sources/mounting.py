"""The camera's mounting refined from the drive's own video (``process --refine-mounting``, the
daemon's ``processing.perception.refine_mounting``).

camera.json holds a mounting measured once, or a fleet's nominal one.  A camera that has moved since
is off by tenths of a degree and centimetres, and every boundary seen far to the side moves with it:
on the simulator, 0.16-0.44° of pitch and 2 cm of height cost 0.22-0.36 m of lateral RMS, and
narrowed the fused outer lanes by 4-11 cm (docs/perception.md).  Pitch and yaw come from the
vanishing point of frames spread over the drive, and, given the roads' lane width, the height from the
host lane (:func:`edge_agent.pipeline.vanishing.estimate_from_frames`).  A result far from the camera
file (more than ``MAX_CHANGE_DEG`` of pitch or yaw, or the height off by more than a quarter) is a
misreading of this drive rather than a moved camera: the camera file is kept, and the note says why.
"""

from __future__ import annotations

from dataclasses import dataclass

from edge_agent.errors import ConfigError
from edge_agent.geo.camera import CameraModel
from edge_agent.pipeline.birdseye import Roi
from edge_agent.pipeline.detect_classical import ClassicalConfig
from edge_agent.pipeline.vanishing import VanishingOptions, estimate_from_frames
from edge_agent.sources.video import VideoSource

SAMPLES = 30  # frames spread over the drive, as `calibrate vanishing VIDEO` takes by default
MAX_CHANGE_DEG = 3.0
MAX_HEIGHT_RATIO = 1.25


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
    options = VanishingOptions(lane_width_m=lane_width_m, detector=ClassicalConfig(roi=roi or Roi()))
    try:
        found = estimate_from_frames([image for _, image in sampled], camera, options)
    except ConfigError as exc:
        return MountingRefinement(camera, False, f"mounting kept from the camera file: {exc}")
    new = found.camera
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
        f"{camera.yaw_deg:.2f}°, {camera.height_m:.3f} m; {height})"
    )
    return MountingRefinement(new, True, note)
