"""Preparation: every kind of bad geometry is rejected with a reason; nothing raises."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from cloud_api.geometry.prepare import prepare
from cloud_api.geometry.types import FusionSettings, Observation
from tests.unit.cloud.geometry.helpers import obs, straight

SETTINGS = FusionSettings()


def _good(n: int = 3) -> list[Observation]:
    return [obs(i, straight(1.75 - 3.5 * (i % 2) + 0.3 * i, 0, 300), f"d{i}", position=1 + i % 2) for i in range(n)]


def test_clean_lines_pass_with_stations_along_the_direction_of_travel() -> None:
    out = prepare(_good(), None, SETTINGS)
    assert not out.rejected and len(out.lines) == 3
    for line in out.lines:
        assert np.all(np.diff(line.s) > 0)
        assert line.s[-1] - line.s[0] == pytest.approx(300.0, abs=1.0)


@pytest.mark.parametrize(
    ("xyz", "reason"),
    [
        (np.array([[0.0, 0.0, 0.0], [np.nan, 1.0, 0.0], [2.0, 0.0, 0.0]]), "non-finite"),
        (np.zeros((5, 3)), "zero length"),
        (np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]), "too short"),
        (np.zeros((4, 2)), "must be (N, 3)"),
        (np.array([[0.0, 0.0, 0.0], [50.0, 0.0, 0.0], [20.0, 0.1, 0.0], [60.0, 0.2, 0.0]]), "reverses inside"),
    ],
)
def test_degenerate_geometry_is_rejected_with_its_reason(xyz: np.ndarray, reason: str) -> None:
    out = prepare([*_good(), obs(99, xyz, "bad")], None, SETTINGS)
    assert reason in out.rejected[99]
    assert {line.obs.obs_id for line in out.lines} == {0, 1, 2}


def test_a_loop_is_rejected_as_self_intersecting() -> None:
    t = np.linspace(0, 2.2 * np.pi, 400)
    loop = np.column_stack([100 + 30 * np.sin(t), 30 - 30 * np.cos(t), np.zeros_like(t)])
    out = prepare([*_good(), obs(99, loop, "bad")], None, SETTINGS)
    assert out.rejected[99] in ("self-intersecting (loop)", "doubles back along the road (stations not increasing)")
    assert "loop" in out.rejected[99]


def test_a_line_running_across_the_road_or_far_from_it_is_rejected() -> None:
    across = np.column_stack([np.full(30, 100.0), np.linspace(-15, 15, 30), np.zeros(30)])
    far = straight(60.0, 0, 300)
    out = prepare([*_good(), obs(98, across, "x"), obs(99, far, "y")], None, SETTINGS)
    assert "across the road" in out.rejected[98] or "doubles back" in out.rejected[98]
    assert "off the road" in out.rejected[99]


def test_a_reversed_line_is_flipped_or_rejected_as_configured() -> None:
    rev = obs(99, straight(2.5, 0, 300)[::-1].copy(), "r")
    flipped = prepare([*_good(), rev], None, SETTINGS)
    assert 99 in flipped.flipped and 99 not in flipped.rejected
    line = next(line for line in flipped.lines if line.obs.obs_id == 99)
    assert np.all(np.diff(line.s) > 0)
    strict = prepare([*_good(), rev], None, FusionSettings(reversed_lines="reject"))
    assert "reversed" in strict.rejected[99]


def test_the_direction_of_travel_is_the_majority_even_when_the_longest_line_is_reversed() -> None:
    lines = _good(4)
    lines.append(obs(9, straight(1.75, -50, 350)[::-1].copy(), "long"))
    out = prepare(lines, None, SETTINGS)
    assert out.flipped == [9]


def test_identical_and_near_identical_repeats_are_duplicates() -> None:
    base = straight(1.75, 0, 300)
    near = base.copy()
    near[:, 1] += 0.02
    near = near[10:-10]  # a shorter repeat within 2 cm
    apart = base.copy()
    apart[:, 1] += 0.2
    out = prepare([obs(1, base, "a"), obs(2, base.copy(), "b"), obs(3, near, "c"), obs(4, apart, "d")], None, SETTINGS)
    assert out.rejected[2].startswith("duplicate of obs 1 (identical")
    assert out.rejected[3].startswith("duplicate of obs 1 (within 2.0 cm")
    assert 4 not in out.rejected


def test_nothing_usable_still_returns_an_axis() -> None:
    out = prepare([obs(1, np.zeros((3, 3)), "a")], None, SETTINGS)
    assert out.lines == [] and "zero length" in out.rejected[1]
    assert prepare([], None, SETTINGS).lines == []


def _far(obs_id: int, east_m: float) -> Observation:
    """A plausible line under the region's road id, ``east_m`` away along the x axis."""
    line = straight(1.75, 0, 300)
    line[:, 0] += east_m
    return obs(obs_id, line, f"far{obs_id}", position=1)


def test_a_line_far_from_the_road_does_not_grow_its_axis() -> None:
    """Once, a line 15 000 km away under the same road id grew the axis across the globe (its state
    from 336 KB to 18 MB) before the line itself was rejected as off the road."""
    first = prepare(_good(), None, SETTINGS)
    state = first.axis.to_state()
    out = prepare([*_good(), _far(99, 1.5e7)], state, SETTINGS)
    assert out.rejected[99] == "not on this road: 15000 km from its other lines (> 20 km)"
    assert out.axis.to_state() == state and {line.obs.obs_id for line in out.lines} == {0, 1, 2}
    near = prepare([*_good(), _far(99, 2_000.0)], state, SETTINGS)  # 2 km on: the road goes on
    assert 99 not in near.rejected and near.axis.s_range[1] > first.axis.s_range[1] + 1_500.0


def test_in_a_new_region_lone_far_lines_cannot_seed_the_axis() -> None:
    """Far lines longer than the road's own are still rejected: the seed is the line with the most
    line length within reach, not the longest."""
    far = [_far(90 + k, 1e6 * (k + 1)) for k in range(3)]
    far = [replace(f, xyz=np.vstack([f.xyz, f.xyz[-1] + [600.0, 0.0, 0.0]])) for f in far]  # longer than the road's
    out = prepare([*_good(), *far], None, SETTINGS)
    assert {line.obs.obs_id for line in out.lines} == {0, 1, 2}
    assert all(out.rejected[90 + k].startswith("not on this road") for k in range(3))
    assert out.axis.s_range[1] - out.axis.s_range[0] < 1_000.0
