"""Data passed between the fusion stages and the worker.

Coordinates are ``(N, 3) float64`` metres in a local ENU frame about the region's origin
(``cloud_api.geometry.frames``); times are milliseconds since the Unix epoch.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]
Side = Literal["left", "right"]
LineType = Literal["solid", "dashed", "unknown"]


@dataclass(frozen=True)
class Observation:
    """One uploaded lane boundary as stored at ingestion."""

    obs_id: int
    upload_id: str
    drive_id: str
    vehicle_id: str
    road_id: str
    lane_id: int
    lane_count: int | None
    side: Side
    position: int  # reported boundary position: lane_id - 1 (left) or lane_id (right)
    confidence: float
    time_ms: int
    xyz: FloatArray
    line_type: LineType = "unknown"


@dataclass(frozen=True)
class FusedBoundary:
    """One fused physical boundary of a region."""

    boundary_id: str  # stable across fusions while the line exists (matched from the previous state)
    road_id: str
    position: int  # 0 = leftmost boundary of the road's direction of travel
    xyz: FloatArray  # (M, 3) fused vertices, ordered in the direction of travel
    spread: FloatArray  # (M,) per-vertex spread (m) of the aligned observations
    drives: tuple[str, ...]
    vehicles: tuple[str, ...]
    time_from_ms: int
    time_to_ms: int
    line_type: LineType
    obs_ids: tuple[int, ...]


@dataclass(frozen=True)
class FusedLane:
    """A lane between two adjacent fused boundaries, with its successor links along the road."""

    lane_id: str
    road_id: str
    number: int  # 1 = leftmost lane in the direction of travel
    left_boundary_id: str
    right_boundary_id: str
    width_mean_m: float
    width_min_m: float
    width_max_m: float
    successors: tuple[str, ...] = ()
    predecessors: tuple[str, ...] = ()


@dataclass(frozen=True)
class FusionResult:
    """The outcome of fusing one region, plus what the next (incremental) fusion starts from."""

    boundaries: tuple[FusedBoundary, ...]
    lanes: tuple[FusedLane, ...]
    state: dict[str, Any]  # JSON-serialisable: per-drive transforms, retired ids, counters
    retired: tuple[str, ...] = ()  # boundary ids that no longer exist
    rejected_obs: dict[int, str] = field(default_factory=dict)  # obs_id -> reason (logged, shown in status)
    diagnostics: dict[str, Any] = field(default_factory=dict)


Method = Literal["robust", "thesis"]
Kernel = Literal["cauchy", "huber", "none"]


@dataclass(frozen=True)
class FusionSettings:
    """Every tunable of the fusion stages (docs/fusion.md explains each one).

    Lengths are metres; thresholds named ``*_sigmas`` are in units of a robust residual scale.
    """

    method: Method = "robust"  # "thesis": per-boundary point-to-point ICP and an equal-weight mean
    # preparation
    resample_step_m: float = 0.5  # station grid of the fused boundaries
    duplicate_tolerance_m: float = 0.05  # an observation this close to another one everywhere is a duplicate
    min_obs_length_m: float = 5.0
    max_turn_deg: float = 120.0  # a sharper turn between consecutive segments is a reversal inside the line
    reversed_lines: Literal["flip", "reject"] = "flip"
    max_lateral_m: float = 40.0  # farther from the region's axis is not this road
    max_road_gap_m: float = 20_000.0  # a line farther from the region's other lines is not on its road at all
    # clustering
    proximity_gate_m: float = 1.75  # half a lane width
    cluster_bin_m: float = 50.0
    max_lane_id_offset: int = 1  # a whole drive's lane ids may be off by this many lanes
    lane_id_prior: float = 4.6  # −log of the prior odds that a whole drive's lane ids are off (1 %)
    gnss_prior_sigma_m: float = 2.0  # per-axis GNSS error of one drive, the prior of its correction
    multipath_jump_m: float = 2.5  # a step of a drive's lateral offset this large within seconds: multipath
    # registration
    registration_step_m: float = 4.0
    robust_kernel: Kernel = "cauchy"  # registration: redescending, so multipath cannot pull a transform
    robust_threshold_sigmas: float = 2.5
    drive_threshold: float = 2.0  # a drive whose typical residual exceeds this multiple of the fleet's is down-weighted
    weak_eigen_ratio: float = 0.02  # eigen-directions weaker than this fraction of the strongest are regularised
    max_iterations: int = 30
    tolerance_m: float = 2e-3  # registration stops when no transform moves more (the map moves far less)
    warm_start: bool = True
    # point-wise fusion
    common_mode: bool = True  # per-drive, per-station offset shared by all boundaries of the drive
    taper_m: float = 10.0  # a drive's weight ramps up over this distance from either end of its coverage
    fusion_kernel: Kernel = "huber"  # point-wise fusion: full weight for every inlier, bounded influence beyond
    reject_sigmas: float = 6.0  # fusion: a residual beyond this many robust sigmas gets no weight at all
    level_smoothing_m: float = 5.0  # σ of the along-road smoothing of the common level (white GNSS noise)
    min_drives_per_station: int = 2
    min_coverage_fraction: float = 0.5  # of the boundary's largest number of drives at a station
    max_gap_m: float = 40.0
    min_boundary_length_m: float = 20.0
    # maintenance
    maintenance: bool = True
    change_bin_m: float = 25.0
    change_min_m: float = 0.2
    change_sigmas: float = 4.0
    change_min_drives: int = 3
    retire_bin_m: float = 50.0
    retire_min_drives: int = 3
    retire_alpha: float = 0.01
    # identity and topology
    id_match_gate_m: float = 1.75
    min_lane_width_m: float = 1.0
    max_lane_width_m: float = 6.0
    # incremental fusion (a few new drives added to a fused region; docs/fusion.md)
    incremental: bool = True
    incremental_max_new_fraction: float = 0.125  # new drives per step: at most this share of the fused ones (≥ 1)
    incremental_max_steps: int = 8  # incremental steps between two full re-fusions
    incremental_max_drift_fraction: float = 0.25  # drives added since the last full fusion, share of its drives

    def __post_init__(self) -> None:
        positive = (
            "resample_step_m",
            "registration_step_m",
            "proximity_gate_m",
            "cluster_bin_m",
            "tolerance_m",
            "change_bin_m",
            "retire_bin_m",
            "gnss_prior_sigma_m",
            "id_match_gate_m",
        )
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"FusionSettings.{name} must be > 0, got {getattr(self, name)!r}")
        if self.method not in ("robust", "thesis"):
            raise ValueError(f"FusionSettings.method must be 'robust' or 'thesis', got {self.method!r}")
        if self.min_drives_per_station < 1 or self.max_iterations < 1:
            raise ValueError("FusionSettings.min_drives_per_station and max_iterations must be >= 1")
        if not 0 < self.retire_alpha < 1 or not 0 < self.weak_eigen_ratio < 1:
            raise ValueError("FusionSettings.retire_alpha and weak_eigen_ratio must lie in (0, 1)")
