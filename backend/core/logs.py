"""Logging of the service: no patient data or tokens in the logs.

Tokens never travel in URLs (headers or the WebSocket subprotocol only), but a query string
can hold patient data (``GET /patients?q=<name>``), so the access log writes paths without it.
"""

from __future__ import annotations

import copy
import logging
from typing import Any


def _cut(path: str) -> str:
    return path.split("?", 1)[0] + "?…" if "?" in path else path


class DropQueryString(logging.Filter):
    """Cut the query string from uvicorn's records: the access log's (its third argument is the
    path) and the WebSocket handshake lines of its error log (``'%s - "WebSocket %s" ...'``, the
    path second), where a client could have put a token or a name."""

    def filter(self, record: logging.LogRecord) -> bool:
        args = record.args
        if not isinstance(args, tuple):
            return True
        if "WebSocket %s" in str(record.msg) and len(args) >= 2 and isinstance(args[1], str):
            record.args = (args[0], _cut(args[1]), *args[2:])
        elif len(args) >= 3 and isinstance(args[2], str):
            record.args = (*args[:2], _cut(args[2]), *args[3:])
        return True


def uvicorn_log_config() -> dict[str, Any]:
    """uvicorn's own logging configuration with the query strings cut from every line."""
    from uvicorn.config import LOGGING_CONFIG

    config = copy.deepcopy(LOGGING_CONFIG)
    config.setdefault("filters", {})["drop_query"] = {"()": DropQueryString}
    for handler in config["handlers"].values():
        handler.setdefault("filters", []).append("drop_query")
    return config
