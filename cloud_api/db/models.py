"""The schema, as SQLAlchemy models: the source of truth that Alembic migrations must match.

Geometries are SRID 4326 ``LineStringZ`` with explicit GiST indexes. The runtime reads and writes
through named SQL in ``cloud_api.db.queries`` (psycopg); these models exist for migrations and the
autogenerate drift test.
"""

from __future__ import annotations

import uuid
from datetime import datetime
from typing import Any

from geoalchemy2 import Geometry
from sqlalchemy import (
    BigInteger,
    CheckConstraint,
    DateTime,
    Float,
    ForeignKey,
    Identity,
    Index,
    Integer,
    LargeBinary,
    SmallInteger,
    Text,
    UniqueConstraint,
    func,
    text,
)
from sqlalchemy.dialects.postgresql import JSONB, UUID
from sqlalchemy.orm import Mapped, mapped_column

from cloud_api.db.base import Base

LINESTRING_Z = Geometry(geometry_type="LINESTRINGZ", srid=4326, spatial_index=False)
NOW = func.now()


class Vehicle(Base):
    """A vehicle of the fleet; its bearer token is stored only as a SHA-256 hash."""

    __tablename__ = "vehicles"
    vehicle_id: Mapped[str] = mapped_column(Text, primary_key=True)
    token_hash: Mapped[bytes] = mapped_column(LargeBinary, unique=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), server_default=NOW)
    revoked_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    __table_args__ = (CheckConstraint("vehicle_id ~ '^[A-Za-z0-9._:-]{1,64}$'", name="vehicle_id_format"),)


class Upload(Base):
    """One accepted upload; (vehicle, Idempotency-Key) is unique, so a retry can never count twice."""

    __tablename__ = "uploads"
    upload_id: Mapped[uuid.UUID] = mapped_column(UUID(as_uuid=True), primary_key=True)
    vehicle_id: Mapped[str] = mapped_column(ForeignKey("vehicles.vehicle_id"))
    idempotency_key: Mapped[str] = mapped_column(Text)
    body_sha256: Mapped[bytes] = mapped_column(LargeBinary)
    content_type: Mapped[str] = mapped_column(Text)
    raw_body: Mapped[bytes | None] = mapped_column(LargeBinary, comment="zlib of the decoded body")
    drive_id: Mapped[str] = mapped_column(Text)
    started_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    ended_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    received_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), server_default=NOW)
    status: Mapped[str] = mapped_column(Text, server_default=text("'accepted'"))
    status_reason: Mapped[str | None] = mapped_column(Text)
    n_lanes: Mapped[int] = mapped_column(Integer)
    n_observations: Mapped[int] = mapped_column(Integer)
    __table_args__ = (
        UniqueConstraint("vehicle_id", "idempotency_key"),
        CheckConstraint("status IN ('accepted', 'fused', 'failed')", name="status_known"),
        CheckConstraint("content_type IN ('json', 'kml')", name="content_type_known"),
        Index("ix_uploads_accepted", "received_at", postgresql_where=text("status = 'accepted'")),
    )


class Observation(Base):
    """One polyline of an upload (a lane boundary or the vehicle's path beside a lane)."""

    __tablename__ = "observations"
    obs_id: Mapped[int] = mapped_column(BigInteger, Identity(always=False), primary_key=True)
    upload_id: Mapped[uuid.UUID] = mapped_column(ForeignKey("uploads.upload_id", ondelete="CASCADE"))
    lane_index: Mapped[int] = mapped_column(SmallInteger)
    kind: Mapped[str] = mapped_column(Text)
    vehicle_id: Mapped[str] = mapped_column(Text)
    drive_id: Mapped[str] = mapped_column(Text)
    road_id: Mapped[str] = mapped_column(Text)
    lane_id: Mapped[int] = mapped_column(SmallInteger)
    lane_count: Mapped[int | None] = mapped_column(SmallInteger)
    osm_lane_count: Mapped[int | None] = mapped_column(SmallInteger)
    position: Mapped[int | None] = mapped_column(SmallInteger)
    line_type: Mapped[str] = mapped_column(Text, server_default=text("'unknown'"))
    confidence: Mapped[float] = mapped_column(Float)
    observed_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    n_vertices: Mapped[int] = mapped_column(Integer)
    geom: Mapped[Any] = mapped_column(LINESTRING_Z)
    fused_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    rejected_reason: Mapped[str | None] = mapped_column(Text)  # why fusion rejected it (NULL: used)
    __table_args__ = (
        CheckConstraint("kind IN ('left', 'right', 'trajectory')", name="kind_known"),
        CheckConstraint("(kind = 'trajectory') = (position IS NULL)", name="position_for_boundaries"),
        Index("ix_observations_geom", "geom", postgresql_using="gist"),
        Index("ix_observations_road_id_obs_id", "road_id", "obs_id"),
        Index("ix_observations_upload_id", "upload_id"),
    )


class FusionJob(Base):
    """A request to (re)fuse one region. At most one pending job per region (coalescing)."""

    __tablename__ = "fusion_jobs"
    job_id: Mapped[int] = mapped_column(BigInteger, Identity(always=False), primary_key=True)
    region: Mapped[str] = mapped_column(Text)
    status: Mapped[str] = mapped_column(Text, server_default=text("'pending'"))
    attempts: Mapped[int] = mapped_column(Integer, server_default=text("0"))
    run_after: Mapped[datetime] = mapped_column(DateTime(timezone=True), server_default=NOW)
    enqueued_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), server_default=NOW)
    started_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    heartbeat_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    finished_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    worker_id: Mapped[str | None] = mapped_column(Text)
    last_error: Mapped[str | None] = mapped_column(Text)
    __table_args__ = (
        CheckConstraint("status IN ('pending', 'running', 'done', 'failed')", name="status_known"),
        Index(
            "uq_fusion_jobs_pending_region",
            "region",
            unique=True,
            postgresql_where=text("status = 'pending'"),
        ),
        Index("ix_fusion_jobs_claimable", "run_after", postgresql_where=text("status = 'pending'")),
        Index("ix_fusion_jobs_running", "heartbeat_at", postgresql_where=text("status = 'running'")),
    )


class FusionRun(Base):
    """One execution of a fusion job: outcome, counts, timings and diagnostics (operator visibility)."""

    __tablename__ = "fusion_runs"
    run_id: Mapped[int] = mapped_column(BigInteger, Identity(always=False), primary_key=True)
    job_id: Mapped[int] = mapped_column(BigInteger)
    region: Mapped[str] = mapped_column(Text)
    worker_id: Mapped[str] = mapped_column(Text)
    started_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    finished_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), server_default=NOW)
    outcome: Mapped[str] = mapped_column(Text)
    n_observations: Mapped[int] = mapped_column(Integer, server_default=text("0"))
    n_drives: Mapped[int] = mapped_column(Integer, server_default=text("0"))
    n_boundaries: Mapped[int] = mapped_column(Integer, server_default=text("0"))
    n_rejected: Mapped[int] = mapped_column(Integer, server_default=text("0"))
    duration_ms: Mapped[float] = mapped_column(Float, server_default=text("0"))
    message: Mapped[str | None] = mapped_column(Text)
    diagnostics: Mapped[dict[str, Any] | None] = mapped_column(JSONB)
    __table_args__ = (
        CheckConstraint("outcome IN ('changed', 'unchanged', 'failed')", name="outcome_known"),
        Index("ix_fusion_runs_region_run_id", "region", "run_id"),
    )


class RegionState(Base):
    """What the next fusion of a region starts from (ENU origin, per-drive transforms, id counters)."""

    __tablename__ = "region_state"
    region: Mapped[str] = mapped_column(Text, primary_key=True)
    state: Mapped[dict[str, Any]] = mapped_column(JSONB)
    fusion_count: Mapped[int] = mapped_column(Integer, server_default=text("0"))
    last_obs_id: Mapped[int] = mapped_column(BigInteger, server_default=text("0"))
    updated_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), server_default=NOW)


class FusedBoundary(Base):
    """The current fused map: one row per physical boundary (retired rows stay, marked)."""

    __tablename__ = "fused_boundaries"
    boundary_id: Mapped[str] = mapped_column(Text, primary_key=True)
    region: Mapped[str] = mapped_column(Text)
    road_id: Mapped[str] = mapped_column(Text)
    position: Mapped[int] = mapped_column(SmallInteger)
    revision: Mapped[int] = mapped_column(Integer)
    geom: Mapped[Any] = mapped_column(LINESTRING_Z)
    spread_m: Mapped[float] = mapped_column(Float)
    n_drives: Mapped[int] = mapped_column(Integer)
    n_vehicles: Mapped[int] = mapped_column(Integer)
    drives: Mapped[list[str]] = mapped_column(JSONB)
    vehicles: Mapped[list[str]] = mapped_column(JSONB)
    time_from: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    time_to: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    line_type: Mapped[str] = mapped_column(Text)
    updated_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    retired_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    __table_args__ = (
        Index("ix_fused_boundaries_geom", "geom", postgresql_using="gist"),
        Index("ix_fused_boundaries_region", "region"),
    )


class BoundaryRevision(Base):
    """Immutable canonical features of every revision of a boundary (deltas are built from these)."""

    __tablename__ = "boundary_revisions"
    boundary_id: Mapped[str] = mapped_column(Text, primary_key=True)
    revision: Mapped[int] = mapped_column(Integer, primary_key=True)
    feature: Mapped[str] = mapped_column(Text, comment="canonical JSON of the feature (docs/tiles.md)")
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), server_default=NOW)


class FusedLane(Base):
    """Lane topology: the lane between two adjacent fused boundaries, with its links along the road."""

    __tablename__ = "fused_lanes"
    lane_id: Mapped[str] = mapped_column(Text, primary_key=True)
    region: Mapped[str] = mapped_column(Text)
    road_id: Mapped[str] = mapped_column(Text)
    number: Mapped[int] = mapped_column(SmallInteger)
    left_boundary_id: Mapped[str] = mapped_column(Text)
    right_boundary_id: Mapped[str] = mapped_column(Text)
    width_mean_m: Mapped[float] = mapped_column(Float)
    width_min_m: Mapped[float] = mapped_column(Float)
    width_max_m: Mapped[float] = mapped_column(Float)
    successors: Mapped[list[str]] = mapped_column(JSONB)
    predecessors: Mapped[list[str]] = mapped_column(JSONB)
    updated_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    __table_args__ = (Index("ix_fused_lanes_region", "region"),)


class Tile(Base):
    """The current version of each published tile (its body is the canonical serialisation)."""

    __tablename__ = "tiles"
    z: Mapped[int] = mapped_column(SmallInteger, primary_key=True)
    x: Mapped[int] = mapped_column(Integer, primary_key=True)
    y: Mapped[int] = mapped_column(Integer, primary_key=True)
    version: Mapped[int] = mapped_column(Integer)
    seq: Mapped[int] = mapped_column(BigInteger)
    sha256: Mapped[str] = mapped_column(Text)
    body: Mapped[bytes] = mapped_column(LargeBinary)
    updated_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), server_default=NOW)


class TileVersion(Base):
    """Every kept version of a tile: its membership (boundary id, revision), from which deltas are made."""

    __tablename__ = "tile_versions"
    z: Mapped[int] = mapped_column(SmallInteger, primary_key=True)
    x: Mapped[int] = mapped_column(Integer, primary_key=True)
    y: Mapped[int] = mapped_column(Integer, primary_key=True)
    version: Mapped[int] = mapped_column(Integer, primary_key=True)
    seq: Mapped[int] = mapped_column(BigInteger, unique=True)
    members: Mapped[list[list[Any]]] = mapped_column(JSONB)
    sha256: Mapped[str] = mapped_column(Text)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), server_default=NOW)


class MapChange(Base):
    """The change feed: every tile version ever published, numbered in commit order; never pruned."""

    __tablename__ = "map_changes"
    seq: Mapped[int] = mapped_column(BigInteger, primary_key=True)
    z: Mapped[int] = mapped_column(SmallInteger)
    x: Mapped[int] = mapped_column(Integer)
    y: Mapped[int] = mapped_column(Integer)
    version: Mapped[int] = mapped_column(Integer)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), server_default=NOW)
    __table_args__ = (UniqueConstraint("z", "x", "y", "version"),)


class GroundTruthLine(Base):
    """Surveyed (or simulated) ground truth, so the operator API can report accuracy per region."""

    __tablename__ = "ground_truth_lines"
    gt_id: Mapped[int] = mapped_column(BigInteger, Identity(always=False), primary_key=True)
    dataset: Mapped[str] = mapped_column(Text)
    road_id: Mapped[str | None] = mapped_column(Text)
    position: Mapped[int] = mapped_column(SmallInteger)
    geom: Mapped[Any] = mapped_column(LINESTRING_Z)
    loaded_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), server_default=NOW)
    __table_args__ = (Index("ix_ground_truth_lines_geom", "geom", postgresql_using="gist"),)
