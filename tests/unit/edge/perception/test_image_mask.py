"""Mask images: pixels of the frames the classical detector must not read (a bonnet, a burnt-in timestamp)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from edge_agent.errors import ConfigError, SourceError
from edge_agent.pipeline import lane_metrics as m
from edge_agent.pipeline.birdseye import GroundGrid, Roi
from edge_agent.pipeline.detect_classical import ClassicalConfig, ClassicalDetector
from edge_agent.pipeline.image_lanes import boundaries_to_image
from edge_agent.pipeline.vanishing import estimate_from_frames, guess_camera
from edge_agent.sources.image_mask import read_mask
from edge_agent.sources.lane_labels import read_culane_label
from tests.unit.edge.perception.synthetic_road import SMALL_CAMERA, Road, four_lines, render

W, H = SMALL_CAMERA.width, SMALL_CAMERA.height


def _write(path: Path, image: np.ndarray) -> Path:
    cv2.imwrite(str(path), image)
    return path


def test_a_mask_image_reads_black_as_hidden(tmp_path):
    image = np.full((H, W), 255, np.uint8)
    image[:, : W // 2] = 0
    image[0, W - 1] = 100  # below mid-grey: hidden too
    mask = read_mask(_write(tmp_path / "m.png", image), (W, H))
    assert mask.dtype == np.bool_ and mask.shape == (H, W)
    assert not mask[:, : W // 2].any() and not mask[0, W - 1] and mask[1:, W // 2 :].all()
    colour = _write(tmp_path / "c.jpg", cv2.cvtColor(image, cv2.COLOR_GRAY2BGR))  # JPEG: blurred edges
    assert (read_mask(colour, (W, H)) != mask).mean() < 0.01


@pytest.mark.parametrize(
    ("make", "error", "message"),
    [
        (lambda d: d / "missing.png", SourceError, "missing.png: no such file"),
        (lambda d: _text(d / "m.png"), SourceError, "m.png: not an image OpenCV can read"),
        (lambda d: _write(d / "m.png", np.full((H, W + 2), 255, np.uint8)), ConfigError,
         f"m.png is {W + 2}x{H} px but the frames are {W}x{H} px"),
        (lambda d: _write(d / "m.png", np.zeros((H, W), np.uint8)), ConfigError, "hides every pixel"),
    ],
)  # fmt: skip
def test_bad_mask_files_are_named(tmp_path, make, error, message):
    with pytest.raises(error, match=message):
        read_mask(make(tmp_path), (W, H))


def _text(path: Path) -> Path:
    path.write_text("not an image")
    return path


def test_the_grid_ignores_the_cells_the_mask_hides():
    mask = np.ones((H, W), bool)
    mask[:, W // 2 :] = False  # the right half of the frame
    plain = GroundGrid.build(SMALL_CAMERA, Roi())
    masked = GroundGrid.build(SMALL_CAMERA, Roi(mask=mask))
    u = plain.pixels[..., 0]
    assert not masked.valid[plain.valid & (u >= W / 2 + 1)].any()
    assert masked.valid[plain.valid & (u < W / 2 - 1)].all()
    assert Roi(mask=mask) == Roi()  # masks do not take part in comparisons (arrays have no single truth)


def test_mask_mistakes_are_clear():
    with pytest.raises(ConfigError, match=f"the ROI mask is 10x10 px but the camera's frames are {W}x{H} px"):
        GroundGrid.build(SMALL_CAMERA, Roi(mask=np.ones((10, 10), bool)))
    with pytest.raises(ValueError, match="2-D array of booleans"):
        Roi(mask=np.ones((H, W), np.uint8))
    road_hidden = np.zeros((H, W), bool)
    road_hidden[: H // 2 + 5] = True  # the sky and a sliver of road under the horizon
    with pytest.raises(ConfigError, match=r"sees no usable road area: .*where the mask allows.*and the mask"):
        GroundGrid.build(SMALL_CAMERA, Roi(mask=road_hidden))


def test_the_detector_does_not_look_where_the_mask_hides():
    image = render(SMALL_CAMERA, Road(four_lines()))
    everything = ClassicalDetector(SMALL_CAMERA).detect(image, np.random.default_rng(0))
    assert sorted(round(b.c, 1) for b in everything) == [-5.5, -1.8, 1.8, 5.5]
    right_hidden = np.ones((H, W), bool)
    right_hidden[:, W // 2 :] = False
    detector = ClassicalDetector(SMALL_CAMERA, ClassicalConfig(roi=Roi(mask=right_hidden)))
    left = detector.detect(image, np.random.default_rng(0))
    assert sorted(round(b.c, 1) for b in left) == [1.8, 5.5]  # +y is left


@pytest.mark.slow
def test_a_timestamp_mask_puts_culane_host_line_on_its_paint(data_dir):
    """CULane frame 04770: the sample's burnt-in timestamp sits where the host-left line's dashes meet
    the bottom of the frame.  Its digits' edges pull that line's near end 0.4 m off the paint; hidden,
    the line lies on its label."""
    from tests.unit.edge.perception.test_real_data_accuracy import culane_unique_images

    images = culane_unique_images(data_dir)
    frames = [cv2.imread(str(p)) for p in images]
    camera = estimate_from_frames(frames, guess_camera(1640, 590, 70.0)).camera
    # The timestamp: the pixels bright (> 230) in more than half of the sample's frames, with the
    # digits' dark outline (4 px) around them.
    stack = np.stack([cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in frames])
    vs, us = np.nonzero((stack[:, 500:, :820] > 230).mean(axis=0) > 0.5)
    assert 420 < us.min() < us.max() < 530 and vs.min() + 500 > 555
    mask = np.ones((590, 1640), bool)
    mask[vs.min() + 500 - 4 :, us.min() - 4 : us.max() + 5] = False
    k = next(i for i, p in enumerate(images) if p.name == "04770.jpg")
    labels = read_culane_label(images[k])[0]
    host_left = labels[1]

    def iou(config: ClassicalConfig) -> float:
        found = ClassicalDetector(camera, config).detect(frames[k], np.random.default_rng(0))
        lanes = boundaries_to_image(camera, found)
        return float(m.culane_iou_matrix([lane.points for lane in lanes], [host_left], (590, 1640)).max())

    assert iou(ClassicalConfig()) < 0.5
    assert iou(ClassicalConfig(roi=Roi(mask=mask))) > 0.6
