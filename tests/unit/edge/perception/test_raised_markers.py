"""Lines of raised pavement markers: the spot response, the line search and its place in the detector."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

import edge_agent.pipeline.detect_classical as detect_classical
import edge_agent.pipeline.raised_markers as raised_markers
from edge_agent.pipeline.detect_classical import ClassicalConfig, ClassicalDetector
from edge_agent.pipeline.parallel_search import SearchConfig
from edge_agent.pipeline.raised_markers import MarkerConfig, marker_lines, markers_along, paired_lines, spot_response
from edge_agent.pipeline.vanishing import estimate_from_frames, guess_camera
from edge_agent.sources.lane_labels import read_tusimple_labels
from tests.unit.edge.perception.synthetic_road import SIM_CAMERA, Marking, Road, four_lines, render

CAMERA = SIM_CAMERA.scaled(512 / 1920)  # 512x384: a dot is a few pixels, as in the TuSimple sample
LANE = 3.65


def _dots(c: float) -> Marking:
    """Botts' dots: 0.12 m markers every 1.2 m."""
    return Marking(c, dashed=True, width=0.12, dash=(0.12, 1.08))


def _streak(c: float) -> Marking:
    """A polished wheel path: a faint bright band along the road, which the ridge filter also sees."""
    return Marking(c, width=0.3, paint=118)


def _detect(image: np.ndarray, markers: bool):
    config = ClassicalConfig(markers=MarkerConfig(enabled=markers))
    return ClassicalDetector(CAMERA, config).detect(image, np.random.default_rng(0))


def _along(z: np.ndarray, ys: np.ndarray, c: float) -> float:
    """Mean over the rows of the strongest spot response within 0.1 m of offset c."""
    band = z[:, np.abs(ys - c) < 0.1]
    band = np.where(band < 0, np.nan, band)
    rows = np.isfinite(band).any(axis=1)
    return float(np.nanmax(band[rows], axis=1).mean())


def test_spot_response_is_strongest_on_dots():
    image = render(CAMERA, Road((_dots(1.8), Marking(-1.8), _streak(0.0)), noise=3.0))
    detector = ClassicalDetector(CAMERA)
    detector.candidates(image)
    assert detector._last_grey is not None
    z = spot_response(detector.grid, detector._last_grey, (0.0, 0.0, 0.0), MarkerConfig()).z
    ys = detector.grid.ys
    dots, line, streak, road = (_along(z, ys, c) for c in (1.8, -1.8, 0.0, 3.5))
    assert dots > 3 * streak and streak < 2 * road  # a wheel path is bright across only
    # A thin solid line sampled at 512 px flickers from row to row (pixel phase), so it is not zero;
    # the dots still stand above it.
    assert dots > line


def _tusimple_frame(data_dir: Path, clip: str):
    """One frame of the TuSimple sample, with the camera estimated from all of them."""
    root = data_dir / "tusimple_512x288"
    labels = read_tusimple_labels(root / "label_data_1280x720_original.json")
    images = [cv2.imread(str(root / lab.raw_file)) for lab in labels]
    camera = estimate_from_frames(images, guess_camera(512, 288, 60.0)).camera
    k = next(i for i, lab in enumerate(labels) if f"/{clip}/" in lab.raw_file)
    return camera, images[k], labels[k]


def _frame_4(data_dir: Path):
    """TuSimple's raised-marker frame (clips/0313-1/14900): host lane marked by Botts' dots on concrete."""
    return _tusimple_frame(data_dir, "14900")


def _label_lines(camera, label) -> list[tuple[float, float]]:
    """Each labelled lane as y = c + b x in the vehicle frame (labels at 1280x720, the frame x0.4)."""
    out = []
    for lane in label.lanes:
        px = np.array([(x * 0.4, y * 0.4) for x, y in zip(lane, label.h_samples, strict=True) if x >= 0])
        if len(px) < 2:  # a lane labelled with no point at all
            continue
        ground = camera.image_to_vehicle(px)
        ok = np.isfinite(ground).all(axis=1) & (ground[:, 0] > 3) & (ground[:, 0] < 60)
        a, b = np.polyfit(ground[ok, 0], ground[ok, 1], 1)
        out.append((float(b), float(a)))
    return out


def test_the_dots_of_a_real_concrete_highway_are_found(data_dir, monkeypatch):
    camera, image, label = _frame_4(data_dir)
    host = [line for line in _label_lines(camera, label) if abs(line[0]) < 2.5]
    assert len(host) == 2

    without = _detect_with(camera, image, markers=False)
    assert not any(_on(b, line) for b in without for line in host)
    found = _detect_with(camera, image, markers=True)
    for line in host:
        near = [b for b in found if _on(b, line)]
        assert len(near) == 1
        assert near[0].confidence >= 0.75  # the two lines, a lane apart, corroborate each other
    monkeypatch.setattr(detect_classical, "paired_lines", lambda fits, *args: fits)
    alone = _detect_with(camera, image, markers=True)
    for line in host:
        near = [b for b in alone if _on(b, line)]
        assert len(near) == 1
        assert 0.5 <= near[0].confidence < 0.75  # each alone stays below the threshold


def _on(b, line) -> bool:
    """Within 0.3 m of the labelled lane at 10 and 20 m."""
    return all(abs(b.lateral(x) - (line[0] + line[1] * x)) < 0.3 for x in (10.0, 20.0))


def test_a_fitted_row_of_markers_counts_the_road_it_marks(data_dir, monkeypatch):
    """TuSimple clips/0313-2/520: the host-left line is a row of Botts' dots in groups about 7 m apart.

    The ridge filter finds it, but its support is the dots alone (0.3 of its length), which leaves it
    just below the threshold under the shape of the search one parameter at a time; the groups along it
    mark the road between them.  (Under the shape of the joint search, the detector's other hypothesis,
    the line is fitted confidently without them, and that hypothesis wins when the markers are off: the
    rule is shown under the one search.)"""
    camera, image, label = _tusimple_frame(data_dir, "520")
    (host_left,) = [line for line in _label_lines(camera, label) if 0.0 < line[0] < 2.5]
    (default,) = [b for b in _detect_with(camera, image, markers=True) if _on(b, host_left)]
    assert default.confidence >= 0.75
    (found,) = [b for b in _detect_with(camera, image, True, joint_hypothesis=False) if _on(b, host_left)]
    assert found.confidence >= 0.75 and found.strength < 0.5
    monkeypatch.setattr(detect_classical, "markers_along", lambda *a, **k: None)
    (alone,) = [b for b in _detect_with(camera, image, True, joint_hypothesis=False) if _on(b, host_left)]
    assert alone.confidence < 0.75 and alone.c == found.c  # the same line, less sure


def test_markers_along_a_boundary_need_a_row_of_them():
    """Dash ends are spots too, but 9 m apart; noise alone stands no row of spots."""
    image = render(CAMERA, Road((Marking(0.5 * LANE, dashed=True), Marking(-0.5 * LANE)), noise=3.0))
    detector = ClassicalDetector(CAMERA)
    fits = detector.fit_supported(detector.candidates(image), np.random.default_rng(0))
    assert detector._last_grey is not None
    config = MarkerConfig()
    response = spot_response(detector.grid, detector._last_grey, (0.0, 0.0, 0.0), config)
    (dashed,) = [f for f in fits if abs(f.params[2] - 0.5 * LANE) < 0.2]
    marked = markers_along(detector.grid, response, dashed, config)
    assert marked is None or marked < 0.5 * dashed.covered_length()  # gaps of 9 m are not bridged
    nowhere = replace(dashed, params=np.array([0.0, 0.0, 0.0]))  # the middle of the host lane
    assert markers_along(detector.grid, response, nowhere, config) is None


def _detect_with(camera, image, markers: bool, joint_hypothesis: bool = True):
    config = ClassicalConfig(
        markers=MarkerConfig(enabled=markers), search=SearchConfig(joint_hypothesis=joint_hypothesis)
    )
    return ClassicalDetector(camera, config).detect(image, np.random.default_rng(0))


def test_marker_lines_need_several_markers():
    image = render(CAMERA, Road((Marking(0.5 * LANE, dashed=True, width=0.12, dash=(0.12, 30.0)),), noise=5.0))
    detector = ClassicalDetector(CAMERA)
    detector.candidates(image)
    assert detector._last_grey is not None
    cfg = detector.config
    lines = marker_lines(
        detector.grid, detector._last_grey, (0.0, 0.0, 0.0), detector._row_length, cfg.markers, cfg.fit, 2.0
    )
    assert lines == []


def test_paint_only_roads_are_left_as_they_were(monkeypatch):
    image = render(CAMERA, Road(four_lines(), noise=5.0))
    assert [(round(b.c, 3), round(b.confidence, 3)) for b in _detect(image, markers=True)] == [
        (round(b.c, 3), round(b.confidence, 3)) for b in _detect(image, markers=False)
    ]
    calls = []
    monkeypatch.setattr(detect_classical, "marker_lines", lambda *a, **k: calls.append(1) or [])
    small = SIM_CAMERA.scaled(0.5)
    ClassicalDetector(small).detect(render(small, Road(four_lines(), noise=5.0)), np.random.default_rng(0))
    assert calls == []  # every boundary found: the search does not run


def test_a_line_of_markers_a_lane_from_another_boundary_is_corroborated():
    from edge_agent.pipeline.boundary_set import BoundarySetConfig, Fitted, confidence
    from edge_agent.pipeline.parabola import PointSet

    bs, cfg = BoundarySetConfig(), MarkerConfig()

    def line(c: float, heading: float = 0.0, cap: float = 0.7, marked: float | None = 12.0) -> Fitted:
        xs = np.arange(8.0, 24.0, 2.0 if marked is not None else 0.25)  # dots, or continuous paint
        support = PointSet.from_xy(np.column_stack([xs, c + heading * xs]))
        return Fitted(np.array([0.0, heading, c]), support, cap=cap, marked=marked)

    dots, partner = line(1.8), line(-1.85)
    assert confidence(dots, bs) < 0.75
    out = paired_lines([dots, partner], bs, cfg)
    assert all(f.grid == bs.grid_weight for f in out)  # each lends the other the lane grid's weight
    assert confidence(out[0], bs) >= 0.75
    for other in (line(0.3), line(-1.85, heading=0.08), line(-7.5), line(-1.85, cap=0.2)):
        assert paired_lines([dots, other], bs, cfg)[0].grid == 0.0  # not a lane, not parallel, too weak
    paint = line(-1.85, cap=1.0, marked=None)  # a painted boundary corroborates, but is not itself judged
    assert confidence(paint, bs) >= cfg.pair_partner
    assert [f.grid for f in paired_lines([dots, paint], bs, cfg)] == [bs.grid_weight, 0.0]


def test_a_faint_line_the_marker_search_also_finds_is_a_line_of_markers(data_dir, monkeypatch):
    """TuSimple clips/0313-1/8260: Botts' dots on concrete, and one painted line, the far left.

    The sensitive pass finds the host-left line of dots as faint paint, capped below the threshold;
    the marker search, across the whole window, finds a line of dots in the same place.  Two
    detections of one line: it is a line of markers, and the far-left line a lane away corroborates it."""
    camera, image, label = _tusimple_frame(data_dir, "8260")
    (host_left,) = [line for line in _label_lines(camera, label) if 0.0 < line[0] < 2.5]
    (found,) = [b for b in _detect_with(camera, image, markers=True) if _on(b, host_left)]
    assert found.confidence >= 0.75
    monkeypatch.setattr(raised_markers, "same_line_marked", lambda fit, *args: fit)
    (alone,) = [b for b in _detect_with(camera, image, markers=True) if _on(b, host_left)]
    assert 0.5 <= alone.confidence < 0.75 and alone.c == found.c  # the same fit, less sure


def test_only_the_same_line_is_marked():
    from edge_agent.pipeline.boundary_set import BoundarySetConfig, Fitted
    from edge_agent.pipeline.parabola import PointSet
    from edge_agent.pipeline.raised_markers import same_line_marked

    bs = BoundarySetConfig()

    def fit(c: float, heading: float = 0.0, cap: float = 0.6, marked: float | None = None, step: float = 0.5):
        xs = np.arange(8.0, 24.0, step)
        support = PointSet.from_xy(np.column_stack([xs, c + heading * xs]))
        return Fitted(np.array([0.0, heading, c]), support, cap=cap, marked=marked)

    faint, dots = fit(1.8, step=2.0), fit(1.9, cap=0.7, marked=14.0, step=2.0)
    assert same_line_marked(faint, dots, bs, 0.25).marked == 14.0
    for other in (fit(2.2, cap=0.7, marked=14.0), fit(1.9, heading=0.08, cap=0.7, marked=14.0), fit(1.9)):
        assert same_line_marked(faint, other, bs, 0.25).marked is None  # 0.4 m off, not parallel, no dots
    strong = fit(1.8, cap=1.0, step=0.25)  # confident on its own: the markers add nothing
    assert same_line_marked(strong, dots, bs, 0.25).marked is None


def test_a_line_follows_a_fit_when_its_own_points_lie_on_it():
    from edge_agent.pipeline.boundary_set import Fitted
    from edge_agent.pipeline.parabola import PointSet
    from edge_agent.pipeline.raised_markers import follows

    def line(c: float, heading: float = 0.0) -> Fitted:
        xs = np.arange(8.0, 24.0, 2.0)
        return Fitted(np.array([0.0, heading, c]), PointSet.from_xy(np.column_stack([xs, c + heading * xs])))

    fit = line(1.8)
    assert follows(fit, line(1.9), 0.15) and not follows(fit, line(2.0), 0.15)
    assert not follows(fit, line(1.8, heading=0.02), 0.15)  # 0.3 m off at the middle of its points


def test_headings_are_judged_against_the_boundaries_that_remain(data_dir):
    """TuSimple clips/0313-1/14900: until the marker lines replace it, a vehicle's edge across the lanes
    is the only other long line, and the outer-right line (2.8 m of paint) runs 0.2 rad off it.  Judged
    against the lines of dots and joints that take its place, it is parallel: no heading penalty
    (judged once, its agreement is 0.001).

    The road shape is given, as video gives the previous frame's: the one the shape search found here
    until it stopped counting points past where its fan meets the lines (MIN_FAN_SCALE).  Under the
    shape it finds now the outer line is not fitted at all, so the search would decide this test,
    not the rule."""
    camera, image, label = _frame_4(data_dir)
    (outer,) = [line for line in _label_lines(camera, label) if line[0] < -4.0]
    detector = ClassicalDetector(camera)
    fits = detector.fit_supported(detector.candidates(image), np.random.default_rng(0), (0.002, 0.07, 0.016))
    (found,) = [f for f in fits if all(abs(float(f.lateral(np.array(x))) - (outer[0] + outer[1] * x)) < 0.3
                                       for x in (10.0, 20.0))]  # fmt: skip
    assert found.agreement == 1.0
