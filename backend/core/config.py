"""Settings of the service, in one pydantic-settings object read from ``LBW_*`` variables."""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    """Everything the API and the workers are configured with (environment ``LBW_<NAME>``)."""

    model_config = SettingsConfigDict(env_prefix="LBW_", extra="ignore")

    runs_dir: Path = Path("runs")
    """Artifacts, logs and (by default) the database; the same variable the pipeline reads."""
    database_url: str = ""
    """SQLAlchemy URL; empty means ``sqlite:///<runs_dir>/lbw.db``."""
    executor: Literal["local", "ray"] = "local"
    ray_address: str | None = None
    """A running Ray cluster (``ray://host:10001`` or ``auto``); unset starts a local Ray instance."""
    api_token: SecretStr | None = None
    """When set, mutating routes need ``Authorization: Bearer <token>``."""
    host: str = "127.0.0.1"
    port: int = Field(8000, ge=1, le=65535)
    workers: int = Field(default_factory=lambda: os.cpu_count() or 1, ge=0)
    """Jobs run at once (worker processes for ``local``, task slots for ``ray``); 0: API only."""
    heartbeat_s: float = Field(1.0, gt=0)
    """How often a worker stamps its running job [s] (and looks for a cancel request)."""
    stale_after_s: float = Field(15.0, gt=0)
    """A running job whose heartbeat is older than this [s] lost its worker."""
    max_attempts: int = Field(3, ge=1)
    """Claims of one job before a lost worker fails it instead of re-queueing it."""
    poll_s: float = Field(0.5, gt=0)
    """How often an idle worker asks the queue for work [s]."""
    access_log: bool = False
    """Log every request (uvicorn's access log). Off by default: the dashboard polls every few
    seconds, and writing a line per request cost a quarter of the API's CPU under load."""
    job_threads: int = Field(1, ge=1)
    """Torch threads of each job process (the workers already use every core)."""
    max_body_bytes: int = Field(1_000_000, ge=1)
    """The largest request body accepted [bytes]; a larger one gets a 413 at once (a spec of the
    paper preset is about 1 kB)."""
    shutdown_grace_s: int = Field(10, ge=1, le=3600)
    """How long a stopping service (SIGTERM, Ctrl-C) waits for requests in flight before it
    closes them [s]; without a bound, one slow client kept it up until a second signal."""
    trusted_hosts: list[str] | None = None
    """The Host names the service answers to (``LBW_TRUSTED_HOSTS``, comma-separated; ``*.x.org``
    for subdomains, ``*`` for any). ``lbw serve`` fills in the bind address and the loopback
    names when unset (any host when it binds every interface: the token guards it then)."""
    insecure: bool = False
    """Let ``lbw serve`` bind an address other than loopback without ``LBW_API_TOKEN``."""
    max_ablation_steps: int = Field(5_000, ge=1)
    """The most steps one submitted ablation may expand into (the paper preset has 257): a larger
    one is refused with a 422 that says its count."""

    @field_validator("trusted_hosts", mode="before")
    @classmethod
    def _comma_separated(cls, v: object) -> object:
        if isinstance(v, str) and not v.lstrip().startswith("["):
            return [h.strip() for h in v.split(",") if h.strip()]
        return v

    @field_validator("ray_address", mode="before")
    @classmethod
    def _empty_is_unset(cls, v: object) -> object:
        return None if v == "" else v

    @model_validator(mode="after")
    def _default_database(self) -> Settings:
        if not self.database_url:
            self.database_url = f"sqlite:///{self.runs_dir / 'lbw.db'}"
        if self.stale_after_s <= 2 * self.heartbeat_s:
            raise ValueError("stale_after_s must be more than twice heartbeat_s")
        return self

    @property
    def logs_dir(self) -> Path:
        return self.runs_dir / "logs"

    def served_hosts(self) -> list[str]:
        """``trusted_hosts``, or the defaults of ``lbw serve``: the bind address and loopback."""
        if self.trusted_hosts is not None:
            return self.trusted_hosts
        if self.host in ("0.0.0.0", "::", ""):
            return ["*"]
        return sorted({self.host, "localhost", "127.0.0.1", "::1"})

    def loopback(self) -> bool:
        """Whether the service binds a loopback address only."""
        import ipaddress

        if self.host == "localhost":
            return True
        try:
            return ipaddress.ip_address(self.host).is_loopback
        except ValueError:
            return False

    def token(self) -> str | None:
        """The API token, or ``None`` when unset or empty (compose passes empty variables)."""
        return (self.api_token.get_secret_value() if self.api_token is not None else "") or None


@lru_cache
def get_settings() -> Settings:
    """The settings of this process, read once from the environment."""
    return Settings()
