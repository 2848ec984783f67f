"""The shared-shape search: what each of its two searches recovers, and the offsets under a shape."""

from __future__ import annotations

import numpy as np
import pytest

from edge_agent.pipeline.parallel_search import (
    SearchConfig,
    _concentration,
    find_offsets,
    search_shape,
    search_shape_jointly,
)

CONFIG = SearchConfig()
XS = np.linspace(4.0, 39.0, 60)


def _lines(a: float, b: float, k: float, offsets: tuple[float, ...], clutter: int = 0, seed: int = 0):
    """Points on parallel boundaries ``y = a x² + b x + c (1 + k x)``, 3 cm of noise, and uniform clutter."""
    rng = np.random.default_rng(seed)
    x = np.tile(XS, len(offsets))
    y = np.concatenate([a * XS**2 + b * XS + c * (1 + k * XS) for c in offsets]) + rng.normal(0, 0.03, x.size)
    x = np.concatenate([x, rng.uniform(4.0, 39.0, clutter)])
    y = np.concatenate([y, rng.uniform(-8.0, 8.0, clutter)])
    return x, y, np.full(x.size, XS[1] - XS[0])  # each point stands for the road to the next


def _worst_miss(shape, a: float, b: float) -> float:
    """Largest difference of the shared shape's lateral term from the true one over the points' range."""
    return float(np.max(np.abs(shape[0] * XS**2 + shape[1] * XS - (a * XS**2 + b * XS))))


@pytest.mark.parametrize("search", [search_shape, search_shape_jointly])
def test_both_searches_recover_a_straight_road_seen_through_a_wrong_pitch(search):
    a, b, k = 0.0, 0.03, 0.008  # lines fanning out 0.8 % per metre: a pitch error of about 0.7°
    x, y, w = _lines(a, b, k, (5.4, 1.8, -1.8), clutter=100)
    found = search(x, y, w, CONFIG)
    assert found[1] == pytest.approx(b, abs=0.005) and found[2] == pytest.approx(k, abs=0.002)
    assert _worst_miss(found, a, b) < 0.15


def test_a_bend_needs_heading_and_curvature_searched_together():
    """A bend of 330 m radius seen from 4 to 39 m: searched one parameter at a time, the heading is
    chosen first, at no curvature, and the chord's heading it settles on keeps the curvature from being
    found (0.0002 and 0.07 instead of 0.0015 and 0: about 0.8 m off at the far end).  Searched together,
    both are found, and the points line up better under them."""
    a, b = 0.0015, 0.0
    x, y, w = _lines(a, b, 0.0, (1.8, -1.8))
    jointly, one_at_a_time = search_shape_jointly(x, y, w, CONFIG), search_shape(x, y, w, CONFIG)
    assert _worst_miss(jointly, a, b) < 0.1
    score = _concentration(x, y, w, np.array([jointly, one_at_a_time]), CONFIG.bin_m)
    assert score[0] >= score[1]


def test_a_prior_narrows_the_search_around_it():
    a, b, k = 0.0015, 0.0, 0.0
    x, y, w = _lines(a, b, k, (1.8, -1.8))
    found = search_shape(x, y, w, CONFIG, prior=(0.0014, 0.01, 0.0))  # the previous frame's shape, say
    assert _worst_miss(found, a, b) < 0.1


def test_the_offsets_are_the_peaks_left_to_right():
    x, y, w = _lines(0.001, -0.03, 0.0, (1.8, -1.8, 5.4), clutter=60, seed=1)
    shape = find_offsets(x, y, w, search_shape_jointly(x, y, w, CONFIG), CONFIG)
    lines = shape.support > 10.0  # m of road: the clutter piles up a metre or two here and there
    assert shape.offsets[lines] == pytest.approx([5.4, 1.8, -1.8], abs=0.15)
    assert np.all(np.diff(shape.offsets) < 0)


@pytest.mark.parametrize("search", [search_shape, search_shape_jointly])
def test_points_where_a_searched_fan_meets_the_lines_do_not_break_the_search(search):
    """The fan K = -0.02 searched scales the lines' spacing by 1 + K x, which is 0 at 50 m, the far end
    of the default window (and below 0.1 from 45 m).  Points there once sent u to infinity, and the
    histogram's size with it (an OverflowError on the Udacity frames with a camera seeing 50 m)."""
    xs = np.linspace(4.0, 50.0, 60)
    x, y = np.tile(xs, 2), np.concatenate([np.full(xs.size, 1.8), np.full(xs.size, -1.8)])
    w = np.full(x.size, xs[1] - xs[0])
    found = search(x, y, w, CONFIG)
    assert abs(found[0]) < 1e-4 and abs(found[1]) < 0.005 and abs(found[2]) < 0.002
    assert find_offsets(x, y, w, found, CONFIG).offsets == pytest.approx([1.8, -1.8], abs=0.1)


def test_the_offsets_leave_out_the_points_past_where_the_fan_meets_the_lines():
    xs = np.linspace(4.0, 50.0, 60)
    x, y = np.tile(xs, 2), np.concatenate([1.8 * (1 - 0.024 * xs), -1.8 * (1 - 0.024 * xs)])
    shape = find_offsets(x, y, np.full(x.size, xs[1] - xs[0]), (0.0, 0.0, -0.024), CONFIG)
    assert shape.offsets[shape.support > 5.0] == pytest.approx([1.8, -1.8], abs=0.1)
    assert np.all(np.isfinite(shape.offsets))
    assert (
        find_offsets(x[x > 45], y[x > 45], np.ones(int((x > 45).sum())), (0.0, 0.0, -0.024), CONFIG).offsets.size == 0
    )
