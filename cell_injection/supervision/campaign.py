"""
A whole identification campaign in simulated time: one embryo per run, one log per run.

The paper's campaign (Section 5.2): 50 zebrafish embryos of radius about 500 um, injected at
several constant velocities (step 1 of the identification: k0, k1, k2) and several constant
accelerations (step 2: g0, g1, g2).  Each run here is one embryo drawn from a population:

- its radius r0 from a normal spread (rounded to ``cell_radius_step_um``: each distinct radius
  needs its own master curve, about a second to build once, then cached on disk);
- its C1 from the rate law times a per-embryo factor (log-normal, ``c1_factor_std``): embryos
  are alike but not identical;
- it rests on the slide, so its top is at ``2 r0`` above the slide; the slide is placed so that
  an embryo of the nominal radius has its top at z = 0;
- the microscope's estimate of the top (what the lab knows and gives the supervisor as
  ``expected_cell_top_z_m``, with its stated uncertainty ``cell_top_std_m``) is the true top plus
  a normal error of that standard deviation: never the truth itself.

Every run goes through :func:`~cell_injection.supervision.simulate.simulate_injection` (the stage,
the simulated cell, the PVDF chain and the supervisor's state machine, the same code the nodes
run) and writes its log in the supervisor's format.  The ``sensor`` record of a log is the
simulated embryo (the truth, as the sensor node of the ROS graph logs it); the ``model`` record
is what the lab's model node would run: the nominal rate law (no per-embryo factor) and the
embryo's radius as measured.  A summary with the truth of every run goes to ``campaign.json``.
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from ..errors import ParameterError
from ..validation import non_negative, positive

#: The paper's campaign: 50 embryos over 5 speeds and 5 accelerations.
PAPER_VELOCITIES_MM_S = (0.2, 0.5, 1.0, 1.5, 2.0)
PAPER_ACCELERATIONS_MM_S2 = (1.0, 2.0, 5.0, 8.0, 10.0)
SUMMARY_NAME = "campaign.json"
#: where each run starts above the expected cell top (the stage node's default start: 2 mm)
START_HEIGHT_M = 2e-3


@dataclass(frozen=True)
class CampaignSpec:
    """What to simulate.  Lengths in um where the option says so, else SI."""

    velocities_mm_s: tuple = PAPER_VELOCITIES_MM_S
    accelerations_mm_s2: tuple = PAPER_ACCELERATIONS_MM_S2
    runs_per_setting: int = 5
    #: "zebrafish", "simulation", "constant" (``c1_Pa``) or "custom" (``k``, ``g``)
    rate_law: str = "zebrafish"
    c1_Pa: float = 150e3
    k: tuple = ()
    g: tuple = ()
    cell_radius_um: float = 500.0
    cell_radius_std_um: float = 10.0
    cell_radius_step_um: float = 5.0
    membrane_thickness_um: float = 3.0
    tip_radius_um: float = 50.0
    c1_factor_std: float = 0.05
    noise_std_V: float = 1e-3
    cell_top_std_m: float = 5e-6
    seed: int = 0
    supervisor: dict = field(default_factory=dict)

    def __post_init__(self):
        for name in ("velocities_mm_s", "accelerations_mm_s2"):
            values = tuple(float(x) for x in getattr(self, name))
            unit = "mm/s" if name.startswith("vel") else "mm/s^2"
            for x in values:
                positive(name, x, unit)
            object.__setattr__(self, name, values)
        if not self.velocities_mm_s and not self.accelerations_mm_s2:
            raise ParameterError("velocities_mm_s", (), "mm/s",
                                 "give at least one speed or one acceleration")
        n = self.runs_per_setting
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ParameterError("runs_per_setting", n, "1", "must be a positive integer")
        if self.rate_law not in ("zebrafish", "simulation", "constant", "custom"):
            raise ParameterError("rate_law", self.rate_law, "",
                                 "must be zebrafish, simulation, constant or custom")
        if self.rate_law == "custom" and (len(self.k) != 3 or len(self.g) != 3):
            raise ParameterError("k", self.k, "MPa, mm/s",
                                 "a custom rate law needs k = (k0, k1, k2) and g = (g0, g1, g2)")
        positive("c1_Pa", self.c1_Pa, "Pa")
        positive("cell_radius_um", self.cell_radius_um, "um")
        non_negative("cell_radius_std_um", self.cell_radius_std_um, "um")
        positive("cell_radius_step_um", self.cell_radius_step_um, "um")
        positive("membrane_thickness_um", self.membrane_thickness_um, "um")
        positive("tip_radius_um", self.tip_radius_um, "um")
        non_negative("c1_factor_std", self.c1_factor_std, "1")
        non_negative("noise_std_V", self.noise_std_V, "V")
        non_negative("cell_top_std_m", self.cell_top_std_m, "m")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) \
                or self.seed < 0:
            raise ParameterError("seed", self.seed, "", "must be a non-negative integer")
        self.base_law()          # a custom law is checked here (k0 > 0, g1 > 0)

    def base_law(self):
        """The population's rate law (before the per-embryo factor)."""
        from ..mechanics.rate_law import RATE_LAW_PRESETS, ConstantRateLaw, RateLaw

        if self.rate_law == "constant":
            return ConstantRateLaw(float(self.c1_Pa))
        if self.rate_law == "custom":
            return RateLaw(*map(float, self.k), *map(float, self.g))
        return RATE_LAW_PRESETS[self.rate_law]

    def settings(self) -> list:
        """(key, value) of every setting, speeds first."""
        return ([("velocity_mm_s", v) for v in self.velocities_mm_s]
                + [("acceleration_mm_s2", a) for a in self.accelerations_mm_s2])

    @property
    def n_runs(self) -> int:
        return len(self.settings()) * self.runs_per_setting


def plan_runs(spec: CampaignSpec) -> list:
    """One dict per run: its setting, its embryo, its seeds, its log name (deterministic)."""
    rng = np.random.default_rng(np.random.SeedSequence([int(spec.seed), 11]))
    slide_z_m = -2 * spec.cell_radius_um * 1e-6
    runs = []
    for key, value in spec.settings():
        for j in range(spec.runs_per_setting):
            i = len(runs)
            r_um = spec.cell_radius_um + spec.cell_radius_std_um * rng.standard_normal()
            step = spec.cell_radius_step_um
            r_um = max(step, step * round(r_um / step))
            factor = float(math.exp(spec.c1_factor_std * rng.standard_normal()))
            top = slide_z_m + 2 * r_um * 1e-6
            expected = top + spec.cell_top_std_m * rng.standard_normal()
            tag = f"v{value:g}mm_s" if key == "velocity_mm_s" else f"a{value:g}mm_s2"
            runs.append({"index": i, "setting": key, "value": value, "cell_radius_um": r_um,
                         "dish_z_m": slide_z_m,
                         "c1_factor": factor, "cell_top_z_m": top,
                         "expected_cell_top_z_m": expected,
                         "noise_seed": int(rng.integers(0, 2**31 - 1)),
                         "log_name": f"run{i:03d}_{tag}_{j + 1}"})
    return runs


def embryo_law(base, factor: float):
    """The base rate law with C1 scaled by ``factor`` (k0, k1, k2 or the constant C1)."""
    from ..mechanics.rate_law import ConstantRateLaw, RateLaw

    if isinstance(base, ConstantRateLaw):
        return ConstantRateLaw(base.c1_value_Pa * factor)
    if factor == 1.0:
        return base
    return RateLaw(base.k0 * factor, base.k1 * factor, base.k2 * factor, base.g0, base.g1,
                   base.g2, name="custom")


_MODELS: dict = {}


def _model(spec: CampaignSpec, cell_radius_um: float, law):
    from ..mechanics import CellModel
    from ..mechanics.constitutive import MooneyRivlin
    from ..mechanics.geometry import CellGeometry

    geometry = CellGeometry(cell_radius_m=cell_radius_um * 1e-6,
                            membrane_thickness_m=spec.membrane_thickness_um * 1e-6,
                            tip_radius_m=spec.tip_radius_um * 1e-6)
    model = CellModel(geometry, MooneyRivlin(0.2), law)
    key = (cell_radius_um, repr(law))
    if key not in _MODELS:
        _MODELS[key] = model
    return _MODELS[key]


def prepare_curve(spec: CampaignSpec, cell_radius_um: float) -> float:
    """Build (or load) the master curve of one radius; returns the seconds it took."""
    t0 = time.perf_counter()
    _model(spec, cell_radius_um, spec.base_law()).master_curve
    return time.perf_counter() - t0


def simulate_run(spec: CampaignSpec, run: dict, out_dir: str) -> dict:
    """Simulate and log one run of the plan; returns its summary (with the truth)."""
    from ..sensing import SensorParameters
    from ..sensing.cell_contact import default_critical_stress_Pa
    from . import log_records
    from .simulate import simulate_injection

    t0 = time.perf_counter()
    base = spec.base_law()
    cell_model = _model(spec, run["cell_radius_um"], embryo_law(base, run["c1_factor"]))
    lab_model = _model(spec, run["cell_radius_um"], base)
    supervisor = dict(spec.supervisor)
    supervisor.update(expected_cell_top_z_m=run["expected_cell_top_z_m"],
                      cell_top_std_m=spec.cell_top_std_m, dish_z_m=run["dish_z_m"])
    # the lab's model node: the nominal law, the cell drawn at the expected top
    lab_record = {**log_records.model_values(lab_model),
                  "cell_top_z_m": run["expected_cell_top_z_m"],
                  "critical_stress_Pa": default_critical_stress_Pa()}
    path = Path(out_dir) / run["log_name"]
    sim = simulate_injection(model=cell_model, cell_top_z_m=run["cell_top_z_m"],
                             start_z_m=run["expected_cell_top_z_m"] + START_HEIGHT_M,
                             sensor=SensorParameters(noise_std_V=spec.noise_std_V),
                             supervisor=supervisor, seed=run["noise_seed"],
                             log_path=path, model_record=lab_record, **_pierce(run))
    k = sim.true_puncture_index
    truth = {"final_phase": sim.final_phase.label, "reason": sim.status.reason,
             "puncture_deformation_m": _num(sim.true_puncture_deformation_m),
             "puncture_force_N": _num(sim.true_puncture_force_N),
             "c1_at_puncture_Pa": _num(sim.c1_Pa[k - 1]) if k else None,
             "velocity_at_puncture_mm_s": _num(-sim.velocity_m_s[k - 1] * 1e3) if k else None,
             "acceleration_at_puncture_mm_s2": _num(-sim.acceleration_m_s2[k - 1] * 1e3)
             if k else None}
    return {**run, **truth, "log_path": str(path), "wall_s": time.perf_counter() - t0}


def _pierce(run: dict) -> dict:
    """The pierce of a run's setting (mm/s or mm/s^2) as the supervisor's parameter (SI)."""
    if run["setting"] == "velocity_mm_s":
        return {"pierce_velocity_m_s": 1e-3 * run["value"]}
    return {"pierce_acceleration_m_s2": 1e-3 * run["value"]}


def _num(x):
    x = float(x)
    return x if math.isfinite(x) else None


def run_campaign(spec: CampaignSpec, out_dir, *, workers: Optional[int] = None,
                 progress: Optional[Callable[[str], None]] = None) -> dict:
    """
    Simulate the whole campaign into ``out_dir`` (created); returns the summary written to
    ``campaign.json``.  ``workers``: processes (default: the CPUs available, at most 2).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    say = progress or (lambda _msg: None)
    runs = plan_runs(spec)
    if workers is None:
        workers = max(1, min(2, len(os.sched_getaffinity(0))))
    t0 = time.perf_counter()
    radii = sorted({r["cell_radius_um"] for r in runs})
    say(f"{len(runs)} runs ({len(spec.settings())} settings x {spec.runs_per_setting}), "
        f"{len(radii)} distinct radii, {workers} worker(s)")
    results = []
    with _pool(workers) as pool:
        for r_um, dt in zip(radii, pool.map(prepare_curve, [spec] * len(radii), radii)):
            say(f"master curve r0 = {r_um:g} um ready ({dt:.1f} s)")
        futures = [pool.submit(simulate_run, spec, run, str(out)) for run in runs]
        for n, fut in enumerate(futures, 1):
            res = fut.result()
            results.append(res)
            d = res["puncture_deformation_m"]
            f = res["puncture_force_N"]
            told = (f"puncture at {d * 1e6:.0f} um, {f * 1e6:.1f} uN" if d is not None
                    else "no puncture")
            say(f"{n}/{len(runs)} {res['log_name']}: {res['final_phase']} ({told}), "
                f"{res['wall_s']:.2f} s")
    wall = time.perf_counter() - t0
    summary = {"spec": _spec_dict(spec), "runs": results, "wall_s": wall,
               "runs_per_s": len(results) / wall if wall > 0 else None, "workers": workers}
    (out / SUMMARY_NAME).write_text(json.dumps(summary, indent=1))
    say(f"{len(results)} logs in {out} ({wall:.1f} s, {summary['runs_per_s']:.2f} runs/s)")
    return summary


def _spec_dict(spec: CampaignSpec) -> dict:
    d = asdict(spec)
    d["velocities_mm_s"], d["accelerations_mm_s2"] = list(d["velocities_mm_s"]), \
        list(d["accelerations_mm_s2"])
    return d


class _Serial:
    """The pool interface, in this process (workers = 1)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    @staticmethod
    def map(fn, *iterables):
        return map(fn, *iterables)

    @staticmethod
    def submit(fn, *args):
        return _Done(fn(*args))


class _Done:
    def __init__(self, value):
        self._value = value

    def result(self):
        return self._value


def _pool(workers: int):
    if workers <= 1:
        return _Serial()
    if multiprocessing.get_start_method() == "fork":
        _import_run_modules()       # once here: every forked worker inherits them
    return ProcessPoolExecutor(max_workers=workers)


def _import_run_modules():
    """Import what a run needs (scipy.signal alone takes about a second of CPU)."""
    from ..mechanics import CellModel                                  # noqa: F401
    from ..nodes import model_parameters, sensor_parameters            # noqa: F401
    from ..recording import bag                                        # noqa: F401
    from ..sensing import cell_contact, pvdf                           # noqa: F401
    from . import log_records, simulate                                # noqa: F401


def stderr_progress(msg: str):
    print(f"[campaign {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)
