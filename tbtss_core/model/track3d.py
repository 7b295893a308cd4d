"""Three-dimensional ballasted track: two rails, sleepers, and ballast and subgrade blocks per rail seat.

Per sleeper i (values per rail seat unless said):

- each rail: Euler–Bernoulli beam elements in vertical bending (w, θy = dw/dx), lateral bending
  (v, θz = dv/dx) and St Venant torsion (roll φ, linear elements), ``elements_per_bay`` per bay;
- pad: a vertical spring-damper (k_pc, c_pc) from the rail axis to the rail seat, a roll spring
  k_pc·w_f²/12 (the pad spread over the foot width w_f) and a lateral one (k_ph, c_ph) from the
  rail foot to the rail seat;
- sleeper: rigid, vertical z, lateral y and roll rx;
- under each rail seat a ballast block and a subgrade block (y and z; they also move in x in the
  paper, but nothing in this model loads the track longitudinally — the rails have no axial DOF
  and the sleepers no x — so their x motion is identically zero and is not integrated): sleeper →
  (k_b/2, c_b/2 vertical; ratio·k_b/2 lateral) → ballast block → (k_s/2 …) → subgrade block →
  (k_g/2 …) → ground; neighbouring ballast blocks along the track coupled in z by (k_w/2, c_w/2)
  and in y by the same shear values.

The track is mirror-symmetric about its centre line (every field value is per sleeper and acts on
both rail seats), so its equations split exactly into a symmetric part (both rails down together,
spreading apart, rolling outwards: "S") and an antisymmetric one (one rail down and the other up,
both rails sideways together, sleeper sideways and rolling: "A"). With u_left = (S + A)/√2 and
u_right = σ(S − A)/√2 (σ = +1 for z and θy, −1 for y, θz and roll, which change sign in the
mirror), the transformation is orthogonal, each rail-element matrix appears once in S and once in
A, and every left spring and its mirror image become one spring of twice the stiffness in S and
one in A. S further splits into

- S_vert: rail w, θy, sleeper z, ballast and subgrade z — exactly the vertical half-track model
  (the S coordinates are √2 times the rail deflection; every energy is twice the half-track's);
- S_lat: rail v, θz, φ on their pads to a sleeper that does not move in y or roll in S (the
  blocks' y in S are unloaded and stay zero, so they are left out);

and A keeps everything else. The three systems are solved separately (three banded factors of
bandwidth 7, 5 and 16 with the default two elements per bay) instead of one of bandwidth ≈ 35 —
about three times fewer operations per step. The state vector is [S_vert | S_lat | A].

Every stiffness and damping under the rail is a field along the track (one value per sleeper): the
vertical pad, ballast and subgrade values (k_pc, c_pc, k_b, c_b, k_s, c_s) as in the vertical
model; the lateral pad values scale with k_pc and c_pc (k_ph·k_pc/k̄_pc), the lateral ballast and
subgrade values are ``lateral_stiffness_ratio`` times the vertical ones (docs/model.md §13).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from tbtss_core.model.sparse import SparsePattern
from tbtss_core.model.track import FIELD_TYPES, FieldsAlongTrack, TrackLayout, _beam_element, hermite_shape
from tbtss_core.names import TRACK_DOF_PATTERN_3D, track_dof_name

SQRT_HALF = math.sqrt(0.5)
#: Systems of the state vector, in order.
SYSTEMS = ("S_vert", "S_lat", "A")
_FIELD_INDEX = {name: k for k, name in enumerate(FIELD_TYPES)}


def _number(n_sleepers: int, elements_per_bay: int, per_node: int, per_stack: int, offset: int
            ) -> tuple[np.ndarray, np.ndarray, int]:
    """Bay-by-bay numbering: the rail nodes of bay i (``per_node`` DOFs each), then the stack.

    Returns
    -------
    node_dof : ndarray, shape (n_nodes,)
        First DOF of each rail node.
    stack_dof : ndarray, shape (n_sleepers,)
        First DOF of each sleeper's stack.
    n : int
        DOFs of the system.
    """
    ne, ns = elements_per_bay, n_sleepers
    block = ne * per_node + per_stack
    n_nodes = (ns - 1) * ne + 1
    node = np.arange(n_nodes)
    bay, inner = node // ne, node % ne
    node_dof = offset + bay * block + inner * per_node
    stack = offset + np.arange(ns) * block + ne * per_node
    stack[-1] = offset + (ns - 1) * block + per_node
    return node_dof.astype(np.int64), stack.astype(np.int64), int((ns - 1) * block + per_node + per_stack)


@dataclass(frozen=True)
class _Quantity:
    """A physical DOF of the left side (or of the centre) in S/A coordinates.

    ``s``, ``a``: the S and A indices (−1: none); ``pair``: a left/right pair (coefficient 1/√2
    on each), else a centre DOF (coefficient 1 on its one index); ``s_dropped``: its S part is one
    of the unloaded, dropped DOFs (blocks' y).
    """

    s: int
    a: int
    pair: bool
    s_dropped: bool = False


class Track3DModel(FieldsAlongTrack):
    """The 3D track in S/A coordinates: DOF maps, element groups, springs, field assembly.

    Parameters
    ----------
    layout : TrackLayout
    values : mapping
        Track values of the spec (``TrackSpec.model_dump()``), SI.
    absorbing_lengths : (float, float)
        Lengths of the absorbing layers at the start and the end of the track, m.
    """

    def __init__(self, layout: TrackLayout, values: Mapping, absorbing_lengths: tuple[float, float] = (0.0, 0.0)):
        self.layout = layout
        self.values = dict(values)
        self.has_subgrade = bool(values["subgrade_block"])
        self.has_shear = bool(values["ballast_shear"])
        self.absorbing_lengths = absorbing_lengths
        self._number_dofs()
        self._list_contributions(absorbing_lengths)

    # ------------------------------------------------------------------ DOFs
    def _number_dofs(self) -> None:
        lay = self.layout
        ns, ne = lay.n_sleepers, lay.elements_per_bay
        stack_v = 3 if self.has_subgrade else 2
        stack_a = 6 if self.has_subgrade else 4
        self.sv_w, sv_stack, n_sv = _number(ns, ne, 2, stack_v, 0)
        self.sl_v, _, n_sl = _number(ns, ne, 3, 0, n_sv)
        self.a_w, a_stack, n_a = _number(ns, ne, 5, stack_a, n_sv + n_sl)
        self.offsets = (0, n_sv, n_sv + n_sl, n_sv + n_sl + n_a)
        self.n_dof = self.offsets[-1]
        self.sleeper_z = sv_stack
        self.ballast_z_s = sv_stack + 1
        self.subgrade_z_s = sv_stack + 2 if self.has_subgrade else np.full(ns, -1)
        self.sleeper_y = a_stack
        self.sleeper_rx = a_stack + 1
        self.ballast_z_a = a_stack + 2
        self.ballast_y_a = a_stack + 3
        self.subgrade_z_a = a_stack + 4 if self.has_subgrade else np.full(ns, -1)
        self.subgrade_y_a = a_stack + 5 if self.has_subgrade else np.full(ns, -1)
        self.rail_node_of_sleeper = np.arange(ns) * ne
        x_node, x_sleeper = lay.rail_node_x(), lay.sleeper_x()
        self.dof_kind = np.empty(self.n_dof, dtype="<U24")
        self.dof_x = np.empty(self.n_dof)
        labels = [
            (self.sv_w, "rail z (S)", x_node), (self.sv_w + 1, "rail θy (S)", x_node),
            (self.sl_v, "rail y (S)", x_node), (self.sl_v + 1, "rail θz (S)", x_node), (self.sl_v + 2, "rail rx (S)", x_node),
            (self.a_w, "rail z (A)", x_node), (self.a_w + 1, "rail θy (A)", x_node), (self.a_w + 2, "rail y (A)", x_node),
            (self.a_w + 3, "rail θz (A)", x_node), (self.a_w + 4, "rail rx (A)", x_node),
            (self.sleeper_z, "sleeper z", x_sleeper), (self.ballast_z_s, "ballast z (S)", x_sleeper),
            (self.sleeper_y, "sleeper y", x_sleeper), (self.sleeper_rx, "sleeper rx", x_sleeper),
            (self.ballast_z_a, "ballast z (A)", x_sleeper), (self.ballast_y_a, "ballast y (A)", x_sleeper),
        ]
        if self.has_subgrade:
            labels += [(self.subgrade_z_s, "subgrade z (S)", x_sleeper), (self.subgrade_z_a, "subgrade z (A)", x_sleeper),
                       (self.subgrade_y_a, "subgrade y (A)", x_sleeper)]
        for dofs, label, x in labels:
            self.dof_kind[dofs] = label
            self.dof_x[dofs] = x
        self.system_of_dof = np.searchsorted(np.asarray(self.offsets[1:]), np.arange(self.n_dof), side="right")

    # ----------------------------------------------------------- quantities
    def _rail(self, node: int, what: str) -> _Quantity:
        """The left rail's DOF ``what`` ∈ {w, ty, v, tz, rx} at a node."""
        if what in ("w", "ty"):
            k = 0 if what == "w" else 1
            return _Quantity(int(self.sv_w[node] + k), int(self.a_w[node] + k), True)
        k = {"v": 0, "tz": 1, "rx": 2}[what]
        return _Quantity(int(self.sl_v[node] + k), int(self.a_w[node] + 2 + k), True)

    def _block(self, kind: str, i: int, what: str) -> _Quantity:
        """The left ballast/subgrade block's z or y under sleeper i."""
        if what == "z":
            s = self.ballast_z_s[i] if kind == "ballast" else self.subgrade_z_s[i]
            a = self.ballast_z_a[i] if kind == "ballast" else self.subgrade_z_a[i]
            return _Quantity(int(s), int(a), True)
        a = self.ballast_y_a[i] if kind == "ballast" else self.subgrade_y_a[i]
        return _Quantity(-1, int(a), True, s_dropped=True)

    def _sleeper(self, i: int, what: str) -> _Quantity:
        if what == "z":
            return _Quantity(int(self.sleeper_z[i]), -1, False)
        return _Quantity(-1, int(self.sleeper_y[i] if what == "y" else self.sleeper_rx[i]), False)

    # --------------------------------------------------------- contributions
    def _list_contributions(self, absorbing_lengths: tuple[float, float]) -> None:
        v, lay = self.values, self.layout
        le, ns = lay.element_length, lay.n_sleepers
        e_mod, mass = v["rail_youngs_modulus"], v["rail_mass_per_length"]
        kv, mv = _beam_element(e_mod * v["rail_second_moment"], mass, le)
        kl, ml = _beam_element(e_mod * v["rail_lateral_second_moment"], mass, le)
        gk, rho_i0 = v["rail_torsion_stiffness"], v["rail_polar_mass_moment"]
        kt = gk / le * np.array([[1.0, -1.0], [-1.0, 1.0]])
        mt = rho_i0 * le / 6 * np.array([[2.0, 1.0], [1.0, 2.0]])
        rd = v["rail_damping"]
        # beam groups: first DOF of the (deflection, slope) pair of each node, and the matrices
        self.beam_dof0 = np.stack([self.sv_w, self.a_w, self.sl_v, self.a_w + 2])
        self.beam_stiffness = np.stack([kv, kv, kl, kl])
        self.beam_mass = np.stack([mv, mv, ml, ml])
        self.beam_damping = rd * self.beam_stiffness
        self.torsion_dof = np.stack([self.sl_v + 2, self.a_w + 4])
        self.torsion_stiffness = np.stack([kt, kt])
        self.torsion_mass = np.stack([mt, mt])
        self.torsion_damping = rd * self.torsion_stiffness
        self.rail_damped = rd > 0

        b_r, h_f, h_st, h_sb = (v["rail_seat_half_distance"], v["rail_foot_below_axis"], v["sleeper_top_above_cg"],
                                v["sleeper_bottom_below_cg"])
        ratio = v["lateral_stiffness_ratio"]
        roll = v["rail_foot_width"] ** 2 / 12
        k_pc0, c_pc0 = v["pad_stiffness"], v["pad_damping"]
        lateral_k = v["pad_lateral_stiffness"] / k_pc0
        # spring definitions (left side): entries, (k field, k factor), (c field, c factor), sleeper
        springs: list[tuple] = []

        def add(entries, k_spec, c_spec, sleeper):
            springs.append((entries, k_spec, c_spec, sleeper))

        q_rail, q_block, q_sleeper = self._rail, self._block, self._sleeper
        const = None
        for i in range(ns):
            node = int(self.rail_node_of_sleeper[i])
            z_s, y_s, r_s = q_sleeper(i, "z"), q_sleeper(i, "y"), q_sleeper(i, "rx")
            add([(q_rail(node, "w"), 1.0), (z_s, -1.0), (r_s, -b_r)], ("k_pc", 1.0), ("c_pc", 1.0), i)
            add([(q_rail(node, "rx"), 1.0), (r_s, -1.0)], ("k_pc", roll), ("c_pc", roll), i)
            c_lat = ("c_pc", v["pad_lateral_damping"] / c_pc0) if c_pc0 > 0 else (const, v["pad_lateral_damping"])
            add([(q_rail(node, "v"), 1.0), (q_rail(node, "rx"), h_f), (y_s, -1.0), (r_s, h_st)],
                ("k_pc", lateral_k), c_lat, i)
            zb, yb = q_block("ballast", i, "z"), q_block("ballast", i, "y")
            add([(zb, 1.0), (z_s, -1.0), (r_s, -b_r)], ("k_b", 0.5), ("c_b", 0.5), i)
            add([(yb, 1.0), (y_s, -1.0), (r_s, -h_sb)], ("k_b", 0.5 * ratio), ("c_b", 0.5 * ratio), i)
            if self.has_subgrade:
                zg, yg = q_block("subgrade", i, "z"), q_block("subgrade", i, "y")
                add([(zg, 1.0), (zb, -1.0)], ("k_s", 0.5), ("c_s", 0.5), i)
                add([(yg, 1.0), (yb, -1.0)], ("k_s", 0.5 * ratio), ("c_s", 0.5 * ratio), i)
                add([(zg, 1.0)], (const, 0.5 * v["foundation_stiffness"]), (const, 0.5 * v["foundation_damping"]), i)
                add([(yg, 1.0)], (const, 0.5 * ratio * v["foundation_stiffness"]),
                    (const, 0.5 * ratio * v["foundation_damping"]), i)
            else:
                add([(zb, 1.0)], ("k_s", 0.5), ("c_s", 0.5), i)
                add([(yb, 1.0)], ("k_s", 0.5 * ratio), ("c_s", 0.5 * ratio), i)
            if self.has_shear and i + 1 < ns:
                for what in ("z", "y"):
                    add([(q_block("ballast", i + 1, what), 1.0), (q_block("ballast", i, what), -1.0)],
                        (const, 0.5 * v["ballast_shear_stiffness"]), (const, 0.5 * v["ballast_shear_damping"]), i)
        # absorbing dashpots to the ground near the ends, per rail (vertical and lateral) and block
        node_x = lay.rail_node_x()
        tributary = np.full(node_x.size, le)
        tributary[[0, -1]] = le / 2
        depth_rail = lay.absorbing_depth(node_x, absorbing_lengths) ** 2
        depth_block = lay.absorbing_depth(lay.sleeper_x(), absorbing_lengths) ** 2
        for node in np.flatnonzero(depth_rail > 0):
            c = v["absorbing_damping"] * depth_rail[node] * tributary[node]
            for what in ("w", "v"):
                add([(q_rail(int(node), what), 1.0)], (const, 0.0), (const, c), -1)
        for i in np.flatnonzero(depth_block > 0):
            c = v["absorbing_damping"] * lay.sleeper_spacing * depth_block[i]
            for what in ("z", "y"):
                add([(q_block("ballast", int(i), what), 1.0)], (const, 0.0), (const, c), -1)
        self._make_springs(springs)

        # lumped masses
        ms, mb, mg = v["sleeper_mass"], 0.5 * v["ballast_mass"], 0.5 * v["subgrade_mass"]
        dofs = [self.sleeper_z, self.sleeper_y, self.sleeper_rx, self.ballast_z_s, self.ballast_z_a, self.ballast_y_a]
        masses = [np.full(ns, ms), np.full(ns, ms), np.full(ns, v["sleeper_roll_inertia"]), np.full(ns, mb),
                  np.full(ns, mb), np.full(ns, mb)]
        if self.has_subgrade:
            dofs += [self.subgrade_z_s, self.subgrade_z_a, self.subgrade_y_a]
            masses += [np.full(ns, mg)] * 3
        self.lumped_mass_dofs = np.concatenate(dofs).astype(np.int64)
        self.lumped_mass = np.concatenate(masses)
        self._make_patterns()

    def _make_springs(self, springs: list[tuple]) -> None:
        """S and A springs (twice the physical stiffness) from the left-side definitions."""
        idx, coef, k_field, k_factor, c_field, c_factor, sleeper, system = [], [], [], [], [], [], [], []
        for entries, (kf, kx), (cf, cx), i in springs:
            for part in ("s", "a"):
                row: list[tuple[int, float]] = []
                dropped = False
                for q, value in entries:
                    if q.pair:
                        if part == "s" and q.s_dropped:
                            dropped = True
                            continue
                        index = q.s if part == "s" else q.a
                        row.append((index, SQRT_HALF * value))
                    else:
                        index = q.s if part == "s" else q.a
                        if index >= 0:
                            row.append((index, value))
                if not row:
                    continue
                if dropped:
                    raise AssertionError("a spring couples a dropped (unloaded) S DOF to the rest")
                systems = {int(self.system_of_dof[j]) for j, _ in row}
                if len(systems) != 1:
                    raise AssertionError("a spring couples two of the S_vert, S_lat, A systems")
                padded = row + [(row[0][0], 0.0)] * (4 - len(row))
                idx.append([j for j, _ in padded])
                coef.append([c for _, c in padded])
                k_field.append(-1 if kf is None else _FIELD_INDEX[kf])
                k_factor.append(2.0 * kx)
                c_field.append(-1 if cf is None else _FIELD_INDEX[cf])
                c_factor.append(2.0 * cx)
                sleeper.append(max(i, 0))
                system.append(systems.pop())
        # sorted by the number of entries (``spring_groups`` hands the kernel each group apart)
        order = np.argsort([sum(1 for c in row if c != 0.0) for row in coef], kind="stable")
        idx, coef = [idx[i] for i in order], [coef[i] for i in order]
        k_field, k_factor = [k_field[i] for i in order], [k_factor[i] for i in order]
        c_field, c_factor = [c_field[i] for i in order], [c_factor[i] for i in order]
        sleeper, system = [sleeper[i] for i in order], [system[i] for i in order]
        self.spring_idx = np.array(idx, dtype=np.int64)
        self.spring_coef = np.array(coef, dtype=float)
        self._k_field = np.array(k_field, dtype=np.int64)
        self._k_factor = np.array(k_factor)
        self._c_field = np.array(c_field, dtype=np.int64)
        self._c_factor = np.array(c_factor)
        self._spring_sleeper = np.array(sleeper, dtype=np.int64)
        self.spring_system = np.array(system, dtype=np.int64)

    def _make_patterns(self) -> None:
        """Fixed sparse patterns of M, C, K per system (values assembled by ``matrices``)."""
        self.patterns = []
        for sys_index in range(3):
            lo, hi = self.offsets[sys_index], self.offsets[sys_index + 1]
            beam_rows, beam_cols, beam_groups = [], [], []
            for g in range(4):
                if self.system_of_dof[self.beam_dof0[g, 0]] != sys_index:
                    continue
                d0 = self.beam_dof0[g]
                dofs = np.column_stack([d0[:-1], d0[:-1] + 1, d0[1:], d0[1:] + 1])
                beam_rows.append(np.repeat(dofs, 4, axis=1).ravel() - lo)
                beam_cols.append(np.tile(dofs, (1, 4)).ravel() - lo)
                beam_groups.append(("beam", g))
            for g in range(2):
                if self.system_of_dof[self.torsion_dof[g, 0]] != sys_index:
                    continue
                d0 = self.torsion_dof[g]
                dofs = np.column_stack([d0[:-1], d0[1:]])
                beam_rows.append(np.repeat(dofs, 2, axis=1).ravel() - lo)
                beam_cols.append(np.tile(dofs, (1, 2)).ravel() - lo)
                beam_groups.append(("torsion", g))
            springs = np.flatnonzero(self.spring_system == sys_index)
            si = self.spring_idx[springs] - lo
            s_rows = np.repeat(si, 4, axis=1).ravel()
            s_cols = np.tile(si, (1, 4)).ravel()
            lumped = (self.lumped_mass_dofs >= lo) & (self.lumped_mass_dofs < hi)
            ld = self.lumped_mass_dofs[lumped] - lo
            er = np.concatenate(beam_rows) if beam_rows else np.zeros(0, dtype=np.int64)
            ec = np.concatenate(beam_cols) if beam_cols else np.zeros(0, dtype=np.int64)
            n = hi - lo
            mass = SparsePattern(np.concatenate([er, ld]), np.concatenate([ec, ld]), n)
            stiff = SparsePattern(np.concatenate([er, s_rows]), np.concatenate([ec, s_cols]), n)
            self.patterns.append({"mass": mass, "stiffness": stiff, "damping": stiff, "springs": springs,
                                  "lumped": lumped, "groups": beam_groups, "n": n})

    # ----------------------------------------------------------------- values
    def spring_values(self, fields: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Stiffness and damping of every S/A spring (``spring_idx``/``spring_coef``) for per-sleeper fields."""
        table = np.stack([np.asarray(fields[name], dtype=float) for name in FIELD_TYPES])  # (6, n_sleepers)
        k = np.where(self._k_field >= 0, self._k_factor * table[np.maximum(self._k_field, 0), self._spring_sleeper],
                     self._k_factor)
        c = np.where(self._c_field >= 0, self._c_factor * table[np.maximum(self._c_field, 0), self._spring_sleeper],
                     self._c_factor)
        return k, c

    def spring_groups(self, fields: Mapping[str, np.ndarray]) -> tuple[np.ndarray, ...]:
        """The springs for the compiled loop, by their number of entries (compact storage).

        Returns
        -------
        tuple
            (s1_i, s1_k, s1_c) one-DOF springs (the coefficient² folded into k and c),
            (s2_a, s2_b, s2_ca, s2_cb, s2_k, s2_c) two-DOF springs,
            (s4_i, s4_coef, s4_k, s4_c) three- and four-DOF springs; indices uint32.
        """
        k, c = self.spring_values(fields)
        count = (self.spring_coef != 0.0).sum(axis=1)
        one, two, more = count == 1, count == 2, count > 2
        u32 = np.uint32
        c0 = self.spring_coef[one, 0] ** 2
        return (self.spring_idx[one, 0].astype(u32), k[one] * c0, c[one] * c0,
                self.spring_idx[two, 0].astype(u32), self.spring_idx[two, 1].astype(u32),
                self.spring_coef[two, 0].copy(), self.spring_coef[two, 1].copy(), k[two], c[two],
                np.ascontiguousarray(self.spring_idx[more].astype(u32)), np.ascontiguousarray(self.spring_coef[more]),
                k[more], c[more])

    def matrices(self, fields: Mapping[str, np.ndarray]) -> list[dict[str, np.ndarray]]:
        """CSR values of M, C, K of each system (on ``patterns[s]``) for per-sleeper fields."""
        k, c = self.spring_values(fields)
        n_el = self.layout.n_rail_nodes - 1
        out = []
        for pat in self.patterns:
            m_parts, k_parts, c_parts = [], [], []
            for kind, g in pat["groups"]:
                if kind == "beam":
                    m_parts.append(np.tile(self.beam_mass[g].ravel(), n_el))
                    k_parts.append(np.tile(self.beam_stiffness[g].ravel(), n_el))
                    c_parts.append(np.tile(self.beam_damping[g].ravel(), n_el))
                else:
                    m_parts.append(np.tile(self.torsion_mass[g].ravel(), n_el))
                    k_parts.append(np.tile(self.torsion_stiffness[g].ravel(), n_el))
                    c_parts.append(np.tile(self.torsion_damping[g].ravel(), n_el))
            sp = pat["springs"]
            outer = (self.spring_coef[sp][:, :, None] * self.spring_coef[sp][:, None, :]).reshape(len(sp), 16)
            m_parts.append(self.lumped_mass[pat["lumped"]])
            k_parts.append((k[sp][:, None] * outer).ravel())
            c_parts.append((c[sp][:, None] * outer).ravel())
            out.append({"mass": pat["mass"].data(np.concatenate(m_parts)),
                        "stiffness": pat["stiffness"].data(np.concatenate(k_parts)),
                        "damping": pat["damping"].data(np.concatenate(c_parts))})
        return out

    # ---------------------------------------------------------- rail geometry
    def element_at(self, x: float) -> tuple[int, float]:
        """Rail element containing x and the local coordinate ξ ∈ [0, 1]."""
        lay = self.layout
        s = (x - lay.x_start) / lay.element_length
        element = int(min(max(math.floor(s), 0), lay.n_rail_nodes - 2))
        return element, s - element

    def rail_vectors(self, x: float, slope: bool = False) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Load/observation vectors of the rails at x in each system (unscaled by the side factors).

        Keys 'Sv_w' (S_vert: rail deflection), 'A_w' (A: rail deflection), 'Sl_y' (S_lat: lateral
        displacement of the rail head, v − h_head·φ), 'A_y' (A: the same). The physical left and
        right rails are (1/√2)(Sv_w ± A_w) for the deflection and (1/√2)(±Sl_y + A_y) for the head.
        With ``slope``, the x-derivatives instead.

        Returns
        -------
        dict of (dofs, weights) with combined-vector DOF indices.
        """
        e, xi = self.element_at(x)
        le = self.layout.element_length
        values, slopes = hermite_shape(xi, le)
        h = values if not slope else slopes
        lin = np.array([1 - xi, xi]) if not slope else np.array([-1 / le, 1 / le])
        head = self.values["rail_head_above_axis"]
        a, b = e, e + 1
        out = {}
        for key, first in (("Sv_w", self.sv_w), ("A_w", self.a_w)):
            out[key] = (np.array([first[a], first[a] + 1, first[b], first[b] + 1]), h.copy())
        for key, first in (("Sl_y", self.sl_v), ("A_y", self.a_w + 2)):
            out[key] = (np.array([first[a], first[a] + 1, first[b], first[b] + 1, first[a] + 2, first[b] + 2]),
                        np.concatenate([h, -head * lin]))
        return out

    def sparse_rail_vectors(self, x: float, side: float, slope: bool = False
                            ) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
        """b_w and b_y of the rail on ``side`` (+1 left, −1 right) at x as (indices, values).

        b_wᵀu is that rail's deflection under x, b_yᵀu its head's lateral displacement (with
        ``slope``, their x-derivatives).
        """
        vec = self.rail_vectors(x, slope)
        bw = (np.concatenate([vec["Sv_w"][0], vec["A_w"][0]]),
              SQRT_HALF * np.concatenate([vec["Sv_w"][1], side * vec["A_w"][1]]))
        by = (np.concatenate([vec["Sl_y"][0], vec["A_y"][0]]),
              SQRT_HALF * np.concatenate([side * vec["Sl_y"][1], vec["A_y"][1]]))
        return bw, by

    def physical_rail_vectors(self, x: float, side: float, slope: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Dense vectors b_w, b_y (shape (n_dof,)) of :meth:`sparse_rail_vectors`."""
        out = []
        for dofs, weights in self.sparse_rail_vectors(x, side, slope):
            dense = np.zeros(self.n_dof)
            np.add.at(dense, dofs, weights)
            out.append(dense)
        return out[0], out[1]

    def locate(self, name: str) -> tuple[str, np.ndarray, np.ndarray, float]:
        """Resolve a 3D track DOF request such as ``'rail.left.y@x=37.5'`` or ``'sleeper.rx@x=20'``.

        The rail selects the nearest pad or mid-bay, the others the nearest sleeper.

        Returns
        -------
        resolved_name, dofs, weights, x
            The recorded value is ``weights @ u[dofs]``.
        """
        match = TRACK_DOF_PATTERN_3D.match(name)
        if match is None:
            raise ValueError(f"{name!r} is not a 3D track DOF name")
        kind, side, what, x = match.group(1), match.group(2), match.group(3), float(match.group(4))
        lay = self.layout
        s = 1.0 if side == "left" else -1.0
        if kind == "rail":
            half = lay.sleeper_spacing / 2
            k = int(np.clip(round(x / half), 2 * lay.first_sleeper, 2 * (lay.first_sleeper + lay.n_sleepers - 1)))
            x_actual = k * half
            e, xi = self.element_at(x_actual)
            node = e if xi < 0.5 else e + 1
            if abs((lay.x_start + node * lay.element_length) - x_actual) > 1e-9:
                raise ValueError(f"{name!r}: no rail node at x = {x_actual:g} m (use an even rail_elements_per_bay)")
            if what == "z":
                dofs, weights = [self.sv_w[node], self.a_w[node]], [SQRT_HALF, s * SQRT_HALF]
            else:
                k_off = 0 if what == "y" else 2
                dofs = [self.sl_v[node] + k_off, self.a_w[node] + 2 + k_off]
                weights = [s * SQRT_HALF, SQRT_HALF]
        else:
            if kind == "subgrade" and not self.has_subgrade:
                raise ValueError(f"{name!r}: the track has no subgrade block")
            i = int(np.clip(round(x / lay.sleeper_spacing) - lay.first_sleeper, 0, lay.n_sleepers - 1))
            x_actual = (lay.first_sleeper + i) * lay.sleeper_spacing
            if kind == "sleeper":
                dofs = [{"z": self.sleeper_z, "y": self.sleeper_y, "rx": self.sleeper_rx}[what][i]]
                weights = [1.0]
            elif what == "z":
                z_s = self.ballast_z_s if kind == "ballast" else self.subgrade_z_s
                z_a = self.ballast_z_a if kind == "ballast" else self.subgrade_z_a
                dofs, weights = [z_s[i], z_a[i]], [SQRT_HALF, s * SQRT_HALF]
            else:  # y: the S part is identically zero, both blocks move with the A part
                y_a = self.ballast_y_a if kind == "ballast" else self.subgrade_y_a
                dofs, weights = [y_a[i]], [SQRT_HALF]
        label = f"{kind}.{side}" if side else kind
        return (track_dof_name(f"{label}.{what}", x_actual), np.asarray(dofs, dtype=np.int64),
                np.asarray(weights, dtype=float), float(x_actual))
