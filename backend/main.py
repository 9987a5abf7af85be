"""The FastAPI application factory."""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI

from backend import __version__
from backend.api.routes import health
from backend.core.config import Settings, get_settings

API_PREFIX = "/api/v1"


def create_app(settings: Settings | None = None) -> FastAPI:
    """Build the ReachAssist API (``settings`` default: from the environment / ``.env``)."""
    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        # the session manager joins here in issue 5
        yield

    app = FastAPI(
        title="ReachAssist",
        version=__version__,
        description="Assist-as-needed robotic arm rehabilitation: sessions, trials, scores.",
        lifespan=lifespan,
        openapi_url=f"{API_PREFIX}/openapi.json",
        docs_url="/docs",
    )
    app.state.settings = settings
    app.include_router(health.router, prefix=API_PREFIX)
    return app
