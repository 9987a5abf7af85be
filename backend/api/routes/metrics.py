"""``GET /metrics``: Prometheus text. Needs a valid user token, or ``METRICS_TOKEN`` for a
scraper (``Authorization: Bearer <METRICS_TOKEN>``); the figures hold no patient data."""

from __future__ import annotations

import hmac

from fastapi import APIRouter, HTTPException, Request, Response, status
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

from backend.api.deps import SessionDep, SettingsDep, TokenDep, signing_key, user_for_token

router = APIRouter(tags=["operations"])


@router.get("/metrics", response_class=Response, responses={200: {"content": {"text/plain": {}}}})
def metrics(request: Request, db: SessionDep, settings: SettingsDep, token: TokenDep) -> Response:
    given = token or ""
    scraper = settings.metrics_token is not None and hmac.compare_digest(
        given.encode(), settings.metrics_token.encode()
    )
    if not scraper and (not given or user_for_token(db, given, signing_key(request)) is None):
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            detail="Not authenticated: a user token or the METRICS_TOKEN is needed",
            headers={"WWW-Authenticate": "Bearer"},
        )
    body = generate_latest(request.app.state.metrics.registry)
    return Response(content=body, media_type=CONTENT_TYPE_LATEST)
