"""
Collocation solver of the paper's multipoint boundary-value problem (formulation "paper").

The three regions of the meridian (substrate disc A-B, free membrane B-E, needle disc E-F) are
mapped onto t in [0, 1] and solved together as one boundary-value problem by scipy's
4th-order collocation (``solve_bvp``) with the turning-point angles psi_B, psi_E and the
pressure P as unknown parameters.  This replaces the paper's nested single shooting
(Algorithm 1), which is violently ill-conditioned (see :mod:`baseline`).

State y = [u_A, lm_A | rho, eta, phi, lm, V | u_F, lm_F]; conditions (paper Eqs. (32)-(42)):

- poles A and F regular: lm = u there (Eqs. 32, 40);
- at B: rho, lm continuous (so both tensions are), eta = 0, tangential departure phi = 0
  (Eq. 33: omega = lm), V = 0;
- at E: rho = rho0 on both sides (Eq. 39), lm continuous (the frictionless edge transmits T_m),
  eta = eta_needle = 2 - delta (Eq. 30), V = V0 (Eq. 42).  phi is free at E: the free membrane
  may meet the needle edge at an angle (a kink carried by a line force of the edge).

The undeformed sphere is a singular point (all tensions vanish), so a state is never started
from it.  The first state is reached by continuation from an inflated sphere lightly touched by
the needle (a regular problem with positive tensions), through a deeper deformation, then to
the unstretched cell volume; further states are continued in delta from the nearest solved one.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from dataclasses import asdict, dataclass

import numpy as np

from ..errors import ParameterError
from ..validation import in_range
from .constitutive import MembraneLaw
from .ode_equations import flat_rhs, free_rhs
from .state import (DimensionlessSolution, Formulation, MeridianFields, SolveStatus, failure,
                    find_wrinkles)

V0 = 4.0 * np.pi / 3.0
#: continuing towards smaller delta stops when T_m(B) / (C1 h) falls below this: the
#: formulation ends where it reaches zero, and the collocation mesh explodes on the way
TM_B_FLOOR = 2e-4
#: nodes of the mesh a warm start begins from
COARSE_NODES = 240
#: collocation tolerance on the continuation path; the requested state is refined to ``tol``
PATH_TOL = 1e-6
#: node budget while the domain of the formulation is mapped: near its lower end the mesh
#: explodes (T_m(B) -> 0), and a step that needs more nodes than this is a step outside it
DOMAIN_MAX_NODES = 4000
#: bump when the domain computation changes (invalidates the cached domains on disk)
DOMAIN_VERSION = 3     # 2: the file holds its spec; 3: the plain-energy start (wide tips)
_DOMAINS: dict = {}


@dataclass(frozen=True)
class PaperDomain:
    """
    Where the paper's formulation has states for one cell (computed once per geometry).

    ``delta_min`` .. ``delta_max`` and ``psi_b_min`` .. ``psi_b_max`` are the extreme states
    the continuation reached (continuation steps down to 2e-3 in delta).  At the lower end the
    meridional tension at B, needed by the tangential departure of Eq. (33), falls to zero;
    ``delta_zero_tension`` is where a power law T_m(B) = c (delta - delta_0)^k through the three
    lowest states puts that zero (NaN when the fit fails).  The upper end is ``upper_reason``.
    ``first_state`` says how the continuation started: "inflated sphere" (deflated and pressed)
    or "plain-energy minimum" (a moving-edge minimum of the plain membrane, whose stationarity
    conditions are this formulation's equations, as the collocation's initial guess).
    """

    tip_ratio: float
    law: str
    delta_min: float
    delta_max: float
    psi_b_min: float
    psi_b_max: float
    tension_m_at_b_min: float
    delta_zero_tension: float
    upper_reason: str
    first_state: str = ""

    @property
    def empty(self) -> bool:
        return not math.isfinite(self.delta_min)

    def describe(self) -> str:
        if self.empty:
            return (f"the paper's formulation (rho0/r0 = {self.tip_ratio:g}, {self.law}) has no "
                    f"state found: {self.upper_reason}")
        zero = ("" if not math.isfinite(self.delta_zero_tension) else
                f", extrapolating to 0 at delta = {self.delta_zero_tension:.4g}")
        return (f"the paper's formulation (rho0/r0 = {self.tip_ratio:g}, {self.law}) has states "
                f"for delta = d/r0 in [{self.delta_min:.4g}, {self.delta_max:.4g}] "
                f"(psi_B in [{self.psi_b_min:.4g}, {self.psi_b_max:.4g}] rad); at its lower end "
                f"T_m at B has fallen to {self.tension_m_at_b_min:.2g} C1 h{zero} (the tangential "
                f"departure of Eq. (33) needs a positive tension); above it: {self.upper_reason}"
                + (f"; first state from the {self.first_state}" if self.first_state else ""))


def zero_of_power_law(x, y):
    """x0 of y = c (x - x0)^k through three points (x ascending, y > 0 increasing), or NaN."""
    from scipy.optimize import brentq

    x = np.asarray(x, float)
    ly = np.log(np.asarray(y, float))

    def mismatch(x0):
        k1 = (ly[1] - ly[0]) / math.log((x[1] - x0) / (x[0] - x0))
        k2 = (ly[2] - ly[1]) / math.log((x[2] - x[0] + x[0] - x0) / (x[1] - x0))
        return k1 - k2

    lo, hi = x[0] - 10.0 * (x[2] - x[0]), x[0] - 1e-9 * max(1.0, abs(x[0]))
    try:
        if mismatch(lo) * mismatch(hi) > 0:
            return float("nan")
        return float(brentq(mismatch, lo, hi, xtol=1e-12))
    except (ValueError, ZeroDivisionError, FloatingPointError):
        return float("nan")


@dataclass
class RawState:
    """A converged collocation solution (kept for warm starts)."""

    x: np.ndarray
    y: np.ndarray
    p: np.ndarray           # (P, psi_B, psi_E)
    deformation: float      # 2 - eta_E
    volume_ratio: float
    sol: object             # scipy's dense output


def _system(law, tip_ratio, needle_height=None, psi_b=None, volume_ratio=1.0):
    """fun and bc for solve_bvp.  Exactly one of needle_height (delta given) or psi_b is set."""
    fixed_psi_b = psi_b

    def unpack(p):
        if fixed_psi_b is None:
            return p[0], p[1], p[2]
        return p[0], fixed_psi_b, p[1]

    def fun(t, y, p):
        pressure, pb, pe = unpack(p)
        d1 = flat_rhs(law, pb * t, y[0], y[1])
        d2 = free_rhs(law, pb + (pe - pb) * t, y[2], y[3], y[4], y[5], pressure)
        d3 = flat_rhs(law, (np.pi - pe) * t, y[7], y[8])
        return np.vstack([pb * d1[0], pb * d1[1]] + [(pe - pb) * q for q in d2]
                         + [(np.pi - pe) * d3[0], (np.pi - pe) * d3[1]])

    def bc(ya, yb, p):
        _, pb, pe = unpack(p)
        res = [ya[1] - ya[0], ya[8] - ya[7],
               ya[2] - yb[0] * np.sin(pb), ya[5] - yb[1], ya[3], ya[4], ya[6],
               yb[2] - tip_ratio, yb[7] * np.sin(np.pi - pe) - tip_ratio, yb[8] - yb[5],
               yb[6] - volume_ratio * V0]
        if fixed_psi_b is None:
            res.append(yb[3] - needle_height)
        return np.array(res)

    return fun, bc


def _inflated_guess(law, tip_ratio, stretch=1.05, gap=0.02, n=300):
    """An inflated sphere of radius ``stretch`` touched by substrate and needle (gap below 2L)."""
    psb = np.sqrt(gap / stretch)
    cap = max(tip_ratio, np.sqrt(gap * stretch))
    pse = np.pi - np.arcsin(min(cap / stretch, 0.9))
    t = np.linspace(0.0, 1.0, n)
    psi = psb + (pse - psb) * t
    rho = stretch * np.sin(psi)
    eta = stretch * (np.cos(psb) - np.cos(psi))
    vol = np.concatenate([[0.0], np.cumsum(np.pi * rho[:-1] ** 2 * np.diff(eta))])
    one = np.full_like(t, stretch)
    y = np.vstack([one, one, rho, eta, psi, one, vol, one, one])
    p = np.array([law.equibiaxial_pressure(stretch), psb, pse])
    return t, y, p


def _guess_from_energy(sol, n=400):
    """
    (t, y, p) for :func:`_system` from a plain-energy state (its nodes on the reference angle
    psi): the discs' hoop stretch and meridional stretch, the free membrane's shape, angle,
    stretch and enclosed volume, sampled on each region's own parameter t.
    """
    g = sol.diagnostics
    psi, rho, eta = (np.asarray(g[k], float) for k in ("nodes_psi", "nodes_rho", "nodes_eta"))
    pb, pe = sol.psi_b, sol.psi_e
    t = np.linspace(0.0, 1.0, n)

    def disc(chi, r):
        lm = np.gradient(r, chi)
        u = np.empty_like(r)
        u[1:] = r[1:] / np.sin(chi[1:])
        u[0] = lm[0]                           # the pole: u = lm
        return u, lm

    u_a, lm_a = disc(pb * t, np.interp(pb * t, psi, rho))
    q = pb + (pe - pb) * t
    r, e = np.interp(q, psi, rho), np.interp(q, psi, eta)
    dr, de = np.gradient(r, q), np.gradient(e, q)
    vol = np.concatenate([[0.0], np.cumsum(np.pi * (0.5 * (r[1:] + r[:-1])) ** 2 * np.diff(e))])
    chi_f = (np.pi - pe) * t
    u_f, lm_f = disc(chi_f, np.interp(np.pi - chi_f, psi, rho))
    y = np.vstack([u_a, lm_a, r, e, np.unwrap(np.arctan2(de, dr)), np.hypot(dr, de), vol,
                   u_f, lm_f])
    return t, y, np.array([sol.pressure, pb, pe])


class PaperSolver:
    """
    Solves the paper's formulation for one cell (tip ratio rho0/r0 and constitutive law).

    Keeps every converged state so that a new request is continued from the nearest one.
    """

    def __init__(self, tip_ratio: float, law: MembraneLaw, *, tol: float = 1e-6,
                 max_nodes: int = 20000):
        self.tip_ratio = in_range("tip_ratio", tip_ratio, 0.0, 1.0, "1", lo_open=True,
                                  hi_open=True)
        if not isinstance(law, MembraneLaw):
            raise ParameterError("law", law, "", "must be a MembraneLaw instance")
        self.law = law
        self.tol = tol
        self.max_nodes = max_nodes
        self._states: list[RawState] = []
        self.first_state = ""            # how the first state was found (see _nearest)

    # --- core -----------------------------------------------------------------------------
    def _bvp(self, guess: RawState | tuple, *, needle_height=None, psi_b=None, volume_ratio=1.0,
             tol=None):
        # imported here: a request answered from the domain (no solve) needs no scipy.integrate
        from scipy.integrate import solve_bvp

        fun, bc = _system(self.law, self.tip_ratio, needle_height, psi_b, volume_ratio)
        tol = tol or max(self.tol, PATH_TOL)
        if isinstance(guess, RawState):
            # solve_bvp only ever adds nodes: restart from a coarse mesh with the same node
            # density, so a long continuation does not drag thousands of nodes along
            m = min(guess.x.size, COARSE_NODES)
            x = np.interp(np.linspace(0.0, 1.0, m), np.linspace(0.0, 1.0, guess.x.size), guess.x)
            y, p = guess.sol(x), guess.p
        else:
            x, y, p = guess
        p = np.asarray(p, dtype=float)
        if psi_b is not None:
            p = np.array([p[0], p[2]])
        with np.errstate(all="ignore"):
            sol = solve_bvp(fun, bc, x, y, p=p, tol=tol, max_nodes=self.max_nodes)
        if sol.status != 0 or not np.all(np.isfinite(sol.y)):
            return None, sol.message
        pfull = sol.p if psi_b is None else np.array([sol.p[0], psi_b, sol.p[1]])
        raw = RawState(sol.x, sol.y, pfull, 2.0 - sol.y[3, -1], volume_ratio, sol.sol)
        ok, why = self._admissible(raw)
        if not ok:
            return None, why
        return raw, "converged"

    def _admissible(self, raw: RawState):
        """Physical admissibility of a collocation solution (the formulation's own assumptions)."""
        pressure, pb, pe = raw.p
        if not (0.0 < pb < pe < np.pi):
            return False, f"turning points out of order: psi_B = {pb:.4g}, psi_E = {pe:.4g} rad"
        if pressure <= 0.0:
            return False, f"non-positive pressure P = {pressure:.3g}: the disc contacts would pull"
        if np.any(raw.y[[0, 1, 5, 7, 8]] <= 0.0) or np.any(raw.y[2] <= 0.0):
            return False, "non-positive stretch or radius"
        tm_b, _ = self.law.tensions(raw.y[5, 0], raw.y[2, 0] / np.sin(pb))
        if tm_b <= 0.0:
            return False, ("meridional tension at B is not positive: tangential departure "
                           "impossible")
        eta = raw.y[3]
        if np.any(eta[1:] < -1e-9):
            return False, "the free membrane penetrates the substrate"
        inside = (raw.y[2] < self.tip_ratio - 1e-9) & (eta > eta[-1] + 1e-9)
        if np.any(inside):
            return False, "the free membrane penetrates the needle"
        return True, ""

    def _first_state(self, anchor_deformation=0.3):
        """Continuation from an inflated sphere to an unstretched cell at anchor_deformation."""
        gap = 0.02
        guess = _inflated_guess(self.law, self.tip_ratio, 1.05, gap)
        raw, why = self._bvp(guess, needle_height=2 * 1.05 - gap, volume_ratio=1.05**3)
        if raw is None:
            return None, f"inflated start failed: {why}"
        mid_ratio = 1.016
        for vr in np.linspace(1.05**3, mid_ratio, 10)[1:]:
            raw, why = self._bvp(raw, needle_height=2 * vr ** (1 / 3) - gap, volume_ratio=vr)
            if raw is None:
                return None, f"deflation failed at volume ratio {vr:.4f}: {why}"
        top = 2 * mid_ratio ** (1 / 3)
        for e in np.linspace(gap, anchor_deformation + (top - 2.0), 16)[1:]:
            raw, why = self._bvp(raw, needle_height=top - e, volume_ratio=mid_ratio)
            if raw is None:
                return None, f"deepening failed at gap {e:.4f}: {why}"
        h = raw.y[3, -1]
        for vr in np.linspace(mid_ratio, 1.0, 9)[1:]:
            raw, why = self._bvp(raw, needle_height=h, volume_ratio=vr)
            if raw is None:
                return None, f"relaxing to the unstretched volume failed at {vr:.4f}: {why}"
        return raw, "converged"

    def _energy_start(self, anchor_deformation):
        """
        A first state from the plain membrane's energy minimum at anchor_deformation: where
        its contact edge B moves (not node-wise) and the needle holds it at the edge, the
        minimum satisfies this formulation's equations, and collocation from it converges to
        this formulation's own state.
        """
        from .variational import solve_energy

        e = solve_energy(self.tip_ratio, self.law, anchor_deformation, tension_field=False)
        where = f"plain-energy start at delta = {anchor_deformation:g}"
        if not e.converged:
            return None, f"{where} failed: {e.message}"
        contact = (e.diagnostics.get("substrate_contact"), e.diagnostics.get("needle_contact"))
        if contact != ("moving edge B", "edge"):
            return None, f"{where}: the minimum's contact is {contact}, not this formulation's"
        raw, why = self._bvp(_guess_from_energy(e), needle_height=2.0 - anchor_deformation)
        if raw is None:
            return None, f"{where}: collocation from it failed: {why}"
        return raw, "converged"

    def _nearest(self, deformation):
        if not self._states:
            # the formulation has no state at small delta (T_m at B vanishes there), so the
            # first state is sought deep, where the tension at B is clearly positive: from an
            # inflated sphere, else (wide or very narrow tips, where that start fails) from the
            # plain membrane's energy minimum
            whys = []
            for start, how in ((self._first_state, "inflated sphere"),
                               (self._energy_start, "plain-energy minimum")):
                for anchor in (0.45, 0.6, 0.8):
                    raw, why = start(anchor)
                    if raw is not None:
                        break
                if raw is not None:
                    self.first_state = how
                    break
                whys.append(why)
            if raw is None:
                return None, f"no first state of the paper's formulation found: {'; '.join(whys)}"
            self._states.append(raw)
        return min(self._states, key=lambda s: abs(s.deformation - deformation)), ""

    def continue_to(self, deformation: float, *, max_step: float = 0.05, min_step: float = 2e-3):
        """Raw state at the given delta, continued from the nearest known state."""
        start, why = self._nearest(deformation)
        if start is None:
            return None, why
        current = start
        step = max_step
        while abs(current.deformation - deformation) > 1e-12:
            tm_b = self.law.tensions(current.y[5, 0], current.y[2, 0] / np.sin(current.p[1]))[0]
            if deformation < current.deformation and tm_b < TM_B_FLOOR:
                return None, (f"no state below delta = {current.deformation:.6g}: T_m at B has "
                              f"fallen to {tm_b:.3g} C1 h there, and the tangential departure of "
                              f"Eq. (33) needs a positive tension")
            gap = deformation - current.deformation
            trial_d = current.deformation + np.clip(gap, -step, step)
            raw, why = self._bvp(current, needle_height=2.0 - trial_d)
            if raw is None:
                step /= 2.0
                if step < min_step:
                    tm_b = self.to_solution(current, fields=False).diagnostics["tension_m_at_B"]
                    return None, (f"continuation stalled at delta = {current.deformation:.6g} "
                                  f"towards {deformation:.6g} (T_m at B has fallen to {tm_b:.3g} "
                                  f"C1 h: the tangential departure of Eq. (33) needs a positive "
                                  f"tension there): {why}")
                continue
            current = raw
            self._states.append(raw)
            step = min(max_step, step * 1.5)
        return self._refine(current, needle_height=2.0 - deformation)

    def _refine(self, raw, **target):
        if self.tol >= PATH_TOL:
            return raw, "converged"
        fine, why = self._bvp(raw, tol=self.tol, **target)
        if fine is None:
            return None, f"refinement to tol = {self.tol:g} failed: {why}"
        return fine, "converged"

    # --- domain -----------------------------------------------------------------------------
    def _domain_spec(self):
        """What a domain depends on (the disk cache file holds it and is read only if equal)."""
        return {"tip_ratio": self.tip_ratio, "law": repr(self.law), "tol": self.tol,
                "version": DOMAIN_VERSION}

    def _domain_key(self):
        spec = self._domain_spec()
        return hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:20]

    def domain(self) -> PaperDomain:
        """
        The formulation's domain for this cell: from memory, the disk cache (next to the
        master curves, ``paper-domain-<key>.json``: written atomically, read only when the
        geometry, law, tolerance and :data:`DOMAIN_VERSION` it was computed for are this
        solver's) or computed once by continuation down and up from a first state (``empty``
        when not even a first state exists).
        """
        if getattr(self, "_domain", None) is not None:
            return self._domain
        key = self._domain_key()
        dom = _DOMAINS.get(key)
        path = None
        if dom is None:
            from .model import cache_dir

            folder = cache_dir()
            path = folder / f"paper-domain-{key}.json" if folder else None
            dom = self._read_domain(path)
        if dom is None:
            dom = self._map_domain()
            if path is not None:
                try:
                    path.parent.mkdir(parents=True, exist_ok=True)
                    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
                    tmp.write_text(json.dumps({"spec": self._domain_spec(),
                                               "domain": asdict(dom)}))
                    os.replace(tmp, path)
                except OSError:
                    pass                    # a read-only cache only costs a new mapping
        _DOMAINS[key] = dom
        self._domain = dom
        return dom

    def _read_domain(self, path):
        """The cached domain at path if it was computed for this solver's spec, else None."""
        if path is None or not path.is_file():
            return None
        try:
            stored = json.loads(path.read_text())
            if stored.get("spec") != self._domain_spec():
                return None                 # another version, geometry or law: recomputed
            return PaperDomain(**stored["domain"])
        except (OSError, ValueError, TypeError, KeyError, AttributeError):
            return None                     # a damaged cache file is recomputed

    def _map_domain(self) -> PaperDomain:
        budget, self.max_nodes = self.max_nodes, min(self.max_nodes, DOMAIN_MAX_NODES)
        try:
            start, why = self._nearest(0.45)
            if start is None:
                nan = float("nan")
                return PaperDomain(self.tip_ratio, repr(self.law), nan, nan, nan, nan, nan, nan,
                                   why)
            self.continue_to(1e-3)
            _, upper = self.continue_to(1.99)
        finally:
            self.max_nodes = budget
        states = sorted(self._states, key=lambda r: r.deformation)
        low = states[:3]
        tm = [self._tension_at_b(r) for r in low]
        zero = (zero_of_power_law([r.deformation for r in low], tm)
                if len(low) == 3 and np.all(np.diff(tm) > 0) else float("nan"))
        top = states[-1].deformation
        reason = (f"{upper.rsplit('): ', 1)[-1]} (continuation from delta = {top:.4g} upward)"
                  if upper != "converged" else "not mapped beyond delta = 1.99")
        return PaperDomain(self.tip_ratio, repr(self.law), float(states[0].deformation),
                           float(states[-1].deformation), float(min(r.p[1] for r in states)),
                           float(max(r.p[1] for r in states)), float(tm[0]), zero, reason,
                           self.first_state)

    def _tension_at_b(self, raw):
        return float(self.law.tensions(raw.y[5, 0], raw.y[2, 0] / np.sin(raw.p[1]))[0])

    def _outside(self, deformation, psi_b):
        """A typed failure for a request outside the domain (no solve), or None."""
        dom = self.domain()
        slack = 1e-9
        if dom.empty:
            why, status = "no state", SolveStatus.NO_SOLUTION
        elif deformation is not None:
            if deformation < dom.delta_min - slack:
                why, status = f"no state at delta = {deformation:g}", SolveStatus.NO_SOLUTION
            elif deformation > dom.delta_max + slack:
                why, status = f"delta = {deformation:g} is beyond the reach", \
                    SolveStatus.OUT_OF_REACH
            else:
                return None
        elif not dom.psi_b_min - slack <= psi_b <= dom.psi_b_max + slack:
            why, status = f"no state with psi_B = {psi_b:g} rad", SolveStatus.NO_SOLUTION
        else:
            return None
        return failure(Formulation.PAPER, status, f"{why}: {dom.describe()}", self.tip_ratio,
                       self.law, deformation=deformation, psi_b=psi_b,
                       diagnostics={"domain": asdict(dom)})

    # --- public ---------------------------------------------------------------------------
    def solve(self, deformation: float | None = None, *, psi_b: float | None = None,
              fields: bool = True, samples: int = 201) -> DimensionlessSolution:
        """
        One state; a request outside the formulation's domain (:meth:`domain`, computed once
        per cell) is answered at once, with the domain in the message.
        """
        t0 = time.perf_counter()
        if (deformation is None) == (psi_b is None):
            raise ParameterError("deformation", deformation, "r0",
                                 "give exactly one of deformation or psi_b")
        if psi_b is not None:
            psi_b = in_range("psi_b", psi_b, 0.0, np.pi / 2, "rad", lo_open=True, hi_open=True)
        else:
            deformation = in_range("deformation", deformation, 0.0, 2.0, "r0", lo_open=True,
                                   hi_open=True)
        outside = self._outside(deformation, psi_b)
        if outside is not None:
            return outside.with_timing(time.perf_counter() - t0)
        if psi_b is not None:
            raw, why = self._solve_psi_b(psi_b)
        else:
            raw, why = self.continue_to(deformation)
        if raw is None:
            return failure(Formulation.PAPER, SolveStatus.NO_SOLUTION, why, self.tip_ratio,
                           self.law, deformation=deformation, psi_b=psi_b,
                           solve_time_s=time.perf_counter() - t0)
        out = self.to_solution(raw, fields=fields, samples=samples)
        return out.with_timing(time.perf_counter() - t0)

    def _solve_psi_b(self, psi_b):
        """
        psi_B prescribed: continue in delta to the nearest state, then free the needle
        height.
        """
        if not self._states:
            start, why = self._nearest(0.3)
            if start is None:
                return None, why
        start = min(self._states, key=lambda s: abs(s.p[1] - psi_b))
        current = start
        step = 0.02
        while abs(current.p[1] - psi_b) > 1e-12:
            target = current.p[1] + np.clip(psi_b - current.p[1], -step, step)
            raw, why = self._bvp(current, psi_b=target)
            if raw is None:
                step /= 2
                if step < 1e-5:
                    return None, f"no state of the paper's formulation with psi_B = " \
                                 f"{psi_b:.6g} rad " \
                                 f"(continuation stalled at {current.p[1]:.6g}): {why}"
                continue
            current = raw
            self._states.append(raw)
            step = min(0.05, step * 1.5)
        return self._refine(current, psi_b=psi_b)

    def to_solution(self, raw: RawState, *, fields=True, samples=201) -> DimensionlessSolution:
        from scipy.integrate import simpson

        law = self.law
        pressure, pb, pe = raw.p
        yb, ye = raw.y[:, 0], raw.y[:, -1]
        rho_b = yb[2]
        force = pressure * np.pi * rho_b**2                                   # Eq. (31)
        tm_e, _ = law.tensions(ye[5], ye[2] / np.sin(pe))
        force_needle = pressure * np.pi * ye[2] ** 2 - 2 * np.pi * ye[2] * tm_e * np.sin(ye[4])
        tm_b, tc_b = law.tensions(yb[5], yb[2] / np.sin(pb))
        # turning points of the free membrane on the dense output
        t = np.linspace(0.0, 1.0, 4001)
        dense = raw.sol(t)
        psi_free = pb + (pe - pb) * t
        psi_c = (float(np.interp(np.pi / 2, dense[4], psi_free))
                 if dense[4].max() > np.pi / 2 else np.nan)
        psi_d = float(psi_free[np.argmax(dense[3])])
        # independent volume check: Simpson on the dense shape
        # eta' from the stretch and angle (eta' = lm sin phi), not from the volume state
        vol = simpson(np.pi * dense[2] ** 2 * dense[5] * np.sin(dense[4]) * (pe - pb), x=t)
        fobj = self._fields(raw, samples) if fields else None
        wr = find_wrinkles(law, fobj) if fields else ()
        return DimensionlessSolution(
            formulation=Formulation.PAPER.value, converged=True, status=SolveStatus.CONVERGED,
            message="converged", tip_ratio=self.tip_ratio, law=repr(law),
            deformation=float(raw.deformation), force=float(force), pressure=float(pressure),
            psi_b=float(pb), psi_c=psi_c, psi_d=psi_d, psi_e=float(pe),
            contact_radius=float(rho_b), energy=float(self.strain_energy(raw)),
            residual=float(np.max(np.abs(self._bc_residual(raw)))),
            volume_error=float(vol / V0 - 1.0),
            force_balance_error=float(abs(force_needle - force) / force),
            fields=fobj, wrinkles=wr,
            diagnostics={"tension_m_at_B": float(tm_b), "tension_c_at_B": float(tc_b),
                         "stretch_A": float(raw.sol(0.0)[0]), "stretch_F": float(raw.sol(0.0)[7]),
                         "phi_E_rad": float(ye[4]), "kink_angle_E_rad": float(ye[4] - np.pi),
                         "crest_height": float(dense[3].max()), "needle_height": float(ye[3]),
                         "force_needle": float(force_needle), "nodes": int(raw.x.size)})

    def _bc_residual(self, raw):
        _, bc = _system(self.law, self.tip_ratio, 2.0 - raw.deformation, None, raw.volume_ratio)
        return bc(raw.y[:, 0], raw.y[:, -1], raw.p)

    def _fields(self, raw, samples):
        pressure, pb, pe = raw.p
        n_disc = max(samples // 6, 8)
        n_free = max(samples - 2 * n_disc, 16)
        tA = np.linspace(0.0, 1.0, n_disc, endpoint=False)
        tB = np.linspace(0.0, 1.0, n_free)
        tF = np.linspace(1.0, 0.0, n_disc + 1)[1:]
        yA, yB, yF = raw.sol(tA), raw.sol(tB), raw.sol(tF)
        psi = np.concatenate([pb * tA, pb + (pe - pb) * tB, np.pi - (np.pi - pe) * tF])
        rho = np.concatenate([yA[0] * np.sin(pb * tA), yB[2], yF[7] * np.sin((np.pi - pe) * tF)])
        eta = np.concatenate([np.zeros_like(tA), yB[3], np.full_like(tF, yB[3, -1])])
        lm = np.concatenate([yA[1], yB[5], yF[8]])
        lc = np.concatenate([yA[0], yB[2] / np.sin(psi[n_disc:n_disc + n_free]), yF[7]])
        tm, tc = self.law.tensions(lm, lc)
        sm, sc = self.law.stresses(lm, lc)
        region = np.array(["AB"] * n_disc + ["BE"] * n_free + ["EF"] * n_disc)
        return MeridianFields(psi, rho, eta, lm, lc, tm, tc, sm, sc, region)

    def strain_energy(self, raw, n=4001):
        """U / (C1 h r0^2): integral of w over the reference sphere, by Simpson per region."""
        from scipy.integrate import simpson

        pressure, pb, pe = raw.p
        t = np.linspace(0.0, 1.0, n)
        y = raw.sol(t)
        total = 0.0
        for psi, lm, lc, scale in (
                (pb * t, y[1], y[0], pb),
                (pb + (pe - pb) * t, y[5], y[2] / np.sin(pb + (pe - pb) * t), pe - pb),
                (np.pi - (np.pi - pe) * t, y[8], y[7], np.pi - pe)):
            total += scale * simpson(2 * np.pi * np.sin(psi) * self.law.w(lm, lc), x=t)
        return total
