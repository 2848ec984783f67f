"""Slab joints searched for as lane lines: the valley search, and its place in the detector on the two
concrete frames of the TuSimple sample."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import edge_agent.pipeline.detect_classical as detect_classical
import edge_agent.pipeline.raised_markers as raised_markers
from edge_agent.pipeline.detect_classical import ClassicalConfig, ClassicalDetector
from edge_agent.pipeline.slab_joints import JointConfig, joint_lines, valley_response
from tests.unit.edge.perception.synthetic_road import SIM_CAMERA, Marking, Road, four_lines, render
from tests.unit.edge.perception.test_raised_markers import _label_lines, _on, _tusimple_frame

CAMERA = SIM_CAMERA.scaled(512 / 1920)


def _joint(c: float) -> Marking:
    """A sawn joint: a dark line 8 cm wide (the road is grey level 100)."""
    return Marking(c, width=0.08, paint=60)


def _searched(image: np.ndarray, config: JointConfig | None = None):
    detector = ClassicalDetector(CAMERA)
    detector.candidates(image)
    assert detector._last_grey is not None
    cfg = detector.config
    joints = config or cfg.joints
    return detector, joint_lines(
        detector.grid, detector._last_grey, (0.0, 0.0, 0.0), detector._row_length, cfg.candidates, joints, cfg.fit, 2.0
    )


def test_dark_joints_are_found_and_capped_below_the_threshold():
    detector, lines = _searched(render(CAMERA, Road((_joint(1.8), _joint(-1.85)), noise=4.0)))
    assert sorted(round(float(f.params[2]), 1) for f in lines) == [-1.9, 1.8]
    assert all(f.cap == 0.7 and f.marked is not None and f.marked > 30.0 for f in lines)
    z = valley_response(detector.grid, detector._last_grey, detector.config.candidates, JointConfig()).z
    ys = detector.grid.ys
    on_joint = z[:, np.abs(ys - 1.8) < 0.08].max(axis=1)  # the strongest cell per row at the joint
    off_joint = z[:, np.abs(ys) < 0.5]  # the middle of the lane
    assert on_joint[on_joint >= 0].mean() > 4 * off_joint[off_joint >= 0].mean()


@pytest.mark.parametrize(
    "markings",
    [
        (),  # plain concrete: noise stands no line
        (Marking(0.9, width=0.4, paint=80),),  # a wide dark stain along a wheel path
    ],
)
def test_no_joint_no_line(markings):
    _, lines = _searched(render(CAMERA, Road(markings, noise=4.0)))
    assert lines == []


def test_two_joints_a_lane_apart_pass_as_a_pair_and_one_alone_does_not():
    pair = ClassicalDetector(CAMERA).detect(render(CAMERA, Road((_joint(1.8), _joint(-1.85)), noise=4.0)))
    assert [round(b.c, 1) for b in pair if b.confidence >= 0.75] == [1.8, -1.9]
    alone = ClassicalDetector(CAMERA).detect(render(CAMERA, Road((_joint(1.8),), noise=4.0)))
    assert all(b.confidence < 0.75 for b in alone)
    off = ClassicalConfig(joints=JointConfig(enabled=False))
    assert ClassicalDetector(CAMERA, off).detect(render(CAMERA, Road((_joint(1.8), _joint(-1.85)), noise=4.0))) == []


def test_paint_only_roads_do_not_search(monkeypatch):
    calls = []
    monkeypatch.setattr(detect_classical, "joint_lines", lambda *a, **k: calls.append(1) or [])
    small = SIM_CAMERA.scaled(0.5)
    ClassicalDetector(small).detect(render(small, Road(four_lines(), noise=5.0)), np.random.default_rng(0))
    assert calls == []  # every boundary found: the search does not run


def _detect(camera, image, joints: bool = True):
    config = ClassicalConfig(joints=replace(JointConfig(), enabled=joints))
    return ClassicalDetector(camera, config).detect(image, np.random.default_rng(0))


def test_the_far_left_joint_of_a_dotted_concrete_highway(data_dir):
    """TuSimple clips/0313-1/14900: the far-left line is a joint between slabs, with no paint and too
    few dots to find as a line of them; a lane from the host-left line of dots, it passes as a pair."""
    camera, image, label = _tusimple_frame(data_dir, "14900")
    (far_left,) = [line for line in _label_lines(camera, label) if line[0] > 3.0]
    (found,) = [b for b in _detect(camera, image) if _on(b, far_left)]
    assert found.confidence >= 0.75
    assert not any(_on(b, far_left) for b in _detect(camera, image, joints=False))


def test_a_joint_takes_the_place_of_a_faint_band_beside_it(data_dir, monkeypatch):
    """TuSimple clips/0313-1/8260: the host-right line is a joint with dots on it; the sensitive pass
    finds a bright band beside the joint (0.2 m off) as faint paint.  The joint search finds the same
    line across the whole window, on the joint: its line takes the band's place."""
    camera, image, label = _tusimple_frame(data_dir, "8260")
    (host_right,) = [line for line in _label_lines(camera, label) if -2.5 < line[0] < 0.0]
    (found,) = [b for b in _detect(camera, image) if _on(b, host_right)]
    assert found.confidence >= 0.75
    monkeypatch.setattr(raised_markers, "follows", lambda *a: True)  # the band kept, marked by the joint
    kept = [b for b in _detect(camera, image) if -2.5 < b.c < 0.0]
    assert len(kept) == 1 and not _on(kept[0], host_right)
