"""Decoder of the compact ``delta-varint-e7`` polyline form (docs/polyline-encoding.md).

The vehicle has its own encoder (the deployables share only the documented format); both are
pinned to the example in the document by their tests.
"""

from __future__ import annotations

import base64
import binascii
from itertools import accumulate, pairwise

import numpy as np
import numpy.typing as npt

ENCODING = "delta-varint-e7"
_SCALE = np.array([1e7, 1e7, 100.0])
MAX_DELTA = 2**40  # quanta: 360 degrees are 3.6e9 of them; 2**40 times 2**23 values stays below 2**63


class PolylineDecodeError(ValueError):
    """Data that does not follow the encoding; the message says why."""


def decode(data: str, max_vertices: int) -> npt.NDArray[np.float64]:
    """``(N, 3)`` ``[lon, lat, alt]`` vertices; refuses more than ``max_vertices`` before building them."""
    return decode_many([data], max_vertices)[0]


def decode_many(datas: list[str], max_vertices: int) -> list[npt.NDArray[np.float64]]:
    """The ``(N, 3)`` vertices of each of several polylines, decoded in one pass.

    An upload carries a few polylines of a few hundred vertices, where numpy's cost per call, not per
    vertex, is most of the work: decoding them together costs about what one did.  An error does not
    say which polyline it is in; a caller that must say decodes them one by one.  The arrays are views
    of one ``(3, N)`` array (a column at a time is what numpy reduces fast).
    """
    raws = [_bytes(d) for d in datas]
    if any(raw and raw[-1] >= 0x80 for raw in raws):  # the last byte of every varint has the high bit clear
        raise PolylineDecodeError("truncated varint at the end of the data")
    arr = np.frombuffer(b"".join(raws), dtype=np.uint8)
    ends = np.flatnonzero(arr < 0x80)
    # The varints of each polyline: those that end inside its bytes (each polyline's bytes end on one).
    value_ends = [0, *np.searchsorted(ends, list(accumulate(len(raw) for raw in raws))).tolist()]
    for lo, hi in pairwise(value_ends):
        if (hi - lo) % 3:
            raise PolylineDecodeError(f"{hi - lo} values is not a whole number of [lon, lat, alt] vertices")
        if (hi - lo) // 3 > max_vertices:
            raise PolylineDecodeError(f"{(hi - lo) // 3} vertices exceed the cap of {max_vertices}")
    q = np.cumsum(_zigzag_values(arr, ends).reshape(-1, 3).T, axis=1)
    # Each polyline's deltas start from zero: take off the sum of the polylines before it (the last
    # first, so that each takes off its predecessor's sum before that is changed).  Integer sums wrap the
    # same way either way, so each polyline is exactly what decoding it alone gives.
    bounds = [v // 3 for v in value_ends]
    for lo, hi in reversed(list(pairwise(bounds))):
        if lo > 0 and hi > lo:
            q[:, lo:hi] -= q[:, lo - 1 : lo]
    xyz = q / _SCALE[:, None]
    return [xyz[:, lo:hi].T for lo, hi in pairwise(bounds)]


def _bytes(data: str) -> bytes:
    # Strict: padding only at the end (the lenient decoder skipped a '=' in the middle).
    try:
        return base64.b64decode(data + "=" * (-len(data) % 4), altchars=b"-_", validate=True)
    except (binascii.Error, ValueError) as exc:
        raise PolylineDecodeError(f"not base64url ({exc})") from exc


def _zigzag_values(arr: npt.NDArray[np.uint8], ends: npt.NDArray[np.intp]) -> npt.NDArray[np.int64]:
    """The signed values of the varints of ``arr``, which end at ``ends`` (the last byte ends one)."""
    if not len(ends):
        return np.zeros(0, dtype=np.int64)
    starts = np.empty_like(ends)
    starts[0] = 0
    starts[1:] = ends[:-1] + 1
    lengths = ends - starts + 1
    if lengths.max() > 10:
        raise PolylineDecodeError("varint longer than 10 bytes")
    # The tenth byte holds only bit 63; more would overflow 64 bits and wrap to a plausible value.
    if (arr[ends[lengths == 10]] > 1).any():
        raise PolylineDecodeError("varint overflows 64 bits")
    # One value, one encoding: a zero last byte after others only pads the value (0x80 0x00 is 0), and
    # would let two byte strings that differ stand for the same line.
    if (arr[ends[lengths > 1]] == 0).any():
        raise PolylineDecodeError("varint padded with a zero last byte (not the shortest encoding)")
    # Vectorised LEB128: each byte contributes its 7 low bits shifted by 7 x (its index in its varint).
    # The groups of one varint occupy disjoint bits, so a segmented sum is the same as an OR.
    shift = (np.arange(len(arr)) - np.repeat(starts, lengths)).astype(np.uint64) * np.uint64(7)
    values = np.add.reduceat((arr & 0x7F).astype(np.uint64) << shift, starts)
    signed: npt.NDArray[np.int64] = (values >> np.uint64(1)).view(np.int64) ^ -(values & np.uint64(1)).view(np.int64)
    # No difference of valid coordinates comes near MAX_DELTA; below it, the running sums of even the
    # largest body's deltas cannot wrap around int64 either, so a wrapped sum never passes the range check.
    if (np.abs(signed) > MAX_DELTA).any():
        raise PolylineDecodeError(f"a delta beyond {MAX_DELTA} quanta (no coordinate difference is that large)")
    return signed
