"""Migrations are the only way the schema changes: they run both ways and match the models."""

from __future__ import annotations

import asyncio

import psycopg
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import create_engine

from cloud_api.db import migrate
from cloud_api.db.base import Base
from cloud_api.db.migrate import include_object
from cloud_api.services.ingest import ingest
from cloud_api.services.upload_rules import Limits
from tests import pg
from tests.uploads import dumps, line, upload


def _tables(url: str) -> set[str]:
    with psycopg.connect(pg.libpq(url)) as conn:
        rows = conn.execute("SELECT tablename FROM pg_tables WHERE schemaname = 'public'").fetchall()
    return {r[0] for r in rows}


def test_upgrade_downgrade_upgrade_and_no_drift(pg_admin_url):
    name = pg.unique_name("hdmap_mig")
    url = pg.create_database(pg_admin_url, name)
    try:
        migrate.upgrade(url)
        assert {"uploads", "observations", "fusion_jobs", "tiles", "map_changes"} <= _tables(url)
        migrate.downgrade(url, "base")
        assert _tables(url) <= {"alembic_version"}
        with psycopg.connect(pg.libpq(url)) as conn:
            assert conn.execute("SELECT count(*) FROM pg_extension WHERE extname = 'postgis'").fetchone() == (0,)
        migrate.upgrade(url)
        engine = create_engine(url)
        with engine.connect() as conn:
            ctx = MigrationContext.configure(conn, opts={"compare_type": True, "include_object": include_object})
            diff = compare_metadata(ctx, Base.metadata)
        engine.dispose()
        assert diff == [], f"models and migrations differ: {diff}"
    finally:
        pg.drop_database(pg_admin_url, name)


def test_geometry_columns_have_srid_4326_and_gist_indexes(db_url):
    with psycopg.connect(pg.libpq(db_url)) as conn:
        cols = conn.execute("SELECT f_table_name, srid, type FROM geometry_columns").fetchall()
        gist = conn.execute(
            "SELECT tablename FROM pg_indexes WHERE indexdef ILIKE '%USING gist%' AND schemaname = 'public'"
        ).fetchall()
    assert cols and all(srid == 4326 for _, srid, _ in cols)
    assert {t for t, _, _ in cols} == {t for (t,) in gist}


def test_big_values_of_every_upload_are_stored_cheaply(db_url):
    """Migration 0003: line geometries lz4-compressed (or, without lz4, not compressed at all) instead of
    pglz, and the already-compressed raw bodies not compressed again."""
    with psycopg.connect(pg.libpq(db_url)) as conn:
        rows = conn.execute(
            """
            SELECT c.relname, a.attname, a.attstorage, a.attcompression
            FROM pg_attribute a JOIN pg_class c ON c.oid = a.attrelid
            WHERE (c.relname, a.attname) IN (('observations', 'geom'), ('fused_boundaries', 'geom'),
                                             ('uploads', 'raw_body'))
            """
        ).fetchall()
        # A real upload of three 1 km lines (about 10 KB of EWKB each: TOASTed) through the ingest statement.
        body = upload("veh-toast")
        for name, offset in (("left_boundary", 1.8), ("right_boundary", -1.8), ("trajectory", 0.0)):
            body["lanes"][0][name] = {"coordinates": line(offset, n=400, length_m=1000.0)}
        conn.execute("INSERT INTO vehicles (vehicle_id, token_hash) VALUES ('veh-toast', %s)", (b"toast",))
        conn.commit()
        asyncio.run(_ingest(db_url, dumps(body)))
        methods = conn.execute(
            "SELECT DISTINCT pg_column_compression(geom) FROM observations WHERE vehicle_id = 'veh-toast'"
        ).fetchall()
    got = {(table, column): (storage, compression) for table, column, storage, compression in rows}
    for key in (("observations", "geom"), ("fused_boundaries", "geom")):
        storage, compression = got[key]
        assert compression == "l" or storage == "e", (key, storage, compression)
    assert got[("uploads", "raw_body")][0] == "e"
    # lz4 where the server has it (Debian's and the official images do), else stored as it is; never pglz.
    lz4 = got[("observations", "geom")][1] == "l"
    assert methods == [("lz4",) if lz4 else (None,)], methods


async def _ingest(db_url: str, body: bytes) -> None:
    async with await psycopg.AsyncConnection.connect(pg.libpq(db_url), autocommit=True) as conn:
        limits = Limits(max_lanes=64, max_vertices=20_000, max_total_vertices=200_000, max_clock_skew_s=86_400)
        await ingest(conn, body=body, kind="json", idempotency_key="k", token_vehicle="veh-toast", limits=limits)
