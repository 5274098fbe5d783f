"""The paper's Fig. 5 and Fig. 6 panels, drawn from the package's own solutions."""

from __future__ import annotations

import numpy as np

from .formulations import DEFAULT_FORMULATION


def deformation_at_psi_b(curve, psi_b):
    """delta whose substrate contact edge sits at psi_B, from the master curve's table."""
    pb = curve.psi_b_table
    if pb is None or not (pb[0] <= psi_b <= pb[-1]):
        return None
    return float(np.interp(psi_b, pb, curve.delta))


def paper_figures(model, path, velocities_mm_s=(0.2, 0.6, 1.0)):
    from .model import CellModel

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curve = model.master_curve
    r0 = model.geometry.cell_radius_m
    fig, ax = plt.subplots(2, 3, figsize=(15, 9))
    # (Fig. 5a) deformed shapes at several psi_B, v = 1 mm/s
    for pb in (0.2, 0.3, 0.4, 0.5, 0.6):
        delta = deformation_at_psi_b(curve, pb)
        if delta is None:
            continue
        s = model.solve(deformation_m=delta * r0, velocity_m_s=1e-3)
        if s.converged:
            f = s.fields
            ax[0, 0].plot(np.r_[-f.rho[::-1], f.rho] * 1e6, np.r_[f.eta[::-1], f.eta] * 1e6,
                          label=f"psi_B = {pb:.1f} rad")
    ax[0, 0].set_aspect("equal")
    ax[0, 0].set(title="deformed shapes (v = 1.0 mm/s)", xlabel="rho [um]", ylabel="eta [um]")
    ax[0, 0].legend(fontsize=8)
    for v in velocities_mm_s:
        c1 = model.c1_Pa(v * 1e-3, 0.0)
        fs = model.geometry.force_scale_N(c1)
        if curve.psi_b_table is not None:
            ax[0, 1].plot(curve.psi_b_table, curve.force_table * fs * 1e3, label=f"v = {v} mm/s")
        ax[0, 2].plot(curve.delta * r0 * 1e6, curve.force_table * fs * 1e3, label=f"v = {v} mm/s")
    ax[0, 1].set(title="(a) force vs psi_B", xlabel="psi_B [rad]", ylabel="F [mN]")
    ax[0, 2].set(title="(b) force vs deformation", xlabel="d [um]", ylabel="F [mN]")
    ax[0, 1].legend(), ax[0, 2].legend()
    # Fig. 6c/d: the state at psi_B = 0.4 rad, from the model's formulation if it has one
    # there, else from the default (the paper's own formulation has none: its states end
    # above psi_B = 0.41 for this cell); the panel titles name the formulation
    fig6 = model
    delta = deformation_at_psi_b(curve, 0.4)
    if delta is None and model.formulation != DEFAULT_FORMULATION:
        fig6 = CellModel(model.geometry, model.law, model.rate_law, DEFAULT_FORMULATION)
        delta = deformation_at_psi_b(fig6.master_curve, 0.4)
    if delta is not None:
        for v in velocities_mm_s:
            s = fig6.solve(deformation_m=delta * r0, velocity_m_s=v * 1e-3)
            if not s.converged:
                continue
            f = s.fields
            ax[1, 0].plot(f.psi_rad, f.stress_m / 1e3, label=f"sigma_m, v = {v}")
            ax[1, 0].plot(f.psi_rad, f.stress_c / 1e3, "--", label=f"sigma_c, v = {v}")
            ax[1, 1].plot(f.psi_rad, f.tension_m, label=f"T_m, v = {v}")
            ax[1, 1].plot(f.psi_rad, f.tension_c, "--", label=f"T_c, v = {v}")
    which = fig6.formulation if delta is not None else "no formulation has this state"
    ax[1, 0].set(title=f"(c) stresses at psi_B = 0.4 rad ({which})", xlabel="psi [rad]",
                 ylabel="stress [kPa]")
    ax[1, 1].set(title=f"(d) tensions at psi_B = 0.4 rad ({which})", xlabel="psi [rad]",
                 ylabel="tension [N/m]")
    ax[1, 0].legend(fontsize=7), ax[1, 1].legend(fontsize=7)
    ax[1, 2].plot(curve.delta * r0 * 1e6, curve.pressure_table, label="P r0 / (C1 h)")
    ax[1, 2].plot(curve.delta * r0 * 1e6, curve.max_stress_table, label="sigma_max / C1")
    ax[1, 2].set(title=f"dimensionless master curve ({curve.formulation})", xlabel="d [um]")
    ax[1, 2].legend()
    fig.suptitle(f"rho0 = {model.geometry.tip_radius_m * 1e6:.0f} um, r0 = {r0 * 1e6:.0f} um, "
                 f"{model.law!r}, formulation {model.formulation}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
