"""Scoring perception against a simulated drive's truth (``drive_NN/truth/frames.npz``, docs/simulator.md)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from edge_agent.geo.camera import CameraModel
from edge_agent.pipeline.perception import Perception, PerceptionConfig
from edge_agent.sources.video import VideoSource


def read_camera(path: Path) -> CameraModel:
    return CameraModel.from_dict(json.loads(path.read_text()))


@dataclass
class DriveScore:
    errors: list[float] = field(default_factory=list)  # lateral errors (m) at x_ahead of matched boundaries
    expected_host: int = 0  # frames x host-lane boundaries that exist in the truth
    found_host: int = 0
    slots: int = 0
    slots_right: int = 0
    lane_changes: list[tuple[int, int]] = field(default_factory=list)  # (frame, direction)
    frames: int = 0

    @property
    def rms(self) -> float:
        return float(np.sqrt(np.mean(np.square(self.errors))))

    @property
    def host_rate(self) -> float:
        return self.found_host / max(self.expected_host, 1)

    @property
    def slot_accuracy(self) -> float:
        return self.slots_right / max(self.slots, 1)

    def merged(self, other: DriveScore) -> DriveScore:
        return DriveScore(
            self.errors + other.errors,
            self.expected_host + other.expected_host,
            self.found_host + other.found_host,
            self.slots + other.slots,
            self.slots_right + other.slots_right,
            self.lane_changes + other.lane_changes,
            self.frames + other.frames,
        )


def expected_slot(position: int, host_lane: int) -> int:
    """Slot of truth boundary ``position`` (0 = leftmost) when driving in lane ``host_lane`` (1 = leftmost)."""
    left = host_lane - 1  # the host lane's left boundary
    return position - left - 1 if position <= left else position - left


def score_drive(
    drive: Path,
    calibration: str = "true",
    config: PerceptionConfig | None = None,
    warm_up: int = 10,
    gate_m: float = 1.0,
    camera: CameraModel | None = None,
) -> DriveScore:
    """Perception of the drive's video with its true or nominal camera file (or ``camera``), scored
    against the truth."""
    truth = np.load(drive / "truth" / "frames.npz")
    if camera is None:
        cam_file = drive / "truth" / "camera_true.json" if calibration == "true" else drive / "camera.json"
        camera = read_camera(cam_file)
    xs = truth["x_ahead"]
    score = DriveScore()
    for fp in Perception(camera, config).run(VideoSource(drive / "video.mp4", camera).frames()):
        i = fp.frame_index
        score.frames += 1
        if fp.lane_change:
            score.lane_changes.append((i, fp.lane_change))
        if i < warm_up:
            continue
        lateral = truth["lateral"][i]
        host = int(truth["host_lane"][i])
        score.expected_host += sum(
            1 for p in (host - 1, host) if 0 <= p < len(lateral) and np.isfinite(lateral[p]).all()
        )
        for tb in fp.boundaries:
            gap = np.abs(lateral[:, 1] - tb.boundary.lateral(10.0))
            if not np.isfinite(gap).any() or np.nanmin(gap) > gate_m:
                continue
            p = int(np.nanargmin(gap))
            err = tb.boundary.lateral(xs) - lateral[p]
            score.errors.extend(err[np.isfinite(err)].tolist())
            score.slots += 1
            score.slots_right += int(tb.slot == expected_slot(p, host))
            score.found_host += int(p in (host - 1, host))
    return score


def mounting_error_rms(drive: Path, warm_up: int = 10, y_half: float = 7.0) -> float:
    """Lateral RMS (5..30 m) that the mounting error alone causes: truth boundaries seen through the true
    camera and projected back with the nominal one (what a perfect detector would report), for the
    boundaries within the detector's ROI (``|y| < y_half`` at 10 m)."""
    truth = np.load(drive / "truth" / "frames.npz")
    true_cam = read_camera(drive / "truth" / "camera_true.json")
    nominal = read_camera(drive / "camera.json")
    xs = truth["x_ahead"]
    errs = []
    for i in range(warm_up, len(truth["t"])):
        for lat in truth["lateral"][i]:
            if not np.isfinite(lat).all() or abs(lat[1]) >= y_half:
                continue
            fine_x = np.linspace(2.0, 45.0, 200)
            fine_y = np.interp(fine_x, xs, lat)  # boundaries are smooth: linear between 5-m samples
            seen = nominal.image_to_vehicle(true_cam.vehicle_to_image(np.column_stack([fine_x, fine_y])))
            errs.extend((np.interp(xs, seen[:, 0], seen[:, 1]) - lat).tolist())
    return float(np.sqrt(np.mean(np.square(errs))))
