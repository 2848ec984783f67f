"""Just enough of ISO/IEC 14496-12 (MP4 / QuickTime boxes) to find a track's samples.

Reads box headers with seeks, so a multi-gigabyte video costs a few kilobytes of reads.  Used to
locate the GoPro ``gpmd`` metadata track and its sample table (offsets, sizes, times).
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from edge_agent.errors import SourceError, os_reason


@dataclass(frozen=True)
class Box:
    kind: bytes
    offset: int  # of the header
    header: int  # header length (8 or 16)
    size: int  # whole box, header included

    @property
    def body(self) -> int:
        return self.offset + self.header

    @property
    def end(self) -> int:
        return self.offset + self.size


@dataclass(frozen=True)
class TrackSamples:
    """A track's samples: file offsets, sizes, and start/duration in seconds of the media clock."""

    handler: bytes
    codec: bytes
    timescale: int
    offsets: list[int]
    sizes: list[int]
    starts_s: list[float]
    durations_s: list[float]


class _Reader:
    def __init__(self, path: Path, f: BinaryIO, length: int) -> None:
        self.path, self.f, self.length = path, f, length

    def fail(self, offset: int, what: str) -> SourceError:
        return SourceError(f"{self.path}: byte offset {offset}: {what}")

    def read(self, offset: int, n: int) -> bytes:
        self.f.seek(offset)
        data = self.f.read(n)
        if len(data) != n:
            raise self.fail(offset, f"file ends inside a box (wanted {n} bytes; truncated?)")
        return data

    def boxes(self, start: int, end: int) -> Iterator[Box]:
        off = start
        while off + 8 <= end:
            size, kind = struct.unpack(">I4s", self.read(off, 8))
            header = 8
            if size == 1:
                (size,) = struct.unpack(">Q", self.read(off + 8, 8))
                header = 16
            elif size == 0:
                size = end - off
            if size < header or off + size > end:
                raise self.fail(off, f"box {kind!r} of {size} bytes runs past its parent (truncated?)")
            yield Box(kind, off, header, size)
            off += size

    def child(self, box: Box, kind: bytes) -> Box | None:
        return next((b for b in self.boxes(box.body, box.end) if b.kind == kind), None)

    def need(self, box: Box, kind: bytes) -> Box:
        found = self.child(box, kind)
        if found is None:
            raise self.fail(box.offset, f"{box.kind.decode(errors='replace')} box has no {kind.decode()} box")
        return found

    def full_body(self, box: Box) -> bytes:
        return self.read(box.body, box.size - box.header)


def is_mp4(head: bytes) -> bool:
    return len(head) >= 8 and head[4:8] in (b"ftyp", b"moov", b"mdat", b"free", b"wide", b"skip")


def _table(body: bytes, entry: str, r: _Reader, box: Box) -> list[tuple[int, ...]]:
    (count,) = struct.unpack(">I", body[4:8])
    width = struct.calcsize(">" + entry)
    if 8 + count * width > len(body):
        raise r.fail(box.offset, f"{box.kind.decode()} table of {count} entries is cut short")
    return [struct.unpack_from(">" + entry, body, 8 + i * width) for i in range(count)]


def _sample_sizes(r: _Reader, stbl: Box) -> list[int]:
    box = r.need(stbl, b"stsz")
    body = r.full_body(box)
    uniform, count = struct.unpack(">II", body[4:12])
    if uniform:
        return [uniform] * count
    if 12 + 4 * count > len(body):
        raise r.fail(box.offset, "stsz table is cut short")
    return list(struct.unpack_from(f">{count}I", body, 12))


def _chunk_offsets(r: _Reader, stbl: Box) -> list[int]:
    box = r.child(stbl, b"stco")
    if box is not None:
        return [e[0] for e in _table(r.full_body(box), "I", r, box)]
    box = r.need(stbl, b"co64")
    return [e[0] for e in _table(r.full_body(box), "Q", r, box)]


def _sample_offsets(r: _Reader, stbl: Box, sizes: list[int]) -> list[int]:
    chunks = _chunk_offsets(r, stbl)
    stsc_box = r.need(stbl, b"stsc")
    stsc = _table(r.full_body(stsc_box), "III", r, stsc_box)
    offsets: list[int] = []
    for i, (first, per_chunk, _desc) in enumerate(stsc):
        last = stsc[i + 1][0] - 1 if i + 1 < len(stsc) else len(chunks)
        for chunk in range(first, last + 1):
            if chunk - 1 >= len(chunks):
                raise r.fail(stsc_box.offset, f"stsc names chunk {chunk} of {len(chunks)}")
            off = chunks[chunk - 1]
            for _ in range(per_chunk):
                if len(offsets) == len(sizes):
                    return offsets
                offsets.append(off)
                off += sizes[len(offsets) - 1]
    return offsets


def _timescale(r: _Reader, mdia: Box) -> int:
    body = r.full_body(r.need(mdia, b"mdhd"))
    scale = struct.unpack_from(">I", body, 20 if body[0] == 1 else 12)[0]
    if scale <= 0:
        raise r.fail(mdia.offset, "mdhd timescale is 0")
    return int(scale)


def _track(r: _Reader, trak: Box) -> TrackSamples:
    mdia = r.need(trak, b"mdia")
    handler = r.full_body(r.need(mdia, b"hdlr"))[8:12]
    stbl = r.need(r.need(mdia, b"minf"), b"stbl")
    stsd = r.full_body(r.need(stbl, b"stsd"))
    codec = stsd[12:16] if len(stsd) >= 16 else b""
    scale = _timescale(r, mdia)
    stts_box = r.need(stbl, b"stts")
    starts: list[float] = []
    durations: list[float] = []
    clock = 0
    for count, delta in _table(r.full_body(stts_box), "II", r, stts_box):
        for _ in range(count):
            starts.append(clock / scale)
            durations.append(delta / scale)
            clock += delta
    sizes = _sample_sizes(r, stbl)
    offsets = _sample_offsets(r, stbl, sizes)
    n = min(len(sizes), len(offsets), len(starts))
    return TrackSamples(handler, codec, scale, offsets[:n], sizes[:n], starts[:n], durations[:n])


def find_track(path: Path, codec: bytes) -> tuple[TrackSamples, list[bytes]] | None:
    """The first track whose sample description is ``codec`` and its sample bytes, or None."""
    try:
        with path.open("rb") as f:
            length = f.seek(0, 2)
            r = _Reader(path, f, length)
            moov = next((b for b in r.boxes(0, length) if b.kind == b"moov"), None)
            if moov is None:
                raise r.fail(0, "no moov box (not an MP4, or a recording that was never finalised)")
            for trak in (b for b in r.boxes(moov.body, moov.end) if b.kind == b"trak"):
                track = _track(r, trak)
                if track.codec == codec:
                    payloads = [r.read(o, s) for o, s in zip(track.offsets, track.sizes, strict=True)]
                    return track, payloads
    except OSError as exc:
        raise SourceError(f"{path}: {os_reason(exc)}") from None
    return None
