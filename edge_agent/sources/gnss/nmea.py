"""NMEA 0183 logs: ``RMC`` (date, position, speed) and ``GGA`` (altitude, fix, HDOP) sentences.

Any talker is accepted (``$GP``, ``$GN``, ``$GL``, ``$GA``, ``$GB``...).  Sentences of other
types are skipped; a checksum that does not match, or an RMC/GGA sentence that does not parse,
is an error naming the line.  RMC and GGA of the same epoch (same time of day) are merged; GGA
takes its date from the RMC sentences around it, so a log needs at least one RMC.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from datetime import UTC, date, datetime
from pathlib import Path

from edge_agent.errors import SourceError, os_reason
from edge_agent.pipeline.gnss_track import FIX_NONE, FIX_UNKNOWN, GnssTrack

_KNOTS = 1852.0 / 3600.0
_SENTENCE = re.compile(r"^[$!](?P<body>[^*]*)(?:\*(?P<sum>[0-9A-Fa-f]{2}))?$")


@dataclass
class _Epoch:
    tod: float  # seconds of the UTC day
    line: int
    date: tuple[int, int, int] | None = None
    lat: float = math.nan
    lon: float = math.nan
    alt: float = math.nan
    dop: float = math.nan
    fix: int = FIX_UNKNOWN
    speed: float = math.nan


def _checksum(body: str) -> int:
    value = 0
    for ch in body.encode("ascii", errors="replace"):
        value ^= ch
    return value


def _tod(text: str) -> float:
    if len(text) < 6:
        raise ValueError(f"time {text!r} is not hhmmss[.sss]")
    h, m, s = int(text[0:2]), int(text[2:4]), float(text[4:])
    if h > 23 or m > 59 or s >= 61:
        raise ValueError(f"time {text!r} out of range")
    return h * 3600 + m * 60 + s


def _angle(value: str, hemi: str, degree_digits: int) -> float:
    if not value:
        return math.nan
    deg = int(value[:degree_digits])
    minutes = float(value[degree_digits:])
    if minutes >= 60:
        raise ValueError(f"minutes {minutes} >= 60 in {value!r}")
    out = deg + minutes / 60.0
    if hemi in ("S", "W"):
        return -out
    if hemi not in ("N", "E"):
        raise ValueError(f"hemisphere {hemi!r}")
    return out


def _rmc(f: list[str], ep: _Epoch) -> bool:
    if len(f) < 10:
        raise ValueError(f"RMC has {len(f)} fields, expected at least 10")
    if f[2] != "A":  # V: the receiver says this fix is void
        ep.fix = FIX_NONE
        return False
    ep.lat, ep.lon = _angle(f[3], f[4], 2), _angle(f[5], f[6], 3)
    ep.speed = float(f[7]) * _KNOTS if f[7] else math.nan
    d = f[9]
    if len(d) != 6:
        raise ValueError(f"date {d!r} is not ddmmyy")
    ep.date = (2000 + int(d[4:6]), int(d[2:4]), int(d[0:2]))
    try:
        date(*ep.date)  # here, where the error can name the line, not when the times are assigned
    except ValueError:
        raise ValueError(f"date {d!r} is not a valid ddmmyy date") from None
    return True


def _gga(f: list[str], ep: _Epoch) -> bool:
    if len(f) < 10:
        raise ValueError(f"GGA has {len(f)} fields, expected at least 10")
    quality = int(f[6]) if f[6] else 0
    if quality == 0:
        ep.fix = FIX_NONE
        return False
    if math.isnan(ep.lat):
        ep.lat, ep.lon = _angle(f[2], f[3], 2), _angle(f[4], f[5], 3)
    ep.fix = 3 if quality in (1, 2, 4, 5, 9) else 2
    ep.dop = float(f[8]) if f[8] else math.nan
    ep.alt = float(f[9]) if f[9] else math.nan
    return True


def _parse_lines(path: Path, text: str) -> list[_Epoch]:
    epochs: list[_Epoch] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        m = _SENTENCE.match(line)
        if m is None:
            raise SourceError(f"{path}: line {lineno}: not an NMEA sentence: {line[:40]!r}")
        body = m.group("body")
        if m.group("sum") is not None and int(m.group("sum"), 16) != _checksum(body):
            raise SourceError(f"{path}: line {lineno}: checksum mismatch")
        fields = body.split(",")
        kind = fields[0][2:] if len(fields[0]) == 5 else ""
        if kind not in ("RMC", "GGA"):
            continue
        if m.group("sum") is None:
            raise SourceError(f"{path}: line {lineno}: {kind} sentence without a checksum (truncated?)")
        try:
            tod = _tod(fields[1])
            ep = epochs[-1] if epochs and epochs[-1].tod == tod else None
            if ep is None:
                ep = _Epoch(tod=tod, line=lineno)
                epochs.append(ep)
            (_rmc if kind == "RMC" else _gga)(fields, ep)
        except (ValueError, IndexError) as exc:
            raise SourceError(f"{path}: line {lineno}: bad {kind} sentence: {exc}") from None
    return epochs


def _assign_dates(path: Path, epochs: list[_Epoch]) -> list[float]:
    """Epoch times; a GGA-only epoch takes the date of the nearest RMC, rolled over midnight."""
    dated = [i for i, e in enumerate(epochs) if e.date is not None]
    if not dated:
        raise SourceError(f"{path}: no valid RMC sentence, so the log has no date")
    times: list[float] = []
    for i, e in enumerate(epochs):
        j = min(dated, key=lambda k: abs(k - i))
        ref = epochs[j]
        assert ref.date is not None
        day = datetime(*ref.date, tzinfo=UTC).timestamp()
        t = day + e.tod
        ref_t = day + ref.tod
        if t - ref_t > 43200:
            t -= 86400
        elif ref_t - t > 43200:
            t += 86400
        times.append(t)
    return times


def read_nmea(path: Path) -> GnssTrack:
    """The valid fixes of an NMEA 0183 log, in time order."""
    try:
        text = path.read_bytes().decode("ascii", errors="strict")
    except UnicodeDecodeError as exc:
        raise SourceError(f"{path}: byte offset {exc.start}: not ASCII text, so not NMEA 0183") from None
    except OSError as exc:
        raise SourceError(f"{path}: {os_reason(exc)}") from None
    epochs = _parse_lines(path, text)
    if not epochs:
        raise SourceError(f"{path}: no RMC or GGA sentence")
    times = _assign_dates(path, epochs)
    rows = [
        (t, e.lat, e.lon, e.alt, e.dop, e.fix, e.speed)
        for t, e in zip(times, epochs, strict=True)
        if e.fix != FIX_NONE and math.isfinite(e.lat)
    ]
    if not rows:
        raise SourceError(f"{path}: no sentence with a valid fix")
    return GnssTrack.from_rows(rows, source=f"nmea:{path}")
