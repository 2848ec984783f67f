"""The classical detector on rendered roads: positions, line types, confidence, robustness."""

from __future__ import annotations

import numpy as np
import pytest

import edge_agent.pipeline.detect_classical as detect_classical
from edge_agent.pipeline.detect_classical import ClassicalConfig, ClassicalDetector
from edge_agent.pipeline.image_lanes import boundaries_to_image
from edge_agent.pipeline.parallel_search import SearchConfig
from tests.unit.edge.perception.synthetic_road import SIM_CAMERA, SMALL_CAMERA, Marking, Road, four_lines, render

XS = np.array([5.0, 10.0, 15.0, 20.0, 25.0, 30.0])


def _errors(road: Road, boundaries) -> list[float]:
    """Largest lateral error at 5..30 m of each found boundary against the nearest painted line."""
    out = []
    for b in boundaries:
        m = min(road.markings, key=lambda mk: abs(road.lateral(mk, np.array([10.0]))[0] - b.lateral(10.0)))
        visible = XS[b.x_min - 1.0 <= XS]
        out.append(float(np.max(np.abs(b.lateral(visible) - road.lateral(m, visible)))))
    return out


@pytest.mark.parametrize("a", [0.0, 0.0015, -0.002])
def test_four_boundaries_within_five_centimetres(a):
    road = Road(four_lines(), a=a, b=0.01)
    found = ClassicalDetector(SMALL_CAMERA).detect(render(SMALL_CAMERA, road), np.random.default_rng(0))
    assert len(found) == 4
    assert max(_errors(road, found)) < 0.05
    assert [b.line_type for b in found] == ["solid", "dashed", "dashed", "solid"]
    assert all(0.75 <= b.confidence <= 1.0 for b in found)
    assert [b.c for b in found] == sorted((b.c for b in found), reverse=True)  # left to right


def test_full_resolution_with_distortion_yaw_and_roll():
    cam = SIM_CAMERA.with_changes(dist=(-0.2, 0.05, 0.0, 0.0, 0.0), yaw_deg=1.0, roll_deg=0.5)
    road = Road(four_lines(), a=0.001)
    found = ClassicalDetector(cam).detect(render(cam, road), np.random.default_rng(0))
    assert len(found) == 4 and max(_errors(road, found)) < 0.03


def test_worn_paint_gives_lower_confidence_than_fresh_paint():
    fresh = Road(four_lines(), paint=215)
    worn = Road(four_lines(), paint=125, noise=6.0)  # 25 grey levels above the asphalt
    det = ClassicalDetector(SMALL_CAMERA)
    c_fresh = [b.confidence for b in det.detect(render(SMALL_CAMERA, fresh), np.random.default_rng(0))]
    c_worn = [b.confidence for b in det.detect(render(SMALL_CAMERA, worn), np.random.default_rng(0))]
    assert len(c_worn) >= 2
    assert np.mean(c_worn) <= np.mean(c_fresh)


def test_a_vehicle_ahead_and_a_shadow_do_not_make_boundaries():
    road = Road(four_lines(), boxes=((14.0, 18.5, -0.9, 0.9),), shadows=((6.0, 12.0, -7.0, 0.3),))
    found = ClassicalDetector(SMALL_CAMERA).detect(render(SMALL_CAMERA, road), np.random.default_rng(0))
    assert len(found) == 4
    assert max(_errors(road, found)) < 0.05


def test_empty_road_gives_nothing():
    road = Road(())
    assert ClassicalDetector(SMALL_CAMERA).detect(render(SMALL_CAMERA, road), np.random.default_rng(0)) == []


def test_sequential_strategy_also_finds_the_lines():
    road = Road(four_lines(dashed_inner=False))
    det = ClassicalDetector(SMALL_CAMERA, ClassicalConfig(strategy="sequential"))
    found = det.detect(render(SMALL_CAMERA, road), np.random.default_rng(0))
    assert len(found) == 4 and max(_errors(road, found)) < 0.03


def test_image_lanes_start_at_the_bottom_and_follow_the_paint():
    road = Road(four_lines())
    image = render(SMALL_CAMERA, road)
    found = ClassicalDetector(SMALL_CAMERA).detect(image, np.random.default_rng(0))
    lanes = boundaries_to_image(SMALL_CAMERA, found)
    host = [ln for ln, b in zip(lanes, found, strict=True) if abs(b.c) < 3]
    assert len(host) == 2
    for lane, b in zip(host, [b for b in found if abs(b.c) < 3], strict=True):
        u, v = lane.points[0]
        # Extended down to where the line leaves the frame: the bottom row or a side.
        assert v > SMALL_CAMERA.height - 3 or u < 3 or u > SMALL_CAMERA.width - 3
        ground = SMALL_CAMERA.image_to_vehicle(lane.points)
        np.testing.assert_allclose(ground[:, 1], b.lateral(ground[:, 0]), atol=1e-6)
    assert all(0 <= ln.confidence <= 1 for ln in lanes)


def _detect_once(image, joint_hypothesis: bool = True):
    config = ClassicalConfig(search=SearchConfig(joint_hypothesis=joint_hypothesis))
    return ClassicalDetector(SMALL_CAMERA, config).detect(image, np.random.default_rng(0))


def test_a_sharp_bend_is_found_under_the_joint_searchs_shape():
    """Two lines on a bend of 200 m radius: searched one parameter at a time, the shared shape is wrong
    (heading 0.12 for 0.03), and one of the two fits lands 1.2 m off its line with both under 0.6; the
    shape searched jointly gives both lines, 3 cm off and confident, and that set has the more
    confidence, so it is the one kept."""
    road = Road((Marking(1.8, dashed=True), Marking(-1.8)), a=0.0025, b=0.03)
    image = render(SMALL_CAMERA, road)
    one = _detect_once(image, joint_hypothesis=False)
    assert max(_errors(road, one)) > 0.5 and all(b.confidence < 0.6 for b in one)
    found = _detect_once(image)
    assert len(found) == 2 and max(_errors(road, found)) < 0.05
    assert all(b.confidence >= 0.75 for b in found)
    assert _detect_once(image) == found  # the same start for both searches: reproducible


def test_without_a_prior_the_set_with_more_confidence_is_kept(monkeypatch):
    """Whichever search's shape wins, the boundaries are those of that shape alone; of these two roads,
    the bend is won by the joint search's shape and the gentler curve by the other's."""
    jointly_only = detect_classical.search_shape_jointly
    winners = []
    for road in (Road((Marking(1.8, dashed=True), Marking(-1.8)), a=0.0025, b=0.03), Road(four_lines(), a=0.0015)):
        image = render(SMALL_CAMERA, road)
        one = _detect_once(image, joint_hypothesis=False)
        with monkeypatch.context() as m:
            m.setattr(detect_classical, "search_shape", lambda x, y, w, c, prior=None: jointly_only(x, y, w, c))
            joint = _detect_once(image, joint_hypothesis=False)
        assert one != joint
        kept = _detect_once(image)
        assert kept == max(one, joint, key=lambda bs: sum(b.confidence for b in bs))
        winners.append("joint" if kept == joint else "one")
    assert winners == ["joint", "one"]
