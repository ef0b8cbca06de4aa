"""One settings object for the API and the worker, read from the environment through `get_settings()`.

Nothing here runs at import time: `get_settings()` builds the object on first call and caches it, so
tests build their own `Settings(...)` and pass it to `create_app(settings)`.
"""

from __future__ import annotations

import ipaddress
from functools import lru_cache
from pathlib import Path

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

DEFAULT_DATA_DIR = Path("var")


class Settings(BaseSettings):
    """Service configuration. Environment variables use the field names in upper case."""

    model_config = SettingsConfigDict(env_file=None, extra="ignore", case_sensitive=False)

    data_dir: Path = Field(DEFAULT_DATA_DIR, description="Where the embedded database, broker and caches live")
    database_url: str | None = Field(None, description="SQLAlchemy URL; default: SQLite in data_dir")
    redis_url: str | None = Field(None, description="Celery broker; default: kombu's filesystem transport")
    broker_url: str | None = Field(None, description="Explicit Celery broker URL (overrides redis_url)")
    api_key: str | None = Field(None, description="A bootstrap API key; stored hashed at start-up")
    default_policy: str | None = Field(
        None, description="The policy a design without one uses: a registry reference ('name', 'name@version' "
                          "or 'name:alias'). Unset: the core's default designer for hebi-x "
                          "(armforge.designers.default_designer: hebi-x-hybrid guiding the search for a plain goal, "
                          "hebi-x-dqn for any other task), from the registry when "
                          "registered, else run by the worker from the shipped file")

    migrate_on_start: bool = Field(True, description="Upgrade the database to the migration head at start-up")
    sqlite_busy_timeout_ms: int = Field(30_000, ge=0, description="How long SQLite waits for a lock (ms)")
    max_body_bytes: int = Field(64 * 1024, ge=1024, description="Request bodies above this get 413")
    max_episodes: int = Field(20_000, ge=1, description="Cap on episodes per training job")
    page_limit_max: int = Field(100, ge=1, description="Largest page a list route returns")

    heartbeat_interval_s: float = Field(5.0, gt=0, description="How often a running job refreshes its lease (s)")
    stale_after_s: float = Field(30.0, gt=0, description="A running job silent this long is presumed lost (s)")
    requeue_after_s: float = Field(60.0, gt=0, description="A queued job untouched this long is re-sent (s)")
    reconcile_interval_s: float = Field(10.0, gt=0, description="How often the worker's reconciler runs (s)")
    max_attempts: int = Field(3, ge=1, description="Deliveries a job gets before it ends failed")
    broker_poll_interval_s: float = Field(0.005, gt=0, description="Polling interval of Redis-less transports (s)")
    publish_timeout_s: float = Field(2.0, gt=0, description="Give up publishing a task after this long (s)")
    cancel_poll_interval_s: float = Field(1.0, ge=0, description="How often training re-reads its cancel flag (s)")
    worker_nice: int = Field(0, ge=0, le=19, description="CPU niceness a worker lowers itself to at start "
                             "(the renders worker uses 10, so pictures yield the CPU to designs)")

    rate_limit_per_s: float = Field(0.2, ge=0, allow_inf_nan=False,
                                    description="Unauthenticated writes (POST /designs without a valid API key) a "
                                                "client may make per second, sustained (0.2: 12 a minute, a "
                                                "small share of what 2 cores design); 0 turns the limit off")
    rate_limit_burst: int = Field(30, ge=1, description="How many unauthenticated writes a client may make at once "
                                                        "before the sustained rate applies (the bucket's size)")
    trusted_proxies: str = Field("", description="Comma-separated addresses or networks of reverse proxies whose "
                                                 "X-Forwarded-For is believed; empty: the peer address is the client")
    max_backlog: int = Field(1000, ge=1, description="POST /designs answers 503 while this many designs are queued "
                                                     "or running")
    design_time_limit_s: float = Field(30.0, gt=0, allow_inf_nan=False,
                                       description="A design still running after this long ends failed with the "
                                                   "reason (the worker's own deadline)")
    render_defer_max_s: float = Field(10.0, ge=0, allow_inf_nan=False,
                                      description="While designs wait in the queue, a picture waits for them, at "
                                                  "most this long (s), so the designs get the CPU first; 0: never")
    checkpoint_store_interval_s: float = Field(10.0, ge=0, allow_inf_nan=False,
                                               description="At most one training checkpoint per job is copied into "
                                                           "the database per this many seconds (0: every one)")

    @field_validator("trusted_proxies")
    @classmethod
    def _networks(cls, value: str) -> str:
        for item in filter(None, (part.strip() for part in value.split(","))):
            try:
                ipaddress.ip_network(item, strict=False)
            except ValueError:
                raise ValueError(f"trusted_proxies: {item!r} is not an IP address or network") from None
        return value

    @property
    def trusted_proxy_networks(self) -> tuple[ipaddress.IPv4Network | ipaddress.IPv6Network, ...]:
        """`trusted_proxies` parsed (validated when the settings were made)."""
        return tuple(ipaddress.ip_network(item, strict=False)
                     for item in filter(None, (part.strip() for part in self.trusted_proxies.split(","))))

    @property
    def sqlalchemy_url(self) -> str:
        """The database URL, defaulting to the embedded SQLite file."""
        if self.database_url:
            url = self.database_url
            if url.startswith("postgresql://") or url.startswith("postgres://"):
                url = "postgresql+psycopg://" + url.split("://", 1)[1]
            return url
        # absolute(), not resolve(): this runs on every request and must not touch the filesystem.
        return f"sqlite:///{(self.data_dir / 'armforge.sqlite').absolute()}"

    @property
    def celery_broker_url(self) -> str:
        """Redis when configured, else kombu's filesystem transport (a folder of message files)."""
        if self.broker_url:
            return self.broker_url
        if self.redis_url:
            return self.redis_url
        return "filesystem://"

    @property
    def embedded_broker(self) -> bool:
        return self.celery_broker_url.startswith("filesystem://")

    @property
    def broker_dir(self) -> Path:
        """The embedded broker's message folder (filesystem transport)."""
        return (self.data_dir / "broker").resolve()

    @property
    def artifact_cache_dir(self) -> Path:
        return self.data_dir / "artifacts"

    @property
    def training_dir(self) -> Path:
        return self.data_dir / "training"


@lru_cache
def get_settings() -> Settings:
    """The process's settings, built from the environment on first call."""
    return Settings()
