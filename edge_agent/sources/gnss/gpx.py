"""GPX 1.0 / 1.1 track points (``<trkpt lat lon><ele><time>``), parsed only through defusedxml.

A SAX handler keeps the line of every element, so a bad point is reported by file and line.
Optional children understood: ``hdop`` (else ``pdop``), ``fix`` (none/2d/3d/dgps/pps), ``speed``
(GPX 1.0, or any ``speed`` element inside ``extensions``).
"""

from __future__ import annotations

import math
import xml.sax
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import defusedxml
import defusedxml.sax

from edge_agent.errors import SourceError, os_reason
from edge_agent.pipeline.gnss_track import FIX_NONE, FIX_UNKNOWN, GnssTrack

_FIX = {"none": FIX_NONE, "2d": 2, "3d": 3, "dgps": 3, "pps": 3}
_CHILDREN = {"ele", "time", "hdop", "pdop", "fix", "speed"}


def parse_iso_time(text: str) -> float:
    """ISO 8601 with a zone (``Z`` or ``±hh:mm``) → seconds since the epoch; naive means UTC."""
    value = datetime.fromisoformat(text.strip().replace("Z", "+00:00").replace("z", "+00:00"))
    if value.tzinfo is None:
        value = value.replace(tzinfo=UTC)
    return value.timestamp()


def _local(name: str) -> str:
    return name.rsplit("}", 1)[-1].rsplit(":", 1)[-1]


class _Handler(xml.sax.ContentHandler):
    def __init__(self, path: Path) -> None:
        super().__init__()
        self.path = path
        self.rows: list[tuple[float, float, float, float, float, int, float]] = []
        self._locator: Any = None
        self._point: dict[str, str] | None = None
        self._point_line = 0
        self._child: str | None = None
        self._text: list[str] = []
        self._seen_gpx = False

    def setDocumentLocator(self, locator: Any) -> None:
        self._locator = locator

    def _line(self) -> int:
        return int(self._locator.getLineNumber()) if self._locator is not None else 0

    def startElement(self, name: str, attrs: Any) -> None:
        tag = _local(name)
        if not self._seen_gpx:
            if tag != "gpx":
                raise SourceError(f"{self.path}: line {self._line()}: root element is <{tag}>, not <gpx>")
            self._seen_gpx = True
        if tag == "trkpt":
            self._point = {"lat": attrs.get("lat", ""), "lon": attrs.get("lon", "")}
            self._point_line = self._line()
        elif self._point is not None and tag in _CHILDREN:
            self._child = tag
            self._text = []

    def characters(self, content: str) -> None:
        if self._child is not None:
            self._text.append(content)

    def endElement(self, name: str) -> None:
        tag = _local(name)
        if self._point is None:
            return
        if tag == self._child:
            self._point.setdefault(tag, "".join(self._text).strip())
            self._child = None
        elif tag == "trkpt":
            self.rows.append(self._row(self._point))
            self._point = None

    def _row(self, p: dict[str, str]) -> tuple[float, float, float, float, float, int, float]:
        where = f"{self.path}: line {self._point_line}"
        try:
            lat, lon = float(p["lat"]), float(p["lon"])
        except ValueError:
            raise SourceError(f"{where}: trkpt lat/lon {p['lat']!r}, {p['lon']!r} are not numbers") from None
        if not (math.isfinite(lat) and math.isfinite(lon) and abs(lat) <= 90 and abs(lon) <= 180):
            raise SourceError(f"{where}: trkpt lat/lon {lat}, {lon} out of range")
        if "time" not in p:
            raise SourceError(f"{where}: trkpt has no <time>")
        try:
            t = parse_iso_time(p["time"])
            alt = float(p["ele"]) if p.get("ele") else math.nan
            dop = float(p.get("hdop") or p.get("pdop") or "nan")
            speed = float(p["speed"]) if p.get("speed") else math.nan
        except ValueError as exc:
            raise SourceError(f"{where}: {exc}") from None
        fix = _FIX.get(p.get("fix", "").lower(), FIX_UNKNOWN)
        return (t, lat, lon, alt, dop, fix, speed)


def read_gpx(path: Path) -> GnssTrack:
    """All track points of all tracks and segments, in time order."""
    handler = _Handler(path)
    parser = defusedxml.sax.make_parser()
    parser.setContentHandler(handler)
    parser.setFeature(xml.sax.handler.feature_namespaces, False)
    try:
        parser.parse(str(path))
    except xml.sax.SAXParseException as exc:
        raise SourceError(
            f"{path}: line {exc.getLineNumber()}, column {exc.getColumnNumber()}: {exc.getMessage()}"
        ) from None
    except defusedxml.DefusedXmlException as exc:
        raise SourceError(f"{path}: refused: {exc}") from None
    except OSError as exc:
        raise SourceError(f"{path}: {os_reason(exc)}") from None
    if not handler.rows:
        raise SourceError(f"{path}: no <trkpt> with a position and a time")
    return GnssTrack.from_rows(handler.rows, source=f"gpx:{path}")
