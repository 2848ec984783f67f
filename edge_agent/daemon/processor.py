"""What the daemon needs from processing: a small protocol, and its adapter to ``edge_agent.processing``.

The daemon depends on :class:`Processor` only, so tests give it a fake and the real pipeline plugs in
through :class:`PipelineProcessor` (docs/edge-processing.md describes the API it adapts).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from edge_agent.daemon.config import DaemonConfig
from edge_agent.daemon.recordings import Recording
from edge_agent.errors import ConfigError, ModelError, SourceError
from edge_agent.uplink.wire import LaneUpload

if TYPE_CHECKING:
    from edge_agent.sources.perceived_video import PerceptionSettings

ProgressFn = Callable[[int, int, str], None]  # (units done, units total, stage) — frames, for the pipeline
ROUTE_SPACING_M = 50.0

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Chunk:
    uploads: Sequence[LaneUpload]
    checkpoint: Any  # JSON-serialisable; given back as ``resume`` to continue after this chunk
    done: int  # units of the recording done after this chunk
    total: int
    route: Sequence[tuple[float, float]] = ()  # (lon, lat) the vehicle drove, for the map cache
    urgent: bool = False  # send even on a metered network (policy small_or_urgent)


class Processor(Protocol):
    def process(self, recording: Recording, *, resume: Any | None, on_progress: ProgressFn) -> Iterator[Chunk]:
        """Yield the chunks not yet yielded after ``resume`` (None: from the start), in order.

        The caller may stop iterating at any time; ``on_progress`` may raise to stop the work.
        Bad inputs raise ``SourceError``/``ConfigError`` (the recording is then marked failed).
        """
        ...


def thin_route(points: Iterable[tuple[float, float]], spacing_m: float = ROUTE_SPACING_M) -> list[tuple[float, float]]:
    """Keep a point whenever it is ``spacing_m`` from the last kept one (and always the last)."""
    kept: list[tuple[float, float]] = []
    tail: tuple[float, float] | None = None
    for lon, lat in points:
        if not (math.isfinite(lon) and math.isfinite(lat)):
            continue
        if not kept or _distance_m(kept[-1], (lon, lat)) >= spacing_m:
            kept.append((lon, lat))
            tail = None
        else:
            tail = (lon, lat)
    if tail is not None:
        kept.append(tail)
    return kept


def _distance_m(a: tuple[float, float], b: tuple[float, float]) -> float:
    # Equirectangular: exact enough at route-thinning distances.
    k = 111_320.0
    dx = (b[0] - a[0]) * k * math.cos(math.radians((a[1] + b[1]) / 2.0))
    dy = (b[1] - a[1]) * k
    return math.hypot(dx, dy)


class PipelineProcessor:
    """``edge_agent.processing.process_recording`` behind the :class:`Processor` protocol."""

    def __init__(self, config: DaemonConfig) -> None:
        try:
            from edge_agent import processing
        except ImportError as exc:  # pragma: no cover - the module ships with the package
            raise ConfigError(f"edge_agent.processing is not available: {exc}") from exc
        self._processing = processing
        options = {"vehicle_id": config.vehicle_id, **config.processing.options}
        try:
            self._config = processing.ProcessingConfig(**options)
        except TypeError as exc:
            raise ConfigError(f"processing.options: {exc}") from exc
        self._osm_source = self._make_osm_source(config)
        self._perception = self._perception_settings(config)

    @staticmethod
    def _perception_settings(config: DaemonConfig) -> PerceptionSettings:
        """The detector settings, with the model loaded once now: a bad model stops the daemon (and
        ``run --check``) before any recording is taken."""
        from edge_agent.sources.image_mask import read_mask
        from edge_agent.sources.model import load_lane_model
        from edge_agent.sources.perceived_video import PerceptionSettings

        p = config.processing.perception
        try:
            settings = PerceptionSettings(
                p.model, p.card, p.threshold, p.batch_size, p.roi_top_px, p.roi_bottom_px, mask=p.mask,
                refine_mounting=p.refine_mounting, lane_width_m=p.lane_width_m,
            )  # fmt: skip
            if settings.mask is not None:
                read_mask(settings.mask)  # its size is checked against each recording's camera
        except (ConfigError, SourceError) as exc:
            raise type(exc)(f"processing.perception: {exc}") from None
        if settings.model is not None:
            try:
                load_lane_model(settings.model, settings.card)
            except ModelError as exc:
                raise ModelError(f"processing.perception: {exc}") from None
        return settings

    @staticmethod
    def _make_osm_source(config: DaemonConfig) -> Any:
        p = config.processing
        try:
            if p.osm_file is not None:
                from edge_agent.sources.osm import OsmFile  # type: ignore[import-not-found, unused-ignore]

                return OsmFile(p.osm_file)
            if p.overpass_url is not None:
                from edge_agent.sources.overpass import (  # type: ignore[import-not-found, unused-ignore]
                    OverpassEndpoint,
                )

                return OverpassEndpoint(p.overpass_url)
        except ImportError as exc:
            raise ConfigError(f"processing: the OSM reader is not available yet: {exc}") from exc
        raise ConfigError("processing: give osm_file or overpass_url (the road map to match lanes to)")

    def process(self, recording: Recording, *, resume: Any | None, on_progress: ProgressFn) -> Iterator[Chunk]:
        proc = self._processing
        checkpoint = None if resume is None else proc.Checkpoint.from_dict(resume)
        route = _gnss_route(recording.gnss) if resume is None else []

        def progress(p: Any) -> None:
            on_progress(int(p.frames_done), int(p.frames_total), str(p.stage))

        chunks = proc.process_recording(
            recording.video,
            recording.gnss,
            recording.camera,
            self._osm_source,
            self._config,
            resume=checkpoint,
            on_progress=progress,
            perception=self._perception,
        )
        skipped, mounting = 0, None
        for result in chunks:
            if result.mounting != mounting:  # once per run over the recording (a resume refines it again)
                mounting = result.mounting
                log.info("%s: %s", recording.recording_id, mounting)
            if result.frames_skipped > skipped:  # undecodable frames are skipped, not fatal: say so once per chunk
                log.warning("%s: %d undecodable video frames skipped so far", recording.recording_id,
                            result.frames_skipped)  # fmt: skip
                skipped = result.frames_skipped
            yield Chunk(
                uploads=tuple(result.uploads),
                checkpoint=result.checkpoint.to_dict(),
                done=int(result.frames_done),
                total=int(result.frames_total),
                route=route,
            )
            route = []  # the whole route rides with the first chunk committed


def _gnss_route(gnss: Path) -> list[tuple[float, float]]:
    from edge_agent.sources.gnss import read_gnss

    track = read_gnss(gnss)
    return thin_route(zip(track.lon.tolist(), track.lat.tolist(), strict=True))
