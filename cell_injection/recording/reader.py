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
    # the live estimate's summary (NaN before one, and in logs written before it existed)
    predicted_puncture_position_m: np.ndarray
    puncture_probability: np.ndarray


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
    p = _log_file(Path(path))
    rec = _read_records(p)
    note = _loss_note(rec)
    channels = _decode_channels(p, rec)
    if channels.message_count == 0:
        raise LogReadError(p, "the log holds no messages" + (f" ({note})" if note else ""))
    missing = [r for r in required if TRACK_TYPES[r] not in channels.by_type]
    if missing:
        present = ", ".join(f"{t.topic} ({t.type_name})"
                            for t in channels.topics.values()) or "none"
        want = ", ".join(f"{r} ({TRACK_TYPES[r]})" for r in missing)
        raise LogReadError(p, f"required topic missing: {want}; topics present: {present}"
                           + (f" ({note})" if note else ""))
    picked = {t: _pick(channels.by_type, TRACK_TYPES[t], t) for t in TRACK_TYPES}
    stamps = [stamp_ns(cols) for _, cols in picked.values() if cols is not None]
    t0 = int(min(s.min() for s in stamps if s.size)) if stamps else 0
    tracks = {field: (_track(track, *picked[track], t0) if picked[track][1] is not None
                      else None)
              for track, field in _TRACK_FIELDS.items()}
    return InjectionLog(path=p, metadata=rec.metadata, topics=channels.topics, t0_ns=t0,
                        **tracks, recovered=not rec.complete, note=note,
                        message_count=channels.message_count, library=rec.header.library,
                        other_messages=channels.other, bag_metadata=rec.bag_metadata)


def _log_file(p: Path) -> Path:
    """The MCAP file of a bag folder (single-file bags only) or a bare file, checked to exist."""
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
    if p.stat().st_size == 0:
        raise LogReadError(p, "the file is empty (0 bytes)")
    return p


@dataclass
class _Records:
    """What a sequential read of the file found, up to where it could read."""

    size: int
    header: Optional[Header] = None
    schemas: Dict[int, Schema] = field(default_factory=dict)
    channels: Dict[int, Channel] = field(default_factory=dict)
    metadata: Dict[str, Dict[str, str]] = field(default_factory=dict)
    bag_metadata: str = ""
    raw: Dict[int, list] = field(default_factory=dict)      # channel id -> [(log_time, data)]
    complete: bool = False                                   # the footer was read
    data_end_seen: bool = False
    error: Optional[Exception] = None                        # what ended the read early


def _read_records(p: Path) -> _Records:
    """Every record up to the end of the file or the first damage (CRCs checked)."""
    rec = _Records(size=p.stat().st_size)
    with open(p, "rb") as f:
        try:
            for r in StreamReader(f, validate_crcs=True).records:
                _take(rec, r)
        except InvalidMagic as e:
            if rec.header is None:
                raise LogReadError(p, "not an MCAP file (bad magic bytes)") from e
            rec.error = e                                # the closing magic is damaged
        except Exception as e:  # noqa: BLE001 (any damage ends the readable part)
            if rec.header is None:
                raise LogReadError(p, f"not a readable MCAP file ({type(e).__name__}: {e})") from e
            rec.error = e
    if rec.header is None:
        raise LogReadError(p, "not an MCAP file (no header record)")
    return rec


def _take(rec: _Records, r):
    if isinstance(r, Header):
        rec.header = r
    elif isinstance(r, Schema):
        rec.schemas[r.id] = r
    elif isinstance(r, Channel):
        rec.channels[r.id] = r
    elif isinstance(r, Message):
        rec.raw.setdefault(r.channel_id, []).append((r.log_time, r.data))
    elif isinstance(r, Metadata) and r.name == "rosbag2":
        rec.bag_metadata = r.metadata.get("serialized_metadata", "")
    elif isinstance(r, Metadata):
        rec.metadata[r.name] = dict(r.metadata)
    elif isinstance(r, DataEnd):
        rec.data_end_seen = True
    elif isinstance(r, Footer):
        rec.complete = True


def _loss_note(rec: _Records) -> str:
    """What an incomplete or damaged file lost (empty for a complete one)."""
    if rec.complete:
        return ""
    from mcap.stream_reader import CRCValidationError

    if isinstance(rec.error, CRCValidationError):
        return (f"the file is damaged (a chunk fails its CRC check, {rec.size} bytes); "
                f"read up to the last intact chunk before it")
    where = ("in the summary section; every message is intact" if rec.data_end_seen
             else "in the data section; read up to the last complete record")
    cause = f" ({type(rec.error).__name__})" if rec.error is not None else ""
    return f"the file is incomplete (no footer, {rec.size} bytes), cut {where}{cause}"


@dataclass
class _Channels:
    """The decoded channels: tracks by type, other topics as messages."""

    topics: Dict[str, TopicInfo] = field(default_factory=dict)
    by_type: Dict[str, List[tuple]] = field(default_factory=dict)   # type -> [(topic, columns)]
    other: Dict[str, list] = field(default_factory=dict)
    message_count: int = 0


def _decode_channels(p: Path, rec: _Records) -> _Channels:
    """Each CDR channel decoded: into columns (the tracks' types) or messages (any other)."""
    decoders = DecoderFactory()
    out = _Channels()
    for cid, items in rec.raw.items():
        ch = rec.channels.get(cid)
        schema = rec.schemas.get(ch.schema_id) if ch is not None else None
        if ch is None or schema is None or ch.message_encoding != "cdr":
            continue
        tname = _canonical(schema.name)
        payloads = [data for _, data in items]
        cols = decode_columns(tname, schema.data.decode("utf-8", "replace"), payloads)
        if cols is None:
            dec = decoders.decoder_for(ch.message_encoding, schema)
            if dec is None:
                continue
            msgs = _decode_messages(p, ch, schema, dec, payloads)
            if tname in TRACK_TYPES.values():
                try:
                    cols = columns_from_messages(tname, msgs)
                except AttributeError as e:
                    raise LogReadError(p, f"{ch.topic} carries {schema.name} without the fields "
                                          f"this package reads ({e})") from e
            else:
                out.other[ch.topic] = msgs
        out.message_count += len(payloads)
        out.topics[ch.topic] = TopicInfo(ch.topic, tname, len(payloads))
        if cols is not None:
            out.by_type.setdefault(tname, []).append((ch.topic, cols))
    return out


def _decode_messages(p, ch, schema, dec, payloads) -> list:
    msgs = []
    for data in payloads:
        try:
            msgs.append(dec(data))
        except Exception as e:                     # noqa: BLE001
            raise LogReadError(p, f"a message on {ch.topic} cannot be decoded as "
                                  f"{schema.name}: {e}") from e
    return msgs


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


def _column(cols, name, dtype):
    if dtype is list:
        return list(cols[name])
    return np.asarray(cols[name], dtype=dtype)


#: each track's type and fields: (track field, message field (its column), dtype); the message
#: fields are those of cell_injection.messages, the track fields their SI spelling
_ESTIMATE_NUMBERS = [f.name for f in dataclasses.fields(EstimateTrack)][6:]
_TRACKS = {
    "needle_state": (NeedleTrack, [
        ("x_m", "position_m.x", float), ("y_m", "position_m.y", float),
        ("z_m", "position_m.z", float), ("velocity_z_m_s", "velocity_m_s.z", float),
        ("acceleration_z_m_s2", "acceleration_m_s2.z", float), ("motion", "motion", np.uint8),
        ("move_id", "move_id", np.uint32)]),
    "injection_force": (ForceTrack, [("force_N", "wrench.force.z", float)]),
    "simulation_truth": (TruthTrack, [
        ("true_force_N", "true_force_n", float), ("deformation_m", "deformation_m", float),
        ("c1_Pa", "c1_pa", float), ("max_stress_Pa", "max_stress_pa", float),
        ("in_contact", "in_contact", bool), ("punctured", "punctured", bool),
        ("voltage_V", "voltage_v", float), ("filtered_voltage_V", "filtered_voltage_v", float)]),
    "supervisor_status": (StatusTrack, [
        ("phase", "phase", np.uint8), ("phase_name", "phase_name", list),
        ("reason", "reason", list), ("contact_position_m", "contact_position_m", float),
        ("puncture_position_m", "puncture_position_m", float),
        ("puncture_force_N", "puncture_force_n", float),
        ("peak_force_N", "peak_force_n", float),
        ("predicted_puncture_position_m", "predicted_puncture_position_m", float),
        ("puncture_probability", "puncture_probability", float)]),
    "puncture_estimate": (EstimateTrack, [
        ("status", "status", list), ("message", "message", list),
        ("samples", "samples", np.int64),
        *[(name, name.lower(), float) for name in _ESTIMATE_NUMBERS]]),
}
#: track name -> the InjectionLog field holding it
_TRACK_FIELDS = {"needle_state": "needle", "injection_force": "force",
                 "supervisor_status": "status", "simulation_truth": "truth",
                 "puncture_estimate": "estimate"}


def _track(track: str, topic: str, cols, t0: int) -> Track:
    """The track of a channel's columns, its stamps relative to ``t0``."""
    cls, fields = _TRACKS[track]
    stamp = stamp_ns(cols)
    return cls(topic, stamp, (stamp - t0) * 1e-9,
               **{name: _column(cols, col, dtype) for name, col, dtype in fields})
