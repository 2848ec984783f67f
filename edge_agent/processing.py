"""One recorded drive → upload bodies: the one place that wires I/O and the pure stages.

sources (video, GNSS, camera, OSM) → perception → time sync and smoothing → georeferencing →
accumulation → OSM matching and lane numbering → privacy trimming → simplification → LaneUpload.

The work is chunked and resumable (docs/edge-processing.md): :func:`process_recording` yields one
:class:`ChunkResult` per chunk of video frames, each with the upload bodies it produced and a
small JSON-serialisable :class:`Checkpoint` from which a later call continues.
"""

from __future__ import annotations

from collections.abc import Callable, Generator, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal, Protocol

import numpy as np
import numpy.typing as npt

from edge_agent.errors import ConfigError, SourceError
from edge_agent.geo.camera import CameraModel
from edge_agent.geo.enu import LocalFrame
from edge_agent.pipeline.accumulate import LaneRun, lane_runs, stable_positions
from edge_agent.pipeline.georef import Observations, georeference, lane_changes
from edge_agent.pipeline.gnss_track import GnssTrack
from edge_agent.pipeline.lane_assign import (
    SegmentLanes,
    assign_segment,
    boundary_positions,
    frame_views,
    host_lanes,
    relative_lane,
    segments,
)
from edge_agent.pipeline.osm_match import RoadWay, match_trajectory
from edge_agent.pipeline.privacy import TrimPlan, new_drive_id, plan_trims
from edge_agent.pipeline.sync import Poses, fill_altitude, frame_times, poses_at, smooth_track
from edge_agent.pipeline.types import FramePerception
from edge_agent.sources.camera_file import read_camera
from edge_agent.sources.gnss import read_gnss
from edge_agent.sources.perceived_video import PerceptionSettings, file_fingerprint
from edge_agent.uplink.build import BuildParams, BuildStats, lane_boundary, uploads
from edge_agent.uplink.wire import LaneBoundary, LaneUpload

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

CHECKPOINT_VERSION = 1


@dataclass(frozen=True)
class ProcessingConfig:
    """What a caller may tune; the defaults are the thesis-like setting."""

    vehicle_id: str = "vehicle"
    clock_offset_s: float = 0.0  # video frame i is at GNSS time t0 + clock_offset_s + i / fps
    polyline_form: Literal["encoded", "plain"] = "encoded"
    chunk_frames: int = 1800  # 60 s of 30 FPS video per chunk
    smoothing_window: int = 30  # GNSS samples per robust quadratic window (thesis §3.3.2)
    simplify_tolerance_m: float = 0.012  # Douglas–Peucker tolerance; + quantisation stays ≤ 2 cm
    trim_range_m: tuple[float, float] = (200.0, 800.0)  # privacy trim per end, drawn uniformly
    include_trajectory: bool = True
    align_to_osm: bool = False  # apply the E_local shift to the geometry (off: see the docs)
    lookahead_m: float = 8.0  # where along each tracked parabola a boundary point is read
    seed: int | None = None  # privacy randomness; None = the OS's entropy (tests pass a seed)

    def __post_init__(self) -> None:
        lo, hi = self.trim_range_m
        if not (200.0 <= lo <= hi):
            raise ConfigError(f"trim_range_m must satisfy 200 <= low <= high, got {self.trim_range_m}")
        if not np.isfinite(self.clock_offset_s):
            raise ConfigError(f"clock_offset_s must be a finite number of seconds, got {self.clock_offset_s}")
        if self.chunk_frames < 2:
            raise ConfigError(f"chunk_frames must be at least 2, got {self.chunk_frames}")
        if self.smoothing_window < 5:
            raise ConfigError(f"smoothing_window must be at least 5, got {self.smoothing_window}")


@dataclass(frozen=True)
class Checkpoint:
    """Where processing of one recording stands; small, JSON-serialisable (:meth:`to_dict`)."""

    recording: str  # fingerprint of the inputs (paths, sizes, mtimes); a resume on other inputs fails
    drive_id: str  # pseudonymous, random, kept for the whole recording
    next_frame: int  # first video frame of the next chunk
    n_frames: int
    chunk_index: int
    state: dict[str, Any]  # stage state carried between chunks (JSON values only)

    @property
    def done(self) -> bool:
        return self.next_frame >= self.n_frames

    def to_dict(self) -> dict[str, Any]:
        return {
            "version": CHECKPOINT_VERSION,
            "recording": self.recording,
            "drive_id": self.drive_id,
            "next_frame": self.next_frame,
            "n_frames": self.n_frames,
            "chunk_index": self.chunk_index,
            "state": self.state,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Checkpoint:
        if data.get("version") != CHECKPOINT_VERSION:
            raise ConfigError(f"checkpoint version {data.get('version')!r} is not {CHECKPOINT_VERSION}")
        try:
            return cls(
                recording=str(data["recording"]),
                drive_id=str(data["drive_id"]),
                next_frame=int(data["next_frame"]),
                n_frames=int(data["n_frames"]),
                chunk_index=int(data["chunk_index"]),
                state=dict(data["state"]),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"malformed checkpoint: {exc}") from exc


@dataclass(frozen=True)
class ChunkResult:
    """The outcome of one chunk: zero or more upload bodies and the checkpoint after it."""

    index: int
    uploads: tuple[LaneUpload, ...]
    checkpoint: Checkpoint
    frames_done: int
    frames_total: int
    stats: BuildStats = field(default_factory=BuildStats)
    frames_skipped: int = 0  # undecodable frames so far in this call (skipped and counted, not fatal)
    mounting: str | None = None  # what the camera's mounting refinement found (PerceptionSettings.refine_mounting)

    @property
    def done(self) -> bool:
        return self.checkpoint.done


@dataclass(frozen=True)
class Progress:
    frames_done: int
    frames_total: int
    stage: str


ProgressCallback = Callable[[Progress], None]


class RoadSource(Protocol):
    """Where road ways come from: :class:`~edge_agent.sources.osm.OsmFile` or an Overpass endpoint."""

    def ways(self, bbox: tuple[float, float, float, float]) -> list[RoadWay]: ...

    def describe(self) -> str: ...


class PerceptionSource(Protocol):
    """Frames of one recording as perception reports them (a video through the perception
    pipeline, or a synthetic sequence in tests)."""

    @property
    def n_frames(self) -> int: ...

    @property
    def fps(self) -> float: ...

    @property
    def fingerprint(self) -> str: ...

    @property
    def frames_skipped(self) -> int:
        """Frames that could not be decoded so far (they yield no perception)."""
        ...

    @property
    def mounting(self) -> str | None:
        """What the camera's mounting refinement from the video found; None when it was not asked for."""
        ...

    def frames(self, start: int, stop: int) -> Iterator[FramePerception]:
        """Perception of frames ``start..stop-1``, in order (a frame may be missing)."""
        ...


@dataclass(frozen=True)
class _Prepared:
    """Everything computed once per recording (deterministically, so a resume recomputes it)."""

    frame: LocalFrame
    poses: Poses
    times: FloatArray
    roads: list[RoadWay]
    way: IntArray  # per frame
    direction: IntArray
    offset: FloatArray
    gnss_t: FloatArray
    gnss_enu: FloatArray
    gnss_speed: FloatArray


_MATCH_STEP = 5  # frames between map-matching samples (1/6 s at 30 FPS: a few metres)


def _prepare(
    track: GnssTrack, roads_source: RoadSource, n_frames: int, fps: float, config: ProcessingConfig
) -> _Prepared:
    track = track.with_fix()
    if len(track) < 3:
        raise SourceError(f"{track.source}: fewer than 3 fixes with a position")
    alt = fill_altitude(track.alt)
    frame = LocalFrame.about(track.lon, track.lat, alt)
    enu = np.column_stack(frame.forward(track.lon, track.lat, alt))
    fits = smooth_track(track.t, enu, window=config.smoothing_window)
    times = frame_times(n_frames, fps, float(track.t[0]), config.clock_offset_s)
    poses = poses_at(fits, times)
    if n_frames and not poses.valid.any():
        # Every frame would be dropped for want of a pose: say why now, not with an empty result.
        raise SourceError(
            f"{track.source}: no video frame falls within the GNSS log: the {n_frames} frames span "
            f"{times[0] - track.t[0]:.1f}..{times[-1] - track.t[0]:.1f} s after its first fix, its fixes "
            f"span 0..{track.t[-1] - track.t[0]:.1f} s (clock offset {config.clock_offset_s:g} s)"
        )
    gv, gd = fits.evaluate(track.t)
    margin = 0.003  # degrees (≈ 300 m): ways just outside the track still match its ends
    bbox = (
        float(track.lon.min() - margin), float(track.lat.min() - margin),
        float(track.lon.max() + margin), float(track.lat.max() + margin),
    )  # fmt: skip
    roads = roads_source.ways(bbox)
    ways_xy = [np.column_stack(frame.forward(r.lonlat[:, 0], r.lonlat[:, 1])[:2]) for r in roads]
    sample = np.arange(0, n_frames, _MATCH_STEP)
    sample = sample[poses.valid[sample]]
    way = np.full(n_frames, -1, dtype=np.int64)
    direction = np.zeros(n_frames, dtype=np.int64)
    offset = np.full(n_frames, np.nan)
    if sample.size and roads:
        m = match_trajectory(poses.enu[sample, :2], poses.heading[sample], roads, ways_xy)
        frames = np.arange(n_frames)
        after = np.searchsorted(sample, frames).clip(0, sample.size - 1)
        before = (after - 1).clip(0, sample.size - 1)
        nearest = np.where(np.abs(sample[before] - frames) <= np.abs(sample[after] - frames), before, after)
        way, direction, offset = m.way[nearest], m.direction[nearest], m.offset[nearest]
        way = np.where(poses.valid, way, -1)
    return _Prepared(frame, poses, times, roads, way, direction, offset, track.t, gv, np.hypot(gd[:, 0], gd[:, 1]))


def _slice_poses(p: Poses, a: int, b: int) -> Poses:
    return Poses(t=p.t[a:b], enu=p.enu[a:b], heading=p.heading[a:b], speed=p.speed[a:b], valid=p.valid[a:b])


def _clip_trajectory(run: LaneRun, times: FloatArray, window: tuple[float, float]) -> LaneRun:
    if run.trajectory is None or run.trajectory_frames is None:
        return run
    t = times[run.trajectory_frames]
    keep = (t >= window[0]) & (t <= window[1])
    if int(keep.sum()) < 2:
        return replace(run, trajectory=None, trajectory_frames=None)
    return replace(run, trajectory=run.trajectory[keep], trajectory_frames=run.trajectory_frames[keep])


def _align_to_osm(obs: Observations, segs: list[SegmentLanes], poses: Poses, first_frame: int) -> Observations:
    """Shift each segment's points by minus its E_local shift, across the direction of travel."""
    enu = obs.enu.copy()
    k = obs.frame - first_frame
    for s in segs:
        if s.shift_m is None:
            continue
        rows = (k >= s.segment.start) & (k < s.segment.end)
        h = poses.heading[k[rows]]
        enu[rows, 0] += s.shift_m * np.sin(h)
        enu[rows, 1] -= s.shift_m * np.cos(h)
    return replace(obs, enu=enu)


@dataclass
class _Run:
    """The state of one call of process_recording."""

    prep: _Prepared
    config: ProcessingConfig
    drive_id: str
    trims: TrimPlan
    build: BuildParams


def _chunk_lanes(
    run: _Run, frames: list[FramePerception], start: int, end: int, prior: tuple[int, int] | None
) -> tuple[list[tuple[LaneBoundary, float, float]], tuple[int, int] | None, BuildStats]:
    """Upload lanes of frames ``start..end-1`` and the (way id, host lane) at the last frame."""
    prep, n = run.prep, end - start
    poses = _slice_poses(prep.poses, start, end)
    obs = georeference(frames, poses, first_frame=start, lookahead_m=run.config.lookahead_m)
    r = relative_lane(lane_changes(frames, start, n))
    views = frame_views(obs, start, n)
    offset = prep.offset[start:end]
    segs = segments(prep.way[start:end], prep.direction[start:end], prep.roads)
    prior_idx = None
    if prior is not None:
        idx = [i for i, w in enumerate(prep.roads) if w.way_id == prior[0]]
        prior_idx = (idx[0], prior[1]) if idx else None
    assigned = [assign_segment(s, views, r, offset, prior_idx if s.start == 0 else None) for s in segs]
    host = host_lanes(assigned, r, n)
    positions = stable_positions(obs, boundary_positions(obs, host, start), assigned, start)
    t_obs = prep.times[obs.frame]
    keep = (t_obs >= run.trims.boundaries[0]) & (t_obs <= run.trims.boundaries[1])
    obs, positions = obs.select(keep), positions[keep]
    if run.config.align_to_osm:
        obs = _align_to_osm(obs, assigned, poses, start)
    stats = BuildStats()
    lanes: list[tuple[LaneBoundary, float, float]] = []
    for lane_run in lane_runs(obs, positions, assigned, host, poses, start):
        clipped = _clip_trajectory(lane_run, prep.times, run.trims.trajectory)
        t0, t1 = float(prep.times[clipped.first_frame]), float(prep.times[clipped.last_frame])
        lane = lane_boundary(clipped, prep.frame, t0, run.build, stats)
        if lane is not None:
            lanes.append((lane, t0, t1))
    last = assigned[-1] if assigned else None
    new_prior = None
    if last is not None and last.segment.way >= 0 and host[-1] > 0:
        new_prior = (prep.roads[last.segment.way].way_id, int(host[-1]))
    return lanes, new_prior, stats


def _frames_with_progress(
    source: PerceptionSource, start: int, stop: int, total: int, on_progress: ProgressCallback | None
) -> list[FramePerception]:
    out: list[FramePerception] = []
    for fp in source.frames(start, stop):
        out.append(fp)
        if on_progress is not None and len(out) % 30 == 0:
            on_progress(Progress(start + len(out), total, "perception"))
    return out


def process_recording(
    video: Path | PerceptionSource,
    gnss: Path,
    camera: Path,
    osm_source: RoadSource,
    config: ProcessingConfig,
    *,
    resume: Checkpoint | None = None,
    on_progress: ProgressCallback | None = None,
    perception: PerceptionSettings | None = None,
) -> Generator[ChunkResult, None, None]:
    """Process one recording chunk by chunk (docs/edge-processing.md).

    ``perception`` (detector, threshold, ROI rows, mask) applies to a video file; a ``PerceptionSource``
    brings its own.
    """
    cam = read_camera(Path(camera))
    if isinstance(video, (str, Path)):
        source = video_perception(Path(video), cam, Path(camera), perception or PerceptionSettings())
    else:
        source = video
    n_frames = source.n_frames
    gnss_path = Path(gnss)
    recording = file_fingerprint(gnss_path, Path(camera)) + ":" + source.fingerprint
    if resume is not None and resume.recording != recording:
        raise ConfigError(
            "the checkpoint was made for other inputs (video, GNSS or camera file, or perception settings changed)"
        )
    prep = _prepare(read_gnss(gnss_path), osm_source, n_frames, source.fps, config)
    rng = np.random.default_rng(config.seed)
    if resume is None:
        trims = plan_trims(prep.gnss_t, prep.gnss_enu, prep.gnss_speed, config.trim_range_m, rng)
        drive_id = new_drive_id() if config.seed is None else f"d-{rng.bytes(16).hex()}"
        resume = Checkpoint(recording, drive_id, 0, n_frames, 0, {"trims": trims.to_dict(), "prior": None})
    trims = TrimPlan.from_dict(resume.state["trims"])
    run = _Run(prep, config, resume.drive_id, trims, BuildParams(
        form=config.polyline_form, tolerance_m=config.simplify_tolerance_m,
        include_trajectory=config.include_trajectory,
    ))  # fmt: skip
    prior_state = resume.state.get("prior")
    prior = (int(prior_state[0]), int(prior_state[1])) if prior_state else None
    start, index = resume.next_frame, resume.chunk_index
    while start < n_frames:
        stop = min(start + config.chunk_frames, n_frames)
        end = min(stop + 1, n_frames)  # chunks share their boundary frame, so lines join up
        frames = _frames_with_progress(source, start, end, n_frames, on_progress)
        lanes, prior, stats = _chunk_lanes(run, frames, start, end, prior)
        bodies = uploads(lanes, config.vehicle_id, run.drive_id)
        state = {"trims": trims.to_dict(), "prior": list(prior) if prior else None}
        checkpoint = Checkpoint(recording, run.drive_id, stop, n_frames, index + 1, state)
        if on_progress is not None:
            on_progress(Progress(stop, n_frames, "chunk"))
        yield ChunkResult(
            index, tuple(bodies), checkpoint, stop, n_frames, stats, source.frames_skipped, source.mounting
        )
        start, index = stop, index + 1


def video_perception(
    video: Path, camera: CameraModel, camera_file: Path | None = None, settings: PerceptionSettings | None = None
) -> PerceptionSource:
    """The perception pipeline over a video file (edge_agent.pipeline.perception)."""
    from edge_agent.sources.perceived_video import VideoPerception

    name = "the camera" if camera_file is None else f"camera file {camera_file}"
    return VideoPerception(video, camera, name, settings)
