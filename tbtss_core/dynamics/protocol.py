"""The ``Model`` protocol: what the run driver (``simulate``) needs from the vertical and the 3D model.

A model is built once per spec (``build_model``: everything that does not depend on the random
fields) and started once per run (:meth:`Model.start`: assemble and factorise the track for the
fields, find the static equilibrium, pack the kernel's typed bundles). The driver then calls
:meth:`Model.advance` chunk by chunk and turns the :class:`~tbtss_core.dynamics.kernel.Output`
into a ``SimulationResult``; everything else — the stepping loop, the recording, the energy
balance and the divergence report — is the driver's, once for both models.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from tbtss_core.dynamics.kernel import Output, State
from tbtss_core.dynamics.loop import integrate
from tbtss_core.spec import SimulationSpec


@dataclass
class RunStart:
    """One run at t = 0: the kernel's bundles, the state and what the driver records of it.

    Attributes
    ----------
    arguments : tuple
        The model's kernel bundles (scheme, controls, track, vehicle, …), passed back to
        :meth:`Model.advance`.
    state : State
    force : ndarray, shape (n_w, n_force)
        Recorded contact forces at t = 0 (normal force; in 3D also the outward lateral force), N.
    energy : ndarray, shape (n_terms,) or None
        The energy row at t = 0 (``output.energy`` runs only).
    energy_state : ndarray
        The kernel's running integrals and rates at t = 0.
    metadata : dict
        What the model adds to the result's metadata (static residual, windows, bandwidths, …).
    """

    arguments: tuple
    state: State
    force: np.ndarray
    energy: np.ndarray | None
    energy_state: np.ndarray
    metadata: dict = field(default_factory=dict)


class Model(Protocol):
    """What ``simulate`` needs of a model (``VerticalModel``, ``Model3D``).

    Attributes
    ----------
    spec : SimulationSpec
    track, vehicle
        The track model (``locate``, ``dof_kind``, ``dof_x``, ``n_dof``, ``layout``) and the
        ``VehicleModel``.
    wheel_names : list of str
    wheel_x0 : ndarray, shape (n_w,)
        Wheel positions at t = 0, m from the zone start.
    n_steps : int
    record_names, requested_names, record_x, record_kind, record_dofs, record_weights
        The recorded DOFs (``assembly.resolve_records``).
    energy_terms : tuple of str
        Names of the energy balance's columns.
    force_columns : int
        Recorded force columns per wheel (1 vertical; 2 in 3D: normal and lateral).
    contact_law : str
        Named in a failed contact iteration's message.
    """

    spec: SimulationSpec
    wheel_names: list[str]
    wheel_x0: np.ndarray
    n_steps: int
    record_names: list[str]
    requested_names: dict
    record_x: dict
    record_kind: np.ndarray
    record_dofs: np.ndarray
    record_weights: np.ndarray
    energy_terms: tuple[str, ...]
    force_columns: int
    contact_law: str

    @property
    def n_dof(self) -> int: ...

    @property
    def static_load(self) -> np.ndarray: ...

    def start(self, fields=None) -> RunStart:
        """Assemble the track for ``fields``, find the equilibrium at t = 0, pack the kernel bundles."""
        ...

    def advance(self, step: int, end: int, run: RunStart, out: Output) -> int:
        """Run the compiled loop from step ``step`` to ``end``; returns the kernel's status code."""
        ...


class CompiledModel:
    """What both models share of the protocol: the compiled loop and the sleeper positions."""

    def advance(self, step: int, end: int, run: RunStart, out: Output) -> int:
        """Run the compiled loop (``loop.integrate``) from step ``step`` to ``end``."""
        return integrate(step, end, *run.arguments, run.state, out)

    @property
    def sleeper_x(self) -> np.ndarray:
        """Sleeper positions, m from the zone start."""
        return self.track.layout.sleeper_x()
