"""Versioned tiles, deltas and the change feed (CONTRACT §3, docs/tiles.md)."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Query, Request, Response
from psycopg_pool import AsyncConnectionPool

from cloud_api.api.deps import ConnDep, PrincipalDep, authenticate, db_connection
from cloud_api.api.openapi_docs import ERROR_RESPONSES
from cloud_api.api.params import check_tile
from cloud_api.errors import InvalidInput
from cloud_api.settings import ApiSettings
from cloud_api.tiles import read
from cloud_api.tiles.cache import TileCache

router = APIRouter(tags=["map"])

TILE_DOC: dict[int | str, dict[str, Any]] = {
    200: {
        "description": "The tile's canonical GeoJSON body (docs/tiles.md)",
        "content": {"application/geo+json": {"schema": {"type": "object"}}},
    },
    304: {"description": "Not modified: If-None-Match names the current version"},
}


def _tags(if_none_match: str | None) -> list[str]:
    return [t.strip().removeprefix("W/") for t in if_none_match.split(",")] if if_none_match else []


def _newest_claimed(tags: list[str]) -> int:
    """The highest version the client names: one newer than the cache holds sends us to the database."""
    versions = [int(t[1:-1]) for t in tags if len(t) > 2 and t[0] == t[-1] == '"' and t[1:-1].isdigit()]
    return max(versions, default=0)


IF_NONE_MATCH: dict[str, Any] = {
    "in": "header",
    "name": "If-None-Match",
    "required": False,
    "description": "the ETag(s) of the version(s) the client holds: 304 when one is current",
    "schema": {"type": "string", "title": "If-None-Match"},
}


async def _authenticated(request: Request) -> tuple[AsyncConnectionPool, ApiSettings]:
    """The tile routes' caller check, without FastAPI dependencies.

    A vehicle up to date costs one revalidation a tile, and a cached one needs no database at all
    but the token: solving the dependencies (the principal, the pool, the settings, the header) cost
    more than the rest of the request (bench/bench_tiles.py).
    """
    settings: ApiSettings = request.app.state.settings
    pool: AsyncConnectionPool = request.app.state.pool
    await authenticate(request, settings, lambda: db_connection(pool))
    return pool, settings


def _headers(version: int, sha256: str) -> dict[str, str]:
    return {"ETag": f'"{version}"', "X-Tile-Sha256": sha256, "Cache-Control": "no-cache"}


@router.get(
    "/v1/tiles/{z}/{x}/{y}",
    operation_id="tiles-get",
    summary="A tile's fused boundaries and version, with ETag / If-None-Match revalidation",
    responses={**ERROR_RESPONSES, **TILE_DOC},
    response_class=Response,
    openapi_extra={"parameters": [IF_NONE_MATCH]},
)
async def get_tile(z: int, x: int, y: int, request: Request) -> Response:
    pool, settings = await _authenticated(request)
    check_tile(z, x, y, settings.tile_zoom)
    cache: TileCache = request.app.state.tile_cache
    tags = _tags(request.headers.get("if-none-match"))
    tile = (z, x, y)
    now = await cache.current_version(lambda: db_connection(pool), tile, _newest_claimed(tags))
    if "*" in tags or f'"{now.version}"' in tags:
        return Response(status_code=304, headers=_headers(now.version, now.sha256))
    # The body may be newer than ``now`` (a publish in between): its own version goes with it.
    stored = await cache.tile(lambda: db_connection(pool), tile, now.version)
    return Response(stored.body, media_type="application/geo+json", headers=_headers(stored.version, stored.sha256))


@router.get(
    "/v1/tiles/{z}/{x}/{y}/delta",
    operation_id="tiles-delta",
    summary="What changed in a tile since a version: upserts and deletes (full tile if that version is gone)",
    responses=ERROR_RESPONSES,
    response_model=dict[str, Any],
)
async def get_delta(
    z: int,
    x: int,
    y: int,
    request: Request,
    since_version: Annotated[int, Query(ge=0, le=2**31 - 1, description="the version the client holds (0 = none)")],
) -> Response:
    pool, settings = await _authenticated(request)
    check_tile(z, x, y, settings.tile_zoom)
    cache: TileCache = request.app.state.tile_cache
    body = await cache.delta(lambda: db_connection(pool), (z, x, y), since_version)
    if body is None:
        raise InvalidInput(
            f"since_version {since_version} is newer than the tile's current version",
            details=[{"loc": ["query", "since_version"], "msg": "from the future"}],
        )
    return Response(body, media_type="application/json")


@router.get(
    "/v1/changes",
    operation_id="changes-list",
    summary="The numbered feed of tile versions after a sequence number (exclusive)",
    responses=ERROR_RESPONSES,
)
async def get_changes(
    _: PrincipalDep,
    conn: ConnDep,
    since: Annotated[int, Query(ge=0, le=2**62, description="last seq the client has seen")] = 0,
    limit: Annotated[int, Query(ge=1, le=10_000)] = 1000,
) -> dict[str, Any]:
    return await read.changes(conn, since, limit)
