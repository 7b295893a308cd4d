"""Ballasted track on subgrade: rail beam elements, pads, sleepers, ballast and subgrade blocks.

Load path (vertical, per sleeper i): rail → pad (k_pc, c_pc) → sleeper → (k_b, c_b) → ballast block
→ (k_s, c_s) → subgrade block → foundation (k_g, c_g) → ground; neighbouring ballast blocks are
coupled by shear spring-dampers (k_w, c_w). Without the subgrade block the ballast block sits on
(k_s, c_s) directly (Zhai's classic model, no k_g).

The rail is a Hermite-cubic Euler–Bernoulli beam (w and θ per node, ``elements_per_bay`` elements
per sleeper bay). The DOFs are numbered bay by bay — the rail node at sleeper i, the rail nodes
inside bay i, then sleeper i, ballast i, subgrade i — so the matrices have a lower bandwidth of
2·elements_per_bay + 3 (the ballast shear coupling spans one bay block).

Every stiffness and damping under the rail is a field along the track: one value per sleeper.
Spec and field values are per rail seat (k_pc, c_pc) or per sleeper shared by both rails (all the
others); the half-track model carries one rail and half of each per-sleeper value and mass, the
lumped model two rails in one beam and the whole of each (``docs/model.md``).

All matrix contributions are listed once (:class:`SparsePattern`); a new set of field values is
assembled with ``np.bincount``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from tbtss_core.model.sparse import SparsePattern
from tbtss_core.names import TRACK_DOF_PATTERN, track_dof_name

#: Names of the random parameter types (fields) and the spec values they replace.
FIELD_TYPES = {
    "k_pc": "pad_stiffness",
    "c_pc": "pad_damping",
    "k_b": "ballast_stiffness",
    "c_b": "ballast_damping",
    "k_s": "subgrade_stiffness",
    "c_s": "subgrade_damping",
}


@dataclass(frozen=True)
class TrackLayout:
    """Where the sleepers and the random sections are.

    Sleeper i is at x_i = (first_sleeper + i)·sleeper_spacing (m, from the zone start), so a
    sleeper sits at x = 0. It belongs to zone section ⌊x_i / section_length⌋ (0-based) if
    0 ≤ x_i < zone length, else to none (−1).
    """

    sleeper_spacing: float
    elements_per_bay: int
    first_sleeper: int
    n_sleepers: int
    section_length: float
    n_sections: int

    @classmethod
    def spanning(cls, x_start: float, x_end: float, sleeper_spacing: float, elements_per_bay: int,
                 section_length: float, n_sections: int) -> TrackLayout:
        """The layout whose sleepers cover [x_start, x_end] (ends rounded inwards to a sleeper)."""
        first = math.ceil(x_start / sleeper_spacing - 1e-9)
        last = math.floor(x_end / sleeper_spacing + 1e-9)
        return cls(sleeper_spacing, elements_per_bay, first, last - first + 1, section_length, n_sections)

    def absorbing_depth(self, x: np.ndarray, lengths: tuple[float, float]) -> np.ndarray:
        """Relative depth (0…1) of x (m) inside the absorbing layers of the given (start, end) lengths (m)."""
        depth = np.zeros_like(x)
        start, end = lengths
        if start > 0:
            depth = np.maximum(depth, np.clip((self.x_start + start - x) / start, 0, 1))
        if end > 0:
            depth = np.maximum(depth, np.clip((x - (self.x_end - end)) / end, 0, 1))
        return depth

    @property
    def element_length(self) -> float:
        return self.sleeper_spacing / self.elements_per_bay

    @property
    def n_rail_nodes(self) -> int:
        return (self.n_sleepers - 1) * self.elements_per_bay + 1

    @property
    def x_start(self) -> float:
        return self.first_sleeper * self.sleeper_spacing

    @property
    def x_end(self) -> float:
        return (self.first_sleeper + self.n_sleepers - 1) * self.sleeper_spacing

    @property
    def zone_length(self) -> float:
        return self.section_length * self.n_sections

    def sleeper_x(self) -> np.ndarray:
        """Sleeper positions, m, shape (n_sleepers,)."""
        return (self.first_sleeper + np.arange(self.n_sleepers)) * self.sleeper_spacing

    def rail_node_x(self) -> np.ndarray:
        """Rail node positions, m, shape (n_rail_nodes,)."""
        return self.x_start + np.arange(self.n_rail_nodes) * self.element_length

    def section_of_sleeper(self) -> np.ndarray:
        """0-based zone section of each sleeper, −1 outside the zone; shape (n_sleepers,)."""
        x = self.sleeper_x()
        section = np.floor(x / self.section_length + 1e-9).astype(np.int64)
        section[(x < -1e-9) | (x >= self.zone_length - 1e-9)] = -1
        return section


def _beam_element(ei: float, mass_per_length: float, length: float) -> tuple[np.ndarray, np.ndarray]:
    """Stiffness and consistent mass of a Hermite-cubic beam element (DOFs w_a, θ_a, w_b, θ_b)."""
    L = length
    k = ei / L**3 * np.array([[12, 6 * L, -12, 6 * L],
                              [6 * L, 4 * L * L, -6 * L, 2 * L * L],
                              [-12, -6 * L, 12, -6 * L],
                              [6 * L, 2 * L * L, -6 * L, 4 * L * L]])
    m = mass_per_length * L / 420 * np.array([[156, 22 * L, 54, -13 * L],
                                              [22 * L, 4 * L * L, 13 * L, -3 * L * L],
                                              [54, 13 * L, 156, -22 * L],
                                              [-13 * L, -3 * L * L, -22 * L, 4 * L * L]])
    return k, m


def hermite_shape(xi: float, length: float) -> tuple[np.ndarray, np.ndarray]:
    """Hermite shape functions N(ξ) and their x-derivatives on an element of ``length``.

    Returns
    -------
    values, slopes : ndarray, shape (4,)
        Weights of (w_a, θ_a, w_b, θ_b) for the deflection and for its slope dw/dx at ξ.
    """
    L = length
    values = np.array([1 - 3 * xi**2 + 2 * xi**3, L * (xi - 2 * xi**2 + xi**3), 3 * xi**2 - 2 * xi**3,
                       L * (-(xi**2) + xi**3)])
    slopes = np.array([(-6 * xi + 6 * xi**2) / L, 1 - 4 * xi + 3 * xi**2, (6 * xi - 6 * xi**2) / L,
                       -2 * xi + 3 * xi**2])
    return values, slopes


class FieldsAlongTrack:
    """Per-sleeper fields of the random parameter types (shared by the vertical and 3D tracks).

    Needs ``self.layout`` (:class:`TrackLayout`) and ``self.values`` (the spec's track values).
    """

    layout: TrackLayout
    values: dict

    def default_fields(self) -> dict[str, np.ndarray]:
        """Per-sleeper arrays of the spec's (deterministic) values, SI, per the spec's reading."""
        ns = self.layout.n_sleepers
        return {name: np.full(ns, float(self.values[key])) for name, key in FIELD_TYPES.items()}

    def expand_fields(self, fields: Mapping[str, np.ndarray] | None) -> dict[str, np.ndarray]:
        """Per-sleeper arrays from per-section (length N), per-zone-sleeper or per-sleeper (length n_sleepers) fields.

        Outside the zone every value stays the spec's deterministic one.

        Raises
        ------
        ValueError
            Unknown type, wrong length, or a non-finite or negative (stiffness ≤ 0) value.
        """
        out = self.default_fields()
        if not fields:
            return out
        sections = self.layout.section_of_sleeper()
        in_zone = sections >= 0
        for name, value in fields.items():
            if name not in FIELD_TYPES:
                raise ValueError(f"fields: unknown parameter type {name!r} (known: {', '.join(FIELD_TYPES)})")
            arr = np.asarray(value, dtype=float)
            if arr.ndim != 1:
                raise ValueError(f"fields[{name!r}] must be one-dimensional")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"fields[{name!r}] holds a non-finite value")
            if name.startswith("k") and np.any(arr <= 0):
                raise ValueError(f"fields[{name!r}]: stiffness must be positive (min {arr.min():g})")
            if name.startswith("c") and np.any(arr < 0):
                raise ValueError(f"fields[{name!r}]: damping must not be negative (min {arr.min():g})")
            if arr.size == self.layout.n_sections:
                out[name][in_zone] = arr[sections[in_zone]]
            elif arr.size == self.layout.n_sleepers:
                out[name] = arr.copy()
            elif arr.size == int(in_zone.sum()):
                out[name][in_zone] = arr  # one per zone sleeper (a random field along the zone)
            else:
                raise ValueError(f"fields[{name!r}] has {arr.size} values; give one per zone section "
                                 f"({self.layout.n_sections}), one per zone sleeper ({int(in_zone.sum())}) or one "
                                 f"per sleeper ({self.layout.n_sleepers})")
        return out


class TrackModel(FieldsAlongTrack):
    """Vertical track: DOF map, constant rail matrices, spring lists and field assembly.

    Parameters
    ----------
    layout : TrackLayout
    values : mapping
        Track values of the spec (``TrackSpec.model_dump()``), SI.
    absorbing_lengths : (float, float)
        Lengths of the absorbing layers at the start and at the end of the track, m.
    """

    def __init__(self, layout: TrackLayout, values: Mapping, absorbing_lengths: tuple[float, float] = (0.0, 0.0)):
        self.layout = layout
        self.values = dict(values)
        lumped = values["rail_model"] == "lumped"
        self.n_rails = 2 if lumped else 1
        self.side_factor = 1.0 if lumped else 0.5
        self.has_subgrade = bool(values["subgrade_block"])
        self.has_shear = bool(values["ballast_shear"])
        self._number_dofs()
        self._list_contributions(absorbing_lengths)

    # ------------------------------------------------------------------ DOFs
    def _number_dofs(self) -> None:
        lay = self.layout
        ne, ns = lay.elements_per_bay, lay.n_sleepers
        per_stack = 3 if self.has_subgrade else 2
        block = 2 * ne + per_stack
        self.rail_w = np.empty(lay.n_rail_nodes, dtype=np.int64)
        i = np.arange(ns)
        for j in range(ne):
            nodes = i * ne + j
            keep = nodes < lay.n_rail_nodes
            self.rail_w[nodes[keep]] = i[keep] * block + 2 * j
        # the last sleeper's block has only its rail node before the stack
        stack0 = i * block + 2 * ne
        stack0[-1] = (ns - 1) * block + 2
        self.sleeper = stack0
        self.ballast = stack0 + 1
        self.subgrade = stack0 + 2 if self.has_subgrade else np.full(ns, -1, dtype=np.int64)
        self.n_dof = int((ns - 1) * block + 2 + per_stack)
        self.rail_node_of_sleeper = i * ne
        self.dof_kind = np.empty(self.n_dof, dtype="<U8")
        self.dof_kind[self.rail_w] = "rail.z"
        self.dof_kind[self.rail_w + 1] = "rail.rot"
        self.dof_kind[self.sleeper] = "sleeper"
        self.dof_kind[self.ballast] = "ballast"
        if self.has_subgrade:
            self.dof_kind[self.subgrade] = "subgrade"
        self.dof_x = np.empty(self.n_dof)
        self.dof_x[self.rail_w] = self.dof_x[self.rail_w + 1] = lay.rail_node_x()
        for stack in (self.sleeper, self.ballast) + ((self.subgrade,) if self.has_subgrade else ()):
            self.dof_x[stack] = lay.sleeper_x()

    # --------------------------------------------------------- contributions
    def _list_contributions(self, absorbing_lengths: tuple[float, float]) -> None:
        v, lay = self.values, self.layout
        le = lay.element_length
        ei = self.n_rails * v["rail_youngs_modulus"] * v["rail_second_moment"]
        self.rail_element_stiffness, self.rail_element_mass = _beam_element(
            ei, self.n_rails * v["rail_mass_per_length"], le)
        self.rail_element_damping = v["rail_damping"] * self.rail_element_stiffness
        n_el = lay.n_rail_nodes - 1
        element_dofs = np.column_stack([self.rail_w[:-1], self.rail_w[:-1] + 1, self.rail_w[1:], self.rail_w[1:] + 1])
        er = np.repeat(element_dofs, 4, axis=1).ravel()
        ec = np.tile(element_dofs, (1, 4)).ravel()

        ns = lay.n_sleepers
        ground = np.full(ns, -1, dtype=np.int64)
        none = np.zeros(0, dtype=np.int64)
        groups = {  # name -> (a, b): two-node spring-dampers, b = -1 for the ground
            "pad": (self.rail_w[self.rail_node_of_sleeper], self.sleeper),
            "ballast": (self.sleeper, self.ballast),
            "subgrade": (self.ballast, self.subgrade if self.has_subgrade else ground),
            "foundation": (self.subgrade, ground) if self.has_subgrade else (none, none),
            "shear": (self.ballast[:-1], self.ballast[1:]) if self.has_shear else (none, none),
        }
        # absorbing dashpots to ground at rail nodes and ballast blocks near the ends
        node_x = lay.rail_node_x()
        tributary = np.full(node_x.size, le)
        tributary[[0, -1]] = le / 2
        absorb_rail = self.n_rails * v["absorbing_damping"] * lay.absorbing_depth(node_x, absorbing_lengths) ** 2 \
            * tributary
        absorb_ballast = self.n_rails * v["absorbing_damping"] * lay.sleeper_spacing \
            * lay.absorbing_depth(lay.sleeper_x(), absorbing_lengths) ** 2
        keep_rail, keep_ballast = absorb_rail > 0, absorb_ballast > 0
        absorb_dofs = np.concatenate([self.rail_w[keep_rail], self.ballast[keep_ballast]])
        groups["absorbing"] = (absorb_dofs, np.full(absorb_dofs.size, -1, dtype=np.int64))
        self._absorbing_damping = np.concatenate([absorb_rail[keep_rail], absorb_ballast[keep_ballast]])
        self.absorbing_lengths = absorbing_lengths

        self._spring_slices = {}
        offset = 0
        for name, (a, _) in groups.items():
            self._spring_slices[name] = slice(offset, offset + a.size)
            offset += a.size
        self.spring_a = np.concatenate([np.asarray(a, dtype=np.int64) for a, _ in groups.values()])
        self.spring_b = np.concatenate([np.asarray(b, dtype=np.int64) for _, b in groups.values()])
        rows, cols, self._spring_sign, self._spring_owner = _spring_entries(self.spring_a, self.spring_b)

        self.lumped_mass_dofs = np.concatenate([self.sleeper, self.ballast] + (
            [self.subgrade] if self.has_subgrade else []))
        self.lumped_mass = np.concatenate(
            [np.full(ns, self.side_factor * v["sleeper_mass"]), np.full(ns, self.side_factor * v["ballast_mass"])]
            + ([np.full(ns, self.side_factor * v["subgrade_mass"])] if self.has_subgrade else []))

        n = self.n_dof
        self._rail_k = np.tile(self.rail_element_stiffness.ravel(), n_el)
        self._rail_m = np.tile(self.rail_element_mass.ravel(), n_el)
        self._rail_damped = v["rail_damping"] > 0
        self.mass_pattern = SparsePattern(np.concatenate([er, self.lumped_mass_dofs]),
                                          np.concatenate([ec, self.lumped_mass_dofs]), n)
        self.stiffness_pattern = SparsePattern(np.concatenate([er, rows]), np.concatenate([ec, cols]), n)
        self.damping_pattern = SparsePattern(np.concatenate(([er] if self._rail_damped else []) + [rows]),
                                             np.concatenate(([ec] if self._rail_damped else []) + [cols]), n)

    def spring_values(self, fields: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Stiffness (N/m) and damping (N·s/m) of every spring of ``spring_a``/``spring_b``.

        In model units: per modelled rail (half-track) or for both rails (lumped).
        """
        v, s, nr = self.values, self.side_factor, self.n_rails
        k = np.zeros(self.spring_a.size)
        c = np.zeros(self.spring_a.size)
        sl = self._spring_slices
        k[sl["pad"]], c[sl["pad"]] = nr * fields["k_pc"], nr * fields["c_pc"]
        k[sl["ballast"]], c[sl["ballast"]] = s * fields["k_b"], s * fields["c_b"]
        k[sl["subgrade"]], c[sl["subgrade"]] = s * fields["k_s"], s * fields["c_s"]
        k[sl["foundation"]], c[sl["foundation"]] = s * v["foundation_stiffness"], s * v["foundation_damping"]
        k[sl["shear"]], c[sl["shear"]] = s * v["ballast_shear_stiffness"], s * v["ballast_shear_damping"]
        c[sl["absorbing"]] = self._absorbing_damping
        return k, c

    def matrices(self, fields: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """CSR values of M, C, K for per-sleeper ``fields`` (on the three fixed patterns).

        Returns
        -------
        mass, damping, stiffness : ndarray
            ``data`` arrays on ``mass_pattern``, ``damping_pattern``, ``stiffness_pattern``.
        """
        k, c = self.spring_values(fields)
        spring_k = self._spring_sign * k[self._spring_owner]
        spring_c = self._spring_sign * c[self._spring_owner]
        mass = self.mass_pattern.data(np.concatenate([self._rail_m, self.lumped_mass]))
        stiffness = self.stiffness_pattern.data(np.concatenate([self._rail_k, spring_k]))
        damping = self.damping_pattern.data(np.concatenate(
            ([self.values["rail_damping"] * self._rail_k] if self._rail_damped else []) + [spring_c]))
        return mass, damping, stiffness

    # ---------------------------------------------------------- rail geometry
    def rail_load_vector(self, x: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """DOFs and Hermite weights of the rail deflection (and slope) at position x.

        Returns
        -------
        dofs : ndarray of int, shape (4,)
        values, slopes : ndarray, shape (4,)
        """
        lay = self.layout
        s = (x - lay.x_start) / lay.element_length
        element = int(min(max(math.floor(s), 0), lay.n_rail_nodes - 2))
        values, slopes = hermite_shape(s - element, lay.element_length)
        a, b = self.rail_w[element], self.rail_w[element + 1]
        return np.array([a, a + 1, b, b + 1]), values, slopes

    def locate(self, name: str) -> tuple[str, np.ndarray, np.ndarray, float]:
        """Resolve a track DOF request such as ``'rail.z@x=37.5'``.

        The rail selects the nearest pad or mid-bay, the others the nearest sleeper.

        Returns
        -------
        resolved_name : str
            With the actual x to 3 decimals, e.g. ``'rail.z@x=37.515'``.
        dofs : ndarray of int
        weights : ndarray
            The recorded value is ``weights @ u[dofs]``.
        x : float
            The actual position, m.
        """
        match = TRACK_DOF_PATTERN.match(name)
        if match is None:
            raise ValueError(f"{name!r} is not a track DOF name")
        kind, x = match.group(1), float(match.group(2))
        lay = self.layout
        if kind == "rail":
            half = lay.sleeper_spacing / 2
            k = int(np.clip(round(x / half), 2 * lay.first_sleeper, 2 * (lay.first_sleeper + lay.n_sleepers - 1)))
            x_actual = k * half
            dofs, weights, _ = self.rail_load_vector(x_actual)
            keep = np.abs(weights) > 1e-14
            dofs, weights = dofs[keep], weights[keep]
        else:
            if kind == "subgrade" and not self.has_subgrade:
                raise ValueError(f"{name!r}: the track has no subgrade block")
            i = int(np.clip(round(x / lay.sleeper_spacing) - lay.first_sleeper, 0, lay.n_sleepers - 1))
            x_actual = (lay.first_sleeper + i) * lay.sleeper_spacing
            dofs = np.array([getattr(self, kind)[i]])
            weights = np.ones(1)
        return track_dof_name(f"{kind}.z", x_actual), dofs, weights, float(x_actual)


def _spring_entries(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Matrix entries of two-node springs (b = −1: to the ground): rows, cols, sign, spring index."""
    a = np.asarray(a, dtype=np.int64)
    b = np.asarray(b, dtype=np.int64)
    idx = np.arange(a.size)
    grounded = b < 0
    two = ~grounded
    rows = [a, b[two], a[two], b[two]]
    cols = [a, b[two], b[two], a[two]]
    sign = [np.ones(a.size), np.ones(two.sum()), -np.ones(two.sum()), -np.ones(two.sum())]
    owner = [idx, idx[two], idx[two], idx[two]]
    return np.concatenate(rows), np.concatenate(cols), np.concatenate(sign), np.concatenate(owner)
