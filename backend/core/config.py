"""The one settings object, read from the environment or ``.env``."""

from __future__ import annotations

import ipaddress
import os
from functools import lru_cache
from pathlib import Path
from typing import Literal
from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

from pydantic import AliasChoices, Field, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

#: keys published in this project's history: refused wherever they are set
PUBLIC_SECRETS = frozenset({"development-only-secret-change-me"})
MIN_SECRET_LENGTH = 32
#: the fewest different characters a production key may have (a random 32-character key in
#: base64 has ~25; 'aaaa...' has one)
MIN_SECRET_DISTINCT = 12


def _zone(name: str) -> ZoneInfo | None:
    try:
        return ZoneInfo(name)
    except (ZoneInfoNotFoundError, ValueError):
        return None


def host_time_zone() -> str:
    """The host's time zone as an IANA name (``TZ``, else what ``/etc/localtime`` links to),
    else ``UTC``: the clinic's when ``CLINIC_TIME_ZONE`` is not set."""
    tz = os.environ.get("TZ", "").lstrip(":")
    if tz and _zone(tz):
        return tz
    with_link = Path("/etc/localtime")
    if with_link.is_symlink():
        _, found, name = str(with_link.resolve()).partition("/zoneinfo/")
        if found and _zone(name):
            return name
    return "UTC"


class Settings(BaseSettings):
    """Service settings.

    ``DATABASE_URL`` defaults to a SQLite file under ``DATA_DIR``. ``SECRET_KEY`` must be set to
    at least 32 random characters in production; in development, when it is unset, a random key
    is generated on first start and kept in ``DATA_DIR/secret_key`` (``backend.core.secret``).
    """

    # hide_input_in_errors: a validation error never prints the values (the key among them)
    model_config = SettingsConfigDict(
        env_file=".env", env_file_encoding="utf-8", extra="ignore", hide_input_in_errors=True
    )

    environment: Literal["development", "production"] = Field(
        default="development", validation_alias="ENVIRONMENT"
    )
    data_dir: Path = Field(default=Path("data"), validation_alias="DATA_DIR")
    database_url: str | None = Field(default=None, validation_alias="DATABASE_URL")
    secret_key: str | None = Field(default=None, validation_alias="SECRET_KEY", repr=False)
    host: str = Field(default="127.0.0.1", validation_alias="HOST")
    port: int = Field(default=8000, ge=1, le=65535, validation_alias="PORT")
    access_token_minutes: int = Field(
        default=30, ge=1, le=720, validation_alias="ACCESS_TOKEN_MINUTES"
    )
    #: proxies whose X-Forwarded-For is believed (IP addresses or networks, comma-separated);
    #: empty: the socket's peer is the client address, forwarded headers are ignored
    trusted_proxies: str = Field(default="", validation_alias="TRUSTED_PROXIES")
    # failed log-ins within LOGIN_WINDOW_SECONDS that lock a key (see api/routes/auth.py)
    login_failures_per_address_account: int = Field(
        default=5,
        ge=1,
        le=100,
        validation_alias=AliasChoices(
            "LOGIN_FAILURES_PER_ADDRESS_ACCOUNT", "LOGIN_ATTEMPTS_PER_5_MIN"
        ),
    )
    login_failures_per_account: int = Field(
        default=20, ge=1, le=1000, validation_alias="LOGIN_FAILURES_PER_ACCOUNT"
    )
    login_failures_per_address: int = Field(
        default=50, ge=1, le=10000, validation_alias="LOGIN_FAILURES_PER_ADDRESS"
    )
    login_window_seconds: int = Field(
        default=300, ge=1, le=86400, validation_alias="LOGIN_WINDOW_SECONDS"
    )
    login_lockout_seconds: int = Field(
        default=60, ge=1, le=3600, validation_alias="LOGIN_LOCKOUT_SECONDS"
    )
    login_lockout_max_seconds: int = Field(
        default=900, ge=1, le=86400, validation_alias="LOGIN_LOCKOUT_MAX_SECONDS"
    )

    max_body_bytes: int = Field(
        default=1024 * 1024, ge=1024, le=64 * 1024 * 1024, validation_alias="MAX_BODY_BYTES"
    )
    sim_device_units: int = Field(default=2, ge=1, le=16, validation_alias="SIM_DEVICE_UNITS")
    #: where a session's 1 kHz loop runs: ``process`` (a device worker process per unit in use,
    #: supervised by the service) or ``thread`` (a thread of the service: tests, embedded use)
    session_runtime: Literal["process", "thread"] = Field(
        default="process", validation_alias="SESSION_RUNTIME"
    )
    #: how long a device worker that hears nothing from the service holds the arm (a
    #: protective stop the therapist resumes once the service answers again) before it gives
    #: the session up: it stores what it has to a spool and ends (docs/operations.md)
    worker_hold_s: float = Field(default=30.0, ge=1.0, le=600.0, validation_alias="WORKER_HOLD_S")
    live_view: bool = Field(default=True, validation_alias="LIVE_VIEW")
    #: uvicorn's access log (a line a request, paths without their query strings): off by
    #: default, since every read of patient data is in the audit trail with its user and every
    #: request in the metrics by route and status, and the line cost ~5 % of a read's CPU
    access_log: bool = Field(default=False, validation_alias="ACCESS_LOG")
    #: a read's audit row on the disk before its answer (an fsync a read); off: committed
    #: before the answer all the same, on the disk within 0.5 s (docs/security.md)
    audit_reads_durable: bool = Field(default=False, validation_alias="AUDIT_READS_DURABLE")
    #: the clinic's time zone (an IANA name: Europe/Paris): every time the reports print and
    #: the dashboard shows is in it, one zone for all (the host's by default)
    clinic_time_zone: str = Field(
        default_factory=host_time_zone, max_length=64, validation_alias="CLINIC_TIME_ZONE"
    )
    metrics_token: str | None = Field(default=None, validation_alias="METRICS_TOKEN")
    frontend_dist: Path = Field(
        default=Path(__file__).resolve().parents[2] / "frontend" / "dist",
        validation_alias="FRONTEND_DIST",
    )

    @field_validator("metrics_token")
    @classmethod
    def _no_empty_metrics_token(cls, value: str | None) -> str | None:
        """An empty ``METRICS_TOKEN`` (Compose's ``${METRICS_TOKEN:-}`` when it is unset) is no
        token: the metrics then need an admin's bearer token, never nothing at all."""
        if value is None:
            return None
        return value.strip() or None

    @field_validator("clinic_time_zone")
    @classmethod
    def _a_time_zone(cls, value: str) -> str:
        if _zone(value.strip()) is None:
            raise ValueError(
                "CLINIC_TIME_ZONE must be a time zone's IANA name (e.g. Europe/Paris, "
                "America/New_York, UTC)"
            )
        return value.strip()

    @property
    def clinic_zone(self) -> ZoneInfo:
        """:attr:`clinic_time_zone` as a time zone."""
        return ZoneInfo(self.clinic_time_zone)

    @field_validator("trusted_proxies")
    @classmethod
    def _proxy_addresses(cls, value: str) -> str:
        for entry in (e.strip() for e in value.split(",")):
            if not entry:
                continue
            try:
                ipaddress.ip_network(entry, strict=False)
            except ValueError:
                raise ValueError(
                    "TRUSTED_PROXIES must list IP addresses or networks (e.g. 10.0.0.2,"
                    "192.168.1.0/24), comma-separated"
                ) from None
        return value

    @property
    def trusted_proxy_list(self) -> list[str]:
        """TRUSTED_PROXIES as a list (empty: forwarded headers are not believed)."""
        return [e.strip() for e in self.trusted_proxies.split(",") if e.strip()]

    @model_validator(mode="after")
    def _refuse_weak_secret(self) -> Settings:
        # the messages never contain the key itself
        if self.secret_key is not None and self.secret_key in PUBLIC_SECRETS:
            raise ValueError(
                "SECRET_KEY is a value published in ReachAssist's source: unset it (development) "
                "or set a random one"
            )
        if self.environment != "development" and (
            self.secret_key is None
            or len(self.secret_key) < MIN_SECRET_LENGTH
            or len(set(self.secret_key)) < MIN_SECRET_DISTINCT
        ):
            raise ValueError(
                f"SECRET_KEY must be set to a random value of at least {MIN_SECRET_LENGTH} "
                f"characters (of at least {MIN_SECRET_DISTINCT} different ones: not one character "
                "repeated) when ENVIRONMENT is not development"
            )
        if self.login_lockout_max_seconds < self.login_lockout_seconds:
            raise ValueError("LOGIN_LOCKOUT_MAX_SECONDS must be >= LOGIN_LOCKOUT_SECONDS")
        return self

    @property
    def sqlalchemy_url(self) -> str:
        """The database URL in effect (the embedded SQLite file unless DATABASE_URL is set)."""
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / 'reachassist.db').resolve()}"


@lru_cache
def get_settings() -> Settings:
    """The process-wide settings (cached; tests clear the cache to change them)."""
    return Settings()
