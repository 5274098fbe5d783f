"""
Monte Carlo runs for the analysis benchmarks: simulated-time injections as analysis Runs.

Each run is :func:`cell_injection.supervision.simulate.simulate_injection` (stage, supervisor,
simulated cell, PVDF chain, in simulated time) turned into the :class:`~cell_injection.analysis.
run.Run` the MCAP loader would make of its log (same samples, same metadata), without writing
and reading the file (the loader is tested on real logs elsewhere).  The microscope's estimate of
the cell top is drawn from its stated spread around the true top, never at it: the supervisor
approaches relative to that estimate, and the log records it with its uncertainty (supervisor
``expected_cell_top_z_m``, ``cell_top_std_m``) for the analysis.
"""

from __future__ import annotations

import numpy as np

from cell_injection.analysis.run import Run
from cell_injection.supervision.simulate import simulate_injection


def _per_1000(x):
    """mm/s (mm/s^2) to m/s (m/s^2); None stays None."""
    return None if x is None else 1e-3 * x


def simulate_run(model, *, pierce_velocity_mm_s=None, pierce_acceleration_mm_s2=None, seed=0,
                 prior_sigma_m=5e-6, cell_top_z_m=0.0, sensor=None, source=None, **kwargs):
    """
    (Run, truth) of one injection; truth holds C1, deformation, force and the contact
    position at the paper's point C (the sample at which the membrane broke), and the drawn
    cell-top estimate.
    """
    rng = np.random.default_rng([int(seed), 7919])
    top_est = cell_top_z_m + (prior_sigma_m * rng.standard_normal() if prior_sigma_m else 0.0)
    kw = dict(kwargs)
    if sensor is not None:
        kw["sensor"] = sensor
    sim = simulate_injection(model=model, pierce_velocity_m_s=_per_1000(pierce_velocity_mm_s),
                             pierce_acceleration_m_s2=_per_1000(pierce_acceleration_mm_s2),
                             seed=int(seed),
                             cell_top_z_m=cell_top_z_m,
                             supervisor={"expected_cell_top_z_m": float(top_est),
                                         "cell_top_std_m": float(prior_sigma_m or 0.0)},
                             **kw)
    k = sim.true_puncture_index
    if k is None:
        return None, None
    name = source or (f"v{pierce_velocity_mm_s:g}" if pierce_velocity_mm_s
                      else f"a{pierce_acceleration_mm_s2:g}")
    keep = sim.force_delivered
    run = Run(f"{name}_s{seed}", sim.time_s[keep], sim.tip_z_m[keep], sim.velocity_m_s[keep],
              sim.acceleration_m_s2[keep], sim.force_N[keep], metadata=sim.metadata,
              motion=sim.motion[keep])
    truth = {"c1_Pa": float(sim.c1_Pa[k]), "deformation_m": float(sim.deformation_m[k]),
             "force_N": float(sim.true_force_N[k]), "contact_z_m": cell_top_z_m,
             "cell_top_estimate_z_m": float(top_est), "puncture_index": int(k),
             "speed_mm_s": float(-1e3 * sim.velocity_m_s[k]),
             "acceleration_mm_s2": float(-1e3 * sim.acceleration_m_s2[k]),
             "sim": sim}
    return run, truth
