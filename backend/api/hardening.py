"""The HTTP edge of the API: bounded request bodies, short error answers, the headers every API
response carries, and a true ``Allow`` on 405. Pure ASGI where it wraps the app, so it costs
nothing per request beyond a header look-up."""

from __future__ import annotations

import json
import re
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from backend.api.routing import settle

#: headers of every API answer (patient data must not sit in a browser's or a proxy's cache)
API_HEADERS = (
    (b"cache-control", b"no-store"),
    (b"x-content-type-options", b"nosniff"),
)


async def _reply(send: Send, status: int, detail: str) -> None:
    body = json.dumps({"detail": detail}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
                (b"connection", b"close"),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})


class BodyLimit:
    """Refuse a request body over ``max_bytes`` with 413: at once when its Content-Length says
    so (the body is never read), else as soon as the streamed body passes the limit."""

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    def _message(self) -> str:
        return f"the request body is larger than the limit of {self.max_bytes} bytes"

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        for name, value in scope["headers"]:
            if name == b"content-length":
                try:
                    declared = int(value)
                except ValueError:
                    await _reply(send, 400, "the Content-Length header is not a number")
                    return
                if declared > self.max_bytes:
                    await _reply(send, 413, self._message())
                    return
        received = 0
        replied = False  # the 413 went out: whatever the app answers after it is dropped

        async def limited_receive() -> Message:
            nonlocal received, replied
            if replied:
                return {"type": "http.disconnect"}
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > self.max_bytes:
                    replied = True
                    await _reply(send, 413, self._message())
                    return {"type": "http.disconnect"}  # the app stops reading here
            return message

        async def watched_send(message: Message) -> None:
            if not replied:
                await send(message)

        await self.app(scope, limited_receive, watched_send)


#: in production, on every answer: browsers reach the service over HTTPS only (the proxy
#: terminates TLS), for a year, subdomains included
HSTS = (b"strict-transport-security", b"max-age=31536000; includeSubDomains")


class ApiHeaders:
    """``Cache-Control: no-store`` and ``nosniff`` on every answer under ``prefix``; with
    ``hsts``, Strict-Transport-Security on every answer."""

    def __init__(self, app: ASGIApp, prefix: str, hsts: bool = False) -> None:
        self.app = app
        self.prefix = prefix
        self.everywhere = (HSTS,) if hsts else ()

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        api = scope["path"].startswith(self.prefix)
        wanted = (*API_HEADERS, *self.everywhere) if api else self.everywhere
        if not wanted:
            await self.app(scope, receive, send)
            return

        async def with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                names = {k.lower() for k, _ in message.get("headers", [])}
                extra = [(k, v) for k, v in wanted if k not in names]
                message = {**message, "headers": [*message.get("headers", []), *extra]}
            await send(message)

        await self.app(scope, receive, with_headers)


def _short(value: Any, limit: int) -> Any:
    if isinstance(value, int) and not isinstance(value, bool):
        return value if abs(value) < 2**53 else str(value)[:limit]
    return str(value)[:limit]


def validation_errors(exc: RequestValidationError) -> list[dict[str, Any]]:
    """What was wrong, by field: location, message and type; never the input itself (it may
    be huge, or not even representable in JSON: NaN)."""
    out = []
    for err in exc.errors()[:20]:
        out.append(
            {
                "loc": [_short(x, 64) for x in err.get("loc", ())][:10],
                "msg": str(err.get("msg", ""))[:300],
                "type": str(err.get("type", ""))[:64],
            }
        )
    return out


def _method_table(app: FastAPI) -> list[tuple[re.Pattern[str], frozenset[str]]]:
    """(path pattern, methods) of every documented API route, from the app's OpenAPI schema
    (the public description of the routes: the dashboard's page route is not in it)."""
    table: list[tuple[re.Pattern[str], frozenset[str]]] | None = getattr(
        app.state, "method_table", None
    )
    if table is None:
        table = []
        for path, ops in app.openapi().get("paths", {}).items():
            pattern = re.escape(path)
            pattern = re.sub(r"\\\{[^}]+\\\}", "[^/]+", pattern)
            methods = frozenset(m.upper() for m in ops if m in _HTTP_METHODS)
            table.append((re.compile(f"^{pattern}$"), methods))
        app.state.method_table = table
    return table


_HTTP_METHODS = {"get", "put", "post", "delete", "options", "head", "patch", "trace"}


def allowed_methods(app: FastAPI, scope: Scope) -> list[str]:
    """Every method some API route answers at this request's path."""
    path = scope["path"]
    methods: set[str] = set()
    for pattern, route_methods in _method_table(app):
        if pattern.match(path):
            methods.update(route_methods)
    if "GET" in methods:
        methods.add("HEAD")
    return sorted(methods)


def install(app: FastAPI, prefix: str, max_body_bytes: int, *, hsts: bool = False) -> None:
    """The handlers (422 without echo, 405 with a true Allow) and the ASGI wrappers."""

    @app.exception_handler(RequestValidationError)
    async def _invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        try:  # who asks comes first: a revoked token is a 401 whatever its body
            await settle(request)
        except StarletteHTTPException as refused:
            return await _http(request, refused)
        return JSONResponse(status_code=422, content={"detail": validation_errors(exc)})

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        headers = dict(exc.headers or {})
        if exc.status_code == 405:
            headers["Allow"] = ", ".join(allowed_methods(app, request.scope))
        detail = exc.detail if isinstance(exc.detail, str | list | dict) else str(exc.detail)
        return JSONResponse(
            status_code=exc.status_code, content={"detail": detail}, headers=headers
        )

    app.add_middleware(BodyLimit, max_bytes=max_body_bytes)
    app.add_middleware(ApiHeaders, prefix=prefix, hsts=hsts)


class Issue(BaseModel):
    """One thing wrong with a request: where (``loc``), what (``msg``) and its kind."""

    loc: list[str | int]
    msg: str
    type: str


class ErrorBody(BaseModel):
    """Every error answer: a short message, or the list of what was wrong (422)."""

    detail: str | list[Issue]


def _error(description: str) -> dict[str, Any]:
    return {"model": ErrorBody, "description": description}


#: the error answers any API route may give (documented on every route: the fuzzer checks that
#: each status a route answers is in its schema)
ERROR_RESPONSES: dict[int | str, dict[str, Any]] = {
    400: _error("the request body could not be parsed"),
    401: _error("no valid token: log in again"),
    403: _error("the user may see the record but not do this"),
    404: _error("no such record, or not one the user may see"),
    409: _error("the request conflicts with the record's state"),
    413: _error("the request body is over the size limit"),
    422: _error("the request is invalid: the message names the field"),
    429: _error("too many requests: retry after the Retry-After header's seconds"),
    503: _error("the service is busy or its database unreachable: retry"),
}
