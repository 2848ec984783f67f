"""``create_app(settings)``: the API, with a lifespan that owns the database pool."""

from __future__ import annotations

import gc
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI

from cloud_api import __version__
from cloud_api.api.errors import add_exception_handlers
from cloud_api.api.openapi_docs import build_openapi
from cloud_api.api.routes import boundaries, fusion, health, operator, tiles, ui, uploads, vehicles
from cloud_api.db.listener import TILES, VEHICLES, ChangeListener
from cloud_api.db.pool import open_async_pool
from cloud_api.observability import Metrics, MetricsMiddleware
from cloud_api.services.ratelimit import TokenBuckets
from cloud_api.services.token_cache import TokenCache
from cloud_api.settings import ApiSettings, DatabaseSettings
from cloud_api.tiles.cache import TileCache

DESCRIPTION = """Lane-level HD maps from ordinary cars: vehicles upload lane boundaries, workers fuse them,
vehicles pull versioned tiles back. The contract is CONTRACT.md; this document is its machine-readable form."""


def create_app(api: ApiSettings | None = None, db: DatabaseSettings | None = None) -> FastAPI:
    api = api or ApiSettings()
    db = db or DatabaseSettings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        app.state.pool = await open_async_pool(db)
        listener.start()
        # Everything built so far (modules, the app, numpy/scipy/shapely) lives as long as the process:
        # out of the collector's sight, a full collection no longer walks it. Those walks were the
        # slowest 1 % of requests: p99 of a tile revalidation 33 ms with them, 8 ms without
        # (bench/bench_tiles.py, docs/tiles.md).
        gc.freeze()
        try:
            yield
        finally:
            await listener.stop()
            await app.state.pool.close()

    app = FastAPI(
        title="hdmap-fleet cloud API",
        version=__version__,
        description=DESCRIPTION,
        lifespan=lifespan,
        docs_url="/docs",
        redoc_url=None,
    )
    app.state.settings = api
    # The caches answer only while the listener is live (cloud_api/db/listener.py).
    listener = ChangeListener(db.conninfo, {})
    app.state.tile_cache = TileCache(api.tile_cache_bytes, listener)
    app.state.token_cache = TokenCache(listener, api.cache_tokens)
    listener.add(TILES, app.state.tile_cache.forget)
    listener.add(VEHICLES, app.state.token_cache.forget)
    app.state.metrics = Metrics()
    app.state.rate_limiter = TokenBuckets(api.rate_per_vehicle, api.burst_per_vehicle)
    for module in (health, vehicles, uploads, fusion, boundaries, tiles, operator, ui):
        app.include_router(module.router)
    add_exception_handlers(app)
    app.add_middleware(MetricsMiddleware, metrics=app.state.metrics)

    def openapi() -> dict[str, Any]:
        return build_openapi(app)

    app.openapi = openapi  # type: ignore[method-assign]
    return app
