"""Cheaper storage of the big values that every upload writes.

A 1 km polyline is ~5 KB of EWKB, above PostgreSQL's TOAST threshold (~2 KB), so by default each one
is compressed with pglz when it is stored. That cost about a quarter of PostgreSQL's CPU per upload
(0.78-0.85 ms per upload, 0.47-0.65 ms without it; bench/bench_ingest.py, docs/scaling.md).
- Line geometries (uploads' observations and the fused map) are compressed with lz4 instead, which
  is several times cheaper for much the same size. A server built without lz4 keeps them
  uncompressed rather than failing the migration.
- Raw bodies are stored zlib-compressed by the API already: PostgreSQL's own attempt only costs CPU.

Only values written after the migration are affected; older ones read back the same.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-19 02:10:00.000000
"""

from __future__ import annotations

from collections.abc import Sequence

from alembic import op

revision: str = "0003"
down_revision: str | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

GEOMETRY_COLUMNS = (("observations", "geom"), ("fused_boundaries", "geom"))


def upgrade() -> None:
    for table, column in GEOMETRY_COLUMNS:
        op.execute(
            f"""
            DO $$ BEGIN
                ALTER TABLE {table} ALTER COLUMN {column} SET COMPRESSION lz4;
            EXCEPTION WHEN feature_not_supported THEN  -- PostgreSQL built without lz4
                ALTER TABLE {table} ALTER COLUMN {column} SET STORAGE EXTERNAL;
            END $$
            """
        )
    op.execute("ALTER TABLE uploads ALTER COLUMN raw_body SET STORAGE EXTERNAL")


def downgrade() -> None:
    op.execute("ALTER TABLE uploads ALTER COLUMN raw_body SET STORAGE EXTENDED")
    for table, column in GEOMETRY_COLUMNS:
        op.execute(f"ALTER TABLE {table} ALTER COLUMN {column} SET STORAGE MAIN")
        op.execute(f"ALTER TABLE {table} ALTER COLUMN {column} SET COMPRESSION DEFAULT")
