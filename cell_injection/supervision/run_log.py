"""
The log of one run, as the supervisor node and the simulated-time runner keep it: where it goes,
the extra records it carries and when it may close (pure logic; the records themselves are
:mod:`.log_records`).
"""

from __future__ import annotations

import json
from datetime import datetime
from pathlib import Path
from typing import Mapping, Optional

from ..errors import ParameterError
from .state_machine import Phase

#: a run aborted before its safe retract finished keeps its log open this long at least [s]
SAFE_RETRACT_LOG_S = 10.0


def bag_path(log_dir, log_name: str, now: datetime) -> Path:
    """
    The bag folder of a new run: ``log_name`` in ``log_dir`` (``~`` expanded; a ``.mcap`` suffix
    dropped: the folder is named without it), or ``injection_<UTC time of now>`` when the name
    is empty; ``_2``, ``_3``... appended so that a run never overwrites an earlier run's log.
    """
    folder = Path(log_dir).expanduser()
    name = log_name or now.strftime("injection_%Y%m%dT%H%M%S_%fZ")
    if name.endswith(".mcap"):
        name = name[:-len(".mcap")]
    path, n = folder / name, 1
    while path.exists():
        n += 1
        path = folder / f"{name}_{n}"
    return path


def extra_records(text: str) -> dict:
    """The records of ``extra_metadata_json`` (``{name: {parameter: value}}``; empty: none)."""
    if not text:
        return {}
    try:
        records = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ParameterError("extra_metadata_json", text[:60], "", f"is not JSON: {exc}") from None
    if not isinstance(records, dict) or not all(isinstance(v, dict) for v in records.values()):
        raise ParameterError("extra_metadata_json", text[:60], "",
                             "must be a JSON object of records {name: {parameter: value}}")
    return records


def extra_metadata_json(records: Optional[Mapping]) -> str:
    """``extra_metadata_json`` of ``records`` (empty for none), as :func:`extra_records` reads."""
    return json.dumps(records) if records else ""


def may_close(supervisor, since_end_s: float, log_tail_s: float) -> bool:
    """
    Whether the log of a finished run may close ``since_end_s`` after the run ended: after
    ``log_tail_s``, or :data:`SAFE_RETRACT_LOG_S` at least while an aborted run's safe retract
    is still under way.
    """
    waiting = supervisor.phase is Phase.ABORTED and not supervisor.safe_retract_complete
    return since_end_s >= (max(log_tail_s, SAFE_RETRACT_LOG_S) if waiting else log_tail_s)
