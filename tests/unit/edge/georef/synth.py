"""Synthetic drives with known geometry: a road, a host path, GNSS, OSM and perception frames.

The road is a smoothed reference line (an OSM way chain or a made-up curve) with lane boundaries
at given lateral offsets; the host drives at constant speed along a lateral path (lane changes
included).  Perception is what an ideal perception stage would report: for every boundary within
two slots of the host, the parabola fitted to the true boundary 5–40 m ahead in the vehicle frame,
with stable track ids, slots and lane-change events.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.ndimage import gaussian_filter1d

from edge_agent.geo.enu import LocalFrame
from edge_agent.pipeline.sync import Poses
from edge_agent.pipeline.types import FramePerception, LineType, ParabolicBoundary, TrackedBoundary

T0 = 1_797_242_400.0  # 2026-12-14T10:00:00Z

CAMERA = {
    "width": 1920, "height": 1440, "fx": 1100.0, "fy": 1100.0, "cx": 960.0, "cy": 720.0,
    "dist": [0.0, 0.0, 0.0, 0.0, 0.0], "height_m": 1.35, "pitch_deg": 3.0, "yaw_deg": 0.0,
    "roll_deg": 0.0, "fps": 30.0,
}  # fmt: skip


@dataclass
class ReferenceLine:
    """A smooth plane curve sampled every ``step`` metres (ENU)."""

    xy: np.ndarray
    step: float
    _tangent: np.ndarray | None = field(default=None, repr=False)

    @classmethod
    def from_polyline(cls, xy: np.ndarray, step: float = 0.5, sigma_m: float = 4.0) -> ReferenceLine:
        seg = np.hypot(*np.diff(xy, axis=0).T)
        s = np.r_[0.0, np.cumsum(seg)]
        grid = np.arange(0.0, s[-1], step)
        dense = np.column_stack([np.interp(grid, s, xy[:, 0]), np.interp(grid, s, xy[:, 1])])
        smooth = gaussian_filter1d(dense, sigma_m / step, axis=0, mode="nearest")
        # Re-parametrise by arc length after smoothing.
        seg = np.hypot(*np.diff(smooth, axis=0).T)
        s2 = np.r_[0.0, np.cumsum(seg)]
        grid2 = np.arange(0.0, s2[-1], step)
        return cls(np.column_stack([np.interp(grid2, s2, smooth[:, 0]), np.interp(grid2, s2, smooth[:, 1])]), step)

    @property
    def length(self) -> float:
        return float((self.xy.shape[0] - 1) * self.step)

    def at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points and unit left normals at stations ``s``."""
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.length)
        grid = np.arange(self.xy.shape[0]) * self.step
        p = np.column_stack([np.interp(s, grid, self.xy[:, 0]), np.interp(s, grid, self.xy[:, 1])])
        if self._tangent is None:
            self._tangent = np.gradient(self.xy, axis=0)
        tangent = self._tangent
        t = np.column_stack([np.interp(s, grid, tangent[:, 0]), np.interp(s, grid, tangent[:, 1])])
        t /= np.linalg.norm(t, axis=1, keepdims=True)
        return p, np.column_stack([-t[:, 1], t[:, 0]])


@dataclass
class Drive:
    """Inputs and truth of one synthetic drive."""

    ref: ReferenceLine
    frame: LocalFrame
    offsets: Callable[[np.ndarray], np.ndarray]  # station → (M, B) boundary offsets, left to right
    host_offset: Callable[[np.ndarray], np.ndarray]  # station → host lateral offset
    speed: float = 25.0
    fps: float = 30.0
    s0: float = 50.0
    s1: float | None = None
    alt: float = 100.0
    gnss_rate: float = 18.0
    gnss_noise_m: float = 0.0
    seed: int = 1
    still_start_s: float = 0.0  # seconds standing at s0 before driving off
    still_end_s: float = 0.0
    max_slot: int = 2
    _cache: dict[int, FramePerception] = field(default_factory=dict, repr=False)

    # --------------------------------------------------------------- motion
    def _station(self, t: np.ndarray) -> np.ndarray:
        end = (self.s1 if self.s1 is not None else self.ref.length - 60.0) - self.s0
        moving = np.clip(t - self.still_start_s, 0.0, end / self.speed)
        return self.s0 + self.speed * moving

    @property
    def duration(self) -> float:
        end = (self.s1 if self.s1 is not None else self.ref.length - 60.0) - self.s0
        return self.still_start_s + end / self.speed + self.still_end_s

    @property
    def n_frames(self) -> int:
        return int(self.duration * self.fps)

    def host_xy(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Host position and heading at times ``t`` (s since the recording start)."""
        s = self._station(t)
        p, n = self.ref.at(s)
        xy = p + self.host_offset(s)[:, None] * n
        ds = 0.05
        p2, n2 = self.ref.at(s + ds)
        ahead = p2 + self.host_offset(s + ds)[:, None] * n2
        d = ahead - xy
        heading = np.arctan2(d[:, 1], d[:, 0])
        return xy, heading

    def poses(self) -> Poses:
        t = np.arange(self.n_frames) / self.fps
        xy, heading = self.host_xy(t)
        enu = np.column_stack([xy, np.zeros(t.size)])
        return Poses(t=T0 + t, enu=enu, heading=heading, speed=np.full(t.size, self.speed), valid=np.ones(t.size, bool))

    # --------------------------------------------------------------- truth
    def boundary_truth(self, position: int, s_from: float, s_to: float, step: float = 1.0) -> np.ndarray:
        s = np.arange(s_from, s_to, step)
        p, n = self.ref.at(s)
        out = np.asarray(p + self.offsets(s)[:, position][:, None] * n)
        return np.asarray(out[np.all(np.isfinite(out), axis=1)])

    # --------------------------------------------------------------- files
    def write_gnss_csv(self, path: Path) -> Path:
        t = np.arange(0.0, self.duration, 1.0 / self.gnss_rate)
        xy, _ = self.host_xy(t)
        rng = np.random.default_rng(self.seed)
        xy = xy + rng.normal(0.0, self.gnss_noise_m, xy.shape) if self.gnss_noise_m else xy
        lon, lat, alt = self.frame.reverse(xy[:, 0], xy[:, 1], np.zeros(t.size))
        rows = [
            f"{T0 + ti:.4f},{la:.9f},{lo:.9f},{a + self.alt:.3f}"
            for ti, la, lo, a in zip(t, lat, lon, alt, strict=True)
        ]
        path.write_text("t,lat,lon,alt\n" + "\n".join(rows) + "\n")
        return path

    # --------------------------------------------------------------- perception
    def perceive(self, k: int) -> FramePerception:
        if k not in self._cache:
            self._cache[k] = self._perceive(k)
        return self._cache[k]

    def _perceive(self, k: int) -> FramePerception:
        t = np.array([k / self.fps])
        xy, heading = self.host_xy(t)
        s = float(self._station(t)[0])
        offs = self.offsets(np.array([s]))[0]
        host = float(self.host_offset(np.array([s]))[0])
        present = [j for j in range(offs.size) if np.isfinite(offs[j])]
        left = [j for j in present if offs[j] > host]
        right = [j for j in present if offs[j] <= host]
        slots = {j: -(len(left) - i) for i, j in enumerate(left)} | {j: i + 1 for i, j in enumerate(right)}
        c, sn = np.cos(heading[0]), np.sin(heading[0])
        ahead = s + np.linspace(5.0, 40.0, 36)
        p, n = self.ref.at(ahead)
        boundaries = []
        for j, slot in slots.items():
            if abs(slot) > self.max_slot:
                continue
            o = self.offsets(ahead)[:, j]
            ok = np.isfinite(o)
            if ok.sum() < 6:
                continue
            world = p[ok] + o[ok][:, None] * n[ok] - xy[0]
            x = c * world[:, 0] + sn * world[:, 1]
            y = -sn * world[:, 0] + c * world[:, 1]
            a, b, cc = np.polyfit(x, y, 2)
            kind: LineType = "solid" if j in (present[0], present[-1]) else "dashed"
            pb = ParabolicBoundary(float(a), float(b), float(cc), float(x.min()), float(x.max()), 1.0, kind, 0.9)
            boundaries.append(TrackedBoundary(track_id=j + 1, boundary=pb, slot=slot, age_frames=10))
        prev_left = self._host_left(k - 1) if k > 0 else None
        now_left = left[-1] if left else -1
        change = 0 if prev_left is None or prev_left == now_left else (1 if now_left > prev_left else -1)
        return FramePerception(frame_index=k, t=k / self.fps, boundaries=tuple(boundaries), lane_change=change)

    def _host_left(self, k: int) -> int:
        s = float(self._station(np.array([k / self.fps]))[0])
        offs = self.offsets(np.array([s]))[0]
        host = float(self.host_offset(np.array([s]))[0])
        left = [j for j in range(offs.size) if np.isfinite(offs[j]) and offs[j] > host]
        return left[-1] if left else -1


@dataclass
class SyntheticPerception:
    """A PerceptionSource over a synthetic drive (what processing.process_recording consumes)."""

    drive: Drive
    calls: list[tuple[int, int]] = field(default_factory=list)

    @property
    def n_frames(self) -> int:
        return self.drive.n_frames

    @property
    def fps(self) -> float:
        return self.drive.fps

    @property
    def fingerprint(self) -> str:
        return f"synthetic:{self.drive.n_frames}:{self.drive.seed}"

    @property
    def frames_skipped(self) -> int:
        return 0

    @property
    def mounting(self) -> str | None:
        return None

    def frames(self, start: int, stop: int) -> Iterator[FramePerception]:
        self.calls.append((start, stop))
        for k in range(start, stop):
            yield self.drive.perceive(k)


def constant_lanes(n_lanes: int, width: float, centre: float = 0.0) -> Callable[[np.ndarray], np.ndarray]:
    """Boundaries of ``n_lanes`` lanes centred ``centre`` metres left of the reference line."""
    offs = centre + (n_lanes / 2.0 - np.arange(n_lanes + 1)) * width

    def f(s: np.ndarray) -> np.ndarray:
        return np.tile(offs, (np.asarray(s).size, 1))

    return f


def lane_change_path(
    lane_centres: Sequence[float], at_s: Sequence[float], duration_m: float = 120.0
) -> Callable[[np.ndarray], np.ndarray]:
    """Host offset: in lane_centres[0], moving to lane_centres[i+1] smoothly around at_s[i]."""

    def f(s: np.ndarray) -> np.ndarray:
        s = np.asarray(s, dtype=float)
        y = np.full(s.shape, float(lane_centres[0]))
        for i, s_c in enumerate(at_s):
            u = np.clip((s - (s_c - duration_m / 2)) / duration_m, 0.0, 1.0)
            blend = 0.5 - 0.5 * np.cos(np.pi * u)
            y = y + blend * (lane_centres[i + 1] - lane_centres[i])
        return y

    return f


def lanes_added_on_the_right(
    junctions: Sequence[float], lanes: Sequence[int], width: float, left_edge: float
) -> Callable[[np.ndarray], np.ndarray]:
    """A carriageway whose left edge stays ``left_edge`` left of the reference line and whose lane
    count is ``lanes[i]`` between ``junctions[i-1]`` and ``junctions[i]`` (lanes come and go on
    the right); missing boundaries are NaN."""
    most = max(lanes)

    def f(s: np.ndarray) -> np.ndarray:
        s = np.asarray(s, dtype=float)
        idx = np.searchsorted(np.asarray(junctions), s, side="right")
        n = np.asarray(lanes)[idx]
        k = np.arange(most + 1)[None, :]
        offs = left_edge - k * width + np.zeros((s.size, 1))
        return np.where(k <= n[:, None], offs, np.nan)

    return f


def way_chain(ways: Sequence[object], frame: LocalFrame) -> tuple[np.ndarray, list[float]]:
    """ENU polyline of consecutive ways (RoadWay) and the chain distance of each junction."""
    parts = []
    junctions = []
    total = 0.0
    for i, w in enumerate(ways):
        lonlat = w.lonlat  # type: ignore[attr-defined]
        xy = np.column_stack(frame.forward(lonlat[:, 0], lonlat[:, 1])[:2])
        parts.append(xy if i == 0 else xy[1:])
        total += float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))
        junctions.append(total)
    return np.vstack(parts), junctions[:-1]


def write_osm(path: Path, ways: Sequence[tuple[int, np.ndarray, dict[str, str]]]) -> Path:
    """A small OSM XML file: each way as (id, lonlat (n, 2), tags); consecutive ways share end nodes."""
    nodes: dict[tuple[float, float], int] = {}
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', '<osm version="0.6" generator="synth">']
    way_xml = []
    for way_id, lonlat, tags in ways:
        refs = []
        for lon, lat in lonlat:
            key = (round(float(lon), 9), round(float(lat), 9))
            if key not in nodes:
                nodes[key] = len(nodes) + 1
                lines.append(f'  <node id="{nodes[key]}" version="1" lat="{key[1]:.9f}" lon="{key[0]:.9f}"/>')
            refs.append(nodes[key])
        body = "".join(f'<nd ref="{r}"/>' for r in refs)
        body += "".join(f'<tag k="{k}" v="{v}"/>' for k, v in tags.items())
        way_xml.append(f'  <way id="{way_id}" version="1">{body}</way>')
    path.write_text("\n".join([*lines, *way_xml, "</osm>"]) + "\n")
    return path
