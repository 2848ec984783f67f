"""The same road at two resolutions: the classical detector reports the same confident boundaries.

A fleet's dashcams record at 720p, 1080p or more, and a frame downscaled for speed is the same view.
The detector works on a ground grid of fixed metres (6 cm columns), so what it finds should not depend
on how many pixels show the road; a constant set in pixels would break that.  Real frames outside the
accuracy test sets, no labels needed: the four unlabelled and three labelled TuSimple frames of
``lanenet_tusimple_masks`` (1280x720), Udacity's eight test images (1280x720) and the first project's
six (960x540).  Each set gets one camera estimated from its frames at full size, and the half-size
frames (``cv2.INTER_AREA``) the same camera scaled by 0.5.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from edge_agent.pipeline.detect_classical import ClassicalDetector
from edge_agent.pipeline.types import ParabolicBoundary
from edge_agent.pipeline.vanishing import estimate_from_frames, guess_camera

pytestmark = pytest.mark.slow

SETS = {
    "TuSimple (lanenet)": (
        "lanenet_tusimple_masks/image/*.png",
        "lanenet_tusimple_masks/unlabelled_tusimple_test_image/*.jpg",
    ),
    "Udacity": ("udacity_advanced_lane_lines/test_images/*.jpg",),
    "Udacity first project": ("udacity_lanelines_p1/test_images/*.jpg",),
}
MATCH_M = 0.3  # same boundary: within this at 15 m ahead
THRESHOLD = 0.75


def _confident(detector: ClassicalDetector, image: np.ndarray) -> list[ParabolicBoundary]:
    return [b for b in detector.detect(image, np.random.default_rng(0)) if b.confidence >= THRESHOLD]


def _matched(a: list[ParabolicBoundary], b: list[ParabolicBoundary]) -> int:
    """Boundaries of ``a`` paired one to one with a boundary of ``b`` within MATCH_M at 15 m."""
    if not (a and b):
        return 0
    gap = np.abs(np.array([x.lateral(15.0) for x in a])[:, None] - np.array([x.lateral(15.0) for x in b])[None, :])
    rows, cols = linear_sum_assignment(np.minimum(gap, MATCH_M))  # pairs beyond MATCH_M cost the same
    return int((gap[rows, cols] < MATCH_M).sum())


def agreement(data_dir: Path) -> dict[str, tuple[int, int]]:
    """Per set: boundaries found at both sizes, and found at either (the union)."""
    out = {}
    for name, patterns in SETS.items():
        files = [p for pattern in patterns for p in sorted(data_dir.glob(pattern))]
        images = [cv2.imread(str(p)) for p in files]
        h, w = images[0].shape[:2]
        camera = estimate_from_frames(images, guess_camera(w, h, 60.0)).camera
        half = camera.scaled(0.5)
        full_detector, half_detector = ClassicalDetector(camera), ClassicalDetector(half)
        both = either = 0
        for image in images:
            small = cv2.resize(image, (half.width, half.height), interpolation=cv2.INTER_AREA)
            a, b = _confident(full_detector, image), _confident(half_detector, small)
            n = _matched(a, b)
            both += n
            either += len(a) + len(b) - n
        out[name] = (both, either)
    return out


def test_half_resolution_finds_the_same_confident_boundaries(data_dir):
    """Of the boundaries of confidence 0.75 or more at either size, at least 80 % are found at both
    (today 54 of 62, 0.87: TuSimple 21 of 22, Udacity 16 of 22, its first project 17 of 18).  Udacity's
    six that differ: four lines at 0.75-0.84 at one size and below 0.75 (or not found) at the other,
    and test4.jpg's host lines, 0.85 at half size and 0.16 at full size, where a vehicle's edge running
    across the lanes outweighs them in the heading test.  With the points' noise floor at 5 mm instead
    of 5 cm (so that a pixel's width sets the confidence) the figure is 0.39."""
    found = agreement(data_dir)
    for name, (both, either) in found.items():
        print(f"{name}: {both} of {either} confident boundaries at both sizes ({both / either:.2f})")
    both = sum(b for b, _ in found.values())
    either = sum(e for _, e in found.values())
    print(f"all: {both} of {either} ({both / either:.3f})")
    assert both / either >= 0.8
    assert all(b / e >= 0.65 for b, e in found.values())
