"""The composition: frames in, one FramePerception per frame out."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from edge_agent.errors import ConfigError
from edge_agent.pipeline.birdseye import GroundGrid, Roi
from edge_agent.pipeline.perception import Perception, PerceptionConfig
from tests.unit.edge.perception.synthetic_road import SMALL_CAMERA, Road, four_lines, render


def _frames(n: int, speed: float = 20.0, drift: float = 0.0):
    for i in range(n):
        t = i / 30.0
        road = Road(four_lines(offset=-drift * i), phase=speed * t, seed=i)
        yield i, t, render(SMALL_CAMERA, road)


def test_every_frame_gets_a_result_with_ordered_confident_boundaries():
    out = list(Perception(SMALL_CAMERA).run(_frames(12)))
    assert [f.frame_index for f in out] == list(range(12))
    last = out[-1]
    assert [b.slot for b in last.boundaries] == [-2, -1, 1, 2]
    np.testing.assert_allclose([b.boundary.c for b in last.boundaries], [5.475, 1.825, -1.825, -5.475], atol=0.05)
    assert all(0.0 <= b.boundary.confidence <= 1.0 for b in last.boundaries)
    assert {b.boundary.line_type for b in last.boundaries if abs(b.slot) == 1} == {"dashed"}
    assert {b.boundary.line_type for b in last.boundaries if abs(b.slot) == 2} == {"solid"}
    assert len({b.track_id for f in out[3:] for b in f.boundaries}) == 4  # stable identities


def test_batches_give_the_same_results_as_single_frames():
    frames = list(_frames(6))
    one = list(Perception(SMALL_CAMERA).run(frames))
    three = list(Perception(SMALL_CAMERA, PerceptionConfig(batch_size=3)).run(frames))
    assert one == three


def test_studio_range_luma_frames_give_what_bgr_frames_give():
    # What VideoSource(luma=True) yields from an MPEG video: the decoder's Y plane, black 16, white 235.
    frames = list(_frames(12))
    luma = [
        (i, t, np.round(16 + cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) * (219 / 255)).astype(np.uint8))
        for i, t, img in frames
    ]
    from_bgr = list(Perception(SMALL_CAMERA).run(frames))[-1].boundaries
    perception = Perception(SMALL_CAMERA, PerceptionConfig(luma_levels=(16, 235)))
    assert perception.takes_luma
    from_luma = list(perception.run(luma))[-1].boundaries
    assert [b.slot for b in from_luma] == [b.slot for b in from_bgr] == [-2, -1, 1, 2]
    for a, b in zip(from_luma, from_bgr, strict=True):
        assert a.boundary.c == pytest.approx(b.boundary.c, abs=0.01)
        assert a.boundary.confidence == pytest.approx(b.boundary.confidence, abs=0.02)
    # Read as full-range luma, the same frames lose contrast: the levels are not ignored.
    grid = GroundGrid.build(SMALL_CAMERA, Roi())
    assert grid.sample(luma[0][2], (16, 235)).max() > grid.sample(luma[0][2]).max()


def test_threshold_one_reports_nothing():
    out = list(Perception(SMALL_CAMERA, PerceptionConfig(detection_threshold=1.0)).run(_frames(5)))
    assert all(f.boundaries == () for f in out)


def test_frames_of_another_size_are_refused():
    perception = Perception(SMALL_CAMERA)
    with pytest.raises(ConfigError, match="frame is 640x480 px but the camera file describes 960x720"):
        perception.step(0, 0.0, np.zeros((480, 640, 3), np.uint8))


def test_onnx_detector_needs_a_session():
    with pytest.raises(ConfigError, match="needs a model session"):
        Perception(SMALL_CAMERA, PerceptionConfig(detector="onnx"))


@pytest.mark.parametrize("bad", [{"detection_threshold": 1.5}, {"batch_size": 0}, {"detector": "hough"}])
def test_bad_configuration(bad):
    with pytest.raises(ConfigError):
        PerceptionConfig(**bad)


def test_a_recording_resumed_in_the_middle_reports_what_an_uninterrupted_run_reports():
    """The full search's random draws depend on the frame, not on the searches before it."""
    frames = list(_frames(40))
    whole = {f.frame_index: f for f in Perception(SMALL_CAMERA).run(frames)}
    resumed = {f.frame_index: f for f in Perception(SMALL_CAMERA).run(frames[10:])}  # a resume at 10
    for i in range(25, 40):
        assert [b.slot for b in resumed[i].boundaries] == [b.slot for b in whole[i].boundaries]
        np.testing.assert_allclose(
            [b.boundary.c for b in resumed[i].boundaries], [b.boundary.c for b in whole[i].boundaries], atol=0.01
        )
