"""The one signing key of the tokens: ``SECRET_KEY`` when set, else ``DATA_DIR/secret_key``.

The file is generated on first start (48 random bytes, URL-safe text), created atomically with
mode 0600 and reused on every restart; neither it nor the key is ever logged.
"""

from __future__ import annotations

import contextlib
import logging
import os
import secrets
import stat
from pathlib import Path

from backend.core.config import MIN_SECRET_LENGTH, PUBLIC_SECRETS, Settings

KEY_FILE = "secret_key"

_log = logging.getLogger("uvicorn.error")


class SecretKeyError(RuntimeError):
    """The key file cannot be read or is damaged (the message never contains the key)."""


def key_file(settings: Settings) -> Path:
    return settings.data_dir / KEY_FILE


def resolve_secret_key(settings: Settings) -> str:
    """``SECRET_KEY`` if set, else the key in ``DATA_DIR/secret_key`` (created on first call)."""
    if settings.secret_key is not None:
        return settings.secret_key
    path = key_file(settings)
    if not path.exists():
        _create(path)
    return _read(path)


def _write_exclusive(path: Path, key: bytes) -> None:
    """``key`` into a file that must not exist yet, private to this user (0600), on disk."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        os.write(fd, key + b"\n")
        os.fsync(fd)
    finally:
        os.close(fd)


def _create(path: Path) -> None:
    """Write a new key to ``path`` unless another process did first: the key goes to a private
    temporary file (O_CREAT | O_EXCL, 0600) that is then hard-linked into place, so a reader
    never sees a half-written key and a concurrent start never replaces one already in use."""
    path.parent.mkdir(parents=True, exist_ok=True)
    key = secrets.token_urlsafe(48).encode()
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}")
    _write_exclusive(tmp, key)
    try:
        os.link(tmp, path)
    except FileExistsError:
        pass  # another process made it first: use theirs
    except OSError:  # no hard links on this file system: create the file itself exclusively
        with contextlib.suppress(FileExistsError):
            _write_exclusive(path, key)
    finally:
        tmp.unlink(missing_ok=True)
    _log.info("generated a new token signing key in %s (mode 0600)", path)


def _read(path: Path) -> str:
    try:
        mode = path.stat().st_mode
        key = path.read_text().strip()
    except OSError as exc:
        raise SecretKeyError(f"cannot read the token signing key {path}: {exc.strerror}") from None
    if len(key) < MIN_SECRET_LENGTH or key in PUBLIC_SECRETS:
        raise SecretKeyError(
            f"the token signing key {path} is damaged: remove it (a new one is made and everyone "
            "logs in again) or set SECRET_KEY"
        )
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        _log.warning("%s is readable by other users: chmod 600 it", path)
    return key
