"""A campaign: load every run, fit each, then the two-step identification over all of them.

One bad file never stops the campaign: its entry carries the error (naming the file and the
defect) and the rest are analysed.  Order of work:

1. each run: decay undone, B and C detected, C1 fitted with a constant C1 over the pierce;
2. step 1 on the constant-velocity runs -> C1v(v);
3. every run refitted with C1 following C1v(v(t)) (Eq. (27) makes C1 follow the instantaneous
   speed: this matters in accelerated runs, and where the approach speed differs from the pierce
   speed), then step 1 again;
4. epsilon of each accelerated run at its breakage speed, and step 2.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from typing import Callable, List, Optional

import numpy as np

from ..errors import ParameterError
from . import identify
from .chain import ForwardChain
from .curves import CurveCache
from .fit import RunFit, fit_run
from .run import Run, RunError
from .specs import cell_spec, chain_spec

CONSTANT, ACCELERATED = "constant-velocity", "accelerated"


@dataclass
class AnalysisOptions:
    cell: dict = field(default_factory=dict)        # radius_m, thickness_m, tip_radius_m, alpha, formulation
    chain: dict = field(default_factory=dict)       # lowpass_cutoff_Hz, lowpass_order, amplifier_time_constant_s
    #: a run whose median |a| in contact exceeds this is an accelerated run [mm/s^2]
    accel_threshold_mm_s2: float = 0.05
    anchor_zero: bool = True
    refit_with_rate_law: bool = True


@dataclass
class RunEntry:
    source: str
    status: str = "error"                 # "ok" or "error"
    error: str = ""
    kind: str = ""
    fit: Optional[RunFit] = None
    run: Optional[Run] = None
    epsilon: float = float("nan")
    epsilon_stderr: float = float("nan")
    read_time_s: float = 0.0
    fit_time_s: float = 0.0


@dataclass
class Campaign:
    runs: List[RunEntry]
    k: identify.ParameterFit
    g: identify.ParameterFit
    cells: dict = field(default_factory=dict)
    chains: dict = field(default_factory=dict)

    @property
    def ok_runs(self):
        return [r for r in self.runs if r.status == "ok"]


def _progress(msg, stream):
    if stream is not None:
        print(msg, file=stream, flush=True)


def analyze(loaders, options: Optional[AnalysisOptions] = None, *, curves: Optional[CurveCache] = None,
            progress=sys.stderr) -> Campaign:
    """``loaders``: (source, callable returning a Run) pairs, in campaign order."""
    options = options or AnalysisOptions()
    curves = curves or CurveCache()
    entries: List[RunEntry] = []
    cells, chains = {}, {}
    contexts = {}
    n = len(loaders)
    for i, (source, load) in enumerate(loaders, 1):
        e = RunEntry(str(source))
        entries.append(e)
        t0 = time.perf_counter()
        run = None
        try:
            run = load()
            e.read_time_s = time.perf_counter() - t0
            t1 = time.perf_counter()
            cspec = cell_spec(run.metadata, e.source, options.cell)
            curve = curves(cspec)
            chain = ForwardChain(chain_spec(run.metadata, run.sample_rate_Hz, options.chain))
            e.fit = fit_run(run, curve, chain)
            e.fit_time_s = time.perf_counter() - t1
            e.run, e.status = run, "ok"
            e.kind = ACCELERATED if e.fit.acceleration_mm_s2 > options.accel_threshold_mm_s2 else CONSTANT
            contexts[id(e)] = (curve, chain)
            cells[e.source] = curve.as_dict()
            chains[e.source] = chain.spec.as_dict()
            _progress(f"[{i}/{n}] {e.source}: {e.kind}, C1 = {e.fit.c1_Pa:.5g} +- {e.fit.c1_stderr_Pa:.2g} Pa",
                      progress)
        except (RunError, ParameterError) as exc:
            e.error = str(exc) if e.source in str(exc) else f"{e.source}: {exc}"
            if run is not None:
                e.run = run
                e.error += "".join(f" ({w})" for w in run.warnings if w.startswith("log incomplete"))
            _progress(f"[{i}/{n}] {e.error}", progress)
        except Exception as exc:                      # noqa: BLE001 (one bad file never stops the campaign)
            e.error = f"{e.source}: cannot be analysed ({type(exc).__name__}: {exc})"
            _progress(f"[{i}/{n}] {e.error}", progress)
        if e.status != "ok" and e.read_time_s == 0.0:
            e.read_time_s = time.perf_counter() - t0

    ok = [e for e in entries if e.status == "ok"]
    kfit = _fit_k(ok)
    if kfit.ok and options.refit_with_rate_law:
        _refit(ok, kfit, contexts, progress)
        kfit = _fit_k(ok)
    gfit = _fit_g(ok, kfit, options.anchor_zero)
    return Campaign(entries, kfit, gfit, cells, chains)


def _fit_k(ok):
    cv = [e for e in ok if e.kind == CONSTANT]
    return identify.fit_c1v([e.fit.velocity_mm_s for e in cv], [1e-6 * e.fit.c1_Pa for e in cv],
                            [1e-6 * e.fit.c1_stderr_Pa for e in cv])


def _refit(ok, kfit, contexts, progress):
    def c1v(speed_m_s):
        # floor at a tenth of k0: a poorly fitted polynomial must not reach zero inside the pierce
        return np.maximum(identify.c1v_MPa(kfit, 1e3 * np.asarray(speed_m_s)), 0.1 * kfit.values["k0"])

    for e in ok:
        curve, chain = contexts[id(e)]
        t1 = time.perf_counter()
        try:
            e.fit = fit_run(e.run, curve, chain, c1v, events=e.fit.events)
        except (RunError, ParameterError) as exc:
            e.status, e.error = "error", str(exc)
            _progress(f"{e.error}", progress)
        e.fit_time_s += time.perf_counter() - t1


def _fit_g(ok, kfit, anchor_zero):
    acc = [e for e in ok if e.kind == ACCELERATED and e.status == "ok"]
    if not kfit.ok:
        return identify.ParameterFit("g", identify.ILL_POSED, parameters=("g0", "g1", "g2"),
                                     n_points=len(acc),
                                     reason=f"step 1 (k) is not available ({kfit.reason}): epsilon needs C1v(v)")
    if not acc:
        return identify.ParameterFit("g", identify.ILL_POSED, parameters=("g0", "g1", "g2"),
                                     reason="no accelerated runs: g0, g1, g2 cannot be identified")
    v = [e.fit.velocity_mm_s for e in acc]
    eps, cov = identify.reduction_coefficients(kfit, v, [1e-6 * e.fit.c1_Pa for e in acc],
                                               [1e-6 * e.fit.c1_stderr_Pa for e in acc])
    for e, x, s in zip(acc, eps, np.sqrt(np.diag(cov))):
        e.epsilon, e.epsilon_stderr = float(x), float(s)
    return identify.fit_epsilon([e.fit.acceleration_mm_s2 for e in acc], eps, cov, anchor_zero=anchor_zero)
