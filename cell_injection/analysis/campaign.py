"""
A campaign: load every run, fit each, then the two-step identification over all of them.

One bad file never stops the campaign: its entry carries the error (naming the file and the
defect) and the rest are analysed.  Order of work:

1. each run: decay undone, B and C detected, C1 fitted with a constant C1 over the run;
2. step 1 on the constant-velocity runs -> C1v(v); step 2 on the accelerated ones -> epsilon(a);
3. every run refitted with C1 following the rate law over the run, C1(v(t), a(t)) (Eq. (27)
   makes C1 follow the instantaneous speed and acceleration: a slow approach in contact, the
   velocity ramp of the pierce and an accelerated pierce all change C1 during one run), then
   steps 1 and 2 again; repeated until k and g move by less than a tenth of their standard
   errors.  The first refit can take its shape from a given law (``initial_law``, e.g. the
   paper's published coefficients): the result is the fixed point of the iteration, the start
   only decides whether it is reached (from a constant C1 the accelerated runs of a supervisor
   log are too far off for step 2 to be posed).
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from typing import List, Optional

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
    # cell_radius_m, membrane_thickness_m, tip_radius_m, alpha, formulation
    cell: dict = field(default_factory=dict)
    # lowpass_cutoff_Hz, lowpass_order, amplifier_time_constant_s
    chain: dict = field(default_factory=dict)
    #: a run whose median |a| in contact exceeds this is an accelerated run [mm/s^2]
    acceleration_threshold_mm_s2: float = 0.05
    anchor_zero: bool = True
    #: refit every run with C1 following the identified rate law over the run, then identify again
    refit_with_rate_law: bool = True
    max_iterations: int = 4
    #: a RateLaw to shape C1 over the runs in the first refit (None: start from a constant C1)
    initial_law: object = None
    #: standard deviation [m] of an independent estimate of the contact position, the cell top
    #: the supervisor expected (``expected_cell_top_z_m`` in the log, e.g. from the microscope
    #: image): a Gaussian prior on z_B.  None: the contact point comes from the force alone.
    contact_prior_sigma_m: Optional[float] = None
    #: per-run priors on the contact position, ``{key: (z_m, sigma_m)}``, the key a log's path,
    #: file name or stem (e.g. one row per embryo from the microscope images); they win over
    #: the supervisor's expected cell top in the log
    contact_priors: dict = field(default_factory=dict)
    #: use the uncertainty of the expected cell top a log states (supervisor ``cell_top_std_m``)
    use_logged_prior: bool = True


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


def analyze(
    loaders,
    options: Optional[AnalysisOptions] = None,
    *,
    curves: Optional[CurveCache] = None,
    progress=sys.stderr,
) -> Campaign:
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
            taus = _post_taus(run.metadata)
            prior = contact_prior(run.metadata, options, e.source)
            e.fit = fit_run(run, curve, chain, post_taus_s=taus, contact_prior=prior)
            e.fit_time_s = time.perf_counter() - t1
            e.run, e.status = run, "ok"
            e.kind = _kind(run, e.fit, options)
            contexts[id(e)] = (curve, chain, taus, prior)
            cells[e.source] = curve.as_dict()
            chains[e.source] = chain.spec.as_dict()
            _progress(f"[{i}/{n}] {e.source}: {e.kind}, first-pass C1 = {1e-3 * e.fit.c1_Pa:.2f} "
                      f"+- {1e-3 * e.fit.c1_stderr_Pa:.2f} kPa", progress)
        except (RunError, ParameterError) as exc:
            e.error = str(exc) if e.source in str(exc) else f"{e.source}: {exc}"
            if run is not None:
                e.run = run
                e.error += "".join(
                    f" ({w})" for w in run.warnings if w.startswith("log incomplete")
                )
            _progress(f"[{i}/{n}] {e.error}", progress)
        # one bad file never stops the campaign
        except Exception as exc:  # noqa: BLE001
            e.error = f"{e.source}: cannot be analysed ({type(exc).__name__}: {exc})"
            _progress(f"[{i}/{n}] {e.error}", progress)
        if e.status != "ok" and e.read_time_s == 0.0:
            e.read_time_s = time.perf_counter() - t0

    ok = [e for e in entries if e.status == "ok"]
    kfit = _fit_k(ok)
    gfit = _fit_g(ok, kfit, options.anchor_zero)
    if options.refit_with_rate_law:
        shape = None
        if options.initial_law is not None:
            law = options.initial_law
            shape = _law_shape(law.k0, law.k1, law.k2, (law.g0, law.g1, law.g2))
        for it in range(options.max_iterations):
            # the approach C1 of an accelerated run is held to the identified C1v(v) only when the
            # shape is that C1v (not a given initial law)
            held = None
            if shape is None:
                if not kfit.ok:
                    break
                shape, held = _shape_of(kfit, gfit), _approach_c1(kfit)
            _refit([e for e in ok if e.status == "ok"], shape, contexts, progress, held)
            ok = [e for e in ok if e.status == "ok"]
            k_new = _fit_k(ok)
            g_new = _fit_g(ok, k_new, options.anchor_zero)
            done = _converged(kfit, k_new) and _converged(gfit, g_new)
            kfit, gfit, shape = k_new, g_new, None
            if done and it > 0:
                break
        for e in ok:                  # the values of the report, in the table's unit
            _progress(f"{e.source}: C1 = {1e-3 * e.fit.c1_Pa:.2f} +- "
                      f"{1e-3 * e.fit.c1_stderr_Pa:.2f} kPa after the refit", progress)
    return Campaign(entries, kfit, gfit, cells, chains)


def _law_shape(k0, k1, k2, g):
    """
    C1(v, a) of Eq. (27) (MPa, any positive scale) as a function of SI speed and acceleration.
    """
    def shape(speed_m_s, accel_m_s2):
        v = 1e3 * np.asarray(speed_m_s, float)
        a = 1e3 * np.asarray(accel_m_s2, float)
        # floor at a tenth of k0: a poorly fitted polynomial must not reach zero inside a run
        c = np.maximum(k0 + k1 * v + k2 * v * v, 0.1 * abs(k0))
        if g is None:
            return c
        return c * np.clip(identify.epsilon_model(a, *g), 0.05, 20.0)
    return shape


def _shape_of(kfit, gfit):
    k = kfit.values
    g = (gfit.values["g0"], gfit.values["g1"], gfit.values["g2"]) if gfit.ok else None
    return _law_shape(k["k0"], k["k1"], k["k2"], g)


def _converged(old, new, share=0.1):
    if old.ok != new.ok:
        return False
    if not new.ok:
        return True
    return all(abs(new.values[n] - old.values[n]) <= share * max(new.stderr[n], 1e-300)
               for n in new.parameters)


def _prior_key(source, priors):
    from pathlib import Path

    p = Path(source)
    for key in (str(source), p.name, p.stem, p.parent.name if p.name == "metadata.yaml" else None):
        if key is not None and key in priors:
            return key
    return None


def contact_prior(metadata, options: AnalysisOptions, source):
    """
    (z, sigma) [m] of the Gaussian prior on the contact position of one run, or None.

    In order: the run's entry in ``options.contact_priors`` (e.g. a CSV of the microscope's
    cell tops); the cell top the supervisor expected (``expected_cell_top_z_m``) to within
    ``options.contact_prior_sigma_m``; the same to within the uncertainty the log states
    (supervisor ``cell_top_std_m``, when positive and ``options.use_logged_prior``).
    """
    key = _prior_key(source, options.contact_priors)
    if key is not None:
        z, s = options.contact_priors[key]
        return _checked_prior(z, s, source, f"contact prior for {key}")
    sup = metadata.get("supervisor") or {}
    sigma_m = options.contact_prior_sigma_m
    if sigma_m is None and options.use_logged_prior:
        logged = _decoded(sup.get("cell_top_std_m"))
        if isinstance(logged, (int, float)) and not isinstance(logged, bool) and logged > 0:
            sigma_m = float(logged)
    if sigma_m is None:
        return None
    v = sup.get("expected_cell_top_z_m")
    if v is None:
        raise RunError(source, "a contact prior was asked for but the log has no supervisor "
                               "expected_cell_top_z_m to centre it on")
    return _checked_prior(v, sigma_m, source, "expected_cell_top_z_m")


def _checked_prior(z, sigma, source, what):
    try:
        z, sigma = float(_decoded(z)), float(_decoded(sigma))
    except (TypeError, ValueError):
        raise RunError(source, f"{what}: cell top {z!r} m, sigma {sigma!r} m are not numbers") \
            from None
    if not (math.isfinite(z) and math.isfinite(sigma) and sigma > 0):
        raise RunError(source, f"{what}: needs a finite cell top [m] and a positive sigma [m] "
                               f"(got {z!r}, {sigma!r})")
    return z, sigma


def _decoded(v):
    if isinstance(v, str):
        import json
        try:
            return json.loads(v)
        except ValueError:
            return v
    return v


def _post_taus(metadata):
    """
    Relaxation times of the force after the puncture the fit tries: its default grid (a
    simulated cell's own relaxation time in the log is the simulation's truth, not read).
    """
    return None


def _kind(run, fit, options):
    """The pierce mode the supervisor logged, else the measured acceleration near breakage."""
    mode = (run.metadata.get("supervisor") or {}).get("pierce_mode")
    if isinstance(mode, str):
        mode = mode.strip('"')
        if mode in ("velocity", "acceleration"):
            return ACCELERATED if mode == "acceleration" else CONSTANT
    accelerated = fit.acceleration_mm_s2 > options.acceleration_threshold_mm_s2
    return ACCELERATED if accelerated else CONSTANT


def _fit_k(ok):
    cv = [e for e in ok if e.kind == CONSTANT]
    return identify.fit_c1v([e.fit.velocity_mm_s for e in cv], [1e-6 * e.fit.c1_Pa for e in cv],
                            [1e-6 * e.fit.c1_stderr_Pa for e in cv])


def _approach_c1(kfit):
    """(Pa per MPa of the shape, relative error of C1v at a speed) from step 1, or None."""
    if kfit is None or not kfit.ok:
        return None

    def rel(speed_mm_s):
        c = float(identify.c1v_MPa(kfit, speed_mm_s))
        return float(identify.c1v_stderr_MPa(kfit, speed_mm_s)[0]) / c if c > 0 else 1.0
    return 1e6, rel


def _constant_in_contact(e, shape) -> bool:
    """
    True when the shape of C1 is constant over the run's contact (one speed, no
    acceleration): a refit would repeat the constant-C1 fit exactly.
    """
    from .fit import injection_rate

    f, run = e.fit, e.run
    if f.shape != "constant":
        return False
    i0, i1 = f.window
    sl = slice(i0, i1)
    motion = None if run.motion is None else run.motion[sl]
    speed, acc = injection_rate(run.velocity_m_s[sl], run.acceleration_m_s2[sl], motion)
    reach = f.contact_position_m + 10.0 * f.contact_position_stderr_m
    touch = run.tip_z_m[sl] <= reach
    touch[f.puncture_index - i0 + 1:] = False
    if not touch.any():
        return False
    w = np.asarray(shape(speed[touch], acc[touch]), float)
    return bool(np.all(np.isfinite(w)) and np.ptp(w) <= 1e-9 * abs(float(np.mean(w))))


def _refit(ok, shape, contexts, progress, approach_c1=None):
    for e in ok:
        curve, chain, taus, prior = contexts[id(e)]
        if _constant_in_contact(e, shape):
            continue
        t1 = time.perf_counter()
        try:
            e.fit = fit_run(
                e.run,
                curve,
                chain,
                shape,
                events=e.fit.events,
                post_taus_s=taus,
                start=e.fit,
                contact_prior=prior,
                approach_c1=approach_c1,
            )
        except (RunError, ParameterError) as exc:
            e.status, e.error = "error", str(exc)
            _progress(f"{e.error}", progress)
        e.fit_time_s += time.perf_counter() - t1


def _fit_g(ok, kfit, anchor_zero):
    acc = [e for e in ok if e.kind == ACCELERATED and e.status == "ok"]
    if not kfit.ok:
        return identify.ParameterFit(
            "g",
            identify.ILL_POSED,
            parameters=("g0", "g1", "g2"),
            n_points=len(acc),
            reason=f"step 1 (k) is not available ({kfit.reason}): epsilon needs C1v(v)",
        )
    if not acc:
        return identify.ParameterFit("g", identify.ILL_POSED, parameters=("g0", "g1", "g2"),
                                     reason="no accelerated runs: g0, g1, g2 cannot be identified")
    v = [e.fit.velocity_mm_s for e in acc]
    eps, cov = identify.reduction_coefficients(kfit, v, [1e-6 * e.fit.c1_Pa for e in acc],
                                               [1e-6 * e.fit.c1_stderr_Pa for e in acc])
    for e, x, s in zip(acc, eps, np.sqrt(np.diag(cov))):
        e.epsilon, e.epsilon_stderr = float(x), float(s)
    return identify.fit_epsilon(
        [e.fit.acceleration_mm_s2 for e in acc], eps, cov, anchor_zero=anchor_zero
    )
