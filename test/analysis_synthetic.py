"""
Synthetic injections for the analysis tests: known rate law, the real sensor chain.

Built independently of the analysis code: the truth is the rate law of Eq. (27) evaluated at the
instantaneous speed, a master curve Phi(d / r0), a stress criterion for the puncture, and
:class:`cell_injection.sensing.pvdf.SensorChain` for decay, noise and low-pass.  The needle rests
``gap`` above the cell, then moves down at constant velocity or at constant acceleration from
rest; the membrane breaks at the first sample where C1 * S(delta) reaches the critical stress,
after which the force falls to ``post_fraction`` of its last value.
"""

from __future__ import annotations

from dataclasses import asdict

import numpy as np

from cell_injection.analysis.run import Run
from cell_injection.mechanics.rate_law import ZEBRAFISH
from cell_injection.sensing.pvdf import SensorChain, SensorParameters

RADIUS_M, THICKNESS_M, TIP_M, ALPHA = 500e-6, 3e-6, 50e-6, 0.2
Z_CONTACT_M = 2.0e-3


def cubic_phi(delta):
    """A smooth monotone stand-in for F / (C1 h r0) (zero slope at contact, like a membrane)."""
    d = np.asarray(delta, float)
    return 3.0 * d**2 + 12.0 * d**3


def quartic_stress(delta):
    """Stand-in for sigma_max / C1: grows steeply, so a stiffer (faster) cell breaks earlier."""
    return 100.0 * np.asarray(delta, float) ** 4


def fake_curve_factory(spec):
    return cubic_phi, 0.9, "test cubic"


def c1_truth_Pa(law, speed_m_s, accel_m_s2):
    v = 1e3 * np.abs(speed_m_s)
    a = 1e3 * np.abs(accel_m_s2)
    return 1e6 * (law.k2 * v * v + law.k1 * v + law.k0) * (law.g0 + 1.0 / (law.g1 + law.g2 * a))


def make_run(*, velocity_mm_s=None, acceleration_mm_s2=None, law=ZEBRAFISH, seed=0,
             noise_std_V=1e-3, amplifier_time_constant_s=10.0, lowpass_cutoff_Hz=20.0,
             sample_rate_Hz=1000.0, critical_stress_Pa=0.3e6, gap_m=20e-6, lead_s=0.4,
             tail_s=0.25, post_fraction=0.05, phi=cubic_phi, stress=quartic_stress,
             source=None, metadata=True):
    if (velocity_mm_s is None) == (acceleration_mm_s2 is None):
        raise ValueError("give exactly one of velocity_mm_s, acceleration_mm_s2")
    fs = sample_rate_Hz
    dt = 1.0 / fs
    z_start = Z_CONTACT_M + gap_m
    # generous time horizon, cut after the puncture + tail
    t = np.arange(0.0, 30.0, dt)
    tau = np.clip(t - lead_s, 0.0, None)
    if velocity_mm_s is not None:
        v0 = 1e-3 * velocity_mm_s
        z = z_start - v0 * tau
        vel = np.where(t >= lead_s, -v0, 0.0)
        acc = np.zeros_like(t)
    else:
        a0 = 1e-3 * acceleration_mm_s2
        z = z_start - 0.5 * a0 * tau**2
        vel = -a0 * tau
        acc = np.where(t >= lead_s, -a0, 0.0)
    delta = np.clip((Z_CONTACT_M - z) / RADIUS_M, 0.0, None)
    c1 = c1_truth_Pa(law, vel, acc)
    broke = np.flatnonzero(c1 * stress(delta) >= critical_stress_Pa)
    if broke.size == 0 or delta[broke[0]] > 0.85:
        raise ValueError("this run never punctures within the master curve's reach")
    k = int(broke[0])                                     # first sample after the breakage
    n = k + int(tail_s * fs)
    t, z, vel, acc, delta, c1 = t[:n], z[:n], vel[:n], acc[:n], delta[:n], c1[:n]
    force = c1 * THICKNESS_M * RADIUS_M * phi(delta)
    force[k:] = post_fraction * force[k - 1]
    deformation = RADIUS_M * delta
    deformation[k:] = 0.0
    sensor = SensorParameters(
        noise_std_V=noise_std_V,
        amplifier_time_constant_s=amplifier_time_constant_s,
        lowpass_cutoff_Hz=lowpass_cutoff_Hz,
        sample_rate_Hz=sample_rate_Hz,
        seed=seed,
    )
    trace = SensorChain(sensor).process(force)
    meta = {}
    if metadata:
        meta = {"model": {"cell_radius_um": RADIUS_M * 1e6,
                          "membrane_thickness_um": THICKNESS_M * 1e6,
                          "tip_radius_um": TIP_M * 1e6, "alpha": ALPHA},
                "sensor": {kk: vv for kk, vv in asdict(sensor).items()}}
    name = source or (
        f"v{velocity_mm_s:g}mm_s" if velocity_mm_s is not None else f"a{acceleration_mm_s2:g}mm_s2"
    )
    run = Run(name, t, z, vel, acc, trace.force_N, metadata=meta,
              truth={"true_force_N": force, "deformation_m": deformation, "c1_Pa": c1})
    info = {
        "puncture_index": k - 1,
        "c1_Pa": float(c1[k - 1]),
        "deformation_m": float(deformation[k - 1]),
        "force_N": float(force[k - 1]),
        "speed_mm_s": float(1e3 * abs(vel[k - 1])),
        "contact_position_m": Z_CONTACT_M,
    }
    return run, info


SPEEDS_MM_S = (0.2, 0.5, 0.8, 1.1, 1.4, 1.7, 2.0)
ACCELERATIONS_MM_S2 = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 12.0)


def make_campaign(
    *, seed=1, noise_std_V=1e-3, speeds=SPEEDS_MM_S, accelerations=ACCELERATIONS_MM_S2, **kw
):
    runs = []
    for i, v in enumerate(speeds):
        runs.append(make_run(velocity_mm_s=v, seed=seed * 1000 + i, noise_std_V=noise_std_V, **kw))
    for i, a in enumerate(accelerations):
        runs.append(
            make_run(
                acceleration_mm_s2=a, seed=seed * 1000 + 100 + i, noise_std_V=noise_std_V, **kw
            )
        )
    return runs


def identifiable_truth(law=ZEBRAFISH):
    """
    What constant-velocity runs can identify: C1(v, 0) = C1v(v) * epsilon(0), epsilon(0) := 1.
    """
    e0 = law.g0 + 1.0 / law.g1
    return ({"k0": law.k0 * e0, "k1": law.k1 * e0, "k2": law.k2 * e0},
            {"g0": law.g0 / e0, "g1": law.g1 * e0, "g2": law.g2 * e0})


T0_NS = 1_800_000_000_000_000_000


def _header(t_ns, frame):
    return {
        "stamp": {"sec": int(t_ns // 1_000_000_000), "nanosec": int(t_ns % 1_000_000_000)},
        "frame_id": frame,
    }


def _motion(run, i):
    """
    NeedleState.MOTION_*: constant acceleration where the needle accelerates, else constant
    velocity while it moves, else idle.
    """
    if run.acceleration_m_s2[i] != 0.0:
        return 2
    return 1 if run.velocity_m_s[i] != 0.0 else 0


def write_mcap(run, path, *, needle=True, force=True, status=True, metadata=True, stamps_s=None,
               chunk_size=32 * 1024):
    """The run as a supervisor log (the three topics, metadata records), for the loader tests."""
    from cell_injection.recording.writer import McapLogWriter

    t = run.time_s if stamps_s is None else np.asarray(stamps_s)
    ns = T0_NS + np.round(t * 1e9).astype(np.int64)
    tf = run.truth.get("true_force_N", np.zeros_like(t))
    dm = run.truth.get("deformation_m", np.zeros_like(t))
    c1 = run.truth.get("c1_Pa", np.zeros_like(t))
    meta = dict(run.metadata) if metadata else None
    with McapLogWriter(path, meta, chunk_size=chunk_size) as w:
        for i in range(t.size):
            s = int(ns[i])
            if needle:
                w.write(
                    "/needle_state",
                    "cell_injection_msgs/msg/NeedleState",
                    {
                        "header": _header(s, "stage"),
                        "position_m": {"x": 0.0, "y": 0.0, "z": float(run.tip_z_m[i])},
                        "velocity_m_s": {"x": 0.0, "y": 0.0, "z": float(run.velocity_m_s[i])},
                        "acceleration_m_s2": {
                            "x": 0.0,
                            "y": 0.0,
                            "z": float(run.acceleration_m_s2[i]),
                        },
                        "motion": _motion(run, i),
                        "move_id": 1,
                    },
                    s,
                )
            if force:
                w.write("/injection_force", "geometry_msgs/msg/WrenchStamped", {
                    "header": _header(s, "needle"),
                    "wrench": {"force": {"x": 0.0, "y": 0.0, "z": float(run.force_N[i])},
                               "torque": {"x": 0.0, "y": 0.0, "z": 0.0}}}, s)
                w.write("/simulation_truth", "cell_injection_msgs/msg/SimulationTruth", {
                    "header": _header(s, "needle"), "true_force_n": float(tf[i]),
                    "deformation_m": float(dm[i]), "c1_pa": float(c1[i]), "max_stress_pa": 0.0,
                    "in_contact": bool(dm[i] > 0), "punctured": False, "voltage_v": 0.0,
                    "filtered_voltage_v": 0.0}, s)
            if status and i % 50 == 0:
                w.write(
                    "/supervisor_status",
                    "cell_injection_msgs/msg/SupervisorStatus",
                    {
                        "header": _header(s, "stage"),
                        "phase": 3,
                        "phase_name": "pierce",
                        "reason": "",
                        "contact_position_m": float("nan"),
                        "puncture_position_m": float("nan"),
                        "puncture_force_n": float("nan"),
                        "peak_force_n": 0.0,
                    },
                    s,
                )
    return path


def cut(run, n, source=None):
    """The first n samples of a run (a log that stops early)."""
    return Run(source or run.source, run.time_s[:n], run.tip_z_m[:n], run.velocity_m_s[:n],
               run.acceleration_m_s2[:n], run.force_N[:n], metadata=run.metadata,
               truth={k: v[:n] for k, v in run.truth.items()})


def write_csv(
    run,
    path,
    *,
    time_unit=("time_s", 1.0),
    position=("position_um", 1e6),
    force=("force_mN", 1e3),
    comments=(),
):
    with open(path, "w") as fh:
        for c in comments:
            fh.write(f"# {c}\n")
        fh.write(f"{time_unit[0]},{position[0]},{force[0]}\n")
        for ti, zi, fi in zip(run.time_s, run.tip_z_m, run.force_N):
            fh.write(
                f"{float(ti * time_unit[1])!r},{float(zi * position[1])!r},"
                f"{float(fi * force[1])!r}\n"
            )
    return path
