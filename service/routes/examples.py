"""``/examples``: the bundled study specs."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from service.results import NotAvailable
from service.routes.deps import errors
from service.schemas import ExampleInfo, ExampleList

router = APIRouter(prefix="/examples", tags=["examples"])


@router.get("", response_model=ExampleList, summary="The bundled example specs")
async def list_examples() -> ExampleList:
    from workers.examples import example_descriptions

    return ExampleList(examples=[ExampleInfo(name=name, description=line, url=f"/examples/{name}")
                                 for name, line in example_descriptions().items()])


@router.get("/{name}", response_model=dict[str, Any], responses=errors(404), summary="One example spec")
async def get_example(name: str) -> dict[str, Any]:
    """The spec as bundled (only the fields it sets); POST it to /studies to run it."""
    from workers.examples import example_data, example_names

    if name not in example_names():  # only bundled names reach the package's files
        raise NotAvailable(f"no bundled example {name!r}; examples: {', '.join(example_names())}")
    return example_data(name)
