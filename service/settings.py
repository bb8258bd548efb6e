"""The one settings object, read from IIA_* environment variables."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

from pydantic import Field, SecretStr, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from service.resources import default_state_dir


class Settings(BaseSettings):
    """Configuration of the service, the CLI and the local database cluster."""

    model_config = SettingsConfigDict(env_prefix="IIA_", extra="ignore")

    database_url: SecretStr | None = Field(
        default=None,
        description="PostgreSQL URL of a PostGIS + pgRouting database; unset: the local cluster.",
    )
    read_database_urls: Annotated[list[SecretStr], NoDecode] = Field(
        default_factory=list,
        description="Hot standbys of the database (comma-separated URLs) for planning, metric,"
        " statistics and viewer reads; empty: every read goes to the primary (docs/scaling.md).",
    )
    replica_wait_ms: int = Field(
        default=200,
        ge=0,
        le=10_000,
        description="How long a read waits for a replica to replay the primary's WAL position"
        " before it goes to the primary instead.",
    )
    replica_retry_s: float = Field(
        default=2.0,
        gt=0,
        le=300,
        description="How often a replica out of rotation (down or lagging) is tried again.",
    )
    state_dir: Path = Field(
        default_factory=default_state_dir,
        description="Where the local cluster keeps its data directory, port and password"
        " (default: ~/.local/share/iia, or a checkout's .iia/ that already holds one).",
    )
    host: str = Field(default="127.0.0.1", description="Address `iia serve` binds to.")
    port: int = Field(default=8000, ge=1, le=65535, description="Port `iia serve` listens on.")
    pool_min_size: int = Field(default=2, ge=1, le=100)
    pool_max_size: int = Field(default=16, ge=1, le=500)
    pool_timeout_s: float = Field(
        default=5.0, gt=0, description="How long a request waits for a connection before a 503."
    )
    statement_timeout_ms: int = Field(
        default=30_000, ge=100, description="Statement timeout on every service query."
    )
    api_key: SecretStr | None = Field(
        default=None, description="When set, write endpoints need the header X-API-Key."
    )
    cors_origins: list[str] = Field(
        default_factory=list, description="Origins allowed by CORS; empty: CORS off."
    )
    batch_max_routes: int = Field(
        default=1000,
        ge=1,
        le=100_000,
        description="Most route requests in one POST /terrains/{name}/routes/batch or"
        " `iia route --batch` (docs/batch.md).",
    )
    batch_overlap: bool = Field(
        default=False,
        description="Plan a batch's lockstep groups in two half-groups on two connections, so"
        " the database and the service work at the same time (pays off when the database"
        " has cores of its own; docs/batch.md).",
    )
    max_body_bytes: int = Field(
        default=512 * 1024 * 1024, ge=1024, description="Largest accepted request body."
    )
    max_json_bytes: int = Field(
        default=1024 * 1024,
        ge=1024,
        description="Largest accepted JSON request body (routes, profiles, runs, follow).",
    )
    route_deadline_s: float = Field(
        default=10.0,
        gt=0,
        le=3600,
        description="Wall time one route request may plan for before a 503 deadline_exceeded.",
    )
    follow_max_samples: int = Field(
        default=100_000,
        ge=100,
        description="Most observations one POST /runs/{id}/follow may record.",
    )
    export_write_timeout_s: float = Field(
        default=30.0,
        gt=0,
        description="How long an export stream waits for a client to take a chunk.",
    )

    @field_validator("database_url", "api_key", mode="before")
    @classmethod
    def _empty_is_unset(cls, value: Any) -> Any:
        """An empty variable (`IIA_API_KEY=`, as compose files write) means unset."""
        return None if isinstance(value, str) and not value.strip() else value

    @field_validator("read_database_urls", mode="before")
    @classmethod
    def _url_list(cls, value: Any) -> Any:
        """`IIA_READ_DATABASE_URLS=url1,url2` (or a JSON list)."""
        if isinstance(value, str):
            text = value.strip()
            if text.startswith("["):
                import json

                return json.loads(text)
            return [u.strip() for u in text.split(",") if u.strip()]
        return value

    def resolved_database_url(self) -> str:
        """The URL every command uses: IIA_DATABASE_URL, else the local cluster's."""
        if self.database_url is not None:
            return self.database_url.get_secret_value()
        from service.localdb import LocalCluster

        return LocalCluster(self.state_dir).url()
