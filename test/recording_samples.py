"""Message dicts for the recording tests (the fields of msg_defs/msg/*.msg)."""

T0_NS = 1_700_000_000_000_000_000
NEEDLE = "cell_injection_msgs/msg/NeedleState"
FORCE = "geometry_msgs/msg/WrenchStamped"
TRUTH = "cell_injection_msgs/msg/SimulationTruth"
STATUS = "cell_injection_msgs/msg/SupervisorStatus"
ESTIMATE = "cell_injection_msgs/msg/PunctureEstimate"


def header(t_ns, frame="stage"):
    return {
        "stamp": {"sec": t_ns // 1_000_000_000, "nanosec": t_ns % 1_000_000_000},
        "frame_id": frame,
    }


def needle(i, t_ns):
    return {"header": header(t_ns), "position_m": {"x": 1e-3, "y": -2e-3, "z": 5e-3 - i * 1e-6},
            "velocity_m_s": {"x": 0.0, "y": 0.0, "z": -1e-3},
            "acceleration_m_s2": {"x": 0.0, "y": 0.0, "z": 0.0}, "motion": 1, "move_id": 7}


def force(i, t_ns):
    return {"header": header(t_ns, "needle"),
            "wrench": {"force": {"x": 0.0, "y": 0.0, "z": i * 1e-7},
                       "torque": {"x": 0.0, "y": 0.0, "z": 0.0}}}


def truth(i, t_ns):
    return {"header": header(t_ns, "needle"), "true_force_n": i * 1.01e-7,
            "deformation_m": i * 1e-6, "c1_pa": 1.3e5, "max_stress_pa": i * 10.0,
            "in_contact": i > 3, "punctured": i > 50, "voltage_v": i * 1e-5,
            "filtered_voltage_v": i * 0.98e-5}


def status(i, t_ns, phase=3, name="pierce"):
    return {"header": header(t_ns), "phase": phase, "phase_name": name, "reason": f"step {i}",
            "contact_position_m": 4.9e-3, "puncture_position_m": float("nan"),
            "puncture_force_n": float("nan"), "peak_force_n": i * 1e-7}


def estimate(i, t_ns):
    nan = float("nan")
    ok = i > 3
    numbers = {k: (i * 1e-6 if ok else nan) for k in (
        "c1_pa", "c1_low_pa", "c1_high_pa", "contact_position_m", "contact_low_m",
        "contact_high_m", "deformation_m", "puncture_deformation_m", "puncture_deformation_low_m",
        "puncture_deformation_high_m", "puncture_force_n", "puncture_force_low_n",
        "puncture_force_high_n", "puncture_position_m", "puncture_position_low_m",
        "puncture_position_high_m", "puncture_probability")}
    return {"header": header(t_ns), "status": "ok" if ok else "no contact yet",
            "message": "" if ok else "the force does not show a contact yet", "samples": 20 * i,
            **numbers}


def write_run(w, n, dt_ns=1_000_000, status_every=100):
    """n needle states, forces and truths, and a status every ``status_every`` samples."""
    for i in range(n):
        t = T0_NS + i * dt_ns
        w.write("/needle_state", NEEDLE, needle(i, t), t)
        w.write("/injection_force", FORCE, force(i, t), t)
        w.write("/simulation_truth", TRUTH, truth(i, t), t)
        if i % status_every == 0:
            w.write("/supervisor_status", STATUS, status(i, t), t)
