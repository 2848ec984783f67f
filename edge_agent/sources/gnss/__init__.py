"""GNSS readers: GPX, NMEA 0183, CSV ``t,lat,lon,alt`` and GoPro GPMF (MP4 ``gpmd`` track or raw).

``read_gnss(path)`` recognises the format by its first bytes (falling back to the extension) and
returns one :class:`~edge_agent.pipeline.gnss_track.GnssTrack`.  Files that cannot be read as
what they look like raise :class:`~edge_agent.errors.SourceError` naming the file and the line
or byte offset.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from edge_agent.errors import SourceError, os_reason
from edge_agent.pipeline.gnss_track import GnssTrack
from edge_agent.sources.gnss.csv_log import read_csv
from edge_agent.sources.gnss.gopro import read_gopro_mp4, read_gpmf_raw
from edge_agent.sources.gnss.gpx import read_gpx
from edge_agent.sources.gnss.mp4 import is_mp4
from edge_agent.sources.gnss.nmea import read_nmea

__all__ = ["GnssTrack", "detect_format", "read_gnss"]

Reader = Callable[[Path], GnssTrack]
READERS: dict[str, Reader] = {
    "gpx": read_gpx,
    "nmea": read_nmea,
    "csv": read_csv,
    "gopro-mp4": read_gopro_mp4,
    "gpmf-raw": read_gpmf_raw,
}
_BY_EXTENSION = {
    ".gpx": "gpx", ".nmea": "nmea", ".nma": "nmea", ".csv": "csv", ".mp4": "gopro-mp4",
    ".mov": "gopro-mp4", ".360": "gopro-mp4", ".raw": "gpmf-raw", ".gpmf": "gpmf-raw",
}  # fmt: skip


def _sniff(head: bytes) -> str | None:
    if is_mp4(head):
        return "gopro-mp4"
    if head.startswith(b"DEVC"):
        return "gpmf-raw"
    text = head.lstrip(b"\xef\xbb\xbf").lstrip()
    if text.startswith(b"<"):
        return "gpx"
    if text[:1] in (b"$", b"!"):
        return "nmea"
    first = text.split(b"\n", 1)[0].decode("utf-8", errors="replace")
    columns = {c.strip() for c in first.split(",")}
    if {"t", "lat", "lon"} <= columns:
        return "csv"
    return None


def detect_format(path: Path) -> str:
    """One of the keys of :data:`READERS`."""
    try:
        with path.open("rb") as f:
            head = f.read(512)
    except OSError as exc:
        raise SourceError(f"{path}: {os_reason(exc)}") from None
    if not head:
        raise SourceError(f"{path}: the file is empty")
    kind = _sniff(head) or _BY_EXTENSION.get(path.suffix.lower())
    if kind is None:
        raise SourceError(f"{path}: not a GNSS format this agent reads (GPX, NMEA 0183, CSV, GoPro GPMF)")
    return kind


def read_gnss(path: Path | str) -> GnssTrack:
    """The fixes of a GNSS log or GoPro recording, in time order (all of them, fix 0 included)."""
    p = Path(path)
    return READERS[detect_format(p)](p)
