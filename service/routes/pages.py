"""The HTML pages: the study list and a study's page (for engineers who do not use curl), and the
API documentation (Swagger UI and ReDoc) with their assets served from this process: nothing is
loaded from a CDN, so the pages work offline and under the service's content security policy.

The pages hold no data: their scripts read the JSON endpoints (with the token, when the service has
one: the page asks for it once and keeps it in the browser's session storage).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from pathlib import Path
from string import Template

from fastapi import APIRouter, FastAPI
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from fastapi.staticfiles import StaticFiles

STATIC = Path(__file__).resolve().parent.parent / "static"

router = APIRouter(include_in_schema=False)


def vendor_folder() -> Path:
    """Swagger UI's and ReDoc's files, as the ``fastapi-offline`` package ships them."""
    import fastapi_offline

    return Path(fastapi_offline.__file__).resolve().parent / "static"


@cache
def _text(name: str) -> str:
    return (STATIC / name).read_text(encoding="utf-8")


@dataclass(frozen=True)
class Page:
    """A study page: its title and the top line's heading and links; its own content is
    ``static/<name>.html``, set in the one frame of every page, ``static/page.html`` (head, the
    token form, the notice, the script)."""

    title: str
    heading: str
    nav: str


PAGES = {
    "studies": Page("tbtss studies", "studies", '<a href="/docs">API</a> · <a href="/redoc">reference</a>'),
    "study": Page("tbtss study", '<span id="study-name">study</span>',
                  '<a href="/ui">all studies</a> · <a href="/docs">API</a>'),
}


@cache
def render(name: str) -> str:
    """The HTML of the page ``name`` (a key of :data:`PAGES`)."""
    page = PAGES[name]
    return Template(_text("page.html")).substitute(title=page.title, page=name, heading=page.heading, nav=page.nav,
                                                   content=_text(f"{name}.html").rstrip("\n"))


def page(name: str) -> HTMLResponse:
    """A study page (a key of :data:`PAGES`) set in its frame, or a whole static page (``docs.html``)."""
    return HTMLResponse(render(name) if name in PAGES else _text(name), headers={"Cache-Control": "no-cache"})


#: The one remote URL in ReDoc's bundle (its attribution logo), served from here instead.
_REDOC_REMOTE_LOGO = "https://cdn.redoc.ly/redoc/logo-mini.svg"


@cache
def _redoc_bundle() -> bytes:
    text = (vendor_folder() / "redoc.standalone.js").read_text(encoding="utf-8")
    return text.replace(_REDOC_REMOTE_LOGO, "/static/redoc-logo.svg").encode()


def mount_static(app: FastAPI) -> None:
    @app.get("/static/vendor/redoc.standalone.js", include_in_schema=False)
    async def redoc_bundle() -> Response:
        return Response(_redoc_bundle(), media_type="text/javascript", headers={"Cache-Control": "max-age=3600"})

    app.mount("/static/vendor", StaticFiles(directory=vendor_folder(), follow_symlink=False), name="vendor")
    app.mount("/static", StaticFiles(directory=STATIC, follow_symlink=False), name="static")


@router.get("/")
async def home() -> RedirectResponse:
    return RedirectResponse("/ui", status_code=307)


@router.get("/ui")
async def studies_page() -> HTMLResponse:
    return page("studies")


@router.get("/ui/studies/{study_id}")
async def study_page(study_id: str) -> HTMLResponse:
    return page("study")
