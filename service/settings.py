"""The service's settings: one typed object read from ``TBTSS_*`` environment variables.

Every field can be set by the environment variable of its name in capitals with the ``TBTSS_``
prefix (``store`` ← ``TBTSS_STORE``, ``max_points`` ← ``TBTSS_MAX_POINTS``), and by the
``tbtss serve`` options where it has one. The limits keep one request from exhausting the
cluster or the disk: a spec over a limit is refused with 422 naming the limit.
"""

from __future__ import annotations

from pathlib import Path

from pydantic import Field, SecretStr, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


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

    # limits (each refusal names the field)
    max_points: int = Field(20_000, ge=0, description="Simulations per study (a verification counts both sets).")
    max_duration: float = Field(20.0, ge=0, description="Simulated time of one point, s.")
    max_time_steps: int = Field(1_000_000, ge=0, description="Time steps of one point (duration / dt).")
    max_recorded_dofs: int = Field(64, ge=0, description="Recorded DOFs and wheels of a study.")
    max_body_bytes: int = Field(1_000_000, ge=1, description="Size of a request body, bytes.")
    max_active_studies: int = Field(4, ge=0, description="Studies queued or running at once.")

    progress_interval: float = Field(0.5, gt=0, le=60, description="Seconds between two progress reads of a study.")
    plot_concurrency: int = Field(1, ge=1, le=16, description="Processes that render plots (each renders one at a time).")
    debug_loop: float = Field(
        0.0, ge=0, description="If > 0: log every event-loop callback that uses more than this many seconds of CPU "
        "(or 20 times that in wall time): a check that nothing blocks the loop.")

    @field_validator("scheduler", "api_token", mode="before")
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
