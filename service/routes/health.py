"""``/health``: the scheduler, its workers and the dashboard (never needs the token)."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import JSONResponse

from service.routes.deps import ServiceDep
from service.schemas import Health
from tbtss_core import __version__

router = APIRouter(tags=["health"])


@router.get("/health", response_model=Health, responses={503: {"model": Health, "description": "No scheduler."}},
            summary="Is the service up, and its cluster?")
async def health(service: ServiceDep):
    """``status`` is ``ok`` when the Dask scheduler answers (503 ``unavailable`` otherwise)."""
    active = await service.count_active()
    try:
        address, workers = await service.cluster_info()
    except (OSError, TimeoutError) as error:
        body = Health(status="unavailable", scheduler=f"{service.client.scheduler.address} ({error})", workers=0,
                      dashboard=service.dashboard, version=__version__, active_studies=active)
        return JSONResponse(body.model_dump(), status_code=503)
    return Health(status="ok", scheduler=address, workers=workers, dashboard=service.dashboard, version=__version__,
                  active_studies=active)
