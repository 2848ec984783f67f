"""The GPS track of a GoPro recording: the ``gpmd`` track of its MP4, or raw GPMF payloads.

Timing (GPS5): the samples of a payload are spread evenly over that payload's span in the track's
sample table (``stts``); the media clock is tied to UTC by the median of ``GPSU - payload start``
over the payloads with a fix (the first payload's GPSU is often stale, the median ignores it).
GPS9 samples carry their own UTC time, which is used as it is.  Raw payload files (no sample
table) are timed by each payload's GPSU, spread to the next payload's GPSU (1 s for the last).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import numpy.typing as npt

from edge_agent.errors import SourceError, os_reason
from edge_agent.pipeline.gnss_track import FIX_UNKNOWN, GnssTrack
from edge_agent.sources.gnss.gpmf import GpmfError, GpsBlock, gps_blocks, parse_klv
from edge_agent.sources.gnss.mp4 import find_track

_NOMINAL_PAYLOAD_S = 1.0


def _pick(blocks: list[GpsBlock], kind: str) -> GpsBlock | None:
    return next((b for b in blocks if b.kind == kind), None)


def _assemble(path: Path, chosen: list[GpsBlock], times: list[npt.NDArray[np.float64]]) -> GnssTrack:
    if not chosen or sum(b.rows.shape[0] for b in chosen) == 0:
        raise SourceError(f"{path}: the GPMF telemetry holds no GPS5 or GPS9 samples")
    rows = np.concatenate([b.rows for b in chosen])
    t = np.concatenate(times)
    if chosen[0].kind == "GPS9":
        dop, fix = rows[:, 7], rows[:, 8].astype(np.int64)
    else:
        dop = np.concatenate([np.full(b.rows.shape[0], np.nan if b.dop is None else b.dop) for b in chosen])
        fix = np.concatenate(
            [np.full(b.rows.shape[0], FIX_UNKNOWN if b.fix is None else b.fix) for b in chosen]
        ).astype(np.int64)
    return GnssTrack(
        t=t,
        lat=rows[:, 0],
        lon=rows[:, 1],
        alt=rows[:, 2],
        dop=dop,
        fix=fix,
        speed=rows[:, 3],
        source=f"gpmf:{path}",
    ).sorted_unique()


def _kind(per_payload: list[list[GpsBlock]]) -> str:
    return "GPS9" if any(_pick(bs, "GPS9") for bs in per_payload) else "GPS5"


def _media_offset(path: Path, chosen: list[tuple[GpsBlock, float]]) -> float:
    diffs = [b.gpsu - start for b, start in chosen if b.gpsu is not None and (b.fix or 0) >= 2]
    if not diffs:
        diffs = [b.gpsu - start for b, start in chosen if b.gpsu is not None]
    if not diffs:
        raise SourceError(f"{path}: GPS5 samples without any GPSU time stamp")
    return float(np.median(diffs))


def read_gopro_mp4(path: Path) -> GnssTrack:
    found = find_track(path, b"gpmd")
    if found is None:
        raise SourceError(f"{path}: the MP4 has no GoPro gpmd telemetry track")
    track, payloads = found
    per_payload: list[list[GpsBlock]] = []
    for offset, payload in zip(track.offsets, payloads, strict=True):
        try:
            per_payload.append(gps_blocks(payload))
        except GpmfError as exc:
            raise SourceError(f"{path}: byte offset {offset + exc.offset}: bad GPMF: {exc}") from None
    kind = _kind(per_payload)
    chosen: list[tuple[GpsBlock, float]] = []
    times: list[npt.NDArray[np.float64]] = []
    for blocks, start, dur in zip(per_payload, track.starts_s, track.durations_s, strict=True):
        block = _pick(blocks, kind)
        if block is None:
            continue
        chosen.append((block, start))
        n = block.rows.shape[0]
        times.append(start + np.arange(n) * (dur / max(n, 1)))
    if kind == "GPS5" and chosen:
        offset_s = _media_offset(path, chosen)
        times = [t + offset_s for t in times]
    else:
        times = [np.asarray(b.times()) for b, _ in chosen]
    return _assemble(path, [b for b, _ in chosen], times)


def read_gpmf_raw(path: Path) -> GnssTrack:
    """Concatenated raw GPMF payloads (one top-level DEVC per payload), as gpmf-parser ships them."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise SourceError(f"{path}: {os_reason(exc)}") from None
    per_payload: list[list[GpsBlock]] = []
    try:
        devcs = parse_klv(data)
    except GpmfError as exc:
        raise SourceError(f"{path}: byte offset {exc.offset}: bad GPMF: {exc}") from None
    for d in devcs:
        try:
            per_payload.append(gps_blocks(data[d.offset : d.offset + 8 + len(d.data)]))
        except GpmfError as exc:
            raise SourceError(f"{path}: byte offset {d.offset + exc.offset}: bad GPMF: {exc}") from None
    kind = _kind(per_payload)
    chosen = [b for bs in per_payload if (b := _pick(bs, kind)) is not None]
    if kind == "GPS9":
        return _assemble(path, chosen, [np.asarray(b.times()) for b in chosen])
    if any(b.gpsu is None for b in chosen):
        raise SourceError(f"{path}: a GPS5 payload without GPSU cannot be timed without the MP4")
    starts = [float(b.gpsu) for b in chosen if b.gpsu is not None]
    ends = [*starts[1:], starts[-1] + _NOMINAL_PAYLOAD_S] if starts else []
    times = [
        s + np.arange(b.rows.shape[0]) * ((e - s) / max(b.rows.shape[0], 1))
        for b, s, e in zip(chosen, starts, ends, strict=True)
    ]
    return _assemble(path, chosen, times)
