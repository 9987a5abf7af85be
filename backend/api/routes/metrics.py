"""``GET /metrics``: Prometheus text, for operators: an admin's token, or ``METRICS_TOKEN`` for a
scraper (``Authorization: Bearer <METRICS_TOKEN>``). The figures hold no patient data, but they
are labelled by session id, which a therapist sees of their own sessions only (403)."""

from __future__ import annotations

import hmac

from fastapi import HTTPException, Request, Response, status
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

from backend.api.deps import SessionDep, SettingsDep, TokenDep, signing_key, user_for_token
from backend.api.routing import api_router

router = api_router(tags=["operations"])


@router.get("/metrics", response_class=Response, responses={200: {"content": {"text/plain": {}}}})
def metrics(request: Request, db: SessionDep, settings: SettingsDep, token: TokenDep) -> Response:
    given = token or ""
    # no token matches nothing: an empty METRICS_TOKEN is refused by the settings, and a
    # request without a token is never the scraper's
    scraper = (
        bool(given)
        and bool(settings.metrics_token)
        and hmac.compare_digest(given.encode(), (settings.metrics_token or "").encode())
    )
    if not scraper:
        user = user_for_token(db, given, signing_key(request)) if given else None
        if user is None:
            raise HTTPException(
                status.HTTP_401_UNAUTHORIZED,
                detail="Not authenticated: an admin's token or the METRICS_TOKEN is needed",
                headers={"WWW-Authenticate": "Bearer"},
            )
        if user.role != "admin":
            raise HTTPException(
                status.HTTP_403_FORBIDDEN,
                detail="the service's metrics are for admins and the metrics scraper",
            )
    body = generate_latest(request.app.state.metrics.registry)
    return Response(content=body, media_type=CONTENT_TYPE_LATEST)
