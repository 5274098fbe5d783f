"""
The simulated cell the needle presses: the true force on the needle, and membrane breakage.

Stage frame (docs/architecture.md): the injection axis is z and the needle pierces by moving
towards -z, so the deformation is ``d = cell_top_z_m - tip_z_m`` (> 0 once in contact).

Velocity and acceleration are given along the injection direction (-z): positive while the
needle moves into the cell (a caller holding stage z components passes ``-v_z, -a_z``).

Rate law policy.  The paper's Eq. (27) is calibrated on injections at constant velocity (a = 0)
and at constant acceleration from rest (a >= 0, v the instantaneous velocity).  The cell is
therefore driven by the speed into the cell, ``max(v, 0)`` (a needle that is withdrawn unloads the
membrane and does not stiffen it), and by the acceleration only during a constant-acceleration
injection: the short ramp to a cruise velocity is not an accelerated injection, and feeding its
acceleration to Eq. (27) would make C1 jump by 1.6x when the ramp ends.  Callers pass the stage's
motion code to :func:`rate_law_acceleration`.  Negative accelerations are clipped at 0 (the law is
not calibrated there, and ``1 / (g1 + g2 a)`` has a pole).

Breakage.  The membrane breaks when the model's largest principal stress (next to the needle tip)
reaches its strength, and the strength of a viscoelastic membrane rises with the rate of
loading, as its stiffness does (the failure envelope of viscoelastic solids: loaded faster, they
break at a higher stress and a smaller strain).  The strength is tied to the same rate state as
the stiffness::

    sigma_b(v, a) = critical_stress_Pa * (C1(v, a) / strength_reference_c1_Pa) ** beta

- ``critical_stress_Pa``: the strength of a membrane whose C1 is ``strength_reference_c1_Pa``;
- ``strength_reference_c1_Pa``: that reference stiffness (default: the zebrafish preset's C1 at
  1 mm/s, 190 kPa);
- ``strength_rate_exponent`` (beta above): how the strength follows the stiffness.  beta = 0 is a
  fixed critical stress (the option of the earlier model); beta = 1 a fixed critical stretch
  (the stress at a given deformation scales with C1, so the membrane then breaks at one
  deformation whatever the rate).  In between, a faster injection breaks at a smaller
  deformation (the strength grows more slowly than the stress) and at a larger force (the force
  at breakage, C1 h r0 Phi(d), falls with d more slowly than the strength rises): both trends of
  the paper's Fig. 11.  With a fixed critical stress (beta = 0) the force at breakage falls with
  the speed instead (the peak stress grows more slowly with d than the force, about as d^2.5).
  For the zebrafish preset both trends hold for beta between about 0.15 and 1.

A rate-independent law (constant C1) gives a rate-independent strength, as it should.  The
defaults (:data:`DEFAULT_BREAK_DEFORMATION_M`, :data:`DEFAULT_STRENGTH_RATE_EXPONENT`) are
explained there.  After breakage the force relaxes exponentially (time constant
``relaxation_time_s``) to a residual ``post_puncture_force_fraction`` of the force at breakage,
while the needle stays in the cell; the cell stays broken until :meth:`SimulatedCell.reset`.  A
deformation beyond the model's reach (no equilibrium exists there) counts as breakage too, with
its own reason, so that the 1 kHz loop never fails on it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

from ..errors import ParameterError
from ..validation import finite, in_range, non_negative, positive
from ..motion.profiles import Motion, along_injection

#: The default puncture criterion, chosen as follows.  The paper gives its forces and deformations
#: at breakage only as curves (Fig. 9 and 11): forces in the uN range its PVDF sensor resolves
#: ("uN-mN"), deformations a large fraction of the embryo's radius (Fig. 12).  The calibration
#: point: the zebrafish preset (r0 = 500 um, h = 3 um, rho0 = 50 um, Mooney-Rivlin alpha = 0.2,
#: the paper's identified rate law, C1 = 190 kPa at 1 mm/s) injected at 1 mm/s breaks at
#: d = 220 um (0.44 r0, inside the 150-250 um window aimed at), which fixes critical_stress_Pa
#: (about 8.3e4 Pa with the default tension-field formulation, see
#: :func:`default_critical_stress_Pa`); 220 rather than 200 um keeps the weakest punctures of a
#: campaign (slow or gently accelerated runs, about 40 uN) some 18 times above the sensor's
#: 2.2 uN rms noise, as the earlier fixed-stress default did at 2 mm/s.  The exponent 0.3 lies
#: in the range that gives both trends of Fig. 11 (about 0.15 to 1) and makes both clear without
#: weakening the slow runs much: at 0.3 / 0.5 / 1 / 1.5 / 2 mm/s the preset breaks at about
#: 287 / 267 / 220 / 185 / 161 um and 45 / 47 / 53 / 59 / 63 uN.  (A fixed critical stress
#: calibrated at the same point: the deformation falls as steeply but the force falls too.)
DEFAULT_BREAK_DEFORMATION_M = 220e-6
DEFAULT_BREAK_VELOCITY_M_S = 1e-3
DEFAULT_STRENGTH_RATE_EXPONENT = 0.3


def default_strength_reference_c1_Pa() -> float:
    """The zebrafish preset's C1 at the calibration speed (1 mm/s, no acceleration) [Pa]."""
    from ..mechanics.rate_law import ZEBRAFISH

    return ZEBRAFISH.c1_Pa(DEFAULT_BREAK_VELOCITY_M_S * 1e3, 0.0)


#: Breakage reasons reported in :attr:`CellResponse.puncture_reason`.
REASON_CRITICAL_STRESS = "critical stress reached"
REASON_OUT_OF_REACH = "deformation beyond the model's reach"


@dataclass(frozen=True)
class CellResponse:
    true_force_N: float
    deformation_m: float        # d = cell_top_z_m - tip_z_m, clipped at 0
    c1_Pa: float                # the rate law's C1 at this sample's speed and acceleration
    # the model's largest membrane stress (0 out of contact or once broken)
    max_stress_Pa: float
    in_contact: bool
    punctured: bool
    puncture_reason: str = ""


def rate_law_acceleration(acceleration_m_s2: float, motion_code: int) -> float:
    """The acceleration Eq. (27) sees: the stage's in a constant-acceleration injection, else 0."""
    return float(acceleration_m_s2) if int(motion_code) == Motion.CONSTANT_ACCELERATION else 0.0


def injection_rate(velocity_m_s: float, acceleration_m_s2: float):
    """
    (speed into the cell, acceleration clipped at 0) fed to the rate law; see the module notes.
    """
    v = finite("velocity_m_s", velocity_m_s, "m/s")
    a = finite("acceleration_m_s2", acceleration_m_s2, "m/s^2")
    return max(v, 0.0), max(a, 0.0)


def critical_stress_for(model, deformation_m: float, velocity_m_s: float,
                        acceleration_m_s2: float = 0.0, strength_rate_exponent: float = 0.0,
                        strength_reference_c1_Pa: Optional[float] = None) -> float:
    """
    The ``critical_stress_Pa`` at which ``model`` breaks at ``deformation_m`` for this
    injection (with the strength law of the module notes; exponent 0: a fixed stress).
    """
    d = positive("deformation_m", deformation_m, "m")
    speed, acc = injection_rate(velocity_m_s, acceleration_m_s2)
    stress = float(model.max_stress_Pa(d, speed, acc))
    if strength_rate_exponent == 0.0:
        return stress
    ref = (default_strength_reference_c1_Pa() if strength_reference_c1_Pa is None
           else strength_reference_c1_Pa)
    return stress / (float(model.c1_Pa(speed, acc)) / ref) ** strength_rate_exponent


_DEFAULT_STRESS = {}


def default_critical_stress_Pa() -> float:
    """
    The default critical stress [Pa] (see :data:`DEFAULT_BREAK_DEFORMATION_M`), computed once
    from the zebrafish preset's master curve.
    """
    if "value" not in _DEFAULT_STRESS:
        from ..mechanics import CellModel

        model = CellModel.preset("zebrafish")
        _DEFAULT_STRESS["value"] = critical_stress_for(model, DEFAULT_BREAK_DEFORMATION_M,
                                                       DEFAULT_BREAK_VELOCITY_M_S)
    return _DEFAULT_STRESS["value"]


class SimulatedCell:
    """
    One cell under the needle (stateful: it remembers breakage).

    ``critical_stress_Pa = None`` takes :func:`default_critical_stress_Pa`,
    ``strength_reference_c1_Pa = None`` :func:`default_strength_reference_c1_Pa`; the strength
    law is in the module notes (``strength_rate_exponent = 0``: a fixed critical stress).
    """

    def __init__(self, model, cell_top_z_m: float, critical_stress_Pa: Optional[float] = None,
                 post_puncture_force_fraction: float = 0.1, relaxation_time_s: float = 0.005,
                 sample_period_s: float = 1e-3,
                 strength_rate_exponent: float = DEFAULT_STRENGTH_RATE_EXPONENT,
                 strength_reference_c1_Pa: Optional[float] = None):
        for attr in ("c1_Pa", "force_N", "max_stress_Pa", "max_deformation_m"):
            if not hasattr(model, attr):
                raise ParameterError(
                    "model", type(model).__name__, "", f"must be a CellModel (no {attr})"
                )
        self.model = model
        self.cell_top_z_m = finite("cell_top_z_m", cell_top_z_m, "m")
        if critical_stress_Pa is None:
            critical_stress_Pa = default_critical_stress_Pa()
        self.critical_stress_Pa = positive("critical_stress_Pa", critical_stress_Pa, "Pa")
        self.strength_rate_exponent = in_range("strength_rate_exponent", strength_rate_exponent,
                                               0.0, 2.0, "1")
        if strength_reference_c1_Pa is None:
            strength_reference_c1_Pa = default_strength_reference_c1_Pa()
        self.strength_reference_c1_Pa = positive("strength_reference_c1_Pa",
                                                 strength_reference_c1_Pa, "Pa")
        self.post_puncture_force_fraction = in_range("post_puncture_force_fraction",
                                                     post_puncture_force_fraction, 0.0, 1.0, "1")
        self.relaxation_time_s = non_negative("relaxation_time_s", relaxation_time_s, "s")
        self.sample_period_s = positive("sample_period_s", sample_period_s, "s")
        self._max_deformation_m = float(model.max_deformation_m)
        self.reset()

    def reset(self):
        """A new, intact cell (same position and parameters)."""
        self.punctured = False
        self.puncture_reason = ""
        self.puncture_deformation_m = math.nan
        self.puncture_force_N = math.nan
        self.puncture_time_s: Optional[float] = None
        self._clock_s = -self.sample_period_s

    def describe(self) -> dict:
        return {"cell_top_z_m": self.cell_top_z_m, "critical_stress_Pa": self.critical_stress_Pa,
                "strength_rate_exponent": self.strength_rate_exponent,
                "strength_reference_c1_Pa": self.strength_reference_c1_Pa,
                "post_puncture_force_fraction": self.post_puncture_force_fraction,
                "relaxation_time_s": self.relaxation_time_s}

    def strength_Pa(self, c1_Pa: float) -> float:
        """The membrane's strength [Pa] when its elastic coefficient is ``c1_Pa``."""
        if self.strength_rate_exponent == 0.0:
            return self.critical_stress_Pa
        return self.critical_stress_Pa * (c1_Pa / self.strength_reference_c1_Pa) \
            ** self.strength_rate_exponent

    def step_stage(self, tip_z_m: float, velocity_z_m_s: float, acceleration_z_m_s2: float,
                   motion: int, time_s: Optional[float] = None) -> CellResponse:
        """
        One sample from a needle state in the stage frame (z components, the motion code):
        :meth:`step` along the injection direction, with the acceleration Eq. (27) sees.
        """
        return self.step(tip_z_m, along_injection(velocity_z_m_s),
                         rate_law_acceleration(along_injection(acceleration_z_m_s2), motion),
                         time_s=time_s)

    def step(self, tip_z_m: float, velocity_m_s: float, acceleration_m_s2: float,
             time_s: Optional[float] = None) -> CellResponse:
        """
        One sample.

        ``tip_z_m``: needle tip z in the stage frame; ``velocity_m_s``, ``acceleration_m_s2``:
        along the injection direction (positive into the cell).  ``time_s`` (e.g. the
        needle-state stamp) times the post-puncture relaxation; without it the cell counts
        ``sample_period_s`` per call.
        """
        z = finite("tip_z_m", tip_z_m, "m")
        speed, acc = injection_rate(velocity_m_s, acceleration_m_s2)
        if time_s is None:
            self._clock_s += self.sample_period_s
            t = self._clock_s
        else:
            t = self._clock_s = finite("time_s", time_s, "s")
        c1 = self.model.c1_Pa(speed, acc)
        d = self.cell_top_z_m - z
        if d <= 0.0:
            return CellResponse(0.0, 0.0, c1, 0.0, False, self.punctured, self.puncture_reason)
        if self.punctured:
            return CellResponse(
                self._residual_force(t), d, c1, 0.0, True, True, self.puncture_reason
            )

        if d > self._max_deformation_m:
            # no equilibrium exists: the membrane cannot be held there, so it has broken
            force = float(self.model.force_N(self._max_deformation_m, speed, acc))
            self._break(t, d, force, f"{REASON_OUT_OF_REACH} ({self._max_deformation_m:.6g} m)")
            return CellResponse(force, d, c1, 0.0, True, True, self.puncture_reason)
        force = float(self.model.force_N(d, speed, acc))
        stress = float(self.model.max_stress_Pa(d, speed, acc))
        if stress >= self.strength_Pa(c1):
            self._break(t, d, force, REASON_CRITICAL_STRESS)
            return CellResponse(force, d, c1, stress, True, True, self.puncture_reason)
        return CellResponse(force, d, c1, stress, True, False, "")

    def _break(self, t, d, force, reason):
        self.punctured = True
        self.puncture_reason = reason
        self.puncture_deformation_m = d
        self.puncture_force_N = force
        self.puncture_time_s = t

    def _residual_force(self, t) -> float:
        f0, frac = self.puncture_force_N, self.post_puncture_force_fraction
        elapsed = max(t - self.puncture_time_s, 0.0)
        if self.relaxation_time_s == 0.0:
            return f0 * frac
        return f0 * (frac + (1.0 - frac) * math.exp(-elapsed / self.relaxation_time_s))
