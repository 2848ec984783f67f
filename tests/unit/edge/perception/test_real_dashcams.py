"""Two real dashcams, calibrated as a user would and followed through the tracked video chain.

Neither has lane labels, so these check what must hold on any drive: a calibrated camera sees a
straight road's boundaries straight and parallel, and the tracked chain reports the host lane in
nearly every frame, under one identity per side, at a steady width.

- Udacity's highway camera (``udacity_advanced_lane_lines``): intrinsics and lens distortion from its
  chessboard photos (``calibrate chessboard``), then pitch, yaw and height from its two straight-road
  frames with a 3.7 m lane (``calibrate vanishing --lane-width 3.7``); its 38-frame clip is the video.
- Udacity's first-project clip (``solidWhiteRight.mp4``, 960x540, camera unknown): a 60° field of
  view assumed, pitch, yaw and height from every 20th frame of the clip itself.
"""

from __future__ import annotations

from collections import Counter, defaultdict
from pathlib import Path

import cv2
import numpy as np
import pytest

from edge_agent.geo.camera import CameraModel
from edge_agent.pipeline.chessboard import calibrate_chessboard
from edge_agent.pipeline.detect_classical import ClassicalDetector
from edge_agent.pipeline.vanishing import VanishingOptions, estimate_from_frames, guess_camera
from edge_agent.sources.perceived_video import VideoPerception

pytestmark = pytest.mark.slow

LANE_WIDTH_M = 3.7


@pytest.fixture(scope="module")
def udacity(data_dir: Path) -> tuple[CameraModel, Path]:
    """The Udacity camera calibrated as in docs/perception.md (chessboard, then vanishing point), and its folder."""
    root = data_dir / "udacity_advanced_lane_lines"
    photos = [cv2.imread(str(p)) for p in sorted((root / "camera_cal").glob("*.jpg"))]
    board = calibrate_chessboard([p for p in photos if p.shape[:2] == (720, 1280)])
    # The mounting ``calibrate chessboard`` writes without --base (1.35 m, level), for vanishing to replace.
    intrinsics = CameraModel(1280, 720, board.fx, board.fy, board.cx, board.cy, 1.35, 0.0, dist=board.dist)
    straight = [cv2.imread(str(root / "test_images" / f"straight_lines{k}.jpg")) for k in (1, 2)]
    found = estimate_from_frames(straight, intrinsics, VanishingOptions(lane_width_m=LANE_WIDTH_M))
    assert found.lane_width_m == pytest.approx(LANE_WIDTH_M, abs=0.1)
    return found.camera, root


def _host_pair(boundaries):
    """The host lane's left and right boundaries (the nearest either side of the camera)."""
    left = [b for b in boundaries if 0.0 < b.c < 3.0]
    right = [b for b in boundaries if -3.0 < b.c < 0.0]
    return min(left, key=lambda b: b.c), max(right, key=lambda b: b.c)


@pytest.mark.parametrize("distortion", [True, False])
def test_a_calibrated_dashcam_sees_a_straight_road_straight_and_parallel(udacity, distortion):
    """Both straight-road frames: the host boundaries confident, under 0.3 m from straight at 40 m,
    parallel within 1°, and the host lane within 0.15 m of the width the height was scaled for.
    Today they are 0.04-0.12 m from straight and 0.14-0.51° apart; with the pitch 1° off, 2.8-3.9°.

    Without the lens distortion (what a user who skipped the chessboard would run) the road ahead
    comes out much the same: the distortion bends the image mostly outside the lane.  This one once
    failed with an OverflowError: a candidate at 50 m, the window's far end, where the shape
    search's fan of -0.02 divided by zero (test_parallel_search holds that case)."""
    camera, root = udacity
    camera = camera if distortion else camera.with_changes(dist=(0.0, 0.0, 0.0, 0.0, 0.0))
    detector = ClassicalDetector(camera)
    for k in (1, 2):
        found = detector.detect(
            cv2.imread(str(root / "test_images" / f"straight_lines{k}.jpg")), np.random.default_rng(0)
        )
        left, right = _host_pair(found)
        for b in (left, right):
            assert b.confidence >= 0.9 and abs(b.a) * 40.0**2 < 0.3
        assert abs(np.arctan(left.b) - np.arctan(right.b)) < np.radians(1.0)
        assert left.c - right.c == pytest.approx(LANE_WIDTH_M, abs=0.15)


def _followed(video: Path, camera: CameraModel) -> tuple[int, int, dict[int, Counter[int]], list[float], int]:
    """Frames, frames with both host boundaries, the track ids seen in each slot, the host widths at
    x = 0, and the frames skipped, from the tracked chain as ``process`` runs it (luma frames)."""
    source = VideoPerception(video, camera)
    ids: dict[int, Counter[int]] = defaultdict(Counter)
    widths = []
    for frame in source.frames(0, source.n_frames):
        by_slot = {b.slot: b for b in frame.boundaries}
        for slot, b in by_slot.items():
            ids[slot][b.track_id] += 1
        if -1 in by_slot and 1 in by_slot:
            widths.append(by_slot[-1].boundary.c - by_slot[1].boundary.c)
    return source.n_frames, len(widths), ids, widths, source.frames_skipped


def _assert_followed(n: int, host: int, ids: dict[int, Counter[int]], widths: list[float], spread_m: float) -> None:
    assert host >= n - 3  # all but the frames before the tracks are confirmed
    assert len(ids[-1]) == 1 and len(ids[1]) == 1  # one identity per host side, all along
    assert max(widths) - min(widths) < spread_m


def test_the_tracked_chain_follows_the_host_lane_of_the_calibrated_dashcam(udacity):
    """The 38-frame clip (1.5 s of motorway): the host lane in every frame after the first two, the
    same two tracks throughout, its width within 0.3 m (3.75-4.00 m today)."""
    camera, root = udacity
    n, host, ids, widths, skipped = _followed(root / "test_video.mp4", camera)
    assert n == 38 and skipped == 0
    _assert_followed(n, host, ids, widths, spread_m=0.3)
    assert np.median(widths) == pytest.approx(LANE_WIDTH_M, abs=0.25)  # 3.81 m today: another stretch of road


def test_the_tracked_chain_follows_the_host_lane_with_a_camera_from_the_clip_itself(data_dir):
    """solidWhiteRight.mp4 (221 frames, a solid right line and a dashed left one): pitch, yaw and
    height from its own frames; the host lane in every frame after the first two, under the same two
    tracks, its width within 0.35 m (3.50-3.77 m today)."""
    video = data_dir / "udacity_lanelines_p1" / "test_videos" / "solidWhiteRight.mp4"
    capture = cv2.VideoCapture(str(video))
    frames = []
    while (frame := capture.read())[0]:
        frames.append(frame[1])
    capture.release()
    options = VanishingOptions(lane_width_m=LANE_WIDTH_M)
    camera = estimate_from_frames(frames[::20], guess_camera(960, 540, 60.0), options).camera
    n, host, ids, widths, skipped = _followed(video, camera)
    assert n == 221 and skipped == 0
    _assert_followed(n, host, ids, widths, spread_m=0.35)
