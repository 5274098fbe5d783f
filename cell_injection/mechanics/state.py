"""
Result objects of the membrane solvers.

Solvers work in the dimensionless problem (lengths / r0, tensions / (C1 h), pressure /
(C1 h / r0), force / (C1 h r0), stresses / C1) and return a :class:`DimensionlessSolution`.
A solution at any C1 (and so at any injection speed) is a rescaling:
:meth:`DimensionlessSolution.to_si` costs no solve.
A failed solve is a solution with ``converged = False``, a :class:`SolveStatus` and a message;
it carries no result: force, pressure, angles, energy, residuals and fields are None (null in
JSON).  Only what was asked for (the requested deformation or psi_B) and the solve time remain.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field, replace
from typing import Optional

import numpy as np


class SolveStatus(enum.Enum):
    CONVERGED = "converged"
    MAX_ITERATIONS = "max_iterations"        # Newton or continuation did not meet the tolerance
    OUT_OF_REACH = "out_of_reach"            # beyond the model's reach (or the solver's)
    NO_SOLUTION = "no_solution"              # the formulation has no equilibrium there
    CONTACT_VIOLATED = "contact_violated"    # only with penetration / tensile contact
    SINGULAR = "singular"                    # a singular Jacobian or Hessian stopped the solve


class Formulation(str, enum.Enum):
    """Which mathematical problem produced a result."""

    #: The paper's multipoint ODE problem: tangential departure at B, kink allowed at E.
    PAPER = "paper"
    #: Energy minimum of the plain membrane (compression allowed): kinks wherever the energy wants.
    ENERGY = "energy"
    #: Energy minimum with the tension-field (wrinkling) relaxation of the strain energy.
    TENSION_FIELD = "tension-field"


@dataclass(frozen=True)
class WrinkleRegion:
    """
    A stretch of the meridian where one principal direction is compressed (a plain-membrane
    solution) or slack (a tension-field solution): where a real membrane wrinkles.
    """

    direction: str            # "meridional" or "hoop"
    psi_start_rad: float
    psi_end_rad: float
    rho_start: float          # dimensionless (or metres in an SI state)
    rho_end: float
    #: the most compressive stress the solution itself carries in that direction (/ C1, or Pa
    #: in SI): negative in a plain-membrane solution, ~0 in a tension-field one (relaxed)
    min_stress: float
    #: the largest wrinkling strain 1 - stretch / natural width in that direction: the
    #: fraction of length the wrinkles take up (dimensionless, > 0)
    max_wrinkle_strain: float = float("nan")


@dataclass(frozen=True)
class MeridianFields:
    """Distributions along the meridian, from the bottom pole A (psi = 0) to the top pole F."""

    psi_rad: np.ndarray
    rho: np.ndarray
    eta: np.ndarray
    stretch_m: np.ndarray
    stretch_c: np.ndarray
    tension_m: np.ndarray
    tension_c: np.ndarray
    stress_m: np.ndarray
    stress_c: np.ndarray
    region: np.ndarray        # "AB", "BE" (free membrane) or "EF" per sample


@dataclass(frozen=True)
class DimensionlessSolution:
    formulation: str
    converged: bool
    status: SolveStatus
    message: str
    tip_ratio: float           # rho0 / r0
    law: str                   # repr of the constitutive law
    deformation: Optional[float]       # d / r0 (the requested one in a failure, or None)
    force: Optional[float]             # F / (C1 h r0)
    pressure: Optional[float]          # P r0 / (C1 h)
    psi_b: Optional[float]             # (the requested one in a failure, or None)
    psi_c: Optional[float]
    psi_d: Optional[float]
    psi_e: Optional[float]
    contact_radius: Optional[float]    # rho_B / r0
    energy: Optional[float] = float("nan")            # U / (C1 h r0^2)
    residual: Optional[float] = float("nan")          # final residual of the solver's equations
    volume_error: Optional[float] = float("nan")      # (V - V0) / V0
    force_balance_error: Optional[float] = float("nan")  # |F_needle - F_substrate| / F
    iterations: int = 0
    solve_time_s: float = 0.0
    fields: Optional[MeridianFields] = None
    wrinkles: tuple = ()
    diagnostics: dict = field(default_factory=dict)

    def __post_init__(self):
        if not self.converged:
            carried = [k for k in RESULT_QUANTITIES if getattr(self, k) is not None]
            if carried or self.fields is not None or self.wrinkles:
                raise ValueError(f"a failed solution carries no result, got {carried}")

    def with_timing(self, seconds: float) -> "DimensionlessSolution":
        return replace(self, solve_time_s=seconds)

    def to_si(self, geometry, c1_Pa: float) -> "EquilibriumState":
        return EquilibriumState.from_dimensionless(self, geometry, c1_Pa)


#: the numbers a failed solution does not carry (None)
RESULT_QUANTITIES = ("force", "pressure", "psi_c", "psi_d", "psi_e", "contact_radius", "energy",
                     "residual", "volume_error", "force_balance_error")


def failure(formulation, status: SolveStatus, message: str, tip_ratio: float, law, *,
            deformation=None, psi_b=None, solve_time_s=0.0, iterations=0, diagnostics=None):
    """
    A typed failure: ``converged`` is False and no result is carried (None); ``deformation``
    and ``psi_b`` are the requested ones (None when not requested).
    """
    none = dict.fromkeys(RESULT_QUANTITIES)
    return DimensionlessSolution(formulation=str(getattr(formulation, "value", formulation)),
                                 converged=False, status=status, message=message,
                                 tip_ratio=tip_ratio, law=repr(law), deformation=deformation,
                                 psi_b=psi_b, solve_time_s=solve_time_s, iterations=iterations,
                                 diagnostics=dict(diagnostics or {}), **none)


def runs(mask):
    """(first, last) index of each contiguous run of True in ``mask``."""
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return []
    splits = np.flatnonzero(np.diff(idx) > 1)
    return list(zip(np.r_[idx[0], idx[splits + 1]], np.r_[idx[splits], idx[-1]]))


def wrinkle_strain(law, stretch, other):
    """
    1 - stretch / natural width(other): the fraction of length wrinkles take up (> 0 where
    the direction is compressed).
    """
    return 1.0 - np.asarray(stretch, float) / law.natural_width(np.asarray(other, float))


def find_wrinkles(law, fields, *, threshold=-1e-9):
    """
    Contiguous runs of the meridian (``MeridianFields``) where a principal stress is below
    ``threshold``: in a plain-membrane solution, the compressed stretches where a real membrane
    wrinkles, with their most compressive stress and largest wrinkling strain.
    """
    out = []
    lm, lc = fields.stretch_m, fields.stretch_c
    for direction, s, strain in (("meridional", fields.stress_m, wrinkle_strain(law, lm, lc)),
                                 ("hoop", fields.stress_c, wrinkle_strain(law, lc, lm))):
        for i0, i1 in runs(np.asarray(s) < threshold):
            out.append(WrinkleRegion(direction, float(fields.psi_rad[i0]),
                                     float(fields.psi_rad[i1]), float(fields.rho[i0]),
                                     float(fields.rho[i1]), float(np.min(s[i0:i1 + 1])),
                                     float(np.max(strain[i0:i1 + 1]))))
    return tuple(out)


def _scaled(value, scale):
    return None if value is None else value * scale


@dataclass(frozen=True)
class EquilibriumState:
    """One equilibrium state in SI units (what the CLI, the nodes and the analysis see)."""

    formulation: str
    converged: bool
    status: str
    message: str
    c1_Pa: float
    force_N: Optional[float]             # None (with every other result) when not converged
    deformation_m: Optional[float]
    pressure_Pa: Optional[float]
    psi_b_rad: Optional[float]
    psi_c_rad: Optional[float]
    psi_d_rad: Optional[float]
    psi_e_rad: Optional[float]
    contact_radius_m: Optional[float]
    strain_energy_J: Optional[float]
    residual: Optional[float]
    volume_error: Optional[float]
    force_balance_error: Optional[float]
    solve_time_s: float
    fields: Optional[MeridianFields]
    wrinkles: tuple

    @classmethod
    def from_dimensionless(cls, sol: DimensionlessSolution, geometry, c1_Pa: float):
        r0 = geometry.cell_radius_m
        t_scale = geometry.tension_scale_N_per_m(c1_Pa)
        f = sol.fields
        if f is not None:
            f = MeridianFields(psi_rad=f.psi_rad, rho=f.rho * r0, eta=f.eta * r0,
                               stretch_m=f.stretch_m, stretch_c=f.stretch_c,
                               tension_m=f.tension_m * t_scale, tension_c=f.tension_c * t_scale,
                               stress_m=f.stress_m * c1_Pa, stress_c=f.stress_c * c1_Pa,
                               region=f.region)
        wr = tuple(replace(w, rho_start=w.rho_start * r0, rho_end=w.rho_end * r0,
                           min_stress=w.min_stress * c1_Pa) for w in sol.wrinkles)
        return cls(formulation=sol.formulation, converged=sol.converged, status=sol.status.value,
                   message=sol.message, c1_Pa=c1_Pa,
                   force_N=_scaled(sol.force, geometry.force_scale_N(c1_Pa)),
                   deformation_m=_scaled(sol.deformation, r0),
                   pressure_Pa=_scaled(sol.pressure, geometry.pressure_scale_Pa(c1_Pa)),
                   psi_b_rad=sol.psi_b, psi_c_rad=sol.psi_c, psi_d_rad=sol.psi_d,
                   psi_e_rad=sol.psi_e, contact_radius_m=_scaled(sol.contact_radius, r0),
                   strain_energy_J=_scaled(sol.energy, t_scale * r0**2), residual=sol.residual,
                   volume_error=sol.volume_error, force_balance_error=sol.force_balance_error,
                   solve_time_s=sol.solve_time_s, fields=f, wrinkles=wr)

    def summary(self) -> dict:
        """Scalar results as a JSON-ready dict whose keys carry their units."""
        return {
            "formulation": self.formulation, "converged": self.converged, "status": self.status,
            "message": self.message, "c1_Pa": self.c1_Pa, "force_N": self.force_N,
            "deformation_m": self.deformation_m, "pressure_Pa": self.pressure_Pa,
            "psi_b_rad": self.psi_b_rad, "psi_c_rad": self.psi_c_rad, "psi_d_rad": self.psi_d_rad,
            "psi_e_rad": self.psi_e_rad, "contact_radius_m": self.contact_radius_m,
            "strain_energy_J": self.strain_energy_J, "residual": self.residual,
            "volume_error": self.volume_error, "force_balance_error": self.force_balance_error,
            "solve_time_s": self.solve_time_s,
            "wrinkles": [{"direction": w.direction, "psi_start_rad": w.psi_start_rad,
                          "psi_end_rad": w.psi_end_rad, "rho_start_m": w.rho_start,
                          "rho_end_m": w.rho_end, "min_stress_Pa": w.min_stress,
                          "max_wrinkle_strain": w.max_wrinkle_strain}
                         for w in self.wrinkles],
        }
