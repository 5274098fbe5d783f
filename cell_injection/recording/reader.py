"""
Read an injection log (MCAP, ros2 profile) into numpy arrays, without ROS.

The file is read sequentially (mcap's stream reader with CRC checks, mcap_ros2's CDR decoder),
so a log whose writer was killed (no summary, no footer, a chunk cut in the middle) is read up to
its last complete chunk: :attr:`InjectionLog.recovered` is then True and
:attr:`InjectionLog.note` says what was lost.  Tracks are found by message type (the topic names
are kept for reference).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, NamedTuple, Optional, Sequence

import numpy as np
from mcap.exceptions import InvalidMagic
from mcap.records import Channel, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory

from ..errors import ParameterError
from ..topics import RECORDED
from .columns import columns_from_messages, decode_columns, stamp_ns

#: Track name -> message type.  ``required`` of :func:`read_log` takes these names.
TRACK_TYPES = {t.name: t.type_name for t in RECORDED}


class LogReadError(ParameterError):
    """A log cannot be used; the message names the file and what is wrong or missing."""

    def __init__(self, path, why: str):
        super().__init__("log", str(path), "", why)


@dataclass(frozen=True)
class Track:
    """What every track has: its topic and one header stamp per message."""

    topic: str
    stamp_ns: np.ndarray          # header stamps [ns] (int64)
    t_s: np.ndarray               # stamps relative to InjectionLog.t0_ns [s]

    def __len__(self):
        return self.stamp_ns.size


@dataclass(frozen=True)
class NeedleTrack(Track):
    x_m: np.ndarray
    y_m: np.ndarray
    z_m: np.ndarray
    velocity_z_m_s: np.ndarray
    acceleration_z_m_s2: np.ndarray
    motion: np.ndarray            # uint8, NeedleState.MOTION_*
    move_id: np.ndarray           # uint32


@dataclass(frozen=True)
class ForceTrack(Track):
    """The measured force (geometry_msgs/WrenchStamped): ``wrench.force.z``."""

    force_N: np.ndarray               # calibrated, filtered


@dataclass(frozen=True)
class TruthTrack(Track):
    """
    The simulation's truth (cell_injection_msgs/SimulationTruth); absent from a rig's log. Its
    stamps are those of the force samples they belong to.
    """

    true_force_N: np.ndarray
    deformation_m: np.ndarray
    c1_Pa: np.ndarray
    max_stress_Pa: np.ndarray
    in_contact: np.ndarray            # bool
    punctured: np.ndarray             # bool
    voltage_V: np.ndarray             # raw amplifier output
    filtered_voltage_V: np.ndarray


@dataclass(frozen=True)
class StatusTrack(Track):
    phase: np.ndarray                 # uint8, SupervisorStatus.PHASE_*
    phase_name: List[str]
    reason: List[str]
    contact_position_m: np.ndarray
    puncture_position_m: np.ndarray
    puncture_force_N: np.ndarray
    peak_force_N: np.ndarray


@dataclass(frozen=True)
class EstimateTrack(Track):
    """
    The supervisor's live estimates (PunctureEstimate.msg; NaN where status is not "ok"), each
    stamped with the last force sample it uses.
    """

    status: List[str]
    message: List[str]
    samples: np.ndarray
    c1_Pa: np.ndarray
    c1_low_Pa: np.ndarray
    c1_high_Pa: np.ndarray
    contact_position_m: np.ndarray
    contact_low_m: np.ndarray
    contact_high_m: np.ndarray
    deformation_m: np.ndarray
    puncture_deformation_m: np.ndarray
    puncture_deformation_low_m: np.ndarray
    puncture_deformation_high_m: np.ndarray
    puncture_force_N: np.ndarray
    puncture_force_low_N: np.ndarray
    puncture_force_high_N: np.ndarray
    puncture_position_m: np.ndarray
    puncture_position_low_m: np.ndarray
    puncture_position_high_m: np.ndarray
    puncture_probability: np.ndarray


class TopicInfo(NamedTuple):
    """A channel of the log: its topic, message type and how many messages it holds."""

    topic: str
    type_name: str
    message_count: int


@dataclass(frozen=True)
class InjectionLog:
    path: Path
    metadata: Dict[str, Dict[str, str]]
    topics: Dict[str, TopicInfo]
    t0_ns: int                                  # earliest header stamp of the tracks
    needle: Optional[NeedleTrack]
    force: Optional[ForceTrack]
    status: Optional[StatusTrack]
    truth: Optional[TruthTrack] = None           # simulated runs only
    estimate: Optional[EstimateTrack] = None     # the supervisor's live estimate, if it ran
    # the file was incomplete and read as far as possible
    recovered: bool = False
    note: str = ""
    message_count: int = 0
    library: str = ""
    other_messages: Dict[str, list] = field(default_factory=dict)   # topic -> decoded messages
    bag_metadata: str = ""          # rosbag2's own record (the bag's metadata.yaml body), if any

    def metadata_value(self, record: str, key: str, default: Any = None):
        """A metadata value decoded back from its JSON text (strings stay strings)."""
        rec = self.metadata.get(record)
        if rec is None or key not in rec:
            if default is not None:
                return default
            raise LogReadError(self.path, f"metadata {record}.{key} is missing"
                               + ("" if rec is not None else f" (no {record!r} record)"))
        text = rec[key]
        try:
            return json.loads(text)
        except ValueError:
            return text


def read_log(path, required: Sequence[str] = ("needle_state", "injection_force")) -> InjectionLog:
    """
    Read a log: a rosbag2 bag folder or a bare .mcap file.

    ``required`` names the tracks that must be present (see :data:`TRACK_TYPES`).
    """
    for r in required:
        if r not in TRACK_TYPES:
            raise ParameterError("required", r, "", f"must be among {sorted(TRACK_TYPES)}")
    p = Path(path)
    if p.is_dir():
        from .bag import bag_paths

        try:
            files = bag_paths(p)
        except ParameterError as exc:
            raise LogReadError(p, exc.why) from None
        if len(files) > 1:
            raise LogReadError(p, f"the bag is split into {len(files)} files; "
                                  "only single-file bags are read")
        p = files[0]
    if not p.is_file():
        raise LogReadError(p, "no such file or bag folder")
    size = p.stat().st_size
    if size == 0:
        raise LogReadError(p, "the file is empty (0 bytes)")

    schemas: Dict[int, Schema] = {}
    channels: Dict[int, Channel] = {}
    metadata: Dict[str, Dict[str, str]] = {}
    bag_metadata = ""
    raw: Dict[int, list] = {}                   # channel id -> [(log_time, data)]
    header = None
    complete, data_end_seen, error = False, False, None
    with open(p, "rb") as f:
        reader = StreamReader(f, validate_crcs=True)
        records = reader.records
        try:
            for rec in records:
                if isinstance(rec, Header):
                    header = rec
                elif isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Message):
                    raw.setdefault(rec.channel_id, []).append((rec.log_time, rec.data))
                elif isinstance(rec, Metadata) and rec.name == "rosbag2":
                    bag_metadata = rec.metadata.get("serialized_metadata", "")
                elif isinstance(rec, Metadata):
                    metadata[rec.name] = dict(rec.metadata)
                elif isinstance(rec, DataEnd):
                    data_end_seen = True
                elif isinstance(rec, Footer):
                    complete = True
        except InvalidMagic as e:
            if header is None:
                raise LogReadError(p, "not an MCAP file (bad magic bytes)") from e
            error = e                                 # the closing magic is damaged
        except Exception as e:  # noqa: BLE001 (any damage ends the readable part)
            if header is None:
                raise LogReadError(p, f"not a readable MCAP file ({type(e).__name__}: {e})") from e
            error = e
    if header is None:
        raise LogReadError(p, "not an MCAP file (no header record)")

    note = ""
    if not complete:
        from mcap.stream_reader import CRCValidationError

        if isinstance(error, CRCValidationError):
            note = (f"the file is damaged (a chunk fails its CRC check, {size} bytes); "
                    f"read up to the last intact chunk before it")
        else:
            where = ("in the summary section; every message is intact" if data_end_seen
                     else "in the data section; read up to the last complete record")
            cause = f" ({type(error).__name__})" if error is not None else ""
            note = f"the file is incomplete (no footer, {size} bytes), cut {where}{cause}"

    decoders = DecoderFactory()
    topics: Dict[str, TopicInfo] = {}
    by_type: Dict[str, List[tuple]] = {}              # type -> [(topic, columns)]
    other: Dict[str, list] = {}
    n_total = 0
    for cid, items in raw.items():
        ch = channels.get(cid)
        schema = schemas.get(ch.schema_id) if ch is not None else None
        if ch is None or schema is None or ch.message_encoding != "cdr":
            continue
        tname = _canonical(schema.name)
        payloads = [data for _, data in items]
        cols = decode_columns(tname, schema.data.decode("utf-8", "replace"), payloads)
        if cols is None:
            dec = decoders.decoder_for(ch.message_encoding, schema)
            if dec is None:
                continue
            msgs = []
            for data in payloads:
                try:
                    msgs.append(dec(data))
                except Exception as e:                     # noqa: BLE001
                    raise LogReadError(p, f"a message on {ch.topic} cannot be decoded as "
                                          f"{schema.name}: {e}") from e
            if tname in TRACK_TYPES.values():
                try:
                    cols = columns_from_messages(tname, msgs)
                except AttributeError as e:
                    raise LogReadError(p, f"{ch.topic} carries {schema.name} without the fields "
                                          f"this package reads ({e})") from e
            else:
                other[ch.topic] = msgs
        n_total += len(payloads)
        topics[ch.topic] = TopicInfo(ch.topic, tname, len(payloads))
        if cols is not None:
            by_type.setdefault(tname, []).append((ch.topic, cols))

    if n_total == 0:
        raise LogReadError(p, "the log holds no messages" + (f" ({note})" if note else ""))
    missing = [r for r in required if TRACK_TYPES[r] not in by_type]
    if missing:
        present = ", ".join(f"{t.topic} ({t.type_name})" for t in topics.values()) or "none"
        want = ", ".join(f"{r} ({TRACK_TYPES[r]})" for r in missing)
        raise LogReadError(p, f"required topic missing: {want}; topics present: {present}"
                           + (f" ({note})" if note else ""))

    picked = {t: _pick(by_type, TRACK_TYPES[t], t) for t in TRACK_TYPES}
    stamps = [stamp_ns(cols) for _, cols in picked.values() if cols is not None]
    t0 = int(min(s.min() for s in stamps if s.size)) if stamps else 0

    return InjectionLog(
        path=p,
        metadata=metadata,
        topics=topics,
        t0_ns=t0,
        needle=(
            _needle(*picked["needle_state"], t0) if picked["needle_state"][1] is not None else None
        ),
        force=(
            _force(*picked["injection_force"], t0)
            if picked["injection_force"][1] is not None
            else None
        ),
        status=(
            _status(*picked["supervisor_status"], t0)
            if picked["supervisor_status"][1] is not None
            else None
        ),
        truth=(
            _truth(*picked["simulation_truth"], t0)
            if picked["simulation_truth"][1] is not None
            else None
        ),
        estimate=(
            _estimate(*picked["puncture_estimate"], t0)
            if picked["puncture_estimate"][1] is not None
            else None
        ),
        recovered=not complete,
        note=note,
        message_count=n_total,
        library=header.library,
        other_messages=other,
        bag_metadata=bag_metadata,
    )


# --- helpers --------------------------------------------------------------------------------

def _canonical(name: str) -> str:
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[-1]}" if len(parts) in (2, 3) else name


def _pick(by_type, type_name, track):
    """The channel of a type: the one named like the track if there are several."""
    found = by_type.get(type_name, [])
    if not found:
        return "", None
    for topic, cols in found:
        if topic.rstrip("/").split("/")[-1] == track:
            return topic, cols
    return max(found, key=lambda tc: len(tc[1]["header.stamp.sec"]))


def _times(cols, t0):
    stamp = stamp_ns(cols)
    return stamp, (stamp - t0) * 1e-9


def _f(cols, name, dtype=float):
    return np.asarray(cols[name], dtype=dtype)


def _needle(topic, c, t0) -> NeedleTrack:
    stamp, t = _times(c, t0)
    return NeedleTrack(
        topic, stamp, t, _f(c, "position_m.x"), _f(c, "position_m.y"), _f(c, "position_m.z"),
        _f(c, "velocity_m_s.z"), _f(c, "acceleration_m_s2.z"), _f(c, "motion", np.uint8),
        _f(c, "move_id", np.uint32))


def _force(topic, c, t0) -> ForceTrack:
    stamp, t = _times(c, t0)
    return ForceTrack(topic, stamp, t, _f(c, "wrench.force.z"))


def _truth(topic, c, t0) -> TruthTrack:
    stamp, t = _times(c, t0)
    return TruthTrack(
        topic, stamp, t, _f(c, "true_force_n"), _f(c, "deformation_m"), _f(c, "c1_pa"),
        _f(c, "max_stress_pa"), _f(c, "in_contact", bool), _f(c, "punctured", bool),
        _f(c, "voltage_v"), _f(c, "filtered_voltage_v"))


def _status(topic, c, t0) -> StatusTrack:
    stamp, t = _times(c, t0)
    return StatusTrack(
        topic, stamp, t, _f(c, "phase", np.uint8), list(c["phase_name"]), list(c["reason"]),
        _f(c, "contact_position_m"), _f(c, "puncture_position_m"), _f(c, "puncture_force_n"),
        _f(c, "peak_force_n"))


def _estimate(topic, c, t0) -> EstimateTrack:
    stamp, t = _times(c, t0)
    numbers = [f.name for f in dataclasses.fields(EstimateTrack)][6:]
    return EstimateTrack(topic, stamp, t, list(c["status"]), list(c["message"]),
                         _f(c, "samples", np.int64),
                         **{name: _f(c, name.lower()) for name in numbers})
