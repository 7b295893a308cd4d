"""What a simulation returns, and how it fails."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tbtss_core.names import DOF_VARIABLES as RESPONSE_VARIABLES
from tbtss_core.names import WHEEL_VARIABLES_3D

__all__ = ["RESPONSE_VARIABLES", "WHEEL_VARIABLES_3D", "SimulationCancelled", "SimulationDiverged", "SimulationResult"]


class SimulationDiverged(Exception):
    """The integration blew up (non-finite values, runaway contact or displacement).

    Attributes
    ----------
    time : float
        Simulated time at which it was detected, s.
    location : str
        Where: a wheel name, a DOF name or a track position.
    reason : str
        What was detected.
    """

    def __init__(self, time: float, location: str, reason: str):
        self.time = float(time)
        self.location = location
        self.reason = reason
        super().__init__(f"simulation diverged at t = {self.time:.6f} s at {location}: {reason}")


class SimulationCancelled(Exception):
    """``should_stop()`` returned True; the run stopped at ``time`` (s)."""

    def __init__(self, time: float):
        self.time = float(time)
        super().__init__(f"simulation cancelled at t = {self.time:.6f} s")


@dataclass
class SimulationResult:
    """Recorded histories of one simulation (output decimation applied to every series).

    Attributes
    ----------
    time : ndarray, shape (nt,)
        s, from 0 (the static equilibrium).
    dof_names : list of str, length n_dof
        Recorded DOFs, e.g. ``'car1.body.z'``, ``'rail.z@x=37.515'``.
    displacement, velocity, acceleration : ndarray, shape (nt, n_dof)
        m (rad), m/s (rad/s), m/s² (rad/s²); positive up. Vehicle DOFs from their static
        equilibrium on rigid smooth track, track DOFs from the unloaded track.
    wheel_names : list of str, length n_wheel
        ``'car1.wheelset1'``… (or ``'load1'``… for moving loads).
    wheel_rail_force : ndarray, shape (nt, n_wheel)
        N, compression positive (per wheel of one rail in the half-track model, per wheelset in
        the lumped model, per wheel in 3D: the normal force).
    metadata : dict
        Facts about the run (DOF count, steps, wall time, static wheel loads, contact iterations…).
    energy : dict of ndarray, optional
        With ``output.energy``: ``kinetic``, ``strain``, ``hertz``, ``dissipated``,
        ``gravity_work``, ``contact_work`` (J, shape (nt,)); in 3D also ``creep_work``, the part
        of ``contact_work`` done by the creep forces.
    lateral_force : ndarray, shape (nt, n_wheel), optional
        3D only: the lateral force of each wheel on its rail, N, positive outwards (spreading the
        gauge: +y on the left rail, −y on the right): the normal force's lateral component minus
        the lateral creep force.
    """

    time: np.ndarray
    dof_names: list[str]
    displacement: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    wheel_names: list[str]
    wheel_rail_force: np.ndarray
    metadata: dict = field(default_factory=dict)
    energy: dict | None = None
    lateral_force: np.ndarray | None = None

    def response(self, name: str) -> np.ndarray:
        """History of a response named ``VARIABLE:DOF`` (contract.md).

        ``VARIABLE`` is ``displacement``, ``velocity`` or ``acceleration`` of a recorded DOF, or
        ``wheel_rail_force`` of a wheel (``wheel_rail_force:car1.wheelset1``; in 3D
        ``car1.wheelset1.left``). In 3D also, per wheel: ``lateral_force`` (N, outwards),
        ``derailment_coefficient`` Q/P = lateral_force / wheel_rail_force (0 while the wheel is
        off the rail) and ``unloading_ratio`` ΔP/P = (P_static − P)/P_static. A track DOF may be
        named with the x that was requested (``rail.z@x=37.5``) or with the actual one.

        Returns
        -------
        ndarray, shape (nt,)
        """
        variable, sep, target = name.partition(":")
        if not sep:
            raise KeyError(f"{name!r} is not of the form VARIABLE:DOF")
        if variable == "wheel_rail_force" or variable in WHEEL_VARIABLES_3D:
            if target not in self.wheel_names:
                raise KeyError(f"no wheel {target!r}; wheels: {', '.join(self.wheel_names)}")
            k = self.wheel_names.index(target)
            normal = self.wheel_rail_force[:, k]
            if variable == "wheel_rail_force":
                return normal
            if self.lateral_force is None:
                raise KeyError(f"{variable!r} is a response of the 3D model (set model: '3d')")
            if variable == "lateral_force":
                return self.lateral_force[:, k]
            if variable == "derailment_coefficient":
                # Q/P; a wheel off the rail carries no force at all (Q = P = 0): reported as 0
                lateral = self.lateral_force[:, k]
                return np.divide(lateral, normal, out=np.zeros_like(lateral), where=normal > 0)
            static = self.metadata["static_wheel_loads"][target]
            return (static - normal) / static
        if variable not in RESPONSE_VARIABLES:
            raise KeyError(f"unknown variable {variable!r}; use one of {RESPONSE_VARIABLES}, wheel_rail_force or "
                           f"(3D) {', '.join(WHEEL_VARIABLES_3D)}")
        aliases = self.metadata.get("requested_dof_names", {})
        dof = aliases.get(target, target)
        if dof not in self.dof_names:
            raise KeyError(f"DOF {target!r} was not recorded; recorded: {', '.join(self.dof_names)}")
        return getattr(self, variable)[:, self.dof_names.index(dof)]
