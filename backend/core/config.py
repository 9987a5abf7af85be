"""The one settings object, read from the environment or ``.env``."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic import Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

DEV_SECRET = "development-only-secret-change-me"


class Settings(BaseSettings):
    """Service settings.

    ``DATABASE_URL`` defaults to a SQLite file under ``DATA_DIR``; ``SECRET_KEY`` must be set to a
    non-default value of at least 32 characters outside development.
    """

    model_config = SettingsConfigDict(env_file=".env", env_file_encoding="utf-8", extra="ignore")

    environment: Literal["development", "production"] = Field(
        default="development", validation_alias="ENVIRONMENT"
    )
    data_dir: Path = Field(default=Path("data"), validation_alias="DATA_DIR")
    database_url: str | None = Field(default=None, validation_alias="DATABASE_URL")
    secret_key: str = Field(default=DEV_SECRET, validation_alias="SECRET_KEY")
    host: str = Field(default="127.0.0.1", validation_alias="HOST")
    port: int = Field(default=8000, ge=1, le=65535, validation_alias="PORT")
    access_token_minutes: int = Field(
        default=30, ge=1, le=720, validation_alias="ACCESS_TOKEN_MINUTES"
    )
    login_attempts_per_5_min: int = Field(
        default=5, ge=1, le=100, validation_alias="LOGIN_ATTEMPTS_PER_5_MIN"
    )

    max_body_bytes: int = Field(
        default=1024 * 1024, ge=1024, le=64 * 1024 * 1024, validation_alias="MAX_BODY_BYTES"
    )
    sim_device_units: int = Field(default=2, ge=1, le=16, validation_alias="SIM_DEVICE_UNITS")
    live_view: bool = Field(default=True, validation_alias="LIVE_VIEW")
    rerun_web_port: int = Field(default=9090, ge=1024, le=65535, validation_alias="RERUN_WEB_PORT")
    rerun_grpc_ports: str = Field(
        default="9876-9899", pattern=r"^\d{4,5}(-\d{4,5})?$", validation_alias="RERUN_GRPC_PORTS"
    )
    rerun_memory_limit: str = Field(default="128MiB", validation_alias="RERUN_MEMORY_LIMIT")
    rerun_cors_origins: str = Field(default="", validation_alias="RERUN_CORS_ORIGINS")
    metrics_token: str | None = Field(default=None, validation_alias="METRICS_TOKEN")
    frontend_dist: Path = Field(
        default=Path(__file__).resolve().parents[2] / "frontend" / "dist",
        validation_alias="FRONTEND_DIST",
    )

    @model_validator(mode="after")
    def _refuse_default_secret(self) -> Settings:
        if self.environment != "development" and (
            self.secret_key == DEV_SECRET or len(self.secret_key) < 32
        ):
            raise ValueError(
                "SECRET_KEY must be set to a random value of at least 32 characters when "
                "ENVIRONMENT is not development"
            )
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
