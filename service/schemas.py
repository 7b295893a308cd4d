"""The HTTP shapes of the REST answers (pydantic models; they make the OpenAPI document)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

StatusName = Literal["queued", "running", "completed", "failed", "cancelled"]


class Health(BaseModel):
    status: Literal["ok", "unavailable"] = Field(description="'ok' when the scheduler answers.")
    scheduler: str = Field(description="Address of the Dask scheduler.")
    workers: int = Field(description="Workers connected to the scheduler.")
    dashboard: str | None = Field(description="URL of the Dask dashboard (None if it is not served).")
    version: str = Field(description="tbtss version.")
    active_studies: int = Field(description="Studies queued or running.")


class Progress(BaseModel):
    done: int = Field(description="Points simulated (completed or failed).")
    total: int = Field(description="Points of the study (every point set).")


class PlotLink(BaseModel):
    url: str
    title: str
    response: str | None
    figure: str = Field(description="The paper's figure it corresponds to, if any.")


class Links(BaseModel):
    self: str
    summary: str | None = None
    points: str | None = None
    responses: dict[str, str] = Field(default_factory=dict, description="Response name → URL of its series.")
    plots: dict[str, PlotLink] = Field(default_factory=dict, description="Plot name → its PNG.")
    dashboard: str | None = None


class StudyCreated(BaseModel):
    id: str
    status: StatusName
    links: Links


class Study(BaseModel):
    id: str
    name: str
    analysis: str
    status: StatusName
    cancel_requested: bool = Field(description="A cancellation was asked and the study has not stopped yet.")
    progress: Progress
    created_at: str
    started_at: str | None
    finished_at: str | None
    error: str | None
    store: str = Field(description="Path of the study's Zarr folder (open it with xarray.open_zarr).")
    links: Links


class StudyList(BaseModel):
    studies: list[Study] = Field(description="Newest first.")


class Problem(BaseModel):
    path: str = Field(description="Field path in the spec (e.g. 'track.zone_sections', 'responses[1]'); "
                                  "'' for the document as a whole.")
    message: str
    limit: str | None = Field(None, description="The limit exceeded (its setting, env TBTSS_<LIMIT>), if any.")


class ProblemReport(BaseModel):
    detail: str
    problems: list[Problem]


class ErrorMessage(BaseModel):
    detail: str


class Series(BaseModel):
    id: str
    response: str = Field(description="Stored response name (VARIABLE:DOF with the actual x).")
    requested: str = Field(description="The response as the spec names it.")
    units: str
    source: Literal["pdem", "mcs", "points"]
    point: int | None = Field(description="The point whose history 'value' is (with ?point=q).")
    p_target: float = Field(description="Probability of [lower, upper].")
    t0: float | None
    t1: float | None
    stride: int
    time: list[float | None] = Field(description="s")
    mean: list[float | None] | None
    std: list[float | None] | None
    lower: list[float | None] | None
    upper: list[float | None] | None
    value: list[float | None] | None = Field(description="One point's history (with ?point=q).")


class PointRow(BaseModel):
    point: int
    status: Literal["pending", "completed", "failed", "unknown"]
    theta: list[float | None] | None
    probability: float | None


class PointTable(BaseModel):
    id: str
    group: str
    parameters: list[str]
    parameter_units: list[str]
    points: list[PointRow]


class Summary(BaseModel):
    """The study's summary as its ``summary`` stage wrote it (fields per analysis, see docs/service.md)."""

    model_config = ConfigDict(extra="allow")

    id: str
    status: StatusName
    summary: dict[str, Any]


class ExampleInfo(BaseModel):
    name: str
    description: str
    url: str


class ExampleList(BaseModel):
    examples: list[ExampleInfo]
