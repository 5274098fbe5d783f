"""
The cell and the sensor chain of a run: from the log's metadata, or from command-line options.

Metadata records (see :mod:`cell_injection.supervision.log_records`) hold JSON values; a
quantity is read under the one name its node's parameter table gives it, from the record of the
node that owns it: the cell as the lab models it from ``model`` (``cell_radius_um``,
``membrane_thickness_um``, ``tip_radius_um``, ``alpha``, ``law``, ``formulation``), the chain from
``sensor`` (``lowpass_cutoff_Hz``, ``lowpass_order``, ``amplifier_time_constant_s``). A CSV from a
rig gives the same names in its ``# name = value`` comments (the ``csv`` record). The sample rate
is never read: the time stamps are what the filter ran at. An option given explicitly wins over
the log. A missing cell parameter is an error (the fit cannot scale the master curve without
it); a missing filter or amplifier parameter only means that its effect is not corrected, which
the run's warnings say.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Optional

from .chain import ChainSpec
from .run import RunError

#: quantity -> (its name in the node's parameter table, factor to SI)
CELL_NAMES = {
    "cell_radius_m": ("cell_radius_um", 1e-6),
    "membrane_thickness_m": ("membrane_thickness_um", 1e-6),
    "tip_radius_m": ("tip_radius_um", 1e-6),
    "alpha": ("alpha", 1.0),
}
CHAIN_NAMES = {
    "lowpass_cutoff_Hz": ("lowpass_cutoff_Hz", 1.0),
    "lowpass_order": ("lowpass_order", 1.0),
    "amplifier_time_constant_s": ("amplifier_time_constant_s", 1.0),
}
#: the records the cell and the chain are read from, in order
CELL_RECORDS, CHAIN_RECORDS = ("model", "csv"), ("sensor", "csv")


@dataclass(frozen=True)
class CellSpec:
    cell_radius_m: float
    membrane_thickness_m: float
    tip_radius_m: float
    alpha: float = 0.2
    formulation: Optional[str] = None
    law: str = "mooney-rivlin"

    def key(self):
        return (self.tip_radius_m / self.cell_radius_m, self.alpha, self.formulation, self.law)


def _decode(text):
    if not isinstance(text, str):
        return text
    try:
        return json.loads(text)
    except ValueError:
        return text


def _lookup(metadata: dict, records, name: str, factor: float):
    """The number under ``name`` in the first of ``records`` that has one, in SI; else None."""
    for rec in records:
        v = _decode((metadata.get(rec) or {}).get(name))
        if v is not None and not isinstance(v, bool) and isinstance(v, (int, float)):
            return float(v) * factor
    return None


def _text(metadata: dict, records, name: str):
    for rec in records:
        v = (metadata.get(rec) or {}).get(name)
        if isinstance(v, str):
            return _decode(v) if v.startswith('"') else v
    return None


def _values(metadata: dict, names: dict, records, overrides: dict) -> dict:
    """Each quantity of ``names`` from ``overrides``, else from the log (None where neither)."""
    vals = {}
    for q, (name, factor) in names.items():
        v = overrides.get(q)
        vals[q] = _lookup(metadata, records, name, factor) if v is None else v
    return vals


def cell_spec(metadata: dict, source: str, overrides: Optional[dict] = None) -> CellSpec:
    overrides = overrides or {}
    vals = _values(metadata, CELL_NAMES, CELL_RECORDS, overrides)
    if vals["alpha"] is None:
        # the paper's value for zebrafish embryos (Section 5.2, after Tan et al.)
        vals["alpha"] = 0.2
    missing = [q for q, v in vals.items() if v is None]
    if missing:
        raise RunError(source, "cell parameters missing from the log and the options: "
                       + ", ".join(f"{m} (give --{CELL_NAMES[m][0].replace('_', '-')})"
                                   for m in missing))
    law = _text(metadata, CELL_RECORDS, "law") or "mooney-rivlin"
    formulation = overrides.get("formulation")
    if formulation is None:
        formulation = _text(metadata, CELL_RECORDS, "formulation")
    return CellSpec(vals["cell_radius_m"], vals["membrane_thickness_m"], vals["tip_radius_m"],
                    vals["alpha"], formulation, law)


def chain_spec(
    metadata: dict, measured_rate_Hz: float, overrides: Optional[dict] = None
) -> ChainSpec:
    vals = _values(metadata, CHAIN_NAMES, CHAIN_RECORDS, overrides or {})
    rate = measured_rate_Hz       # the time stamps are what the filter actually ran at
    order = int(vals["lowpass_order"]) if vals["lowpass_order"] is not None else 2
    tau = vals["amplifier_time_constant_s"]
    if tau is not None and not math.isfinite(tau):
        tau = math.inf
    return ChainSpec(sample_rate_Hz=rate, lowpass_cutoff_Hz=vals["lowpass_cutoff_Hz"],
                     lowpass_order=order, amplifier_time_constant_s=tau)
