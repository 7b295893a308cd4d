"""A stored study as a Python object, and the blocking calls that make one (``tbtss.run``).

Everything here reads and writes through :mod:`workers.runner` (the interface the CLI and the REST
service use): the store is the study's truth, the lifecycle machine the only writer of its status.
"""

from __future__ import annotations

import builtins
from dataclasses import dataclass
from pathlib import Path
from typing import Any

#: The groups a study's store can hold (``docs/pipeline.md`` §3); which ones depends on the analysis.
GROUPS = ("points", "full_rate", "mcs_points", "full_rate_mcs_points", "pdem", "intervals", "mcs", "comparison",
          "sensitivity", "stages")


def _default_store() -> str:
    from service.commands import default_store

    return default_store()


@dataclass(frozen=True)
class Plot:
    """One of a study's plots: ``png`` (bytes), shown inline by Jupyter (``_repr_png_``)."""

    name: str
    title: str
    png: bytes

    def _repr_png_(self) -> bytes:
        return self.png

    def save(self, path: str | Path) -> Path:
        """Write the PNG to ``path``; return it."""
        path = Path(path)
        path.write_bytes(self.png)
        return path


def store_location(store: str | Path) -> Any:
    """A store argument as the store layer's location (a Path, or an object store's RemotePath)."""
    from workers.location import store_location as location

    return location(store)


class Study:
    """A study of a store: its status, summary, xarray groups and plots, read when asked.

    Parameters
    ----------
    study_id : str
        The study's id (``quick-20261212-142847-f27c7b``).
    store : str or Path
        The folder of the studies, or an object store's URL (``s3://bucket/prefix``) (default ``$TBTSS_STORE`` or ``./tbtss-studies``).
    """

    def __init__(self, study_id: str, store: str | Path | None = None):
        from workers import store as stores

        self.store = store_location(store if store is not None else _default_store())
        self.id = study_id
        self.path = stores.existing_study_path(self.store, study_id)

    # ---------------------------------------------------------------- status and summary
    def status_info(self):
        """The store's :class:`workers.runner.StudyStatus` (points, stages, stage and message, times)."""
        from workers import runner

        return runner.study_status(self.store, self.id)

    @property
    def status(self) -> str:
        """``queued``, ``running``, ``completed``, ``failed`` or ``cancelled``."""
        return self.status_info().status

    @property
    def progress(self) -> dict[str, int]:
        """Points simulated (``done``) of ``total``."""
        info = self.status_info()
        return {"done": info.done, "total": info.total}

    @property
    def summary(self) -> dict[str, Any] | None:
        """The summary stage's figures with the study's status (None before it ran)."""
        from workers import runner

        return runner.read_summary(self.store, self.id)

    @property
    def spec(self):
        """The validated :class:`workers.study_spec.StudySpec`."""
        from workers import runner

        return runner.read_spec(self.store, self.id)

    @property
    def key_figures(self) -> str:
        """What the study runs, from its spec (``pdem, vertical model, 1M1T at 300 km/h, ...``)."""
        from service.report import key_figures

        return key_figures(self.spec)

    # ---------------------------------------------------------------- data
    @property
    def groups(self) -> list[str]:
        """The groups the store holds now."""
        from workers import store

        return [name for name in GROUPS if store.has_group(self.path, name)]

    def group(self, name: str):
        """One group as a lazy ``xarray.Dataset`` (``points``, ``pdem``, ``mcs``, ...)."""
        from workers import store

        if not store.has_group(self.path, name):
            raise KeyError(f"study {self.id} has no group {name!r} (yet); it has: {', '.join(self.groups) or 'none'}")
        return store.open_group(self.path, name)

    points = property(lambda self: self.group("points"), doc="The ``points`` group: theta, probability, histories.")
    full_rate = property(lambda self: self.group("full_rate"), doc="Every-step histories (PDEM studies).")
    pdem = property(lambda self: self.group("pdem"), doc="PDEM densities and statistics over time.")
    mcs = property(lambda self: self.group("mcs"), doc="Monte Carlo statistics over time.")
    comparison = property(lambda self: self.group("comparison"), doc="PDEM against Monte Carlo.")
    sensitivity = property(lambda self: self.group("sensitivity"), doc="One-at-a-time Δ (Eq. 25).")

    def datatree(self):
        """Every group at once, as an ``xarray.DataTree``."""
        import xarray as xr

        return xr.open_datatree(str(self.path), engine="zarr", consolidated=False)

    def response(self, name: str, **selection: Any) -> dict[str, Any]:
        """Statistics over time of one response (:func:`workers.runner.read_response`: ``t0``, ``t1``,
        ``stride``, ``source``)."""
        from workers import runner

        return runner.read_response(self.store, self.id, name, **selection)

    # ---------------------------------------------------------------- plots and report
    def plots(self) -> dict[str, str]:
        """Name → title of the plots the study can draw now."""
        from service import plots, results

        return {name: info.title for name, info in plots.catalog(results.open_study(self.store, self.id)).items()}

    def plot(self, name: str) -> Plot:
        """One plot (see :meth:`plots`), displayed inline in a notebook."""
        from service import plots, results

        stored = results.open_study(self.store, self.id)
        info = plots.catalog(stored).get(name)
        if info is None:
            raise KeyError(f"study {self.id} has no plot {name!r}; plots: {', '.join(plots.catalog(stored))}")
        return Plot(name, info.title, plots.render(stored, name))

    def report(self, out_dir: str | Path):
        """Write every plot and the summary (Markdown + JSON) into ``out_dir`` (``tbtss report``)."""
        from service.report import write_report

        return write_report(self.store, self.id, out_dir)

    # ---------------------------------------------------------------- running
    def resume(self, *, scheduler: str | None = None, workers: int | None = None, client: Any = None,
               progress: bool = True) -> Study:
        """Run what the study still lacks (see :func:`run`); returns itself once it has ended."""
        from service.registry_sync import registry_follower
        from workers import runner

        runner.resume(self.id, self.store, scheduler=scheduler, n_workers=workers, client=client,
                      progress=_printer() if progress else None, on_persist=registry_follower(self.store))
        return self

    def __repr__(self) -> str:
        return f"<tbtss.Study {self.id} {self.status} in {self.store}>"

    def _repr_html_(self) -> str:
        import html

        info = self.status_info()
        return (f"<b>tbtss study</b> <code>{html.escape(self.id)}</code>: {html.escape(info.status)}, "
                f"{info.done}/{info.total} points<br>{html.escape(self.key_figures)}<br>groups: "
                f"{html.escape(', '.join(self.groups))}")


def _printer():
    """A progress callback that prints a line per stage (a notebook cell shows them as they come)."""
    last = {"stage": None}

    def show(progress) -> None:
        if progress.stage != last["stage"]:
            last["stage"] = progress.stage
            builtins.print(f"{progress.stage:<9} {progress.message}", flush=True)

    return show


def _spec_argument(spec: Any):
    """A spec from a StudySpec, a dict, a spec file path or a bundled example's name."""
    from workers.study_spec import StudySpec, load_spec, validate_spec

    if isinstance(spec, StudySpec):
        return spec
    if isinstance(spec, dict):
        return validate_spec(spec)
    if isinstance(spec, (str, Path)):
        if Path(spec).is_file():
            return load_spec(spec)
        from workers.examples import example_names, example_spec

        if str(spec) in example_names():
            return example_spec(str(spec))
        raise FileNotFoundError(f"{spec!r} is neither a spec file nor a bundled example "
                                f"({', '.join(example_names())})")
    raise TypeError(f"a spec is a dict, a StudySpec, a file path or an example name, not {type(spec).__name__}")


def run(spec: Any, *, store: str | Path | None = None, scheduler: str | None = None, workers: int | None = None,
        client: Any = None, progress: bool = True) -> Study:
    """Create a study and run it to the end; return it.

    Parameters
    ----------
    spec : dict, StudySpec, str or Path
        The study spec, a spec file (JSON or YAML) or the name of a bundled example (``"quick"``).
    store : str or Path, optional
        Folder of the studies (default ``$TBTSS_STORE`` or ``./tbtss-studies``).
    scheduler : str, optional
        Address of a running Dask scheduler (``"tcp://host:8786"``); default ``$TBTSS_SCHEDULER``,
        else a local cluster started for this call and stopped at its end.
    workers : int, optional
        Workers of that local cluster (default one per core).
    client : distributed.Client, optional
        A (synchronous) client to use instead, e.g. one kept open across the cells of a notebook.
    progress : bool
        Print a line as each stage begins.

    Raises
    ------
    workers.study_spec.SpecError
        The spec is invalid (every problem with its field path); nothing is written.
    """
    from workers import runner
    from workers.study_spec import SpecError

    spec = _spec_argument(spec)
    problems = runner.check_spec(spec)
    if problems:
        raise SpecError(problems)
    store = store_location(store if store is not None else _default_store())
    study = Study(runner.create_study(spec, store), store)
    return study.resume(scheduler=scheduler, workers=workers, client=client, progress=progress)


def open(study: str | Path, store: str | Path | None = None) -> Study:  # noqa: A001 - tbtss.open reads as it should
    """A stored study, by id (in ``store``) or by the path (or object-store URL) of its ``.zarr`` folder."""
    path = store_location(study)
    if path.suffix == ".zarr" and (path / "zarr.json").is_file():
        return Study(path.name[: -len(".zarr")], path.resolve().parent)
    return Study(str(study), store)


def studies(store: str | Path | None = None) -> list[Study]:
    """The studies of a store, newest first."""
    from workers import store as stores

    store = store_location(store if store is not None else _default_store())
    return [Study(study_id, store) for study_id in stores.list_studies(store)]
