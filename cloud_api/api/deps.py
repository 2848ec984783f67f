"""Typed dependencies of the routes: settings, a database connection, the caller's identity."""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from dataclasses import dataclass
from typing import Annotated, Any

import psycopg
from fastapi import Depends, Request
from psycopg import AsyncConnection
from psycopg_pool import AsyncConnectionPool, PoolTimeout

from cloud_api.db import queries
from cloud_api.db.pool import Db
from cloud_api.errors import Forbidden, Unauthenticated, Unavailable
from cloud_api.services.auth import bearer_token, is_operator, token_hash
from cloud_api.services.token_cache import TokenCache
from cloud_api.settings import ApiSettings


@dataclass(frozen=True)
class Principal:
    """Who is calling: the operator, or one vehicle."""

    vehicle_id: str | None

    @property
    def is_operator(self) -> bool:
        return self.vehicle_id is None


# async, though they do no I/O: FastAPI runs a plain ``def`` dependency in a worker thread, a thread
# hop per request that cost more than the tile lookup itself (bench/bench_tiles.py).
async def get_settings(request: Request) -> ApiSettings:
    settings: ApiSettings = request.app.state.settings
    return settings


async def get_pool(request: Request) -> AsyncConnectionPool:
    pool: AsyncConnectionPool = request.app.state.pool
    return pool


@asynccontextmanager
async def db_connection(pool: AsyncConnectionPool) -> AsyncIterator[AsyncConnection[Any]]:
    """A pooled connection; a database that cannot be reached is a 503, not a 500."""
    try:
        async with pool.connection() as conn:
            yield conn
    except PoolTimeout as exc:
        raise Unavailable("the database is not reachable; retry later") from exc
    except psycopg.OperationalError as exc:
        raise Unavailable("the database connection failed; retry later") from exc


async def get_connection(
    request: Request, pool: Annotated[AsyncConnectionPool, Depends(get_pool)]
) -> AsyncIterator[AsyncConnection[Any]]:
    async with db_connection(pool) as conn:
        request.state.db_conn = conn  # for get_principal: one request never holds two pooled connections
        try:
            yield conn
        finally:
            request.state.db_conn = None


SettingsDep = Annotated[ApiSettings, Depends(get_settings)]
ConnDep = Annotated[AsyncConnection[Any], Depends(get_connection)]


PoolDep = Annotated[AsyncConnectionPool, Depends(get_pool)]


@asynccontextmanager
async def held(conn: AsyncConnection[Any]) -> AsyncIterator[AsyncConnection[Any]]:
    """A connection the caller already holds, where a ``Db`` is expected (never a second one from the pool)."""
    yield conn


# No ConnDep here: a token the cache knows needs no connection at all (the tile routes' hot path).
async def get_principal(request: Request, settings: SettingsDep, pool: PoolDep) -> Principal:
    conn: AsyncConnection[Any] | None = getattr(request.state, "db_conn", None)
    if conn is not None:  # the route's own connection, resolved before this dependency
        return await authenticate(request, settings, lambda: held(conn))
    return await authenticate(request, settings, lambda: db_connection(pool))


async def authenticate(request: Request, settings: ApiSettings, db: Db) -> Principal:
    if len(request.headers.getlist("authorization")) > 1:  # which one a proxy and we each read is anyone's guess
        raise Unauthenticated("more than one Authorization header")
    token = bearer_token(request.headers.get("authorization"))
    operator = settings.operator_token.get_secret_value() if settings.operator_token else None
    if is_operator(token, operator):
        return Principal(vehicle_id=None)
    digest = token_hash(token)
    cache: TokenCache = request.app.state.token_cache
    vehicle_id = cache.get(digest)
    if vehicle_id is not None:
        return Principal(vehicle_id=vehicle_id)
    generation = cache.generation()
    async with db() as conn:
        cur = await conn.execute(queries.AUTH_VEHICLE, (digest,))
        row = await cur.fetchone()
    if row is None:
        cache.drop_hint(digest)
        raise Unauthenticated("unknown or revoked token")
    cache.put(generation, digest, str(row[0]))
    cache.remember(digest, str(row[0]))
    return Principal(vehicle_id=str(row[0]))


async def hinted_principal(request: Request, settings: ApiSettings, db: Db) -> tuple[Principal, bytes | None]:
    """Who is calling, and the token hash still to be checked when that is only a hint.

    A token that authenticated before is taken at its hint's word (no query); the caller must then
    check that it is still live in the statement its action commits with (``token_live`` in
    db/queries.py), and confirm it with :func:`authenticate` before answering any other refusal, so
    that a revoked token is told 401 first, as it would have been.  See services/token_cache.py.
    """
    if len(request.headers.getlist("authorization")) == 1:
        token = bearer_token(request.headers.get("authorization"))
        operator = settings.operator_token.get_secret_value() if settings.operator_token else None
        if not is_operator(token, operator):
            digest = token_hash(token)
            cache: TokenCache = request.app.state.token_cache
            vehicle_id = cache.hint(digest) if cache.get(digest) is None else None
            if vehicle_id is not None:
                return Principal(vehicle_id=vehicle_id), digest
    return await authenticate(request, settings, db), None


PrincipalDep = Annotated[Principal, Depends(get_principal)]


async def require_operator(principal: PrincipalDep) -> Principal:
    if not principal.is_operator:
        raise Forbidden("this endpoint needs the operator token")
    return principal


async def require_vehicle(principal: PrincipalDep) -> Principal:
    if principal.is_operator:
        raise Forbidden("only a vehicle may upload (the operator token cannot)")
    return principal


OperatorDep = Annotated[Principal, Depends(require_operator)]
VehicleDep = Annotated[Principal, Depends(require_vehicle)]
