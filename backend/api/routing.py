"""The API's routes: a route whose function is plain (``def``, it does blocking I/O) runs it in
one worker-thread call, and nothing else of the request leaves the event loop.

Each call into a worker thread is a hop from the event loop to a thread and back, ~0.3 ms of
the service's CPU on a 2-core box (bench/README.md, "Where a read's CPU goes"). FastAPI runs
a plain route function in a worker thread, then checks what it returned against the route's
``response_model`` in a second one (a coroutine's answer is checked on the loop), and runs
each plain dependency in one of its own: a read paid for six. Here:

- :class:`OneHopRoute` hands FastAPI the function as a coroutine that runs it in a worker
  thread: the same function, in the same thread pool, with the same signature, its answer
  checked against the same ``response_model`` and serialised as before;
- a dependency that needs blocking I/O (authenticating the caller: the token's record and its
  user) is a coroutine that gives a :class:`Deferred`: the work, done in the route's own
  worker-thread call just before the route runs, and handed to it as the value (the route's
  parameter is the user, not the promise). What it can decide without I/O (a token's
  signature and expiry) it decides at once, on the loop. A request refused for its input
  (422) has its deferred work done all the same, before the 422 (:func:`settle`): a revoked
  token is a 401, whatever the body it came with, as when the work ran first.
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable
from typing import Any, Generic, TypeVar

from fastapi import APIRouter, FastAPI
from fastapi.concurrency import run_in_threadpool
from fastapi.routing import APIRoute, APIWebSocketRoute
from starlette.requests import HTTPConnection

T = TypeVar("T")


class Deferred(Generic[T]):
    """A dependency's value that needs blocking I/O: ``work`` runs in the route's worker-thread
    call, once, when the route is about to run (what it raises, a 401 or a 403, is the
    request's answer)."""

    __slots__ = ("_after", "_done", "_value", "_work")

    def __init__(self, work: Callable[[], T], after: list[Callable[[bool], None]]) -> None:
        self._work = work
        self._done = False
        self._after = after  # the request's work for when its route is done (after_route)

    @property
    def done(self) -> bool:
        return self._done

    def value(self) -> T:
        if not self._done:
            self._value = self._work()
            self._done = True
        return self._value


def defer(request: HTTPConnection, work: Callable[[], T]) -> Deferred[T]:
    """``work`` as a :class:`Deferred` of this request (:func:`settle` finds it)."""
    pending = Deferred(work, request.scope.setdefault(_AFTER, []))
    request.scope.setdefault(_PENDING, []).append(pending)
    return pending


def after_route(request: HTTPConnection, work: Callable[[bool], None]) -> None:
    """``work(failed)`` in the route's worker-thread call, once the route has returned
    (``failed`` False) or raised (True); for a coroutine route, once its :class:`Deferred`
    parameters are worked out (False). Runs only for a route that takes a Deferred."""
    request.scope.setdefault(_AFTER, []).append(work)


_PENDING = "reachassist.deferred"
_AFTER = "reachassist.after_route"


def _finish(kwargs: dict[str, Any], failed: bool) -> None:
    """The request's :func:`after_route` work, once (found through its Deferred parameters)."""
    for v in kwargs.values():
        if isinstance(v, Deferred):
            after = v._after
            while after:
                after.pop(0)(failed)
            return


async def settle(request: HTTPConnection) -> None:
    """Do this request's deferred work that has not run (in one worker-thread call): for an
    answer given without the route, whose work would otherwise never run. Raises what the
    work raises (a 401, a 403)."""
    pending = [d for d in request.scope.get(_PENDING, ()) if not d.done]
    if pending:
        await run_in_threadpool(lambda: [d.value() for d in pending])


def _worked_out(kwargs: dict[str, Any]) -> dict[str, Any]:
    return {k: v.value() if isinstance(v, Deferred) else v for k, v in kwargs.items()}


def _call(endpoint: Callable[..., Any], args: tuple[Any, ...], kwargs: dict[str, Any]) -> Any:
    try:
        result = endpoint(*args, **_worked_out(kwargs))
    except BaseException:
        _finish(kwargs, True)
        raise
    _finish(kwargs, False)
    return result


def _worked_out_first(kwargs: dict[str, Any]) -> dict[str, Any]:
    try:
        worked_out = _worked_out(kwargs)
    except BaseException:
        _finish(kwargs, True)
        raise
    _finish(kwargs, False)
    return worked_out


def in_one_hop(endpoint: Callable[..., Any]) -> Callable[..., Any]:
    """A route function as a coroutine that works out its :class:`Deferred` parameters and, for
    a plain function, runs it, in one worker-thread call (FastAPI reads the parameters, their
    annotations and the module's names through ``__wrapped__``)."""
    if (
        not inspect.isfunction(endpoint)
        or inspect.isasyncgenfunction(endpoint)
        or getattr(endpoint, _IN_ONE_HOP, False)
    ):
        return endpoint
    if inspect.iscoroutinefunction(endpoint):

        @functools.wraps(endpoint)
        async def deferred_first(*args: Any, **kwargs: Any) -> Any:
            if any(isinstance(v, Deferred) for v in kwargs.values()):
                kwargs = await run_in_threadpool(_worked_out_first, kwargs)
            return await endpoint(*args, **kwargs)

        setattr(deferred_first, _IN_ONE_HOP, True)
        return deferred_first
    if inspect.isgeneratorfunction(endpoint):
        return endpoint

    @functools.wraps(endpoint)
    async def hop(*args: Any, **kwargs: Any) -> Any:
        return await run_in_threadpool(_call, endpoint, args, kwargs)

    setattr(hop, _IN_ONE_HOP, True)
    return hop


#: set on a route function :func:`in_one_hop` made (a route mounted again is not wrapped twice)
_IN_ONE_HOP = "__reachassist_one_hop__"


class OneHopRoute(APIRoute):
    """An API route whose plain function runs in one worker-thread call (module docstring)."""

    def __init__(self, path: str, endpoint: Callable[..., Any], **kwargs: Any) -> None:
        super().__init__(path, in_one_hop(endpoint), **kwargs)


def api_router(**kwargs: Any) -> APIRouter:
    """Every router of the API: its routes are :class:`OneHopRoute`\\ s."""
    return APIRouter(route_class=OneHopRoute, **kwargs)


def mount_flat(
    app: FastAPI,
    router: APIRouter,
    *,
    prefix: str,
    responses: dict[int | str, dict[str, Any]],
) -> None:
    """``router``'s routes, each made a route of ``app`` itself under ``prefix`` (with
    ``responses`` beside its own): what ``include_router`` did before FastAPI 0.168.

    FastAPI 0.168 includes a router as one lazy entry of the app's routes that, for every
    request, walks each included router's routes with its own bookkeeping in the scope and
    walks the matched one's again to handle it: ~10 % of a read's CPU with this API's twelve
    routers (bench/README.md, "Where a read's CPU goes"). Flat, a request is matched once
    against one list of regular expressions, as in Starlette. The routes are the same: their
    paths, methods, schemas, dependencies and names (the OpenAPI document is unchanged)."""
    for route in router.routes:
        if isinstance(route, APIRoute):
            app.router.add_api_route(
                prefix + route.path,
                route.endpoint,
                response_model=route.response_model,
                status_code=route.status_code,
                tags=route.tags,
                dependencies=route.dependencies,
                summary=route.summary,
                description=route.description,
                response_description=route.response_description,
                responses={**responses, **route.responses},
                deprecated=route.deprecated,
                methods=route.methods,
                operation_id=route.operation_id,
                response_model_include=route.response_model_include,
                response_model_exclude=route.response_model_exclude,
                response_model_by_alias=route.response_model_by_alias,
                response_model_exclude_unset=route.response_model_exclude_unset,
                response_model_exclude_defaults=route.response_model_exclude_defaults,
                response_model_exclude_none=route.response_model_exclude_none,
                include_in_schema=route.include_in_schema,
                response_class=route.response_class,
                name=route.name,
                callbacks=route.callbacks,
                openapi_extra=route.openapi_extra,
                generate_unique_id_function=route.generate_unique_id_function,
                route_class_override=type(route),
                strict_content_type=route.strict_content_type,
                max_body_size=route.max_body_size,
                form_limits=route.form_limits,
            )
        elif isinstance(route, APIWebSocketRoute):
            app.router.add_api_websocket_route(
                prefix + route.path,
                route.endpoint,
                name=route.name,
                dependencies=route.dependencies,
            )
        else:
            path = getattr(route, "path", "?")
            raise TypeError(f"{type(route).__name__} {path}: not an API route")
