"""
High-order solver of the tension-field (default) formulation: a multipoint boundary-value
problem solved by Chebyshev collocation, with every region boundary an unknown.

The relaxed membrane is smooth inside each taut or wrinkled region (see
:mod:`tension_field_equations`); the element solver loses its order because the boundaries
between them fall inside elements.  Here the meridian is cut into its regions, in order from the
bottom pole A to the top pole F:

    [slack core] substrate annulus | free regions (taut, hoop-wrinkled, taut, ...) | needle disc
    [slack core]

and each region is mapped onto t in [0, 1] and collocated at its own Chebyshev-Lobatto points.
The unknowns are the nodal states (u, lm on a disc; rho, phi, lm on a free region) and the
parameters P, psi_B, psi_E, the material angles of the wrinkle boundaries and of the slack cores.
Conditions: regular pole (lm = u) or natural state at a core edge (u = lm = 1); at B the free
membrane starts on the substrate (rho, lm continuous, phi = 0: tangential, the energy's corner
condition for a membrane with T_m(B) > 0 on a smooth obstacle); at a wrinkle boundary rho, phi,
lm continuous and w2(lm, lc) = 0; at E rho = rho0 on both sides and lm continuous (the
frictionless edge transmits T_m; the kink angle is free); the needle height is the integral of
eta' = lm sin phi from B to E and the volume the integral of pi rho^2 eta' (Clenshaw-Curtis).

Newton's method on the collocation equations with a finite-difference Jacobian that uses their
structure (the right-hand sides are pointwise, so one evaluation per state component gives a
whole block; the boundary conditions are a small function of the end values).  The region
structure (topology) of a first state comes from a coarse element solution; continuation in
delta carries it, and a state that leaves its topology (a region shrinks to nothing or a tension
changes sign) is reported as not converged, for the caller to re-seed or fall back.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.linalg import LinAlgError
from scipy.sparse import csc_matrix, csr_matrix
from scipy.sparse.linalg import splu

from . import chebyshev as cheb
from .ode_equations import flat_rhs
from .state import DimensionlessSolution, Formulation, MeridianFields, SolveStatus, failure
from .tension_field_equations import (meridional_tension, relaxed_energy_density, taut_terms,
                                      wrinkled_terms)

V0 = 4.0 * np.pi / 3.0
#: Chebyshev points per region kind at resolution 1 (scaled by ``resolution``)
BASE_NODES = {"substrate": 10, "taut": 12, "wrinkled": 24, "needle": 10}
TAUT, WRINKLED = "taut", "wrinkled"
#: Newton stops when the correction (max norm of the unknowns) falls below this
NEWTON_TOL = 1e-10
#: ... or when it stagnates below this (round-off: the corrections stop contracting)
STALL_TOL = 1e-8
MAX_NEWTON = 40
#: a kept factorisation is refreshed when a Newton step contracts less than this
REUSE_CONTRACTION = 0.3
FD_STEP = 1e-6


@dataclass(frozen=True)
class Topology:
    """Which regions the meridian has, in order."""

    substrate_core: bool
    free: tuple                 # kinds of the free regions from B to E
    needle_core: bool
    #: partial contact on the needle face: E is a free boundary on the face (the membrane
    #: leaves it tangentially, like B on the substrate) instead of the needle edge
    face_contact: bool = False

    def describe(self):
        parts = (["slack core"] if self.substrate_core else []) + ["substrate"]
        parts += list(self.free) + ["needle face" if self.face_contact else "needle"]
        parts += ["slack core"] if self.needle_core else []
        return " | ".join(parts)


#: the free region next to B is cut at these fractions of its length: T_m(B) is small at small
#: delta and the curvature has a boundary layer of width about T_m(B) / (P lm) at B (it becomes
#: the plain membrane's kink as T_m(B) -> 0); the cuts follow that width geometrically
B_LAYER_CUTS = (0.03, 0.5)
B_LAYER_NODES = 14
B_LAYER_RATIO = 4.0
#: ... and towards its far end (the crest bends over towards the needle; sharply at small delta)
END_CUTS = (0.75, 0.9, 0.97, 0.99)
#: nodes of its last piece: at d/r0 0.012 its 14 (x 1.3) left a force error of 2.4e-5
CREST_NODES = 28
#: ... unless the layer at E (width T_m(E) / (P lm)) is thinner than this fraction: then it is
#: cut like the one at B
E_LAYER_WIDTH = 0.02


def b_layer_cuts(width_fraction):
    """Cuts of the free region next to B for a boundary layer of the given relative width."""
    cuts = []
    # the first cut on a power of 2: a state's pieces depend on its own layer width only, not
    # on the path that reached it (a cold solve and a continued one are the same discrete state)
    c = 2.0 ** round(np.log2(max(width_fraction, 1e-7) / B_LAYER_RATIO))
    while c <= B_LAYER_CUTS[-1] / 2.0:
        cuts.append(c)
        c *= B_LAYER_RATIO
    return tuple(cuts) + (B_LAYER_CUTS[-1],)


def _bound_indices(layout):
    """Indices among the parameters of psi_B, the wrinkle boundaries and psi_E, in order."""
    names = layout.param_names
    nfree = len(layout.topology.free)
    return ([names.index("psi_B")] + [names.index(f"psi_w{i}") for i in range(nfree - 1)]
            + [names.index("psi_E")])


def _region_on(interval, y, fine):
    """Region ``y`` (Chebyshev values) at the fractions ``fine`` of its ``interval``: (x, y)."""
    a, b = interval
    return a + (b - a) * fine, cheb.interpolate(y, fine)


def _mirrored(cuts):
    """Cuts at the far end of a region: 1 - c, increasing."""
    return tuple(1.0 - c for c in reversed(cuts))


@dataclass
class Layout:
    """
    Index bookkeeping of one topology at one resolution.

    The regions are collocated in pieces: the free region next to B is cut into a few pieces
    (plain continuity joins, no physics) to resolve its boundary layer; with partial contact
    on the needle face the free region next to E is cut the same way from its end (the layer
    at E mirrors the one at B).
    """

    topology: Topology
    sizes: tuple                # nodes per piece
    comps: tuple                # state components per piece
    kinds: tuple                # "substrate", "taut", "wrinkled", "needle" per piece
    region: tuple               # index of the physical region of each piece
    fractions: tuple            # (start, end) of each piece as fractions of its region
    offsets: tuple
    n_states: int
    param_names: tuple
    resolution: float = 1.0
    #: (cuts at B, cuts at E) as fractions of the free region from its own edge (E: None
    #: for fixed cuts towards the needle edge, END_CUTS)
    cuts: tuple = (B_LAYER_CUTS, None)

    @classmethod
    def build(cls, topology, resolution=1.0, sizes=None, b_cuts=B_LAYER_CUTS, e_cuts=None):
        b_cuts = tuple(float(c) for c in b_cuts)
        if topology.face_contact and e_cuts is None:
            e_cuts = B_LAYER_CUTS
        e_cuts = None if e_cuts is None else tuple(float(c) for c in e_cuts)
        phys = ("substrate",) + tuple(topology.free) + ("needle",)
        nfree = len(topology.free)
        kinds, region, fractions, base = [], [], [], []
        for i, k in enumerate(phys):
            if i == 1 or (e_cuts is not None and i == nfree):
                if i == 1 and (e_cuts is None or nfree > 1):
                    inner = tuple(b_cuts) + END_CUTS
                elif i == 1:
                    # both layers in one region: B's cuts up to the middle, E's from there
                    inner = tuple(c for c in b_cuts if c < 0.5) + (0.5,) + tuple(
                        c for c in _mirrored(e_cuts) if c > 0.5)
                else:
                    inner = _mirrored(e_cuts)
                cuts = (0.0,) + inner + (1.0,)
                nodes = [B_LAYER_NODES] * (len(cuts) - 1)
                if i == 1 and (e_cuts is None or nfree > 1):
                    nodes[-1] = CREST_NODES
            else:
                cuts, nodes = (0.0, 1.0), [BASE_NODES[k]]
            for j in range(len(cuts) - 1):
                kinds.append(k)
                region.append(i)
                fractions.append((cuts[j], cuts[j + 1]))
                base.append(nodes[j])
        if sizes is None:
            sizes = tuple(max(8, int(round(b * resolution))) for b in base)
        comps = tuple(2 if k in ("substrate", "needle") else 3 for k in kinds)
        offsets, n = [], 0
        for m, k in zip(comps, sizes):
            offsets.append(n)
            n += m * k
        names = ["P", "psi_B", "psi_E"] + [f"psi_w{i}" for i in range(len(topology.free) - 1)]
        if topology.substrate_core:
            names.append("psi_s")
        if topology.needle_core:
            names.append("chi_s")
        return cls(topology, tuple(sizes), comps, tuple(kinds), tuple(region), tuple(fractions),
                   tuple(offsets), n, tuple(names), float(resolution), (b_cuts, e_cuts))

    @property
    def size(self):
        return self.n_states + len(self.param_names)

    @property
    def b_cuts(self):
        return self.cuts[0]

    @property
    def e_cuts(self):
        return self.cuts[1]

    def split(self, z):
        ys = [z[o: o + m * n].reshape(m, n)
              for o, m, n in zip(self.offsets, self.comps, self.sizes)]
        return ys, dict(zip(self.param_names, z[self.n_states:]))

    def region_intervals(self, p):
        """(a, b) of each physical region's variable (psi; chi = pi - psi on the needle)."""
        nfree = len(self.topology.free)
        bounds = [p["psi_B"]] + [p[f"psi_w{i}"] for i in range(nfree - 1)] + [p["psi_E"]]
        out = [(p.get("psi_s", 0.0), p["psi_B"])]
        out += [(bounds[i], bounds[i + 1]) for i in range(nfree)]
        out.append((p.get("chi_s", 0.0), np.pi - p["psi_E"]))
        return out

    def intervals(self, p):
        """(a, b) of each piece."""
        reg = self.region_intervals(p)
        out = []
        for i, (f0, f1) in zip(self.region, self.fractions):
            a, b = reg[i]
            out.append((a + f0 * (b - a), a + f1 * (b - a)))
        return out


@dataclass
class RawState:
    """A converged collocation solution (kept for warm starts)."""

    layout: Layout
    z: np.ndarray
    deformation: float
    iterations: int = 0
    residual: float = float("nan")
    extra: dict = field(default_factory=dict)


@dataclass
class Factorisation:
    """LU of the collocation Jacobian at a state, with that state's row scales T_m."""

    lu: object
    scales: list

    def solve(self, r):
        return self.lu.solve(r)


class CollocationProblem:
    """The discrete equations of one topology and resolution for one cell and law."""

    def __init__(self, tip_ratio, law, layout: Layout):
        self.tip_ratio, self.law, self.layout = tip_ratio, law, layout
        self.d = [cheb.differentiation_matrix(n) for n in layout.sizes]
        self.q = [cheb.quadrature_weights(n) for n in layout.sizes]
        self.t = [cheb.nodes(n) for n in layout.sizes]
        self.groups = {}
        for r, k in enumerate(layout.kinds):
            self.groups.setdefault("disc" if k in ("substrate", "needle") else k, []).append(r)
        self.row0 = np.cumsum([0] + [m * (k - 1) for m, k in zip(layout.comps, layout.sizes)])
        self.complex_step = self._complex_safe()
        self._bc_colors = None
        self.step = 1e-30 if self.complex_step else FD_STEP
        self._index()

    def _index(self):
        """
        Index arrays of the residual: the collocation rows of every piece are D y (one sparse
        matrix for all pieces) minus L f, which is evaluated per region kind at once
        (gathered from z, scattered to the rows of nodes 1..k-1).
        """
        lay = self.layout
        rows, cols, vals = [], [], []
        self._ends_idx = []
        for r, (m, k) in enumerate(zip(lay.comps, lay.sizes)):
            off = lay.offsets[r]
            self._ends_idx.append((off + np.arange(m) * k, off + np.arange(m) * k + k - 1))
            i, j = np.meshgrid(np.arange(k - 1), np.arange(k), indexing="ij")
            for c in range(m):
                rows.append(self.row0[r] + c * (k - 1) + i.ravel())
                cols.append(off + c * k + j.ravel())
                vals.append(self.d[r][1:, :].ravel())
        self._dsel = csr_matrix((np.concatenate(vals), (np.concatenate(rows),
                                                        np.concatenate(cols))),
                                shape=(int(self.row0[-1]), lay.n_states))
        self._gather, self._scatter, self._inner, self._piece_of = {}, {}, {}, {}
        self._tnodes, self._qnodes = {}, {}
        for cls, idx in self.groups.items():
            m = lay.comps[idx[0]]
            gather = np.hstack([lay.offsets[r] + np.arange(m)[:, None] * lay.sizes[r]
                                + np.arange(lay.sizes[r])[None, :] for r in idx])
            inner = np.concatenate([np.arange(lay.sizes[r]) > 0 for r in idx])
            scatter = np.hstack([self.row0[r] + np.arange(m)[:, None] * (lay.sizes[r] - 1)
                                 + np.arange(lay.sizes[r] - 1)[None, :] for r in idx])
            self._gather[cls], self._inner[cls], self._scatter[cls] = gather, inner, scatter
            self._piece_of[cls] = np.concatenate([np.full(lay.sizes[r], j)
                                                  for j, r in enumerate(idx)])
            self._tnodes[cls] = np.concatenate([self.t[r] for r in idx])
            self._qnodes[cls] = np.concatenate([self.q[r] for r in idx])

    # --- pieces of the residual --------------------------------------------------------------
    def _group_rhs(self, cls, iv, ys, pressure):
        """
        (L f, s) at the nodes of every piece of one kind ('disc', 'taut', 'wrinkled') at
        once: the right-hand sides are pointwise, so one call serves them all (see
        :meth:`_pointwise` for f and the row scale s).
        """
        x, length = self._group_nodes(cls, iv)
        y = np.hstack([ys[r] for r in self.groups[cls]])
        f, scale = self._pointwise(cls, x, y, pressure)
        return length * f, scale

    def _group_nodes(self, cls, iv):
        """Variable x and piece length at the nodes of every piece of one kind."""
        idx = self.groups[cls]
        x = np.concatenate([iv[r][0] + (iv[r][1] - iv[r][0]) * self.t[r] for r in idx])
        length = np.concatenate([np.full(self.t[r].size, iv[r][1] - iv[r][0]) for r in idx])
        return x, length

    def _pointwise(self, cls, x, y, pressure):
        """
        (f, s) of one region kind, pointwise: the collocation rows are s (d y / d x) = f.
        On a disc s is None (s = 1); on a free region s = T_m in the normal balance (phi)
        and 1 elsewhere, so that row is T_m phi' = lm (P - ...) without the division by
        T_m, whose pole makes Newton's linear model poor where T_m is small (near B, and
        on the whole free membrane at small delta).
        """
        with np.errstate(all="ignore"):
            if cls == "disc":
                return np.vstack(flat_rhs(self.law, x, y[0], y[1])), None
            terms = taut_terms if cls == TAUT else wrinkled_terms
            drho, normal, dlm, tm = terms(self.law, x, y[0], y[1], y[2], pressure)
        return np.vstack((drho, normal, dlm)), tm

    def _split_group(self, cls, f):
        idx = self.groups[cls]
        cuts = np.cumsum([self.t[r].size for r in idx])[:-1]
        return dict(zip(idx, np.split(f, cuts, axis=-1)))

    def integrands(self, r, a, b, y):
        """(eta', V') / dpsi at the nodes of free region r, times its length."""
        eta_p = y[2] * np.sin(y[1])
        return (b - a) * eta_p, (b - a) * np.pi * y[0] ** 2 * eta_p

    def boundary(self, ends, p, deformation, integrals):
        """Boundary and junction conditions from the piece end values and the parameters."""
        lay, law = self.layout, self.law
        iv = lay.intervals(p)
        last = len(ends) - 1
        (ua, la), (ub, lb) = ends[0]
        res = []
        if lay.topology.substrate_core:
            res += [ua - 1.0, la - 1.0]
        else:
            res.append(la - ua)
        psi_b = p["psi_B"]
        f0a = ends[1][0]
        res += [f0a[0] - ub * np.sin(psi_b), f0a[2] - lb, f0a[1]]
        for i in range(2, last):
            prev_b, nxt_a = ends[i - 1][1], ends[i][0]
            res += [nxt_a[0] - prev_b[0], nxt_a[1] - prev_b[1], nxt_a[2] - prev_b[2]]
            if lay.region[i] != lay.region[i - 1]:
                _, w2 = law.dw(prev_b[2], prev_b[0] / np.sin(iv[i][0]))
                res.append(w2)
        last_b = ends[last - 1][1]
        (un, ln), (ue, le) = ends[last]
        chi_e = iv[-1][1]
        if lay.topology.face_contact:
            # E on the face: rho continuous, the free membrane leaves it tangentially
            res += [ue * np.sin(chi_e) - last_b[0], last_b[1] - np.pi, le - last_b[2]]
        else:
            res += [last_b[0] - self.tip_ratio, ue * np.sin(chi_e) - self.tip_ratio,
                    le - last_b[2]]
        if lay.topology.needle_core:
            res += [un - 1.0, ln - 1.0]
        else:
            res.append(ln - un)
        height, volume = integrals
        res += [height - (2.0 - deformation), volume / V0 - 1.0]
        return np.array(res)

    def _ends(self, ys):
        return [(y[:, 0].copy(), y[:, -1].copy()) for y in ys]

    def _integrals(self, ys, iv):
        h = v = 0.0
        for r in range(1, len(ys) - 1):
            a, b = iv[r]
            eh, ev = self.integrands(r, a, b, ys[r])
            h += self.q[r] @ eh
            v += self.q[r] @ ev
        return h, v

    def _group_values(self, z, p):
        """Per region kind: (x, L, y, L f, s) at the nodes of all its pieces (``_pointwise``)."""
        iv = np.asarray(self.layout.intervals(p))
        out = {}
        for cls, idx in self.groups.items():
            a, b = iv[idx, 0][self._piece_of[cls]], iv[idx, 1][self._piece_of[cls]]
            length = b - a
            x = a + length * self._tnodes[cls]
            y = z[self._gather[cls]]
            f, scale = self._pointwise(cls, x, y, p["P"])
            out[cls] = (x, length, y, length * f, scale)
        return out

    def row_scales(self, z):
        """T_m at the nodes of every free piece, per region kind (the normal balance's scale)."""
        _, p = self.layout.split(z)
        return {cls: v[4] for cls, v in self._group_values(z, p).items()}

    def residual(self, z, deformation, scales=None):
        """
        The collocation equations.  The normal balance is the row T_m phi' = lm (P - ...)
        with T_m of ``z`` itself, or, with ``scales`` (T_m at the nodes of another state,
        :meth:`row_scales`), the row s (phi' - lm (P - ...) / T_m): the same equation
        scaled by that state's fixed T_m.  At that state both are one system with one
        Jacobian, so a factorisation kept from it serves its neighbours with the scale it
        was made with (the chord iteration then contracts as for the unscaled equations).
        """
        lay = self.layout
        p = dict(zip(lay.param_names, z[lay.n_states:]))
        rows = self._dsel @ z[: lay.n_states]
        height = volume = 0.0
        for cls, (x, length, y, lf, scale) in self._group_values(z, p).items():
            inner = self._inner[cls]
            scatter = self._scatter[cls]
            if scale is not None:
                s = scale if scales is None else scales[cls]
                rows[scatter[1]] *= s[inner]
                if scales is not None:
                    lf[1] = s * lf[1] / scale
                eta_p = length * self._qnodes[cls] * y[2] * np.sin(y[1])
                height = height + eta_p.sum()
                volume = volume + (eta_p * np.pi * y[0] ** 2).sum()
            rows[scatter] -= lf[:, inner]
        ends = [(z[i0], z[i1]) for i0, i1 in self._ends_idx]
        bc = self.boundary(ends, p, deformation, (height, volume))
        return np.concatenate([rows, bc])

    def _complex_safe(self):
        try:
            with np.errstate(all="ignore"):
                x = np.array([1.1 + 1e-30j])
                self.law.natural_width(x)
                self.law.d2w(x, x)
            return True
        except (TypeError, ValueError):
            return False

    def _derivative(self, fun, x, dx):
        """
        d fun / d x along dx: complex step (exact to round-off) when the law allows it,
        central differences otherwise.
        """
        if self.complex_step:
            return fun(x + 1j * dx).imag / np.max(np.abs(dx))
        h = np.max(np.abs(dx))
        return (fun(x + dx) - fun(x - dx)).real / (2.0 * h)

    def jacobian(self, z, deformation):
        """
        The collocation Jacobian: exact for the differentiation matrices, complex-step (or
        central-difference) derivatives of the pointwise right-hand sides, of the boundary
        conditions (a function of the end values) and of the parameters.
        """
        lay = self.layout
        n = lay.size
        jac = np.zeros((n, n))
        ys, p = lay.split(z)
        iv = lay.intervals(p)
        pressure = p["P"]
        row = 0
        n_bc = n - sum(m * (k - 1) for m, k in zip(lay.comps, lay.sizes))
        bc_row = n - n_bc
        ends = self._ends(ys)
        integ = self._integrals(ys, iv)
        h = self.step
        # phi' at the nodes of the free pieces and the row scale T_m there (rows T_m phi' = f)
        dphi = {r: (y @ self.d[r].T)[1] for r, y in enumerate(ys) if lay.comps[r] == 3}
        scales = {}
        for cls, idx in self.groups.items():
            m = lay.comps[idx[0]]
            group = [ys[r] for r in idx]
            if m == 3:
                scales.update(self._split_group(cls, self._group_rhs(cls, iv, ys, pressure)[1]))
                dphi_all = np.concatenate([dphi[r] for r in idx])
            for c in range(m):
                def fun(yy, c=c):
                    trial = list(ys)
                    for r, q in zip(idx, np.split(yy, np.cumsum([g.shape[1] for g in group])[:-1],
                                                  axis=1)):
                        trial[r] = q
                    lf, scale = self._group_rhs(cls, iv, trial, pressure)
                    if scale is not None:
                        # the scale's own dependence on the state, phi' held
                        lf = lf.astype(np.result_type(lf, scale))
                        lf[1] -= scale * dphi_all
                    return lf
                y_all = np.hstack(group)
                dy = np.zeros_like(y_all)
                dy[c] = h
                parts = self._split_group(cls, self._derivative(fun, y_all, dy))
                for r in idx:
                    df, k, off = parts[r], lay.sizes[r], lay.offsets[r]
                    cols = off + c * k + np.arange(1, k)
                    for kk in range(m):
                        jac[self.row0[r] + kk * (k - 1) + np.arange(k - 1), cols] -= df[kk, 1:]
        for r, y in enumerate(ys):
            m, k = y.shape
            off = lay.offsets[r]
            a, b = iv[r]
            if lay.kinds[r] in (TAUT, WRINKLED):
                # the integrals' dependence on the nodal states of this piece:
                # eta' = lm sin(phi), V' = pi rho^2 eta' (times the length)
                rho, phi, lm = y
                w = (b - a) * self.q[r]
                sp, cp = np.sin(phi), np.cos(phi)
                jac[n - 2, off + k: off + 2 * k] += w * lm * cp
                jac[n - 2, off + 2 * k: off + 3 * k] += w * sp
                jac[n - 1, off: off + k] += w * 2.0 * np.pi * rho * lm * sp / V0
                jac[n - 1, off + k: off + 2 * k] += w * np.pi * rho**2 * lm * cp / V0
                jac[n - 1, off + 2 * k: off + 3 * k] += w * np.pi * rho**2 * sp / V0
            for kk in range(m):
                rows = row + kk * (k - 1) + np.arange(k - 1)
                dm = self.d[r][1:, :]
                if kk == 1 and r in scales:
                    dm = scales[r][1:, None] * dm
                jac[rows, off + kk * k: off + (kk + 1) * k] += dm
            row += m * (k - 1)
        # boundary conditions: derivatives in the end values
        flat_ends = np.concatenate([np.concatenate([ya, yb]) for ya, yb in ends])

        def bc_of(v):
            e, i = [], 0
            for ya, yb in ends:
                m = ya.size
                e.append((v[i: i + m], v[i + m: i + 2 * m]))
                i += 2 * m
            return self.boundary(e, p, deformation, integ)[:-2]

        columns = [lay.offsets[r] + c * k + node for r, (m, k) in enumerate(zip(lay.comps,
                                                                                lay.sizes))
                   for node in (0, k - 1) for c in range(m)]
        if self._bc_colors is None:
            # once per layout: which conditions each end value enters, and groups of end
            # values that enter disjoint conditions (one derivative evaluation per group)
            pattern, groups = [], []
            for i, col in enumerate(columns):
                dv = np.zeros(flat_ends.size)
                dv[i] = h
                d = self._derivative(bc_of, flat_ends, dv)
                rows = np.flatnonzero(d != 0.0)
                pattern.append(rows)
                jac[bc_row + rows, col] += d[rows]
                for g in groups:
                    if not g[1].intersection(rows):
                        g[0].append(i)
                        g[1].update(rows)
                        break
                else:
                    groups.append(([i], set(rows)))
            self._bc_colors = (pattern, [g[0] for g in groups])
        else:
            pattern, groups = self._bc_colors
            for members in groups:
                dv = np.zeros(flat_ends.size)
                dv[members] = h
                d = self._derivative(bc_of, flat_ends, dv)
                for i in members:
                    jac[bc_row + pattern[i], columns[i]] += d[pattern[i]]
        self._parameter_columns(jac, ys, p, iv, deformation, bc_row)
        return jac

    def _parameter_columns(self, jac, ys, p, iv, deformation, bc_row):
        """
        Jacobian columns of the parameters by the chain rule.  A parameter enters the
        collocation rows of piece r, D y - L f(x, y; P) with x = a + L t, through the
        pressure and through the piece's interval (a, L), which is affine in the parameters;
        so per region kind one derivative in x and one in P serve every parameter.  The
        boundary conditions are differentiated directly, with the integrals (linear in each
        piece's length) carried along.
        """
        lay = self.layout
        names = lay.param_names
        npar = len(names)
        pvec = np.array([float(p[k]) for k in names])
        h = self.step
        pieces = len(ys)
        dphi = {r: (y @ self.d[r].T)[1] for r, y in enumerate(ys) if lay.comps[r] == 3}

        def a_and_length(v):
            q = dict(zip(names, v))
            return np.array([(a, b - a) for a, b in lay.intervals(q)]).T

        dav, dlen = np.empty((npar, pieces)), np.empty((npar, pieces))
        for j in range(npar):
            dv = np.zeros(npar)
            dv[j] = h
            dav[j], dlen[j] = self._derivative(a_and_length, pvec, dv)
        j_p = names.index("P")
        cols = lay.n_states + np.arange(npar)

        def stacked(cls, x, y, pressure):
            f, scale = self._pointwise(cls, x, y, pressure)
            return f if scale is None else np.vstack((f, scale))

        for cls, idx in self.groups.items():
            x, length = self._group_nodes(cls, iv)
            y = np.hstack([ys[r] for r in idx])
            f = stacked(cls, x, y, p["P"])
            fx = self._derivative(lambda xx: stacked(cls, xx, y, p["P"]), x,
                                  np.full_like(x, h))
            fp = (None if cls == "disc" else
                  self._derivative(lambda pp: self._pointwise(cls, x, y, pp[0])[0],
                                   np.array([p["P"]]), np.array([h])))
            fs, fxs = self._split_group(cls, f), self._split_group(cls, fx)
            fps = self._split_group(cls, fp) if fp is not None else None
            for r in idx:
                k, m = lay.sizes[r], lay.comps[r]
                t = self.t[r]
                lr = iv[r][1] - iv[r][0]
                dx = dav[:, r, None] + dlen[:, r, None] * t[None, :]      # (npar, k)
                # (npar, m, k): d(L f)/dp = dL f + L f_x (da + dL t) (+ L f_P for P)
                d = (dlen[:, r, None, None] * fs[r][None, :m]
                     + lr * fxs[r][None, :m] * dx[:, None, :])
                if fps is not None:
                    d[j_p] += lr * fps[r]
                if m == 3:
                    # the row T_m phi' - L f: T_m depends on x too
                    d[:, 1] -= fxs[r][3][None, :] * dphi[r][None, :] * dx
                rows = self.row0[r] + np.arange(lay.comps[r] * (k - 1))
                jac[np.ix_(rows, cols)] = -d[:, :, 1:].reshape(npar, -1).T
        ends = self._ends(ys)
        free = list(range(1, pieces - 1))
        sums = np.array([[self.q[r] @ g for g in self.integrands(r, 0.0, 1.0, ys[r])]
                         for r in free])

        def bc_of_p(v):
            q = dict(zip(names, v))
            ivq = lay.intervals(q)
            lengths = np.array([ivq[r][1] - ivq[r][0] for r in free])
            return self.boundary(ends, q, deformation, tuple(lengths @ sums))

        for j in range(npar):
            dv = np.zeros(npar)
            dv[j] = h
            jac[bc_row:, lay.n_states + j] = self._derivative(bc_of_p, pvec, dv)

    def factor(self, z, deformation):
        """
        Sparse LU (SuperLU) of the Jacobian: it is a few per cent full, and a dense LU
        runs multithreaded BLAS, which on a shared machine is 10-100 times slower.
        """
        jac = self.jacobian(z, deformation)
        if not np.all(np.isfinite(jac)):
            raise ValueError("non-finite Jacobian")
        try:
            return Factorisation(splu(csc_matrix(jac)), self.row_scales(z))
        except RuntimeError as exc:                 # SuperLU: "Factor is exactly singular"
            raise LinAlgError(str(exc)) from None

    # --- Newton -------------------------------------------------------------------------------
    def newton(self, z, deformation, *, lu=None, tol=NEWTON_TOL, max_iter=MAX_NEWTON):
        """
        Newton's method with Jacobian reuse (a factorisation is kept while it contracts
        well, e.g. the one of a neighbouring state) and Deuflhard's natural monotonicity test
        as globalisation.  Returns (z, message, iterations, last correction, factorisation).
        """
        z = np.array(z, float)
        # a kept factorisation (of a neighbouring state) is used with its own row scales;
        # a fresh one with the scales of the current iterate (the multiplied-out rows, whose
        # linear model stays good where T_m is small)
        scales = None if lu is None else lu.scales
        r = self.residual(z, deformation, scales)
        if not np.all(np.isfinite(r)):
            return None, "non-finite residual at the initial guess", 0, np.inf, None
        fresh = lu is None
        try:
            if lu is None:
                lu = self.factor(z, deformation)
            dz = -lu.solve(r)
            for it in range(1, max_iter + 1):
                norm = float(np.max(np.abs(dz)))
                lam = 1.0
                while True:
                    zt = z + lam * dz
                    rt = self.residual(zt, deformation, scales)
                    if np.all(np.isfinite(rt)):
                        dbar = -lu.solve(rt)
                        theta = float(np.max(np.abs(dbar))) / max(norm, 1e-300)
                        # a kept factorisation only has to contract; a fresh one must pass
                        # the natural monotonicity test
                        bound = 1.0 - 0.25 * lam if fresh else 0.95
                        corr = float(np.max(np.abs(dbar)))
                        if theta <= bound or corr < tol or (fresh and lam == 1.0
                                                            and norm < STALL_TOL):
                            break
                    if not fresh:              # an old factorisation: refresh it first
                        lu, fresh = self.factor(z, deformation), True
                        if scales is not None:
                            scales = None
                            r = self.residual(z, deformation)
                        dz = -lu.solve(r)
                        norm = float(np.max(np.abs(dz)))
                        continue
                    lam *= 0.5
                    if lam < 1e-4:
                        return None, f"Newton diverged (correction {norm:.3e})", it, norm, None
                z, r = zt, rt
                if corr < tol or (norm < STALL_TOL and theta > 0.5):
                    return z + dbar, "converged", it, corr, lu
                if theta > REUSE_CONTRACTION or lam < 1.0:
                    lu, fresh = self.factor(z, deformation), True
                    if scales is not None:
                        scales = None
                        r = self.residual(z, deformation)
                    dz = -lu.solve(r)
                else:
                    fresh = False
                    dz = dbar
        except (LinAlgError, ValueError) as exc:
            return None, f"singular collocation Jacobian: {exc}", 0, np.inf, None
        return None, f"no convergence in {max_iter} Newton iterations", max_iter, norm, None


# --- initial states ------------------------------------------------------------------------------
def topology_from_elements(law, sol):
    """Region structure and boundaries read off a converged element (tension-field) solution."""
    psi = sol.diagnostics["nodes_psi"]
    f = sol.fields
    tm, tc = law.tensions(f.stretch_m, f.stretch_c)
    region = f.region
    slack = (f.stretch_m <= 1.0) & (f.stretch_c <= 1.0) & ~((tm > 0) & (tc > 0))
    sub = np.flatnonzero(region == "AB")
    taut_sub = sub[~slack[sub] & (tm[sub] > 0) & (tc[sub] > 0)]
    core_s = bool(slack[sub[0]]) and taut_sub.size > 0
    psi_s = float(psi[taut_sub[0]]) if core_s else 0.0
    ndl = np.flatnonzero(region == "EF")
    core_n = bool(slack[ndl[-1]])
    chi_s = 0.0
    if core_n:
        taut_n = ndl[~slack[ndl]]
        core_n = taut_n.size > 0
        chi_s = float(np.pi - psi[taut_n[-1] + 1]) if core_n else 0.0
    free = np.flatnonzero(region == "BE")
    wr = tc[free] <= 0.0
    kinds, bounds = [], []
    for i, w in zip(free, wr):
        kind = WRINKLED if w else TAUT
        if not kinds or kinds[-1] != kind:
            if kinds:
                bounds.append(float(psi[i]))
            kinds.append(kind)
    face = sol.diagnostics.get("needle_contact") == "partial"
    return Topology(core_s, tuple(kinds), core_n, face), bounds, psi_s, chi_s


def guess(topology, params, fields, deformation, resolution=1.0, cuts=(B_LAYER_CUTS, None)):
    """
    A collocation state of the given topology and parameters interpolated from dense fields
    (psi, rho, phi, lm, lc along the whole meridian, psi increasing).
    """
    psi, rho, phi, lm, lc = fields
    lay = Layout.build(topology, resolution, None, *cuts)
    p = {k: float(params[k]) for k in lay.param_names}
    z = np.zeros(lay.size)
    ys, _ = lay.split(z)
    for r, (a, b) in enumerate(lay.intervals(p)):
        x = a + (b - a) * cheb.nodes(lay.sizes[r])
        kind = lay.kinds[r]
        if kind in ("substrate", "needle"):
            xp = x if kind == "substrate" else np.pi - x
            ys[r][0] = np.interp(xp, psi, lc)
            ys[r][1] = np.interp(xp, psi, lm)
            core = topology.substrate_core if kind == "substrate" else topology.needle_core
            if core:
                ys[r][:, 0] = 1.0
            else:
                ys[r][1, 0] = ys[r][0, 0]
        else:
            ys[r][0] = np.interp(x, psi, rho)
            ys[r][1] = np.interp(x, psi, phi)
            ys[r][2] = np.interp(x, psi, lm)
    for r in range(len(ys)):
        z[lay.offsets[r]: lay.offsets[r] + ys[r].size] = ys[r].ravel()
    z[lay.n_states:] = [p[k] for k in lay.param_names]
    return RawState(lay, z, deformation)


def element_fields(sol):
    """(psi, rho, phi, lm, lc) at the element midpoints of an element solution."""
    d, f = sol.diagnostics, sol.fields
    phi = np.unwrap(np.arctan2(np.diff(d["nodes_eta"]), np.diff(d["nodes_rho"])))
    return f.psi_rad, f.rho, phi, f.stretch_m, f.stretch_c


def element_parameters(topology, bounds, psi_s, chi_s, sol):
    p = {"P": sol.pressure, "psi_B": sol.psi_b, "psi_E": sol.psi_e}
    for i, b in enumerate(bounds[: len(topology.free) - 1]):
        p[f"psi_w{i}"] = b
    p["psi_s"], p["chi_s"] = psi_s, chi_s
    return p


def state_from_elements(tip_ratio, law, sol, resolution=1.0):
    """A collocation initial guess interpolated from an element solution."""
    topo, bounds, psi_s, chi_s = topology_from_elements(law, sol)
    p = element_parameters(topo, bounds, psi_s, chi_s, sol)
    return guess(topo, p, element_fields(sol), sol.deformation, resolution)


def collocation_fields(problem, raw):
    """Dense (psi, rho, phi, lm, lc) of a collocation state (for a guess of another topology)."""
    prof = profile(problem, raw, per_region=200)
    return tuple(np.concatenate(q) for q in (prof.psi, prof.rho, prof.phi, prof.lm, prof.lc))


def resample(raw: RawState, resolution: float = 1.0, sizes=None) -> RawState:
    """The same state on another number of Chebyshev points (spectral interpolation)."""
    lay = Layout.build(raw.layout.topology, resolution, sizes, *raw.layout.cuts)
    ys, p = raw.layout.split(raw.z)
    z = np.zeros(lay.size)
    for r, y in enumerate(ys):
        new = cheb.interpolate(y, cheb.nodes(lay.sizes[r]))
        z[lay.offsets[r]: lay.offsets[r] + new.size] = new.ravel()
    z[lay.n_states:] = [p[k] for k in lay.param_names]
    return RawState(lay, z, raw.deformation)


def relayout(raw: RawState, b_cuts, e_cuts=None) -> RawState:
    """
    The same state on pieces cut elsewhere: each new node's value from the interpolant of
    the old piece that holds it (spectrally accurate).
    """
    old = raw.layout
    lay = Layout.build(old.topology, old.resolution, None, b_cuts,
                       old.e_cuts if e_cuts is None else e_cuts)
    ys, p = old.split(raw.z)
    iv_old, iv_new = old.intervals(p), lay.intervals(p)
    z = np.zeros(lay.size)
    for r, (a, b) in enumerate(iv_new):
        x = a + (b - a) * cheb.nodes(lay.sizes[r])
        val = np.zeros((lay.comps[r], x.size))
        for q, (qa, qb) in enumerate(iv_old):
            if old.region[q] != lay.region[r]:
                continue
            inside = (x >= min(qa, qb) - 1e-15) & (x <= max(qa, qb) + 1e-15)
            if inside.any():
                t = np.clip((x[inside] - qa) / (qb - qa), 0.0, 1.0)
                val[:, inside] = cheb.interpolate(ys[q], t)
        z[lay.offsets[r]: lay.offsets[r] + val.size] = val.ravel()
    z[lay.n_states:] = [p[k] for k in lay.param_names]
    return RawState(lay, z, raw.deformation)


def _on_layout(raw: RawState, layout: Layout):
    """The state on ``layout`` (same topology: resampled and re-cut), or None."""
    if raw.layout == layout:
        return raw
    if raw.layout.topology != layout.topology:
        return None
    moved = relayout(resample(raw, layout.resolution), *layout.cuts)
    return moved if moved.layout == layout else None


def wanted_cuts(law, raw):
    """
    (B cuts, E cuts) for the state's own layer widths T_m / (P lm) at B and, with partial
    contact on the needle face, at E (None otherwise).
    """
    lay = raw.layout
    ys, p = lay.split(raw.z)
    iv = lay.region_intervals(p)
    pressure = max(abs(float(p["P"])), 1e-300)

    def width(piece, node, psi, region):
        rho, lm = ys[piece][0, node], ys[piece][2, node]
        tm = float(meridional_tension(law, lay.kinds[piece], psi, rho, lm))
        return abs(tm) / (pressure * lm) / (iv[region][1] - iv[region][0])

    e_width = width(len(ys) - 2, -1, p["psi_E"], len(iv) - 2)
    # at the needle edge the fixed END_CUTS serve unless the layer is thinner (near the
    # switch to face contact, where the kink at E closes)
    e_cuts = (b_layer_cuts(e_width) if lay.topology.face_contact or e_width < E_LAYER_WIDTH
              else None)
    return b_layer_cuts(width(1, 0, p["psi_B"], 1)), e_cuts


# --- checks and results --------------------------------------------------------------------------
def _admissible(problem, raw):
    """
    The state satisfies the assumptions of its topology (signs of the tensions, order of the
    regions, contact without penetration or pull).
    """
    lay, law = problem.layout, problem.law
    ys, p = lay.split(raw.z)
    iv = lay.intervals(p)
    if p["P"] <= 0.0:
        return False, f"non-positive pressure P = {p['P']:.3g}"
    lo = [a for a, _ in iv[:-1]] + [iv[-1][0]]
    if not all(b - a > 1e-6 for a, b in iv):
        return False, "a region has shrunk to nothing (topology change)"
    if not (0.0 <= lo[0] and iv[-2][1] < np.pi):
        return False, "region boundaries out of order"
    fine = np.linspace(0.0, 1.0, 41)[1:-1]
    tol = 1e-9
    eta_end = 0.0
    for r, y in enumerate(ys):
        a, b = iv[r]
        x = a + (b - a) * fine
        yf = cheb.interpolate(y, fine)
        kind = lay.kinds[r]
        if kind in ("substrate", "needle"):
            tm, tc = law.tensions(yf[1], yf[0])
            if np.min(yf) <= 0.0 or np.min(tm) < -tol or np.min(tc) < -tol:
                return False, f"the {kind} disc is not taut"
            continue
        if np.min(yf[0]) <= 0.0 or np.min(yf[2]) <= 0.0:
            return False, "non-positive radius or stretch"
        tm = meridional_tension(law, kind, x, yf[0], yf[2])
        _, tc = law.tensions(yf[2], yf[0] / np.sin(x))
        if np.min(tm) <= 0.0:
            return False, f"meridional tension not positive in a {kind} region"
        if kind == TAUT and np.min(tc) < -tol:
            return False, "hoop compression in a taut region (a wrinkle is missing)"
        if kind == WRINKLED and np.max(tc) > tol:
            return False, "hoop tension in a wrinkled region (it should be taut)"
        eta_p = y[2] * np.sin(y[1]) * (b - a)
        eta = eta_end + cheb.integration_matrix(y.shape[1]) @ eta_p
        eta_end = eta[-1]
        eta_f = cheb.interpolate(eta, fine)
        if np.min(eta_f) < -1e-9:
            return False, "the free membrane penetrates the substrate"
        eta_n = 2.0 - raw.deformation
        if np.any((yf[0] < problem.tip_ratio - 1e-9) & (eta_f > eta_n + 1e-9)):
            return False, "the free membrane penetrates the needle"
    phi_e = ys[-2][1, -1]
    if lay.topology.face_contact:
        rho_e = ys[-2][0, -1]
        if rho_e > problem.tip_ratio:
            return False, f"the face contact passes the needle edge (rho_E = {rho_e:.6g})"
    elif not (np.pi - 1e-9 <= phi_e <= 1.5 * np.pi):
        return False, f"the needle edge would pull the membrane (phi_E = {phi_e:.4g} rad)"
    return True, ""


@dataclass
class Profile:
    """Dense fields of a collocation state, region by region."""

    psi: list
    rho: list
    eta: list
    lm: list
    lc: list
    kinds: tuple
    phi: list


def profile(problem, raw, per_region=None):
    """Fields at the nodes (or at ``per_region`` equispaced points) of every region."""
    lay = problem.layout
    ys, p = lay.split(raw.z)
    iv = lay.intervals(p)
    out = Profile([], [], [], [], [], lay.kinds, [])
    eta_end = 0.0
    for r, y in enumerate(ys):
        a, b = iv[r]
        n = y.shape[1]
        kind = lay.kinds[r]
        if kind in ("substrate", "needle"):
            t = cheb.nodes(n) if per_region is None else np.linspace(0.0, 1.0, per_region)
            yy = y if per_region is None else cheb.interpolate(y, t)
            chi = a + (b - a) * t
            if kind == "substrate":
                psi = chi
                eta = np.zeros_like(chi)
            else:
                psi, chi = (np.pi - chi)[::-1], chi[::-1]
                yy = yy[:, ::-1]
                eta = np.full_like(chi, 2.0 - raw.deformation)
            out.psi.append(psi)
            out.rho.append(yy[0] * np.sin(chi))
            out.phi.append(np.full_like(chi, 0.0 if kind == "substrate" else np.pi))
            out.eta.append(eta)
            out.lm.append(yy[1])
            out.lc.append(yy[0])
            continue
        eta_p = y[2] * np.sin(y[1]) * (b - a)
        eta = eta_end + cheb.integration_matrix(n) @ eta_p
        eta_end = eta[-1]
        t = cheb.nodes(n) if per_region is None else np.linspace(0.0, 1.0, per_region)
        yy = y if per_region is None else cheb.interpolate(y, t)
        ee = eta if per_region is None else cheb.interpolate(eta, t)
        psi = a + (b - a) * t
        cut = 1 if r > 0 and lay.region[r] == lay.region[r - 1] else 0
        out.psi.append(psi[cut:])
        out.rho.append(yy[0][cut:])
        out.phi.append(yy[1][cut:])
        out.eta.append(ee[cut:])
        out.lm.append(yy[2][cut:])
        out.lc.append((yy[0] / np.sin(psi))[cut:])
    # the needle disc was built from the pole: put it last, ordered from E to F
    return out


def strain_energy(problem, raw):
    """U / (C1 h r0^2): Clenshaw-Curtis per region (the slack cores carry none)."""
    lay, law = problem.layout, problem.law
    ys, p = lay.split(raw.z)
    iv = lay.intervals(p)
    total = 0.0
    for r, y in enumerate(ys):
        a, b = iv[r]
        x = a + (b - a) * problem.t[r]
        kind = lay.kinds[r]
        if kind in ("substrate", "needle"):
            w = law.w(y[1], y[0])
        else:
            w = relaxed_energy_density(law, kind, y[2], y[0] / np.sin(x))
        total += (b - a) * (problem.q[r] @ (2.0 * np.pi * np.sin(x) * w))
    return float(total)


def to_solution(problem, raw, *, fields=True, samples=201):
    """DimensionlessSolution of a converged collocation state."""
    from .variational_results import tension_field_regions
    from .variational_elements import TAUT as S_TAUT, WRINKLED_HOOP, SLACK

    lay, law = problem.layout, problem.law
    ys, p = lay.split(raw.z)
    iv = lay.intervals(p)
    pressure, psi_b, psi_e = p["P"], p["psi_B"], p["psi_E"]
    rho_b = ys[0][0, -1] * np.sin(psi_b)
    force = pressure * np.pi * rho_b**2
    last = ys[-2]
    kind_e = lay.kinds[-2]
    tm_e = float(meridional_tension(law, kind_e, psi_e, last[0, -1], last[2, -1]))
    phi_e = float(last[1, -1])
    rho_e = float(last[0, -1])                 # rho0, or the face contact's radius
    force_needle = pressure * np.pi * rho_e**2 - 2.0 * np.pi * rho_e * tm_e * np.sin(phi_e)
    tm_b = float(meridional_tension(law, lay.kinds[1], psi_b, ys[1][0, 0], ys[1][2, 0]))
    n_regions = len(lay.region_intervals(p))
    n_per = max(samples // n_regions, 8)
    prof = profile(problem, raw, per_region=n_per)
    psi = np.concatenate(prof.psi)
    rho = np.concatenate(prof.rho)
    eta = np.concatenate(prof.eta)
    lm = np.concatenate(prof.lm)
    lc = np.concatenate(prof.lc)
    region = np.concatenate([np.full(len(x), "AB" if k == "substrate" else
                                     ("EF" if k == "needle" else "BE"))
                             for x, k in zip(prof.psi, prof.kinds)])
    kinds = np.concatenate([np.full(len(x), k) for x, k in zip(prof.psi, prof.kinds)])
    w1, w2 = law.dw(lm, lc)
    nw = law.natural_width(lm)
    g, _ = law.dw(lm, nw)
    wr = kinds == WRINKLED
    w1 = np.where(wr, g, w1)
    w2 = np.where(wr, 0.0, w2)
    tm, tc = w1 / lc, w2 / lm
    sm, sc = lm * w1, lc * w2
    # the slack cores (no tension, shape undetermined): drawn as the cap projected flat
    cores = []
    if lay.topology.substrate_core:
        x = np.linspace(0.0, iv[0][0], max(n_per // 2, 4), endpoint=False)
        cores.append(("AB", x, np.sin(x), np.zeros_like(x), np.cos(x), np.ones_like(x)))
    if lay.topology.needle_core:
        chi = np.linspace(iv[-1][0], 0.0, max(n_per // 2, 4) + 1)[1:]
        x = np.pi - chi
        cores.append(("EF", x, np.sin(chi), np.full_like(x, 2.0 - raw.deformation),
                      np.cos(chi), np.ones_like(x)))
    state = np.where(wr, WRINKLED_HOOP, S_TAUT)
    for reg, x, rr, ee, ll, cc in cores:
        z0 = np.zeros_like(x)
        before = reg == "AB"
        cat = (lambda a, b: np.concatenate([a, b]) if before else np.concatenate([b, a]))
        psi, rho, eta, lm, lc = (cat(x, psi), cat(rr, rho), cat(ee, eta), cat(ll, lm),
                                 cat(cc, lc))
        tm, tc, sm, sc = cat(z0, tm), cat(z0, tc), cat(z0, sm), cat(z0, sc)
        region = cat(np.full(len(x), reg), region)
        state = cat(np.full(len(x), SLACK), state)
    fobj = MeridianFields(psi, rho, eta, lm, lc, tm, tc, sm, sc, region)
    wrinkles = tension_field_regions(law, fobj, state)
    i_c = int(np.argmax(rho))
    free = region == "BE"
    j = np.flatnonzero(free)[int(np.argmax(eta[free]))]
    energy = strain_energy(problem, raw)
    _, volume = problem._integrals(ys, iv)
    peak = max(float(np.max(sm)), float(np.max(sc)))
    diag = {
        "method": "collocation", "topology": lay.topology.describe(),
        "region_nodes": list(lay.sizes), "unknowns": lay.size,
        "parameters": {k: float(v) for k, v in p.items()},
        "force_needle": float(force_needle), "tension_m_at_b": tm_b,
        "needle_contact": "partial" if lay.topology.face_contact else "edge",
        "needle_contact_radius": rho_e,
        "tension_m_at_e": tm_e, "kink_angle_e_rad": float(phi_e - np.pi),
        "crest_height": float(eta[j] - (2.0 - raw.deformation)),
        "peak_stress": peak, "newton_iterations": raw.iterations,
        "seed": raw.extra.get("seed", "continuation"),
        "warm_start": {"collocation": raw},
    }
    return DimensionlessSolution(
        formulation=Formulation.TENSION_FIELD.value, converged=True,
        status=SolveStatus.CONVERGED, message="converged", tip_ratio=problem.tip_ratio,
        law=repr(law), deformation=float(raw.deformation), force=float(force),
        pressure=float(pressure), psi_b=float(psi_b), psi_c=float(psi[i_c]),
        psi_d=float(psi[j]), psi_e=float(psi_e), contact_radius=float(rho_b), energy=energy,
        residual=float(raw.residual), volume_error=float(volume / V0 - 1.0),
        force_balance_error=float(abs(force_needle - force) / force),
        iterations=raw.iterations, fields=fobj if fields else None,
        wrinkles=wrinkles, diagnostics=diag)


# --- the solver ----------------------------------------------------------------------------------
#: admissibility failures that mean the state has left its topology (a region appears or
#: vanishes): continuation switches topology instead of shortening its step
TOPOLOGY_EVENTS = ("not taut", "shrunk", "wrinkle is missing", "should be taut",
                   "needle edge would pull", "passes the needle edge")
MAX_SWITCHES = 4
#: below this delta the B layer is thin: more nodes everywhere
SMALL_DEFORMATION = 0.15
SMALL_DEFORMATION_RESOLUTION = 1.3
RELATIVE_STEP = 0.3
#: a free region narrower than this fraction of the free membrane may vanish at a topology
#: change; a new band is put in this wide (half-width, same fraction)
BAND_FRACTION = 0.02
BAND_SEED = 1e-4
#: ... at this fraction of the way from the state where it appears to the target
BAND_START = 0.1


class CollocationSolver:
    """Tension-field states by collocation, continued in delta from the nearest known state."""

    def __init__(self, tip_ratio, law, *, resolution=1.0, seed_elements=100, stored_seeds=True):
        self.tip_ratio, self.law = float(tip_ratio), law
        self.resolution = float(resolution)
        self.seed_elements = int(seed_elements)
        self.stored_seeds = bool(stored_seeds)
        self._problems = {}
        self.states: list[RawState] = []

    def problem(self, layout):
        key = (layout.topology, layout.sizes, layout.fractions)
        if key not in self._problems:
            self._problems[key] = CollocationProblem(self.tip_ratio, self.law, layout)
        return self._problems[key]

    def newton(self, guess: RawState, deformation, max_iter=MAX_NEWTON):
        """
        Newton from ``guess``; the pieces at B are re-cut to the layer width of the solution
        (and the state solved again) until they fit it.
        """
        its = 0
        res = self.resolution * (SMALL_DEFORMATION_RESOLUTION
                                 if deformation < SMALL_DEFORMATION else 1.0)
        if guess.layout.resolution != res:
            guess = resample(guess, res)
        for _ in range(4):
            cuts = wanted_cuts(self.law, guess)
            have = guess.layout.cuts
            # a guess is re-cut before its first solve only when far off (its own layer width
            # is an extrapolation: T_m(B) is small); a solution whenever its pieces are not
            # its own
            far = any((w is None) != (h is None)
                      or (w is not None and not 0.5 * h[0] <= w[0] <= 2 * h[0])
                      for w, h in zip(cuts, have))
            if cuts != have and (its or far):
                guess = relayout(guess, *cuts)
            elif its:
                break
            prob = self.problem(guess.layout)
            z, why, it, res, lu = prob.newton(guess.z, deformation, lu=guess.extra.get("lu"),
                                              max_iter=max_iter)
            if z is None:
                return None, why
            its += it
            guess = RawState(guess.layout, z, deformation, its, res, {"lu": lu})
        raw = guess
        ok, why = _admissible(prob, raw)
        if not ok:
            return None, why
        return raw, "converged"

    def _element_seed(self, deformation):
        from .variational import solve_energy

        sol = solve_energy(self.tip_ratio, self.law, deformation, tension_field=True,
                           n_elements=self.seed_elements)
        if not sol.converged:
            return None, f"element seed failed: {sol.message}"
        return sol, ""

    def seed(self, deformation, near: RawState | None = None):
        """
        A state at delta from an element solution: its topology and region boundaries,
        with the fields of ``near`` (a collocation state of another topology) when given.
        """
        sol, why = self._element_seed(deformation)
        if sol is None:
            return None, why
        topo, bounds, psi_s, chi_s = topology_from_elements(self.law, sol)
        p = element_parameters(topo, bounds, psi_s, chi_s, sol)
        guesses = []
        if near is not None:
            _, old = near.layout.split(near.z)
            q = dict(p)
            q.update({k: float(v) for k, v in old.items() if not k.startswith("psi_w")
                      or near.layout.topology.free == topo.free})
            fields = collocation_fields(self.problem(near.layout), near)
            guesses.append(guess(topo, q, fields, deformation, self.resolution))
        guesses.append(guess(topo, p, element_fields(sol), deformation, self.resolution))
        for g in guesses:
            raw, why = self.newton(g, deformation)
            if raw is not None:
                self.states.append(raw)
                return raw, "converged"
        return None, f"collocation from the element seed ({topo.describe()}) failed: {why}"

    def cold_start(self, deformation):
        """
        A first state: Newton from the nearest stored states of other cells
        (:mod:`tension_field_seeds`); where none converges at delta (a topology the seed does
        not have, e.g. at small delta), the nearest one at its own deformation (only the cell
        differs there) and continuation from it; else from an element solution (:meth:`seed`).
        """
        if self.stored_seeds:
            from .tension_field_seeds import nearest

            pulled = []
            seeds = nearest(self.law, self.tip_ratio, deformation)
            for name, g in seeds:
                raw, why = self.newton(g, deformation)
                if raw is None and "needle edge would pull" in why:
                    pulled.append((name, g))
                if raw is not None:
                    raw.extra["seed"] = name
                    self.states.append(raw)
                    return raw, "converged"
            # the membrane does not reach the edge: the same seeds with face contact
            for name, g in pulled:
                raw, _ = self._contact_switch(g, deformation, "needle edge would pull")
                if raw is not None:
                    raw.extra["seed"] = f"{name}, with face contact"
                    self.states.append(raw)
                    return raw, "converged"
            tried = set()
            for name, g in seeds:
                d_s = g.extra.get("stored_deformation")
                if d_s is None or d_s == deformation or d_s in tried:
                    continue
                anchor, _ = self.newton(replace(g, deformation=d_s, extra={}), d_s)
                if anchor is None:
                    continue
                tried.add(d_s)                # one continuation from each stored d/r0
                anchor.extra["seed"] = name
                self.states.append(anchor)
                raw, _ = self.continue_to(deformation, anchor)
                if raw is not None:
                    raw.extra["seed"] = f"{name} at its own d/r0, continued"
                    return raw, "converged"
        raw, why = self.seed(deformation)
        if raw is not None:
            raw.extra["seed"] = f"element solution ({self.seed_elements} elements)"
        return raw, why

    def _core_switch(self, cur, deformation, why):
        """
        A slack core appears at a pole (its disc centre has fallen below the natural state):
        the same state with a small core, from the current fields.
        """
        topo = cur.layout.topology
        if "needle disc is not taut" in why and not topo.needle_core:
            new = replace(topo, needle_core=True)
        elif "substrate disc is not taut" in why and not topo.substrate_core:
            new = replace(topo, substrate_core=True)
        else:
            return None, ""
        ys, p = cur.layout.split(cur.z)
        iv = cur.layout.region_intervals(p)
        q = {k: float(v) for k, v in p.items()}
        q.setdefault("chi_s", 0.05 * iv[-1][1])
        q.setdefault("psi_s", 0.05 * iv[0][1])
        fields = collocation_fields(self.problem(cur.layout), cur)
        for frac in (0.05, 0.2, 0.4):
            if new.needle_core and not topo.needle_core:
                q["chi_s"] = frac * iv[-1][1]
            if new.substrate_core and not topo.substrate_core:
                q["psi_s"] = frac * iv[0][1]
            g = guess(new, q, fields, deformation, self.resolution)
            raw, why2 = self.newton(g, deformation)
            if raw is not None:
                return raw, "converged"
        return None, why2

    def _band_switch(self, cur, deformation, why, only=None):
        """
        A region of the free membrane vanishes or appears between two of its neighbours: a
        narrow band (at most BAND_FRACTION of the free membrane) is removed, its neighbours
        merged; where a taut region would need hoop compression ("a wrinkle is missing") a
        wrinkled band is put in at its least hoop tension, and a taut band into a wrinkled
        region where it would need hoop tension.  Each candidate starts from the current
        fields; the first that converges to an admissible state is taken.  ``only``: the
        index of the one free region to remove.
        """
        lay = cur.layout
        topo = lay.topology
        _, p = lay.split(cur.z)
        q = {k: float(v) for k, v in p.items()}
        free = list(topo.free)
        bounds = [q["psi_B"]] + [q[f"psi_w{i}"] for i in range(len(free) - 1)] + [q["psi_E"]]
        widths = np.diff(bounds)
        span = bounds[-1] - bounds[0]
        candidates = []
        # removals, narrowest first: an interior band merges its two neighbours (of one kind)
        for i in np.argsort(widths):
            if widths[i] > BAND_FRACTION * span:
                break
            if only is not None and i != only:
                continue
            if 0 < i < len(free) - 1 and free[i - 1] == free[i + 1]:
                kinds = free[: i - 1] + [free[i - 1]] + free[i + 2:]
                inner = bounds[1: i] + bounds[i + 2: -1]
            elif i in (0, len(free) - 1) and len(free) > 1:
                kinds = free[1:] if i == 0 else free[:-1]
                inner = bounds[2:-1] if i == 0 else bounds[1:-2]
            else:
                continue
            candidates.append((kinds, inner))
        if "wrinkle is missing" in why:
            raw = self._band_from_limit(cur, deformation)
            if raw is not None:
                return raw, "converged"
        if "wrinkle is missing" in why or "should be taut" in why:
            kind = TAUT if "wrinkle is missing" in why else WRINKLED
            new = WRINKLED if kind == TAUT else TAUT
            at = self._least_hoop_tension(cur, kind)
            if at is not None:
                i, x0 = at
                half = min(BAND_SEED * span, 0.25 * (bounds[i + 1] - bounds[i]),
                           x0 - bounds[i], bounds[i + 1] - x0) * 0.999
                if half > 0.0:
                    kinds = free[:i] + [kind, new, kind] + free[i + 1:]
                    inner = bounds[1: i + 1] + [x0 - half, x0 + half] + bounds[i + 1: -1]
                    candidates.insert(0, (kinds, inner))
        if not candidates:
            return None, ""
        fields = collocation_fields(self.problem(lay), cur)
        why2 = "no band to remove or insert"
        for kinds, inner in candidates:
            new_topo = replace(topo, free=tuple(kinds))
            qq = {k: v for k, v in q.items() if not k.startswith("psi_w")}
            qq.update({f"psi_w{j}": float(b) for j, b in enumerate(inner)})
            g = guess(new_topo, qq, fields, deformation, lay.resolution, lay.cuts)
            raw, why2 = self.newton(g, deformation)
            if raw is not None:
                return raw, "converged"
        return None, why2

    @staticmethod
    def _band_closing(path, deformation):
        """
        Where a narrow free region of the path's last state closes, if before
        ``deformation``: its width squared (a band vanishes like sqrt(delta - delta*))
        extrapolated linearly from the last two states of the path falls to zero within the
        step: (that delta, the region's index), or None if no band closes there.
        """
        if len(path) < 2 or path[-1].layout.topology != path[-2].layout.topology:
            return None
        (a, b) = path[-2:]
        wa, wb = (np.diff([s.z[s.layout.n_states + i] for i in _bound_indices(s.layout)])
                  for s in (a, b))
        span = wb.sum()
        out = None
        for i, (w0, w1) in enumerate(zip(wa, wb)):
            if w1 > BAND_FRACTION * span or w1 >= w0:
                continue
            slope = (w1**2 - w0**2) / (b.deformation - a.deformation)
            if w1**2 + slope * (deformation - b.deformation) <= 0.0:
                at = b.deformation - w1**2 / slope
                if out is None or abs(at - b.deformation) < abs(out[0] - b.deformation):
                    out = (float(at), i)
        return out

    def _band_from_limit(self, cur, deformation):
        """
        A wrinkled band put into a taut region where it appears: the state where the least
        hoop tension inside the region reaches zero (:meth:`topology_limit`), then a narrow
        band around that point a little beyond it (continuation goes on from there).
        """
        at = self._least_hoop_tension(cur, TAUT)
        if at is None:
            return None
        i = at[0]
        topo = cur.layout.topology
        free = topo.free
        toward = replace(topo, free=free[:i] + (TAUT, WRINKLED, TAUT) + free[i + 1:])
        lim = self.topology_limit(cur, toward, deformation)
        if lim is None:
            return None
        least = self._interior_least_hoop_tension(lim.layout, lim.z, i + 1)
        if least is None:
            return None
        x0 = least[1]
        _, p = lim.layout.split(lim.z)
        q = {k: float(v) for k, v in p.items()}
        bounds = ([q["psi_B"]] + [q[f"psi_w{j}"] for j in range(len(free) - 1)]
                  + [q["psi_E"]])
        half = min(BAND_SEED * (bounds[-1] - bounds[0]), 0.25 * (x0 - bounds[i]),
                   0.25 * (bounds[i + 1] - x0))
        inner = bounds[1: i + 1] + [x0 - half, x0 + half] + bounds[i + 1: -1]
        qq = {k: v for k, v in q.items() if not k.startswith("psi_w")}
        qq.update({f"psi_w{j}": float(b) for j, b in enumerate(inner)})
        fields = collocation_fields(self.problem(lim.layout), lim)
        d1 = lim.deformation + BAND_START * (deformation - lim.deformation)
        g = guess(toward, qq, fields, d1, lim.layout.resolution, lim.layout.cuts)
        raw, _ = self.newton(g, d1)
        return raw

    def _least_hoop_tension(self, cur, kind):
        """
        (free region index, psi) where a free region of the given kind is nearest to the other
        kind: the least plain hoop tension of a taut region, the largest of a wrinkled one
        (by its hoop stretch above the natural width), inside the region; None if none.
        """
        lay = cur.layout
        ys, p = lay.split(cur.z)
        iv = lay.intervals(p)
        fine = np.linspace(0.0, 1.0, 41)[1:-1]
        best = None
        for r, y in enumerate(ys):
            if lay.kinds[r] != kind:
                continue
            x, yf = _region_on(iv[r], y, fine)
            lc = yf[0] / np.sin(x)
            if kind == TAUT:
                score = self.law.tensions(yf[2], lc)[1]
            else:
                score = self.law.natural_width(yf[2]) - lc
            j = int(np.argmin(score))
            if best is None or score[j] < best[0]:
                best = (float(score[j]), lay.region[r] - 1, float(x[j]))
        return None if best is None else best[1:]

    def _contact_switch(self, cur, deformation, why):
        """
        The needle contact changes between the edge and a disc of the face: where the
        wrapping state's kink at E closes (phi_E -> pi; below, the edge would have to pull)
        the membrane leaves E tangentially on the face, and where the face contact's edge
        reaches rho0 it wraps the edge.  Both are the same state at the switch, so the new
        topology starts from the current fields and boundaries.
        """
        topo = cur.layout.topology
        if "needle edge would pull" in why and not topo.face_contact:
            new = replace(topo, face_contact=True)
        elif "passes the needle edge" in why and topo.face_contact:
            new = replace(topo, face_contact=False)
        else:
            return None, ""
        _, p = cur.layout.split(cur.z)
        q = {k: float(v) for k, v in p.items()}
        fields = collocation_fields(self.problem(cur.layout), cur)
        b_cuts = cur.layout.b_cuts
        g = guess(new, q, fields, deformation, cur.layout.resolution, (b_cuts, b_cuts))
        if new.face_contact:
            g = relayout(g, *wanted_cuts(self.law, g))
        return self.newton(g, deformation)

    def face_contact_limit(self, raw: RawState, tol=1e-12, max_iter=12):
        """
        The state where the face contact's edge reaches the needle edge (rho_E = rho0), from
        a face-contact state ``raw``: the secant method in delta on rho_E(delta) - rho0, each
        state by Newton on ``raw``'s layout (the face-contact equations hold on both sides of
        the switch).  Returns the state, or None if it did not converge.
        """
        if not raw.layout.topology.face_contact:
            raise ValueError("face_contact_limit needs a face-contact state")
        rho0 = self.tip_ratio

        def gap(z):
            return float(raw.layout.split(z)[0][-2][0, -1]) - rho0

        # first step: the contact radius grows about as sqrt(delta)
        first = raw.deformation * (rho0 / (rho0 + gap(raw.z))) ** 2
        return self._secant_limit(raw, gap, first, tol, max_iter, "face contact limit")

    def topology_limit(self, raw: RawState, toward: Topology, other: float, tol=1e-11,
                       max_iter=16):
        """
        The state of ``raw``'s topology where it turns into ``toward`` (a slack core appears
        at a pole, or a wrinkled band in a taut region), found from ``raw``'s side by the
        secant method in delta on a quantity that crosses zero there: the hoop stretch at the
        pole minus 1, or the least hoop tension inside the taut region.  Each state by Newton
        on ``raw``'s layout (its equations hold across the event; only admissibility ends).
        ``other`` is a deformation on the far side.  Returns the state, or None.
        """
        topo = raw.layout.topology
        lay = raw.layout
        if toward == replace(topo, needle_core=True) or toward == replace(topo,
                                                                          substrate_core=True):
            piece = -1 if toward.needle_core != topo.needle_core else 0

            def crossing(z):
                return float(lay.split(z)[0][piece][0, 0]) - 1.0
        else:
            free = topo.free
            split = [i for i in range(len(free)) if free[i] == TAUT and toward == replace(
                topo, free=free[:i] + (TAUT, WRINKLED, TAUT) + free[i + 1:])]
            if not split:
                return None
            region = split[0] + 1

            def crossing(z):
                least = self._interior_least_hoop_tension(lay, z, region)
                return None if least is None else least[0]
            if crossing(raw.z) is None:
                return None
        first = raw.deformation + 0.5 * (other - raw.deformation)
        return self._secant_limit(raw, crossing, first, tol, max_iter,
                                  f"limit of {topo.describe()}")

    def _interior_least_hoop_tension(self, lay, z, region):
        """
        (T_c, psi) of the least plain hoop tension inside free region ``region`` (a local
        minimum, refined by a parabola through the finest samples), or None if it lies at
        the region's end.
        """
        ys, p = lay.split(z)
        iv = lay.intervals(p)
        xs, tcs = [], []
        fine = np.linspace(0.0, 1.0, 101)
        for r, y in enumerate(ys):
            if lay.region[r] != region:
                continue
            x, yf = _region_on(iv[r], y, fine)
            xs.append(x)
            tcs.append(self.law.tensions(yf[2], yf[0] / np.sin(x))[1])
        x, tc = np.concatenate(xs), np.concatenate(tcs)
        j = int(np.argmin(tc))
        if j == 0 or j == tc.size - 1:
            return None
        y0, y1, y2 = tc[j - 1: j + 2]
        curv = y0 - 2.0 * y1 + y2
        if not curv > 0.0:
            return float(y1), float(x[j])
        shift = (y0 - y2) / (2.0 * curv)            # in samples, |shift| <= 1/2
        return (float(y1 - (y2 - y0) ** 2 / (8.0 * curv)),
                float(x[j] + shift * (x[j + 1] - x[j])))

    def _secant_limit(self, raw, crossing, first, tol, max_iter, name):
        """The state of ``raw``'s layout where crossing(z) = 0, by the secant method in delta."""
        prob = self.problem(raw.layout)
        pts = [(raw.deformation, crossing(raw.z), raw.z)]
        d = first
        for _ in range(max_iter):
            zg = pts[-1][2]
            if len(pts) > 1:
                (d0, _, z0), (d1, _, z1) = pts[-2], pts[-1]
                zg = z1 + (d - d1) / (d1 - d0) * (z1 - z0)
            z, why, it, _, _ = prob.newton(zg, d)
            if z is None:
                return None
            g = crossing(z)
            if g is None:
                return None
            pts.append((d, g, z))
            if abs(g) < tol:
                return RawState(raw.layout, z, d, it, extra={"seed": name})
            (d0, g0, _), (d1, g1, _) = pts[-2], pts[-1]
            if g1 == g0:
                return None
            d = d1 - g1 * (d1 - d0) / (g1 - g0)
        return None

    @staticmethod
    def _predict(path, deformation):
        """
        Predictor at delta: the polynomial through the last (up to three) converged states
        of ``path``, each brought onto the last one's layout (the B-layer pieces are re-cut
        as delta falls; spectral interpolation), error O(h^3) with three.
        """
        b = path[-1]
        pts = [s for s in (_on_layout(s, b.layout) for s in path[-3:]) if s is not None]
        ds = [s.deformation for s in pts]
        if len(set(ds)) < len(ds):
            pts = [b]
        z = np.zeros_like(b.z)
        for i, si in enumerate(pts):          # Lagrange weights
            w = 1.0
            for j, sj in enumerate(pts):
                if j != i:
                    w *= (deformation - sj.deformation) / (si.deformation - sj.deformation)
            z += w * si.z
        return replace(b, z=z, deformation=deformation)

    def continue_to(self, deformation, start=None, *, max_step=0.1, min_step=2e-3):
        """
        State at delta by continuation from ``start`` (or the nearest known state); where
        the state leaves its topology, a new one is read off an element solution there.
        """
        if start is None:
            if not self.states:
                return self.cold_start(deformation)
            start = min(self.states, key=lambda s: abs(s.deformation - deformation))
        # a secant predictor through the nearest known state behind the start
        behind = sorted((s for s in self.states if s.layout.topology == start.layout.topology and
                         (s.deformation - start.deformation) * (deformation - start.deformation)
                         < 0), key=lambda s: abs(s.deformation - start.deformation))
        path = behind[:2][::-1] + [start]
        cur = start
        step = max_step
        switches = 0
        while abs(cur.deformation - deformation) > 1e-14:
            gap = deformation - cur.deformation
            # steps relative to delta: the state changes on the scale of delta itself
            step = min(step, max_step, RELATIVE_STEP * cur.deformation)
            d = deformation if abs(gap) <= step else cur.deformation + np.sign(gap) * step
            closing = self._band_closing(path, d)
            if closing is not None:
                at, band = closing
                if abs(at - cur.deformation) > 0.1 * abs(d - cur.deformation):
                    # a narrow band closes within the step: up to just before it first
                    d = cur.deformation + 0.9 * (at - cur.deformation)
                else:
                    # just before it: the state without the band, as far beyond it
                    beyond = at + (at - cur.deformation)
                    d_sw = (beyond if abs(beyond - cur.deformation) < abs(d - cur.deformation)
                            else d)
                    raw, _ = self._band_switch(cur, d_sw, "", only=band)
                    if raw is not None:
                        cur = raw
                        path = [cur]
                        continue
            raw, why = self.newton(self._predict(path, d), d)
            if raw is not None:
                cur = raw
                path = path[-2:] + [cur]
                step = min(max_step, 2.0 * step)
                continue
            # close in on the event (a topology change is continuous there), then switch
            if step > min(min_step, 0.02 * cur.deformation):
                # shorter than the step that failed (which may have been the remaining gap)
                step = min(step, abs(d - cur.deformation))
                step *= 0.25 if any(e in why for e in TOPOLOGY_EVENTS) else 0.5
                continue
            switches += 1
            if switches > MAX_SWITCHES:
                break
            raw, why2 = self._core_switch(cur, d, why)
            if raw is None:
                raw, why2 = self._contact_switch(cur, d, why)
            if raw is None:
                raw, why2 = self._band_switch(cur, d, why)
            if raw is None:
                raw, why2 = self.seed(d, near=cur)
            if raw is None:
                return None, f"continuation stopped at delta = {cur.deformation:g} ({why}); {why2}"
            cur = raw
            path = [cur]
            step = max(min_step, 0.5 * step)
        else:
            self.states.append(cur)
            return cur, "converged"
        return None, f"continuation stopped at delta = {cur.deformation:g}: {why}"

    def solve(self, deformation, *, initial=None, fields=True, samples=201):
        t0 = time.perf_counter()
        start = None
        if initial is not None:
            ws = getattr(initial, "diagnostics", {}).get("warm_start", {})
            start = ws.get("collocation") if isinstance(ws, dict) else None
        raw, why = self.continue_to(float(deformation), start)
        if raw is None:
            return failure(Formulation.TENSION_FIELD, SolveStatus.NO_SOLUTION,
                           f"collocation at delta = {deformation:g}: {why}", self.tip_ratio,
                           self.law, deformation=float(deformation),
                           solve_time_s=time.perf_counter() - t0)
        sol = to_solution(self.problem(raw.layout), raw, fields=fields, samples=samples)
        return sol.with_timing(time.perf_counter() - t0)
