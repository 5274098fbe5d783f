"""
The metadata records of an injection log, exactly as the supervisor node writes them.

The supervisor node stores its own parameters as the record ``supervisor`` and fetches those of
its peer nodes (``stage_node``, ``sensor_node``, ``model_node``) through their parameter
services, storing each under the node name without ``_node``.  A peer's record therefore holds
every row of that node's parameter table (after the node resolved its "choose for me" values)
plus the parameters every rclpy node declares by itself.  The simulated-time runs
(:mod:`cell_injection.supervision.simulate`, ``cell-injection campaign``) build the same records
here from the same tables, so that a log from the ROS graph and a simulated one carry the same
topics, types and metadata keys.

Pure Python: the node tables live in modules without ROS imports.
"""

from __future__ import annotations

from typing import Mapping, Optional

from ..motion import parameters as stage_table
from .parameters import NODE_PARAMETERS

#: Parameters every rclpy node declares by itself (they are listed by its parameter services).
ROS_NODE_PARAMETERS = {"use_sim_time": False, "start_type_description_service": True}

#: The supervisor's peers and the record each is stored under (its ``peer_nodes`` default).
PEER_RECORDS = {"stage_node": "stage", "sensor_node": "sensor", "model_node": "model"}

#: The cell's geometry and membrane law, which the sensor's simulated cell and the model node
#: must share (the rate law may differ: the simulated embryo's C1 is not the lab's prior model).
CELL_GEOMETRY_KEYS = ("cell_radius_um", "membrane_thickness_um", "tip_radius_um", "law", "alpha")


def cell_disagreement(model: Mapping, sensor: Mapping, rel_tol: float = 1e-9) -> Optional[str]:
    """
    Why the sensor's simulated cell and the model node describe different cells (None: they
    agree, or a record lacks the rows, as a real sensor's does). ``alpha`` counts only for a
    Mooney-Rivlin law.
    """
    keys = [k for k in CELL_GEOMETRY_KEYS if k in model and k in sensor]
    if len(keys) < 3:
        return None
    for k in keys:
        if k == "alpha" and model.get("law") == "neo-hookean":
            continue
        a, b = model[k], sensor[k]
        if isinstance(a, (int, float)) and isinstance(b, (int, float)):
            same = abs(a - b) <= rel_tol * max(abs(a), abs(b))
        else:
            same = a == b
        if not same:
            return (f"the sensor's simulated cell and the model node describe different cells: "
                    f"{k} = {b!r} (sensor_node) against {a!r} (model_node)")
    return None


def model_values(model) -> dict:
    """
    The model-node table values (``cell_radius_um`` ... ``formulation``) describing ``model``.

    ``model``: a :class:`~cell_injection.mechanics.CellModel`.  A rate law equal to a preset is
    named by it; any other Eq. (27) law is ``custom`` with its coefficients.
    """
    from ..mechanics.rate_law import RATE_LAW_PRESETS, ConstantRateLaw
    from ..nodes import model_parameters as mp

    v = mp.defaults()
    if not hasattr(model, "geometry"):          # a stand-in model: what its describe() says
        d = model.describe() if hasattr(model, "describe") else {}
        for stem in ("cell_radius", "membrane_thickness", "tip_radius"):
            if f"{stem}_m" in d:
                v[f"{stem}_um"] = float(d[f"{stem}_m"]) * 1e6
        if d.get("rate_law") in mp.RATE_LAW_CHOICES:
            v["rate_law"] = d["rate_law"]
        return v
    g = model.geometry
    v.update(cell_radius_um=g.cell_radius_m * 1e6,
             membrane_thickness_um=g.membrane_thickness_m * 1e6,
             tip_radius_um=g.tip_radius_m * 1e6, formulation=model.formulation)
    v["law"] = getattr(model.law, "name", "mooney-rivlin")
    if v["law"] != "neo-hookean":
        v["law"] = "mooney-rivlin"
        v["alpha"] = float(model.law.alpha)
    law = model.rate_law
    if isinstance(law, ConstantRateLaw):
        v.update(rate_law="constant", c1_Pa=float(law.c1_value_Pa))
    else:
        coeffs = {k: float(getattr(law, k)) for k in ("k0", "k1", "k2", "g0", "g1", "g2")}
        preset = next((name for name, p in RATE_LAW_PRESETS.items()
                       if all(getattr(p, k) == c for k, c in coeffs.items())), None)
        v["rate_law"] = preset or "custom"
        if preset is None:
            v.update(coeffs)
    return v


def sensor_values(model_vals: Mapping, cell, sensor, frame_id: str = "needle") -> dict:
    """
    The sensor-node table values of a simulated cell over ``model_vals`` and a sensor chain.

    ``cell``: a :class:`~cell_injection.sensing.cell_contact.SimulatedCell` (its ``describe()``
    gives the cell rows); ``sensor``: the :class:`~cell_injection.sensing.SensorParameters`
    used (its seed is the one the node would have resolved and logged).
    """
    from ..nodes import sensor_parameters as sp

    v = sp.defaults()
    v.update({k: model_vals[k] for k in sp.MODEL_KEYS if k in model_vals})
    cell_rows = cell.describe()
    v.update({k: cell_rows[k] for k in sp.CELL_KEYS if k in cell_rows})
    s = sensor.as_dict()
    v.update({k: s[k] for k in sp.SENSOR_KEYS if k != "seed"})
    v["seed"] = -1 if s["seed"] is None else int(s["seed"])
    v["frame_id"] = frame_id
    return v


def stage_values(limits, start_z_m: float, rate_Hz: float, **overrides) -> dict:
    """The stage-node table values of a stage with ``limits`` starting at ``start_z_m``."""
    v = stage_table.defaults()
    v.update(travel_lower_m=[float(x) for x in limits.lower_m],
             travel_upper_m=[float(x) for x in limits.upper_m],
             max_velocity_m_s=float(limits.max_velocity_m_s),
             max_acceleration_m_s2=float(limits.max_acceleration_m_s2),
             max_jerk_m_s3=float(limits.max_jerk_m_s3),
             encoder_resolution_m=float(limits.encoder_resolution_m),
             initial_position_m=[0.0, 0.0, float(start_z_m)], publish_rate_Hz=float(rate_Hz))
    v.update(overrides)
    return v


def supervisor_values(sup_params, **node_overrides) -> dict:
    """The supervisor's own record: its threshold table and its node table."""
    v = {p.name: p.default for p in NODE_PARAMETERS}
    v.update(node_overrides)
    v.update(sup_params.as_dict())
    return v


def log_records(supervisor: Mapping, stage: Mapping, sensor: Mapping, model: Mapping,
                extra: Optional[Mapping] = None) -> dict:
    """The metadata records of a log: the supervisor's own, then one per peer node."""
    records = {"supervisor": dict(supervisor)}
    for node, values in (("stage_node", stage), ("sensor_node", sensor), ("model_node", model)):
        records[PEER_RECORDS[node]] = {**dict(values), **ROS_NODE_PARAMETERS}
    for name, rec in (extra or {}).items():
        records[name] = dict(rec)
    return records
