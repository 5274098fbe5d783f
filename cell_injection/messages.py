"""
The content of every message the rig records, once: plain field dicts (no ROS).

Each function maps a domain object to the fields of one message type of
:data:`cell_injection.topics.RECORDED`, as nested dicts in the ``.msg``'s own names (a nested
message is a dict, a header is ``{"stamp": {"sec", "nanosec"}, "frame_id"}``).  Both halves of
the rig use them:

- the simulated-time runner (:mod:`cell_injection.supervision.simulate`) gives the dicts to the
  log writer, whose CDR encoder (:mod:`cell_injection.recording.cdr`) turns them into the bytes;
- the nodes fill their rclpy messages from the same dicts
  (:func:`cell_injection.nodes.messages.fill`) and publish them.

So a message of the ROS graph and a record of a simulated run built from the same sample carry
the same fields, to the bit (test/test_messages.py compares rclpy's serialisation with the CDR
encoder's for every type).  Numbers are Python floats, ints and bools here, as the messages'
field types require.
"""

from __future__ import annotations

import math

from . import topics

_ZERO3 = {"x": 0.0, "y": 0.0, "z": 0.0}


def stamp(t_ns: int) -> dict:
    """A builtin_interfaces/Time of ``t_ns`` nanoseconds."""
    sec, nanosec = divmod(int(t_ns), 1_000_000_000)
    return {"sec": sec, "nanosec": nanosec}


def header(t_ns: int, frame_id: str) -> dict:
    """A std_msgs/Header."""
    return {"stamp": stamp(t_ns), "frame_id": frame_id}


def _xyz(v) -> dict:
    x, y, z = v
    return {"x": float(x), "y": float(y), "z": float(z)}


def needle_state(t_ns: int, sample, frame_id: str = topics.STAGE_FRAME) -> dict:
    """
    A NeedleState (msg_defs/msg/NeedleState.msg) from a :class:`cell_injection.motion.StageSample`:
    the encoder position, the velocity, the acceleration, the motion code and the move id.
    """
    return {"header": header(t_ns, frame_id), "position_m": _xyz(sample.position_m),
            "velocity_m_s": _xyz(sample.velocity_m_s),
            "acceleration_m_s2": _xyz(sample.acceleration_m_s2),
            "motion": int(sample.motion), "move_id": int(sample.move_id)}


def injection_force(t_ns: int, reading, frame_id: str = topics.NEEDLE_FRAME) -> dict:
    """
    The measured force as a geometry_msgs/WrenchStamped, from a
    :class:`cell_injection.sensing.SensorSample`: ``wrench.force.z`` is the force of the cell on
    the needle (+z while pressing); the PVDF film measures along the needle only, the other
    components are zero.
    """
    return {"header": header(t_ns, frame_id),
            "wrench": {"force": {"x": 0.0, "y": 0.0, "z": float(reading.force_N)},
                       "torque": dict(_ZERO3)}}


def simulation_truth(t_ns: int, response, reading, frame_id: str = topics.NEEDLE_FRAME) -> dict:
    """
    A SimulationTruth (msg_defs/msg/SimulationTruth.msg) from the simulated cell's
    :class:`~cell_injection.sensing.CellResponse` and the chain's
    :class:`~cell_injection.sensing.SensorSample` of one needle state.
    """
    return {"header": header(t_ns, frame_id),
            "true_force_n": float(response.true_force_N),
            "deformation_m": float(response.deformation_m), "c1_pa": float(response.c1_Pa),
            "max_stress_pa": float(response.max_stress_Pa),
            "in_contact": bool(response.in_contact), "punctured": bool(response.punctured),
            "voltage_v": float(reading.raw_voltage_V),
            "filtered_voltage_v": float(reading.filtered_voltage_V)}


def supervisor_status(t_ns: int, status, transition=None,
                      frame_id: str = topics.STAGE_FRAME) -> dict:
    """
    A SupervisorStatus (msg_defs/msg/SupervisorStatus.msg) from a
    :class:`~cell_injection.supervision.state_machine.SupervisorStatus`.

    With ``transition``, the phase and reason are that transition's (one status per phase
    change, also when several happen within one step).
    """
    phase, reason = status.phase, status.reason
    if transition is not None:
        phase, reason = transition.to_phase, transition.reason
    return {"header": header(t_ns, frame_id),
            "phase": int(phase), "phase_name": phase.label, "reason": reason,
            "contact_position_m": float(status.contact_position_m),
            "puncture_position_m": float(status.puncture_position_m),
            "puncture_force_n": float(status.puncture_force_N),
            "peak_force_n": float(status.peak_force_N),
            "predicted_puncture_position_m": float(status.predicted_puncture_position_m),
            "puncture_probability": float(status.puncture_probability)}


def puncture_estimate(t_ns: int, estimate, frame_id: str = topics.STAGE_FRAME) -> dict:
    """
    A PunctureEstimate (msg_defs/msg/PunctureEstimate.msg) from a
    :class:`~cell_injection.analysis.live.LiveEstimate`: NaN for every number the estimate does
    not carry.
    """
    def num(x):
        return math.nan if x is None else float(x)

    def pair(x):
        return (math.nan, math.nan) if x is None else (float(x[0]), float(x[1]))

    e = estimate
    out = {"header": header(t_ns, frame_id),
           "status": e.status, "message": e.message, "samples": int(e.samples),
           "c1_pa": num(e.c1_Pa), "contact_position_m": num(e.contact_position_m),
           "deformation_m": num(e.deformation_m),
           "puncture_deformation_m": num(e.puncture_deformation_m),
           "puncture_force_n": num(e.puncture_force_N),
           "puncture_position_m": num(e.puncture_position_m),
           "puncture_probability": num(e.puncture_probability)}
    for name, value in (("c1", e.c1_ci95_Pa), ("contact", e.contact_ci95_m),
                        ("puncture_deformation", e.puncture_deformation_ci95_m),
                        ("puncture_force", e.puncture_force_ci95_N),
                        ("puncture_position", e.puncture_position_ci95_m)):
        unit = {"c1": "pa", "puncture_force": "n"}.get(name, "m")
        out[f"{name}_low_{unit}"], out[f"{name}_high_{unit}"] = pair(value)
    return out
