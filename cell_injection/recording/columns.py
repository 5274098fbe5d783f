"""
Message fields as numpy columns: a vectorised CDR decoder for the fixed-layout track types.

NeedleState, WrenchStamped and SimulationTruth are a std_msgs/Header followed by fixed-size
primitives (nested messages of primitives flatten to the same layout), so once
the length of ``header.frame_id`` is known every field sits at a fixed byte offset.  Messages with
the same frame_id length are stacked into one byte array and each field is read with a single
numpy view: about ten times faster than decoding message by message, which matters for a 1 kHz
log of minutes.  The fast path is taken only when the file's schema is exactly this package's
definition and the payload is little-endian CDR; anything else goes through mcap_ros2's generic
decoder (:func:`columns_from_messages`), and a test checks that both give the same columns.

CDR (XCDR1, as ROS 2 writes it): a 4-byte encapsulation header (``00 01 00 00`` for little
endian), then each primitive aligned to its own size relative to the start of the payload;
a string is a uint32 length (including the terminating NUL) and its bytes.
"""

from __future__ import annotations

import struct
from collections import namedtuple
from typing import Callable, Dict, List, Optional, Sequence

import numpy as np

from .. import topics
from .schemas import ros2msg_schema

NEEDLE_STATE = topics.NEEDLE_STATE.type_name
INJECTION_FORCE = topics.INJECTION_FORCE.type_name
SIMULATION_TRUTH = topics.SIMULATION_TRUTH.type_name
SUPERVISOR_STATUS = topics.SUPERVISOR_STATUS.type_name
PUNCTURE_ESTIMATE = topics.PUNCTURE_ESTIMATE.type_name

_VECTOR = ("x", "<f8"), ("y", "<f8"), ("z", "<f8")

#: (field path, numpy dtype) after the header, in message order.
FIELDS = {
    NEEDLE_STATE: [(f"{v}.{c}", d) for v in ("position_m", "velocity_m_s", "acceleration_m_s2")
                   for c, d in _VECTOR] + [("motion", "u1"), ("move_id", "<u4")],
    INJECTION_FORCE: [(f"wrench.{v}.{c}", d) for v in ("force", "torque") for c, d in _VECTOR],
    SIMULATION_TRUTH: [("true_force_n", "<f8"), ("deformation_m", "<f8"), ("c1_pa", "<f8"),
                       ("max_stress_pa", "<f8"), ("in_contact", "?"), ("punctured", "?"),
                       ("voltage_v", "<f8"), ("filtered_voltage_v", "<f8")],
    SUPERVISOR_STATUS: [("phase", "u1"), ("phase_name", "str"), ("reason", "str"),
                        ("contact_position_m", "<f8"), ("puncture_position_m", "<f8"),
                        ("puncture_force_n", "<f8"), ("peak_force_n", "<f8"),
                        ("predicted_puncture_position_m", "<f8"),
                        ("puncture_probability", "<f8")],
    PUNCTURE_ESTIMATE: [("status", "str"), ("message", "str"), ("samples", "<u4")] + [
        (f"{q}{end}", "<f8") for q, ends in (
            ("c1", ("_pa", "_low_pa", "_high_pa")),
            ("contact", ("_position_m", "_low_m", "_high_m")), ("deformation_m", ("",)),
            ("puncture_deformation", ("_m", "_low_m", "_high_m")),
            ("puncture_force", ("_n", "_low_n", "_high_n")),
            ("puncture_position", ("_m", "_low_m", "_high_m")),
            ("puncture_probability", ("",))) for end in ends],
}
#: fields a log written before they existed lacks: read as this value there
ADDED_LATER = {SUPERVISOR_STATUS: {"predicted_puncture_position_m": float("nan"),
                                   "puncture_probability": float("nan")}}
_FIXED = (NEEDLE_STATE, INJECTION_FORCE, SIMULATION_TRUTH)
_CDR_LE = b"\x00\x01"
_known_schema: Dict[str, str] = {}


def _schema_is_ours(type_name: str, schema_text: str) -> bool:
    if type_name not in _known_schema:
        try:
            _known_schema[type_name] = ros2msg_schema(type_name)
        except FileNotFoundError:
            _known_schema[type_name] = ""
    return schema_text == _known_schema[type_name]


def _layout(fields, frame_len: int):
    """Byte offsets (into the payload after the encapsulation header) for one frame_id length."""
    pos = 12 + frame_len                    # sec, nanosec, string length, string bytes
    offsets = []
    for name, dtype in fields:
        size = np.dtype(dtype).itemsize
        pos = (pos + size - 1) // size * size
        offsets.append((name, dtype, pos))
        pos += size
    return offsets, pos


def decode_columns(type_name: str, schema_text: str, payloads: Sequence[bytes]) -> Optional[dict]:
    """Columns of a fixed-layout type, or None when the fast path does not apply."""
    if type_name not in _FIXED or not payloads or not _schema_is_ours(type_name, schema_text):
        return None
    fields = FIELDS[type_name]
    n = len(payloads)
    sizes = np.fromiter((len(b) for b in payloads), dtype=np.int64, count=n)
    if sizes.min() < 16:
        return None
    heads = np.frombuffer(b"".join(bytes(b[:16]) for b in payloads), dtype=np.uint8).reshape(n, 16)
    if np.any(heads[:, 0:2] != np.frombuffer(_CDR_LE, np.uint8)):
        return None                          # big-endian or another encoding: generic path
    frame_len = heads[:, 12:16].copy().view("<u4").ravel().astype(np.int64)
    out = {name: np.empty(n, dtype=dtype) for name, dtype in fields}
    out["header.stamp.sec"] = heads[:, 4:8].copy().view("<i4").ravel().astype(np.int64)
    out["header.stamp.nanosec"] = heads[:, 8:12].copy().view("<u4").ravel().astype(np.int64)
    frame_ids: List[str] = [""] * n
    for length in np.unique(frame_len):
        idx = np.flatnonzero(frame_len == length)
        offsets, end = _layout(fields, int(length))
        if np.any(sizes[idx] < 4 + end):
            return None                      # shorter than the layout says: not this type
        block = np.frombuffer(b"".join(bytes(payloads[i][:4 + end]) for i in idx),
                              dtype=np.uint8).reshape(idx.size, 4 + end)
        for name, dtype, off in offsets:
            size = np.dtype(dtype).itemsize
            out[name][idx] = block[:, 4 + off:4 + off + size].copy().view(dtype).ravel()
        stop = 16 + max(int(length) - 1, 0)          # the string's bytes without its NUL
        for i in idx:
            frame_ids[i] = bytes(payloads[i][16:stop]).decode("utf-8", "replace")
    out["header.frame_id"] = frame_ids
    return out


_STRUCT_CODES = {"<f8": "d", "u1": "B", "<u4": "I", "?": "?"}
_sample_types: Dict[str, type] = {}
_sample_structs: Dict[tuple, struct.Struct] = {}


def sample_type(type_name: str) -> type:
    """
    The record one message of a fixed-layout type decodes to (:func:`sample_decoder`): a named
    tuple of ``stamp_ns``, ``frame_id`` and the fields of :data:`FIELDS` in message order, dots
    spelled as underscores (NeedleState: ``position_m_z``, ``velocity_m_s_z``, ``motion`` ...).
    """
    if type_name not in _FIXED:
        raise KeyError(f"{type_name} is not a fixed-layout type ({', '.join(_FIXED)})")
    if type_name not in _sample_types:
        names = ["stamp_ns", "frame_id"] + [n.replace(".", "_") for n, _ in FIELDS[type_name]]
        _sample_types[type_name] = namedtuple(type_name.rsplit("/", 1)[-1] + "Sample", names)
    return _sample_types[type_name]


def _sample_struct(type_name: str, frame_len: int) -> struct.Struct:
    key = (type_name, frame_len)
    if key not in _sample_structs:
        offsets, _ = _layout(FIELDS[type_name], frame_len)
        fmt, pos = ["<"], 4 + 12 + frame_len            # after the header's string bytes
        for _name, dtype, off in offsets:
            fmt.append("x" * (4 + off - pos) + _STRUCT_CODES[dtype])
            pos = 4 + off + np.dtype(dtype).itemsize
        _sample_structs[key] = struct.Struct("".join(fmt))
    return _sample_structs[key]


def sample_decoder(type_name: str) -> Callable[[bytes], Optional[tuple]]:
    """
    A decoder of one message of a fixed-layout type (this package's definitions, as the nodes
    publish them), for the 1 kHz inputs of a node: CDR bytes -> :func:`sample_type`, or None when
    the bytes are not little-endian CDR of that layout (too short, another encapsulation).  One
    precompiled :class:`struct.Struct` per frame_id length; a few microseconds a message against
    about 40 of rclpy's ``deserialize_message`` (a test checks both give the same values).
    """
    make = sample_type(type_name)._make
    head = struct.Struct("<iII")

    def decode(data: bytes):
        if len(data) < 16 or data[0:2] != _CDR_LE:
            return None
        sec, nanosec, frame_len = head.unpack_from(data, 4)
        st = _sample_struct(type_name, frame_len)
        start = 16 + frame_len
        if len(data) < start + st.size:
            return None
        frame_id = bytes(data[16:16 + max(frame_len - 1, 0)]).decode("utf-8", "replace")
        return make((sec * 1_000_000_000 + nanosec, frame_id) + st.unpack_from(data, start))

    return decode


def columns_from_messages(type_name: str, messages) -> dict:
    """The same columns from decoded messages (any schema mcap_ros2 can parse)."""
    def get(m, path):
        for part in path.split("."):
            m = getattr(m, part)
        return m

    out = {
        "header.stamp.sec": np.array(
            [get(m, "header.stamp.sec") for m in messages], dtype=np.int64
        ),
        "header.stamp.nanosec": np.array(
            [get(m, "header.stamp.nanosec") for m in messages], dtype=np.int64
        ),
        "header.frame_id": [get(m, "header.frame_id") for m in messages],
    }
    later = ADDED_LATER.get(type_name, {})
    for name, dtype in FIELDS[type_name]:
        if name in later and messages and not hasattr(messages[0], name):
            values = [later[name]] * len(messages)     # an older log: the field did not exist
        else:
            values = [get(m, name) for m in messages]
        out[name] = values if dtype == "str" else np.array(values, dtype=dtype)
    return out


def stamp_ns(cols: dict) -> np.ndarray:
    return cols["header.stamp.sec"] * 1_000_000_000 + cols["header.stamp.nanosec"]
