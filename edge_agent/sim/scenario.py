"""The scenario file (YAML): every parameter of a simulation, validated strictly.

Unknown keys, wrong types and impossible values are :class:`~edge_agent.errors.ConfigError` s
that name the key path (``drives.speed_mps``).  The built-in scenario ships as
``edge_agent/sim/scenarios/default.yaml``; relative source paths resolve against the data root
(:mod:`edge_agent.sim.dataroot`).  Field meanings are documented in docs/simulator.md.
"""

from __future__ import annotations

import datetime as dt
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from edge_agent.errors import ConfigError
from edge_agent.sources.textfile import parse_yaml, read_text

SCHEMA = "hdmap-sim-scenario/1"
Pos = Annotated[float, Field(gt=0.0)]
NonNeg = Annotated[float, Field(ge=0.0)]
Prob = Annotated[float, Field(ge=0.0, le=1.0)]
# YAML gives sequences as lists; strict pydantic would refuse them as tuples.
PosPair = Annotated[list[Pos], Field(min_length=2, max_length=2)]
NonNegPair = Annotated[list[NonNeg], Field(min_length=2, max_length=2)]
ProbPair = Annotated[list[Prob], Field(min_length=2, max_length=2)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False)


def _ordered(pair: list[float], name: str) -> list[float]:
    if pair[0] > pair[1]:
        raise ValueError(f"{name} must be [low, high] with low <= high, got {list(pair)}")
    return pair


class RoadConfig(_Strict):
    source: Literal["osm", "opendrive", "lanelet2"]
    file: str
    ways: list[int] | None = None
    road: str | None = None
    lanelets: list[int] | None = None
    origin: Annotated[list[float], Field(min_length=2, max_length=2)] | None = None
    start_m: NonNeg = 0.0
    end_m: Pos | None = None
    lanes: Annotated[int, Field(ge=1, le=8)] | None = None
    lane_width_m: Annotated[float, Field(ge=2.0, le=6.0)] = 3.65
    lane_widths_m: list[Annotated[float, Field(ge=2.0, le=6.0)]] | None = None
    lane_types: list[str] = ["driving"]
    altitude_m: Annotated[float, Field(ge=-500.0, le=9000.0)] = 100.0
    smoothing_sigma_m: Annotated[float, Field(ge=0.0, le=10.0)] = 0.7
    taper_m: NonNeg = 150.0
    drop_side: Literal["left", "right"] = "right"
    shoulder_left_m: Annotated[float, Field(ge=0.0, le=10.0)] = 1.0
    shoulder_right_m: Annotated[float, Field(ge=0.0, le=10.0)] = 2.5

    @model_validator(mode="after")
    def _source_keys(self) -> RoadConfig:
        needed = {"osm": "ways", "opendrive": "road", "lanelet2": "lanelets"}[self.source]
        if getattr(self, needed) is None or getattr(self, needed) == []:
            raise ValueError(f"source {self.source} needs road.{needed}")
        if self.source == "opendrive" and self.origin is None:
            raise ValueError("source opendrive needs road.origin [lat, lon] of the file's x/y origin")
        if self.origin is not None and not (-85 <= self.origin[0] <= 85 and -180 <= self.origin[1] <= 180):
            raise ValueError(f"road.origin {list(self.origin)} is not a [lat, lon] pair")
        if self.end_m is not None and self.end_m <= self.start_m:
            raise ValueError("road.end_m must be greater than road.start_m")
        return self


class MarkingsConfig(_Strict):
    line_width_m: Annotated[float, Field(ge=0.05, le=0.5)] = 0.15
    dash_length_m: Annotated[float, Field(ge=0.5, le=20.0)] = 4.0
    dash_gap_m: Annotated[float, Field(ge=0.5, le=40.0)] = 8.0
    left_edge_yellow: bool = True
    worn_dash_fraction: Prob = 0.05
    worn_solid_gaps_per_km: NonNeg = 8.0


class DrivesConfig(_Strict):
    count: Annotated[int, Field(ge=1, le=10000)] = 16
    days: Annotated[int, Field(ge=1, le=365)] = 4
    first_day: dt.date = dt.date(2026, 5, 4)
    day_start_hour: Annotated[float, Field(ge=0.0, le=23.0)] = 8.0
    day_end_hour: Annotated[float, Field(ge=0.0, le=24.0)] = 18.0
    vehicles: Annotated[int, Field(ge=1, le=10000)] = 8
    speed_mps: Annotated[list[Annotated[float, Field(ge=1.0, le=60.0)]], Field(min_length=2, max_length=2)] = [
        22.0,
        33.0,
    ]
    speed_variation_mps: Annotated[float, Field(ge=0.0, le=10.0)] = 1.5
    start_jitter_m: Annotated[float, Field(ge=0.0, le=500.0)] = 60.0
    end_jitter_m: Annotated[float, Field(ge=0.0, le=500.0)] = 60.0
    view_margin_m: Annotated[float, Field(ge=0.0, le=1000.0)] = 100.0
    lane_change_probability: Prob = 0.3
    lane_change_duration_s: PosPair = [4.0, 7.0]
    lateral_wander_m: Annotated[float, Field(ge=0.0, le=0.5)] = 0.1

    @model_validator(mode="after")
    def _ranges(self) -> DrivesConfig:
        _ordered(self.speed_mps, "drives.speed_mps")
        _ordered(self.lane_change_duration_s, "drives.lane_change_duration_s")
        if self.day_end_hour <= self.day_start_hour:
            raise ValueError("drives.day_end_hour must be after drives.day_start_hour")
        if self.speed_mps[1] - self.speed_mps[0] < 2 * self.speed_variation_mps:
            raise ValueError("drives.speed_variation_mps must fit twice into the drives.speed_mps range")
        return self


class CameraConfig(_Strict):
    width: Annotated[int, Field(ge=64, le=8192)] = 1920
    height: Annotated[int, Field(ge=48, le=8192)] = 1440
    fx: Pos = 1100.0
    fy: Pos = 1100.0
    cx: float = 960.0
    cy: float = 720.0
    height_m: Annotated[float, Field(ge=0.3, le=5.0)] = 1.35
    pitch_deg: Annotated[float, Field(ge=-10.0, le=30.0)] = 3.0
    yaw_deg: Annotated[float, Field(ge=-20.0, le=20.0)] = 0.0
    roll_deg: Annotated[float, Field(ge=-20.0, le=20.0)] = 0.0
    dist: Annotated[list[float], Field(min_length=5, max_length=5)] = [0.0, 0.0, 0.0, 0.0, 0.0]
    fps: Annotated[float, Field(gt=0.0, le=240.0)] = 30.0
    scale: Annotated[float, Field(ge=0.1, le=1.0)] = 1.0


class MountingErrorConfig(_Strict):
    pitch_deg_sigma: Annotated[float, Field(ge=0.0, le=5.0)] = 0.3
    yaw_deg_sigma: Annotated[float, Field(ge=0.0, le=5.0)] = 0.3
    height_m_sigma: Annotated[float, Field(ge=0.0, le=0.3)] = 0.03


class OutlierConfig(_Strict):
    count: Annotated[int, Field(ge=0)] = 1
    drives: list[Annotated[int, Field(ge=1)]] | None = None
    bias_m: NonNegPair = [5.0, 10.0]
    fraction: ProbPair = [0.3, 0.6]
    ramp_s: NonNeg = 3.0

    @model_validator(mode="after")
    def _ranges(self) -> OutlierConfig:
        _ordered(self.bias_m, "gnss.outliers.bias_m")
        _ordered(self.fraction, "gnss.outliers.fraction")
        return self


class GnssConfig(_Strict):
    rate_hz: Annotated[float, Field(gt=0.0, le=100.0)] = 18.0
    day_sigma_m: NonNeg = 0.6
    slow_sigma_m: NonNeg = 1.8
    slow_tau_s: Pos = 300.0
    fast_sigma_m: NonNeg = 0.4
    fast_tau_s: Pos = 10.0
    white_sigma_m: NonNeg = 0.3
    vertical_factor: NonNeg = 2.0
    clock_offset_sigma_s: Annotated[float, Field(ge=0.0, le=1.0)] = 0.02
    outliers: OutlierConfig = OutlierConfig()


class DegradationsConfig(_Strict):
    noise_sigma: Annotated[float, Field(ge=0.0, le=40.0)] = 2.5
    exposure_sigma: Annotated[float, Field(ge=0.0, le=0.5)] = 0.08
    exposure_tau_s: Pos = 4.0
    motion_blur_exposure_s: Annotated[float, Field(ge=0.0, le=0.05)] = 0.002
    shadows_per_km: NonNeg = 6.0
    shadow_darkness: ProbPair = [0.45, 0.7]
    vehicles_ahead: Annotated[int, Field(ge=0, le=10)] = 2

    @model_validator(mode="after")
    def _ranges(self) -> DegradationsConfig:
        _ordered(self.shadow_darkness, "degradations.shadow_darkness")
        return self


class PerceptionConfig(_Strict):
    lateral_noise_m: NonNeg = 0.05
    bias_sigma_m: NonNeg = 0.05
    dash_dropout_probability: Prob = 0.1
    eval_distance_m: Annotated[float, Field(ge=2.0, le=60.0)] = 10.0
    sample_spacing_m: Annotated[float, Field(ge=0.2, le=50.0)] = 2.0
    neighbour_lanes: Annotated[int, Field(ge=0, le=4)] = 1
    confidence: ProbPair = [0.8, 0.98]
    segment_s: Annotated[float, Field(ge=1.0, le=3600.0)] = 30.0
    encoding: Literal["plain", "delta-varint-e7"] = "delta-varint-e7"

    @model_validator(mode="after")
    def _ranges(self) -> PerceptionConfig:
        _ordered(self.confidence, "perception.confidence")
        return self


class RenderConfig(_Strict):
    max_distance_m: Annotated[float, Field(ge=20.0, le=1000.0)] = 150.0
    texture_texel_m: Annotated[float, Field(ge=0.005, le=0.5)] = 0.04
    video_bitrate_mbps: Annotated[float, Field(ge=0.5, le=200.0)] = 8.0


class Scenario(_Strict):
    schema_: Literal["hdmap-sim-scenario/1"] = Field("hdmap-sim-scenario/1", alias="schema")
    name: str = "scenario"
    seed: Annotated[int, Field(ge=0, lt=2**63)] = 0
    road: RoadConfig
    markings: MarkingsConfig = MarkingsConfig()
    drives: DrivesConfig = DrivesConfig()
    camera: CameraConfig = CameraConfig()
    mounting_error: MountingErrorConfig = MountingErrorConfig()
    gnss: GnssConfig = GnssConfig()
    degradations: DegradationsConfig = DegradationsConfig()
    perception: PerceptionConfig = PerceptionConfig()
    render: RenderConfig = RenderConfig()

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False, populate_by_name=True)

    @model_validator(mode="after")
    def _cross(self) -> Scenario:
        outliers = self.gnss.outliers
        if outliers.drives is not None and any(d > self.drives.count for d in outliers.drives):
            raise ValueError(f"gnss.outliers.drives lists a drive beyond drives.count={self.drives.count}")
        if outliers.drives is None and outliers.count > self.drives.count:
            raise ValueError(f"gnss.outliers.count={outliers.count} exceeds drives.count={self.drives.count}")
        return self

    def with_overrides(self, drives: int | None = None, seed: int | None = None) -> Scenario:
        """The scenario with ``--drives`` / ``--seed`` applied (and re-validated)."""
        data = self.model_dump(by_alias=True)
        if drives is not None:
            data["drives"]["count"] = drives
            outl = data["gnss"]["outliers"]
            outl["count"] = min(outl["count"], drives)
            if outl["drives"] is not None:
                outl["drives"] = [d for d in outl["drives"] if d <= drives]
        if seed is not None:
            data["seed"] = seed
        return validate_scenario(data, "overrides")

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.model_dump(mode="json", by_alias=True), sort_keys=False)


def _key_path(loc: tuple[int | str, ...]) -> str:
    # Pydantic adds validator names to locations of model-level checks; they are not keys.
    parts = [str(p) for p in loc if not str(p).startswith(("function-", "tagged-union", "list["))]
    return ".".join("schema" if p == "schema_" else p for p in parts) or "(top level)"


def validate_scenario(data: Any, where: str) -> Scenario:
    """A validated Scenario from parsed YAML; ConfigError naming the first bad keys otherwise."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: a scenario must be a mapping of keys, got {type(data).__name__}")
    try:
        return Scenario.model_validate(_coerce_dates(data))
    except ValidationError as exc:
        problems = []
        for err in exc.errors()[:5]:
            key = _key_path(err["loc"])
            msg = "unknown key" if err["type"] == "extra_forbidden" else err["msg"].removeprefix("Value error, ")
            problems.append(f"{key}: {msg}")
        raise ConfigError(f"{where}: " + "; ".join(problems)) from None


def _coerce_dates(data: dict[str, Any]) -> dict[str, Any]:
    # YAML gives dates as datetime.date already; strict mode would reject the ISO string form.
    drives = data.get("drives")
    if isinstance(drives, dict) and isinstance(drives.get("first_day"), str):
        try:
            drives = {**drives, "first_day": dt.date.fromisoformat(drives["first_day"])}
        except ValueError:
            raise ConfigError(f"drives.first_day: not an ISO date ({drives['first_day']!r})") from None
        data = {**data, "drives": drives}
    return data


def load_scenario(path: Path | None) -> Scenario:
    """The scenario in ``path``, or the built-in default one."""
    if path is None:
        text = resources.files("edge_agent.sim").joinpath("scenarios/default.yaml").read_text(encoding="utf-8")
        where = "built-in scenario"
    else:
        where = f"scenario file {path}"
        text = read_text(path, where, ConfigError)
    return validate_scenario(parse_yaml(text, where, ConfigError), where)
