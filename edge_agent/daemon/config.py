"""The daemon's YAML configuration (docs/vehicle-daemon.md lists every key).

Strict: an unknown key, a wrong type or an impossible value is a :class:`ConfigError` that names the
key and the file. Relative paths are taken relative to the configuration file's folder.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    ValidationInfo,
    model_validator,
)

from edge_agent.errors import ConfigError
from edge_agent.queue.outbox import OutboxLimits
from edge_agent.sources.textfile import load_yaml
from edge_agent.uplink.client import ClientSettings
from edge_agent.uplink.sender import MeteredPolicy, NetworkState, SenderSettings

DEFAULT_CONFIG = Path("/etc/edge-agent/config.yaml")
CONFIG_ENV = "EDGE_AGENT_CONFIG"


def _resolve(value: Path, info: ValidationInfo) -> Path:
    base = (info.context or {}).get("base_dir")
    return value if value.is_absolute() or base is None else Path(base) / value


ConfigPath = Annotated[Path, AfterValidator(_resolve)]
Seconds = Annotated[float, Field(gt=0)]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class RecordingsConfig(_Section):
    dir: ConfigPath
    complete_marker: str = ".complete"
    settle_s: Seconds = 120.0
    scan_interval_s: Seconds = 10.0
    video_patterns: tuple[str, ...] = ("*.mp4", "*.MP4", "*.mov", "*.MOV", "*.avi", "*.mkv")
    gnss_patterns: tuple[str, ...] = ("*.gpx", "*.nmea", "*.csv")
    camera_file: str = "camera.json"


class ServerConfig(_Section):
    base_url: Annotated[str, Field(pattern=r"^https?://")]
    token: Annotated[str, Field(min_length=1)] | None = None
    token_file: ConfigPath | None = None
    connect_timeout_s: Seconds = 5.0
    read_timeout_s: Seconds = 30.0
    write_timeout_s: Seconds = 30.0
    pool_timeout_s: Seconds = 5.0

    @model_validator(mode="after")
    def _one_token(self) -> ServerConfig:
        if (self.token is None) == (self.token_file is None):
            raise ValueError("give exactly one of token and token_file")
        return self


class SenderConfig(_Section):
    backoff_base_s: Seconds = 2.0
    backoff_cap_s: Seconds = 900.0
    retry_after_cap_s: Seconds = 3600.0
    metered_policy: MeteredPolicy = MeteredPolicy.SMALL_OR_URGENT
    metered_max_bytes: Annotated[int, Field(ge=0)] = 64 * 1024
    auth_retry_s: Seconds = 600.0
    lease_s: Seconds = 120.0
    gzip_min_bytes: Annotated[int, Field(ge=0)] | None = 1024
    max_attempts: Annotated[int, Field(ge=1)] | None = None
    idle_poll_s: Seconds = 5.0


class NetworkConfig(_Section):
    state_file: ConfigPath | None = None
    missing: NetworkState = NetworkState.UNMETERED  # the state when the file is absent or unreadable


class IdleConfig(_Section):
    state_file: ConfigPath | None = None
    idle_states: tuple[str, ...] = ("parked", "charging")
    ignition_file: ConfigPath | None = None
    max_load: Annotated[float, Field(gt=0)] | None = None  # None: the machine's CPU count
    check_interval_s: Seconds = 10.0


class OutboxConfig(_Section):
    max_body_bytes: Annotated[int, Field(gt=0)] = OutboxLimits.max_body_bytes
    max_pending_uploads: Annotated[int, Field(gt=0)] = OutboxLimits.max_pending_uploads
    max_pending_bytes: Annotated[int, Field(gt=0)] = OutboxLimits.max_pending_bytes
    keep_sent_days: Annotated[float, Field(ge=0)] = 7.0


class MapCacheConfig(_Section):
    enabled: bool = True
    zoom: Annotated[int, Field(ge=0, le=22)] = 15
    radius_m: Annotated[float, Field(ge=0)] = 500.0
    recent_days: Annotated[float, Field(gt=0)] = 30.0
    interval_s: Seconds = 300.0
    revalidate_s: Seconds | None = 86400.0
    page_limit: Annotated[int, Field(ge=1, le=10000)] = 1000
    on_metered: bool = True  # deltas are small; False pulls only on an unmetered network


class PerceptionSection(_Section):
    """The lane detector (edge_agent.sources.perceived_video.PerceptionSettings)."""

    model: ConfigPath | None = None  # an ONNX export; None: the classical detector
    card: ConfigPath | None = None  # its model card; None: the card next to the model
    threshold: Annotated[float, Field(ge=0, le=1)] = 0.75
    batch_size: Annotated[int, Field(ge=1)] = 1
    roi_top_px: Annotated[float, Field(ge=0, allow_inf_nan=False)] | None = None
    roi_bottom_px: Annotated[float, Field(gt=0, allow_inf_nan=False)] | None = None
    mask: ConfigPath | None = None  # black where the classical detector must not look (edge_agent.sources.image_mask)
    # The camera's pitch and yaw from each recording's own frames, and with lane_width_m (the roads'
    # lanes) its height (edge_agent.sources.mounting); False: the recording's camera file as it is.
    refine_mounting: bool = False
    lane_width_m: Annotated[float, Field(allow_inf_nan=False)] | None = None


class ProcessingConfig(_Section):
    osm_file: ConfigPath | None = None
    overpass_url: Annotated[str, Field(pattern=r"^https?://")] | None = None
    progress_log_s: Seconds = 30.0
    perception: PerceptionSection = PerceptionSection()
    # Passed unchanged to edge_agent.processing, which validates its own settings.
    options: dict[str, Any] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _one_map(self) -> ProcessingConfig:
        if self.osm_file is not None and self.overpass_url is not None:
            raise ValueError("give at most one of osm_file and overpass_url")
        return self


class DaemonConfig(_Section):
    vehicle_id: Annotated[str, Field(min_length=1, max_length=64)]
    state_dir: ConfigPath
    log_level: Literal["debug", "info", "warning", "error"] = "info"
    shutdown_grace_s: Seconds = 20.0
    recordings: RecordingsConfig
    server: ServerConfig
    sender: SenderConfig = SenderConfig()
    network: NetworkConfig = NetworkConfig()
    idle: IdleConfig = IdleConfig()
    outbox: OutboxConfig = OutboxConfig()
    mapcache: MapCacheConfig = MapCacheConfig()
    processing: ProcessingConfig = ProcessingConfig()

    # ---------------------------------------------------------------- derived
    @property
    def state_db(self) -> Path:
        return self.state_dir / "state.sqlite"

    @property
    def mapcache_db(self) -> Path:
        return self.state_dir / "mapcache.sqlite"

    def client_settings(self) -> ClientSettings:
        s = self.server
        return ClientSettings(
            s.base_url,
            s.token,
            s.token_file,
            s.connect_timeout_s,
            s.read_timeout_s,
            s.write_timeout_s,
            s.pool_timeout_s,
        )

    def sender_settings(self) -> SenderSettings:
        s = self.sender
        return SenderSettings(
            backoff_base_s=s.backoff_base_s,
            backoff_cap_s=s.backoff_cap_s,
            retry_after_cap_s=s.retry_after_cap_s,
            metered_policy=s.metered_policy,
            metered_max_bytes=s.metered_max_bytes,
            auth_retry_s=s.auth_retry_s,
            lease_s=s.lease_s,
            gzip_min_bytes=s.gzip_min_bytes,
            max_attempts=s.max_attempts,
        )

    def outbox_limits(self) -> OutboxLimits:
        o = self.outbox
        return OutboxLimits(o.max_body_bytes, o.max_pending_uploads, o.max_pending_bytes)


def _describe(error: Any) -> str:
    where = ".".join(str(p) for p in error["loc"]) or "(top level)"
    if error["type"] == "extra_forbidden":
        return f"unknown key {where!r}"
    if error["type"] == "missing":
        return f"missing key {where!r}"
    return f"{where}: {error['msg']}"


def parse_config(data: Any, *, source: str = "config", base_dir: Path | None = None) -> DaemonConfig:
    """Validate an already-loaded mapping; errors name the key and ``source``."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: expected a mapping of keys at the top level")
    try:
        return DaemonConfig.model_validate(data, context={"base_dir": base_dir})
    except ValidationError as exc:
        reasons = "; ".join(_describe(e) for e in exc.errors())
        raise ConfigError(f"{source}: {reasons}") from None


def load_config(path: Path) -> DaemonConfig:
    data = load_yaml(path, f"configuration {path}", ConfigError)
    return parse_config(data, source=str(path), base_dir=path.resolve().parent)


def default_config_path() -> Path:
    return Path(os.environ.get(CONFIG_ENV, str(DEFAULT_CONFIG)))
