"""The FastAPI application: :func:`create_app` builds it; its lifespan owns the asynchronous Dask
client (and the local cluster, when no scheduler is given) and the study service.

Layers (as in the FastAPI template): ``routes/`` speak HTTP only, :mod:`service.adapter` drives
the study lifecycle, :mod:`service.registry` persists it, :mod:`service.results` and
:mod:`service.plots` read the store; :mod:`service.settings` is the one typed configuration.
"""

from __future__ import annotations

import asyncio
import logging
import multiprocessing
import os
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from contextlib import asynccontextmanager

from fastapi import Depends, FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.utils import get_openapi
from fastapi.responses import JSONResponse
from fastapi.routing import APIRoute
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.middleware.trustedhost import TrustedHostMiddleware
from starlette.routing import Match

from service import plots
from service.adapter import ServiceUnavailable, SpecRejected, StudyService, StudyUnknown, TooManyStudies, close_pool
from service.body import UnsupportedMediaType
from service.lifecycle import InvalidTransition
from service.registry import Registry, StoreUnavailable
from service.results import NotAvailable
from service.routes import examples, health, pages, studies, sweeps
from service.routes.deps import ERRORS, errors, require_token
from service.schemas import ProblemReport
from service.settings import Settings
from tbtss_core import __version__
from workers import store
from workers.study_spec import StudySpec

log = logging.getLogger("tbtss.service")

DESCRIPTION = """Probabilistic dynamics of a high-speed train on ballasted track-subgrade (PDEM,
Monte Carlo, sensitivity). Submit a study spec, watch its progress (and the Dask dashboard),
fetch its summary, series and plots; open its store with xarray. When the service has a token
(`TBTSS_API_TOKEN`), every endpoint but `/health` needs `Authorization: Bearer <token>`."""


def _operation_id(route: APIRoute) -> str:
    return f"{route.tags[0]}-{route.name}" if route.tags else route.name


#: A callback of the watched loop is reported when it takes this many times the CPU budget in wall
#: time (a blocking wait uses no CPU; on a busy machine wall time alone says little).
WALL_FACTOR = 20.0


def watch_event_loop(loop: asyncio.AbstractEventLoop, cpu_budget: float) -> None:
    """Log every callback of ``loop`` that uses more than ``cpu_budget`` seconds of CPU, or more
    than ``WALL_FACTOR`` times that in wall time (a debugging aid: ``TBTSS_DEBUG_LOOP``).

    CPU time of the loop's thread is what its own work costs; it does not grow while the process
    waits for a core or for the GIL, so the check holds on a loaded machine.
    """
    original = asyncio.events.Handle._run
    if getattr(original, "tbtss_watch", False):
        return
    thread = threading.get_ident()
    wall_budget = WALL_FACTOR * cpu_budget

    def timed_run(handle):
        if threading.get_ident() != thread:
            return original(handle)
        cpu0, wall0 = time.thread_time(), time.perf_counter()
        try:
            return original(handle)
        finally:
            cpu, wall = time.thread_time() - cpu0, time.perf_counter() - wall0
            if cpu > cpu_budget or wall > wall_budget:
                log.warning("event loop held %.3f s (%.3f s of CPU) by %s", wall, cpu, _describe(handle))

    timed_run.tbtss_watch = True
    asyncio.events.Handle._run = timed_run
    log.info("event loop watch: callbacks over %g s of CPU or %g s are logged", cpu_budget, wall_budget)


def warm_up_first_use(app: FastAPI) -> None:
    """Do, on a thread before serving, what the libraries would otherwise do on the event loop the
    first time they are used (blocking or CPU work of 0.2-0.7 s each on a busy machine):

    - anyio imports its asyncio backend at the first synchronous dependency or endpoint FastAPI runs
      in its thread pool;
    - distributed reads every installed package's metadata (``get_versions``, cached afterwards) when a
      client first connects;
    - FastAPI reads each endpoint's source lines (for its error context, cached) at its first request.
    """
    import anyio._backends._asyncio  # noqa: F401 - what anyio.to_thread loads on its first call
    from distributed.versions import get_versions
    from fastapi import routing

    get_versions()
    extract = getattr(routing, "_extract_endpoint_context", None)   # private, cached; absent from older FastAPI
    if extract is not None:
        for route in app.routes:
            if isinstance(route, APIRoute):
                extract(route.dependant.call)


def _describe(handle: asyncio.Handle) -> str:
    """A callback of the loop by name: the coroutine of a task's step (its repr says only
    ``TaskStepMethWrapper``), else the handle's repr."""
    task = getattr(getattr(handle, "_callback", None), "__self__", None)
    if isinstance(task, asyncio.Task):
        coroutine = task.get_coro()
        return f"{handle!r}, a step of task {task.get_name()} ({getattr(coroutine, '__qualname__', coroutine)})"
    return repr(handle)


@asynccontextmanager
async def lifespan(app: FastAPI):
    """Connect to the scheduler (or start a local cluster), then take over the registry's active studies."""
    from distributed import Client

    settings: Settings = app.state.settings
    if settings.debug_loop:
        watch_event_loop(asyncio.get_running_loop(), settings.debug_loop)
    await asyncio.to_thread(warm_up_first_use, app)
    cluster = None
    address = settings.scheduler
    if address is None:
        from workers.cluster import start_local_cluster

        cluster = await asyncio.to_thread(start_local_cluster, settings.workers, dashboard_port=settings.dashboard_port,
                                          **_local_host(settings))
        address = cluster.scheduler_address
    # not dask's default scheduler: the service's own reads of the store (xarray loads in its threads)
    # must run here, not queue behind simulations on the cluster's workers (or hang without any)
    client = await Client(address, asynchronous=True, timeout="30s", set_as_default=False)
    dashboard = cluster.dashboard_link if cluster is not None and cluster.dashboard_link else None
    # plots render in processes of their own: drawn in a thread they compete with the loop for the GIL
    plot_pool = ProcessPoolExecutor(settings.plot_concurrency, mp_context=multiprocessing.get_context("spawn"),
                                    initializer=plots.plot_process_init, initargs=(os.getpid(),))
    warm = asyncio.get_running_loop().run_in_executor(plot_pool, plots.warm_up)
    try:
        registry = await asyncio.to_thread(Registry, settings.registry_path)
        service = StudyService(settings, client, registry, dashboard, plot_pool)
        await service.start()
        app.state.service = service
        log.info("tbtss service started: store %s, scheduler %s", settings.store, address)
        log.info("dashboard: %s", service.dashboard or "none (the scheduler serves no dashboard)")
        problem = await asyncio.to_thread(service.store_health.problem)   # a probe file written and fsync'ed
        if problem is not None:
            log.warning("the service is degraded: %s", problem)
        try:
            yield
        finally:
            app.state.service = None
            await service.stop()
            if service.client is not client:     # reconnected to a new scheduler meanwhile
                await service.client.close()
    finally:
        warm.cancel()
        close_pool(plot_pool)
        await client.close()
        if cluster is not None:
            await asyncio.to_thread(cluster.close)
        log.info("tbtss service stopped")


def _local_host(settings: Settings) -> dict:
    """The interface the local cluster listens on (127.0.0.1 unless ``TBTSS_CLUSTER_HOST`` says
    otherwise), passed only if ``start_local_cluster`` takes it."""
    import inspect

    from workers.cluster import start_local_cluster

    if "host" in inspect.signature(start_local_cluster).parameters:
        return {"host": settings.cluster_host}
    return {}


#: Headers on every answer: no MIME sniffing, no framing, no referrer, and a content security policy
#: that allows only the service's own scripts (the docs and study pages load no CDN).
SECURITY_HEADERS = (
    (b"x-content-type-options", b"nosniff"),
    (b"x-frame-options", b"DENY"),
    (b"referrer-policy", b"no-referrer"),
    (b"cross-origin-opener-policy", b"same-origin"),
    (b"cross-origin-resource-policy", b"same-origin"),
    (b"content-security-policy",
     b"default-src 'none'; script-src 'self'; style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; "
     b"connect-src 'self'; font-src 'self' data:; worker-src 'self' blob:; frame-ancestors 'none'; "
     b"base-uri 'none'; form-action 'self'"),
)


class SecurityHeaders:
    """ASGI middleware adding :data:`SECURITY_HEADERS` to every HTTP answer (errors included)."""

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)

        async def with_headers(message):
            if message["type"] == "http.response.start":
                present = {name.lower() for name, _ in message.get("headers", [])}
                message["headers"] = [*message.get("headers", []),
                                      *((name, value) for name, value in SECURITY_HEADERS if name not in present)]
            await send(message)

        await self.app(scope, receive, with_headers)


def token_from_file(settings: Settings) -> Settings:
    """The settings with the token of ``api_token_file`` when no token is given: read, or generated
    there (readable by its owner only) and logged once, at its creation."""
    import secrets

    if settings.token or settings.api_token_file is None:
        return settings
    path = settings.api_token_file
    if not path.is_file():
        path.parent.mkdir(parents=True, exist_ok=True)
        token = secrets.token_urlsafe(32)
        descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(descriptor, "w") as handle:
            handle.write(token + "\n")
        log.warning("API token generated (printed this once; kept in %s): %s", path, token)
    token = path.read_text().strip()
    if not token:
        raise SystemExit(f"tbtss serve: {path} (api_token_file) is empty")
    from pydantic import SecretStr

    return settings.model_copy(update={"api_token": SecretStr(token)})


def create_app(settings: Settings | None = None) -> FastAPI:
    """The application for one store (settings default to the ``TBTSS_*`` environment)."""
    settings = token_from_file(settings or Settings())
    app = FastAPI(title="tbtss", version=__version__, description=DESCRIPTION, lifespan=lifespan,
                  openapi_url=None, docs_url=None, redoc_url=None, generate_unique_id_function=_operation_id)
    app.state.settings = settings
    app.state.service = None
    # with a token, every router but health's requires it (and the OpenAPI document says so)
    protected = {"dependencies": [Depends(require_token)], "responses": errors(401)} if settings.token else {}
    app.include_router(health.router)
    app.include_router(health.cluster_router, **protected)
    app.include_router(studies.router, **protected)
    app.include_router(sweeps.router, **protected)
    app.include_router(examples.router, **protected)
    app.include_router(pages.router)
    pages.mount_static(app)
    _add_error_handlers(app)
    _add_openapi(app, protected.get("dependencies", []))
    # outermost last: the host check answers before anything else, and every answer gets the headers
    if "*" not in settings.allowed_hosts:
        app.add_middleware(TrustedHostMiddleware, allowed_hosts=settings.allowed_hosts)
    app.add_middleware(SecurityHeaders)
    return app


def _problem_report(status: int, detail: str, problems: list[dict]) -> JSONResponse:
    return JSONResponse({"detail": detail, "problems": problems}, status_code=status)


def _add_error_handlers(app: FastAPI) -> None:
    retry = {"Retry-After": str(app.state.settings.retry_after)}

    @app.exception_handler(SpecRejected)
    async def spec_rejected(request: Request, error: SpecRejected):
        return _problem_report(422, error.detail, [{"path": p.path, "message": p.message, "limit": p.limit,
                                                    **({"estimate": p.estimate} if p.estimate else {})}
                                                   for p in error.problems])

    @app.exception_handler(TooManyStudies)
    async def too_many(request: Request, error: TooManyStudies):
        answer = _problem_report(429, error.detail, [{"path": p.path, "message": p.message, "limit": p.limit}
                                                     for p in error.problems])
        answer.headers.update(retry)
        return answer

    @app.exception_handler(ServiceUnavailable)
    @app.exception_handler(StoreUnavailable)
    async def unavailable(request: Request, error: Exception):
        reason = getattr(error, "reason", str(error))
        service = getattr(request.app.state, "service", None)
        if isinstance(error, StoreUnavailable) and service is not None:
            service.store_health.report(reason)
        return JSONResponse({"detail": reason}, status_code=503, headers=retry)

    @app.exception_handler(UnsupportedMediaType)
    async def unsupported(request: Request, error: UnsupportedMediaType):
        return JSONResponse({"detail": str(error)}, status_code=415, headers={"Accept-Post": "application/json, "
                                                                                             "application/yaml"})

    @app.exception_handler(RequestValidationError)
    async def bad_request(request: Request, error: RequestValidationError):
        problems = [{"path": ".".join(str(part) for part in item.get("loc", ())), "message": item.get("msg", ""),
                     "limit": None} for item in error.errors()]
        return _problem_report(422, "the request is not valid", problems)

    @app.exception_handler(StudyUnknown)
    @app.exception_handler(store.StudyNotFound)
    async def unknown_study(request: Request, error: Exception):
        return JSONResponse({"detail": "no such study"}, status_code=404)

    @app.exception_handler(NotAvailable)
    async def not_available(request: Request, error: NotAvailable):
        return JSONResponse({"detail": str(error)}, status_code=error.code)

    @app.exception_handler(InvalidTransition)
    async def conflict(request: Request, error: InvalidTransition):
        return JSONResponse({"detail": str(error)}, status_code=409)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, error: StarletteHTTPException):
        headers = dict(error.headers or {})
        if error.status_code == 405:
            # Starlette names the methods of the first route matching the path only
            allowed = set()
            for route in app.router.routes:
                match, _ = route.matches(request.scope)
                if match != Match.NONE and getattr(route, "methods", None):
                    allowed |= route.methods
            headers["Allow"] = ", ".join(sorted(allowed))
        return JSONResponse({"detail": error.detail}, status_code=error.status_code, headers=headers)


def build_openapi(app: FastAPI) -> dict:
    """The OpenAPI document: the routes, the study spec's JSON schema as the body of ``POST
    /studies``, and the service's own 422 shape (``ProblemReport``) wherever FastAPI put its own."""
    schema = get_openapi(title=app.title, version=app.version, description=app.description, routes=app.routes)
    spec = StudySpec.model_json_schema(ref_template="#/components/schemas/{model}")
    components = schema.setdefault("components", {}).setdefault("schemas", {})
    components.update(spec.pop("$defs", {}))
    components["StudySpec"] = spec
    report = {"description": ERRORS[422]["description"],
              "content": {"application/json": {"schema": {"$ref": "#/components/schemas/ProblemReport"}}}}
    for operations in schema.get("paths", {}).values():
        for operation in operations.values():
            if "422" in operation.get("responses", {}):
                operation["responses"]["422"] = report
    if "ProblemReport" not in components:
        components["ProblemReport"] = ProblemReport.model_json_schema(ref_template="#/components/schemas/{model}")
        components.update(components["ProblemReport"].pop("$defs", {}))
    for unused in ("HTTPValidationError", "ValidationError"):
        components.pop(unused, None)
    return schema


def _add_openapi(app: FastAPI, protected: list) -> None:
    def openapi() -> dict:
        if app.openapi_schema is None:
            app.openapi_schema = build_openapi(app)
        return app.openapi_schema

    app.openapi = openapi

    @app.get("/openapi.json", include_in_schema=False, dependencies=protected)
    async def openapi_document() -> JSONResponse:
        if app.openapi_schema is None:  # built once, off the event loop
            app.openapi_schema = await asyncio.to_thread(build_openapi, app)
        return JSONResponse(app.openapi_schema)

    @app.get("/docs", include_in_schema=False, dependencies=protected)
    async def docs():
        return pages.page("docs.html")

    @app.get("/redoc", include_in_schema=False, dependencies=protected)
    async def redoc():
        return pages.page("redoc.html")
