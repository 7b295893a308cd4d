"""The service's settings: one typed object read from ``TBTSS_*`` environment variables.

Every field can be set by the environment variable of its name in capitals with the ``TBTSS_``
prefix (``store`` ← ``TBTSS_STORE``, ``max_points`` ← ``TBTSS_MAX_POINTS``), and by the
``tbtss serve`` options where it has one. The limits keep one request from exhausting the
cluster or the disk: a spec over a limit is refused with 422 naming the limit.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

from pydantic import Field, SecretStr, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict


class Settings(BaseSettings):
    """Configuration of one API process."""

    model_config = SettingsConfigDict(env_prefix="TBTSS_", extra="ignore", frozen=True)

    store: Path = Field(Path("tbtss-studies"), description="Folder of the studies and of the registry.")
    scheduler: str | None = Field(
        None, description="Address of a running Dask scheduler; None starts a local cluster beside the service.")
    workers: int | None = Field(None, ge=1, description="Workers of the local cluster (default: one per core).")
    dashboard_port: int = Field(8787, ge=0, le=65535, description="Dashboard port of the local cluster (0: any).")
    api_token: SecretStr | None = Field(
        None, description="Bearer token every endpoint but /health requires; None: no authentication.")
    api_token_file: Path | None = Field(
        None, description="Without api_token: the file holding the token; one is generated there (and logged once) "
        "if it does not exist yet. docker-compose.yml sets it, so the API never runs without a token.")

    # limits (each refusal names the field)
    max_points: int = Field(20_000, ge=0, description="Simulations per study (a verification counts both sets).")
    max_duration: float = Field(20.0, ge=0, description="Simulated time of one point, s.")
    max_time_steps: int = Field(1_000_000, ge=0, description="Time steps of one point (duration / dt).")
    max_body_bytes: int = Field(1_000_000, ge=1, description="Size of a request body, bytes.")
    max_active_studies: int = Field(4, ge=0, description="Studies queued or running at once.")
    max_model_dofs: int = Field(1_000_000, ge=1, description="DOFs of a study's model (counted from the track "
                                "layout before anything is built).")
    max_worker_bytes: int = Field(2 * 2**30, ge=1, description="Estimated memory of a worker simulating one point "
                                  "(model and recorded histories), bytes.")
    max_store_bytes: int = Field(50 * 2**30, ge=1, description="Estimated size of a study's store, bytes.")
    max_nesting: int = Field(32, ge=4, le=1000, description="Nesting depth of a spec body (checked before parsing).")
    max_number_length: int = Field(40, ge=17, le=1000, description="Characters of one number in a spec body "
                                   "(checked before parsing).")
    min_free_bytes: int = Field(64 * 2**20, ge=0, description="Free space the store must keep; below it the "
                                "service is degraded and takes no new study (503).")
    store_check_interval: float = Field(5.0, gt=0, le=3600, description="Seconds between two checks that the store "
                                        "is writable and has space.")
    retry_after: int = Field(10, ge=1, le=3600, description="Seconds a client is told to wait (Retry-After) when "
                             "the service cannot take a request now (429, 503) or a study is still running.")

    # exposure
    allowed_hosts: Annotated[list[str], NoDecode] = Field(
        ["127.0.0.1", "localhost", "::1"], description="Host names the service answers to (the Host header; a "
        "guard against DNS rebinding); '*' for any. TBTSS_ALLOWED_HOSTS is a comma-separated list.")
    cluster_host: str = Field("127.0.0.1", description="Interface the local cluster's scheduler, workers and "
                              "dashboard listen on (without --scheduler).")
    check_timeout: float = Field(120.0, gt=0, description="Seconds the model check of a spec may take (in a process of "
                                 "its own); then 503.")
    check_memory: int = Field(2 * 2**30, ge=2**28, description="Address-space limit of the process that checks a "
                              "spec against the model (bytes): a check never runs in the API process itself.")

    progress_interval: float = Field(0.5, gt=0, le=60, description="Seconds between two progress reads of a study.")
    plot_concurrency: int = Field(1, ge=1, le=16, description="Processes that render plots (each renders one at a time).")
    debug_loop: float = Field(
        0.0, ge=0, description="If > 0: log every event-loop callback that uses more than this many seconds of CPU "
        "(or 20 times that in wall time): a check that nothing blocks the loop.")

    @field_validator("allowed_hosts", mode="before")
    @classmethod
    def _comma_separated(cls, value):
        if isinstance(value, str) and not value.lstrip().startswith("["):
            return [part.strip() for part in value.split(",") if part.strip()]
        return value

    @field_validator("scheduler", "api_token", "api_token_file", mode="before")
    @classmethod
    def _empty_is_none(cls, value):
        return None if value == "" else value

    @property
    def token(self) -> str | None:
        """The bearer token in clear, or None."""
        return self.api_token.get_secret_value() if self.api_token is not None else None

    @property
    def registry_path(self) -> Path:
        """The SQLite file of the registry, inside the store."""
        return self.store / "registry.sqlite3"
