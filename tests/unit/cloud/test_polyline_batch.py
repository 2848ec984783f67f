"""The one-pass decoding and checking of an upload's polylines agrees with the polyline-by-polyline path.

The fast path (``decode_many`` and ``_vertices_ok``) only decides whether the slow path would pass;
any disagreement would either store a polyline that breaks a rule or refuse a good upload.
"""

from __future__ import annotations

import base64
from datetime import UTC, datetime
from itertools import pairwise

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cloud_api.errors import InvalidInput
from cloud_api.geometry.polyline_codec import PolylineDecodeError, decode, decode_many
from cloud_api.geometry.webmercator import MAX_LAT
from cloud_api.schemas.uploads import UploadIn
from cloud_api.services import upload_rules
from cloud_api.services.upload_rules import MAX_SEGMENT_DEG, Limits, _check_vertices, _vertices_ok, check_upload
from edge_agent.codec.polyline import decode as reference_decode
from edge_agent.codec.polyline import encode
from tests.uploads import dumps, upload


def _line(rng: np.random.Generator, n: int) -> np.ndarray:
    start = np.array([rng.uniform(-179, 179), rng.uniform(-89, 89), rng.uniform(-100, 3000)])
    steps = rng.normal(0.0, [3e-5, 3e-5, 0.2], size=(n, 3))
    scale = np.array([1e7, 1e7, 100.0])
    return np.round((start + np.cumsum(steps, axis=0)) * scale) / scale


@given(st.lists(st.integers(0, 300), min_size=1, max_size=6), st.integers(0, 2**32 - 1))
@settings(max_examples=60, deadline=None)
def test_decode_many_is_decode_of_each(sizes, seed):
    rng = np.random.default_rng(seed)
    datas = [encode(_line(rng, n)) if n else "" for n in sizes]
    together = decode_many(datas, 10_000)
    assert len(together) == len(datas)
    for data, got in zip(datas, together, strict=True):
        # The vehicle's decoder is a separate, byte-at-a-time implementation of the same format.
        reference = reference_decode(data).reshape(-1, 3)
        assert got.shape == reference.shape
        assert np.array_equal(got, reference)
        assert np.array_equal(decode(data, 10_000), reference)


def test_decode_many_refuses_what_decode_refuses():
    good = encode(_line(np.random.default_rng(1), 5))
    raw = base64.urlsafe_b64decode(good + "=" * (-len(good) % 4))

    def b64(data: bytes) -> str:
        return base64.urlsafe_b64encode(data).decode().rstrip("=")

    bad = {
        "not base64url": "AAAAA",  # 5 characters: no whole number of bytes
        "truncated varint": b64(raw + b"\x80"),
        "not a whole number": b64(raw + b"\x01"),
        "longer than 10 bytes": b64(b"\xff" * 11 + b"\x01" + b"\x00\x00"),
        # 3 x 2^64 + z in ten bytes wrapped to z: a vertex far out of range decoded as a plausible one.
        "overflows 64 bits": b64(b"\x80" * 9 + b"\x06" + b"\x00\x00"),
        # Deltas of 2^62 sum to a multiple of 2^64 after four vertices: back to where they started.
        "delta beyond": b64(b"\x80" * 8 + b"\x80\x01" + b"\x00\x00"),
        # 0x81 0x00 is 1 in two bytes: the same line as 0x01, in other bytes.
        "padded with a zero last byte": b64(raw[:-1] + bytes([raw[-1] | 0x80]) + b"\x00"),
        "Discontinuous padding": good[:4] + "=" + good[4:],
        "exceed the cap": encode(_line(np.random.default_rng(2), 12)),
    }
    for message, data in bad.items():
        for datas in ([data], [good, data], [data, good]):
            with pytest.raises(PolylineDecodeError, match=message):
                decode_many(datas, 10)
        with pytest.raises(PolylineDecodeError, match=message):
            decode(data, 10)


def _slow_ok(coords: list[np.ndarray]) -> bool:
    try:
        for c in coords:
            _check_vertices(c, ["x"])
    except InvalidInput:
        return False
    return True


BREAKS = ("none", "nan", "inf", "lon", "lat", "alt", "jump", "repeat", "short")


@given(
    st.lists(st.tuples(st.integers(2, 40), st.sampled_from(BREAKS), st.integers(0, 39)), min_size=1, max_size=5),
    st.integers(0, 2**32 - 1),
)
@settings(max_examples=200, deadline=None)
def test_one_pass_check_agrees_with_each_polyline_check(specs, seed):
    rng = np.random.default_rng(seed)
    coords = []
    for n, brk, at in specs:
        c = _line(rng, n)
        k = at % n
        if brk == "nan":
            c[k, k % 3] = np.nan
        elif brk == "inf":
            c[k, 2] = -np.inf
        elif brk in ("lon", "lat", "alt"):
            # The whole polyline moved just past one end of the range: no jump rule can catch it instead.
            axis, (low, high) = {
                "lon": (0, (-180.0, 180.0)),
                "lat": (1, (-MAX_LAT, MAX_LAT)),
                "alt": (2, (-1000.0, 10_000.0)),
            }[brk]
            if at % 2:
                c[:, axis] += high + 1e-6 - c[:, axis].min()
            else:
                c[:, axis] += low - 1e-6 - c[:, axis].max()
        elif brk == "jump" and n > 1:
            c[k:, 0] += MAX_SEGMENT_DEG * 1.01 if k else 0.0
        elif brk == "repeat":
            c[:] = c[0]
        elif brk == "short":
            c = c[:1]
        coords.append(c)
    # The same arrays the decoder gives: views of one (3, N) array.
    columns = np.concatenate([c.T for c in coords], axis=1)
    bounds = np.cumsum([0, *[len(c) for c in coords]])
    views = [columns[:, lo:hi].T for lo, hi in pairwise(bounds)]
    assert _vertices_ok(views) == _slow_ok(coords)
    assert _vertices_ok(coords) == _slow_ok(coords)


def test_a_jump_between_two_polylines_is_not_a_segment():
    a = _line(np.random.default_rng(3), 10)
    b = a + np.array([1.0, 1.0, 0.0])  # a degree away: fine as the start of another polyline
    assert _vertices_ok([a, b])
    assert not _vertices_ok([np.concatenate([a, b])])


def _upload_with(lines: list[np.ndarray]) -> UploadIn:
    body = upload("veh-1", lanes=len(lines) // 3)
    for k, lane in enumerate(body["lanes"]):
        for j, name in enumerate(("left_boundary", "right_boundary", "trajectory")):
            lane[name] = {"encoding": "delta-varint-e7", "data": encode(lines[3 * k + j])}
    return UploadIn.model_validate_json(dumps(body))


LIMITS = Limits(max_lanes=64, max_vertices=20_000, max_total_vertices=200_000, max_clock_skew_s=86_400)


def _rows_or_error(up: UploadIn) -> object:
    try:
        rows = check_upload(up, token_vehicle="veh-1", limits=LIMITS, now=datetime.now(UTC))
    except InvalidInput as exc:
        return exc.details
    return [(r.kind, r.lane_index, r.coords.tolist()) for r in rows]


@pytest.mark.parametrize("brk", ["none", "jump", "short", "alt"])
def test_both_paths_of_check_upload_answer_the_same(monkeypatch, brk):
    rng = np.random.default_rng(5)
    lines = [_line(rng, 60) for _ in range(6)]
    if brk == "jump":
        lines[4][30:, 1] += 0.2
    elif brk == "short":
        lines[2] = lines[2][:1]
    elif brk == "alt":
        lines[3][:, 2] = 20_000.0
    up = _upload_with(lines)
    fast = _rows_or_error(up)
    monkeypatch.setattr(upload_rules, "FAST_PATH_CHARS", 0)  # every upload checked polyline by polyline
    slow = _rows_or_error(up)
    assert fast == slow
    assert isinstance(fast, list) and (brk == "none") == isinstance(fast[0], tuple)


def test_a_big_upload_is_not_decoded_all_at_once(monkeypatch):
    """Past FAST_PATH_CHARS the caps of each polyline bound the memory before it is spent."""
    calls = []
    monkeypatch.setattr(upload_rules, "decode_many", lambda *a: calls.append(a) or [])
    monkeypatch.setattr(upload_rules, "FAST_PATH_CHARS", 100)
    up = _upload_with([_line(np.random.default_rng(6), 60) for _ in range(3)])
    assert len(_rows_or_error(up)) == 3  # type: ignore[arg-type]
    assert calls == []
