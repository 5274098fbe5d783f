"""
CDR encoding of message dicts from their .msg definitions, without ROS installed.

The simulated-time runner writes its logs without ROS, so it cannot use rclpy's serialisation.
This module turns a dict of a type's fields into the bytes ROS 2 publishes (XCDR1 little endian,
as Fast DDS writes it): a 4-byte encapsulation header ``00 01 00 00``, then the fields in
definition order, each primitive aligned to its own size (at most 8) relative to the end of the
header; a string is a uint32 length that counts the terminating NUL, then its bytes and the NUL; a
sequence is a uint32 element count, then the elements; a fixed array is its elements.  Padding
bytes are zero.  A missing field takes the type's default (0, False, "" or empty), as a default-
constructed ROS message would; constants are not part of the payload.

The definitions come from :func:`~cell_injection.recording.schemas.definition_text` (the project's
``msg_defs`` and the bundled standard types), so the encoder and the schema written into the log
are always the same text.  The reader's decoders (mcap_ros2's and :mod:`.columns`) are the
independent check; a test also compares the bytes with rclpy's own serialisation.

Two encoders, the same bytes: :func:`reference_encoder` walks the definition field by field for
every message; :func:`encoder` (what the log writer uses) compiles a type made of primitives,
strings and nested types once into a function that packs each run of primitives with one
precompiled :class:`struct.Struct` (a run after a string has one ``Struct`` per alignment phase).
Anything it does not handle (fixed arrays, sequences, a value that ``struct`` refuses but the
reference converts, a mapping that is not a dict, a bad field) goes to the reference encoder, so
both accept and refuse the same messages and give the same bytes (checked by a test on random
messages of every logged type).
"""

from __future__ import annotations

import math
import re
import struct
from typing import Any, Callable, Dict, List, Mapping, Optional, Tuple

from .schemas import definition_text, split_type_name

#: primitive type -> (struct format, size, default)
_PRIMITIVES = {
    "bool": ("?", 1, False), "byte": ("B", 1, 0), "char": ("B", 1, 0),
    "int8": ("b", 1, 0), "uint8": ("B", 1, 0), "int16": ("h", 2, 0), "uint16": ("H", 2, 0),
    "int32": ("i", 4, 0), "uint32": ("I", 4, 0), "int64": ("q", 8, 0), "uint64": ("Q", 8, 0),
    "float32": ("f", 4, 0.0), "float64": ("d", 8, 0.0),
}
_ARRAY = re.compile(r"^(?P<base>[^\[]+)(\[(?P<bound><=)?(?P<size>\d*)\])?$")

Field = Tuple[str, str, str, int]     # (name, base type, kind: one|fixed|seq, fixed size)
_definitions: Dict[str, List[Field]] = {}
_encoders: Dict[str, Callable[[Mapping[str, Any]], bytes]] = {}
_reference_encoders: Dict[str, Callable[[Mapping[str, Any]], bytes]] = {}


def _fields(pkg: str, name: str) -> List[Field]:
    key = f"{pkg}/{name}"
    if key in _definitions:
        return _definitions[key]
    out: List[Field] = []
    for line in definition_text(key).splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) < 2 or "=" in parts[1] or (len(parts) > 2 and parts[2].startswith("=")):
            continue                                   # a constant: not in the payload
        m = _ARRAY.match(parts[0])
        if m is None:
            raise ValueError(f"cannot parse field {line!r} of {key}")
        base = re.sub(r"<=\d+$", "", m.group("base"))  # string<=N is a plain string on the wire
        if base not in _PRIMITIVES and base not in ("string", "wstring"):
            p = base.split("/")
            base = f"{p[0]}/{p[-1]}" if len(p) > 1 else f"{pkg}/{base}"
        if m.group(2) is None:
            kind, size = "one", 0
        elif m.group("size") and not m.group("bound"):
            kind, size = "fixed", int(m.group("size"))
        else:
            kind, size = "seq", 0
        out.append((parts[1], base, kind, size))
    _definitions[key] = out
    return out


_HEADER = b"\x00\x01\x00\x00"          # XCDR1 little endian, options 0


class _Buffer:
    def __init__(self):
        self.data = bytearray(_HEADER)

    def align(self, size: int):
        pad = (-(len(self.data) - 4)) % size
        if pad:
            self.data += b"\x00" * pad

    def primitive(self, t: str, value):
        fmt, size, _ = _PRIMITIVES[t]
        self.align(size)
        if t in ("float32", "float64"):
            value = float(value)
        elif t == "bool":
            value = bool(value)
        elif isinstance(value, float) and not (math.isfinite(value) and value == int(value)):
            raise TypeError(f"{t} needs an integer, got {value!r}")
        else:
            value = int(value)
        self.data += struct.pack("<" + fmt, value)

    def string(self, value):
        if not isinstance(value, str):
            raise TypeError(f"string needs str, got {type(value).__name__}")
        raw = value.encode("utf-8")
        self.primitive("uint32", len(raw) + 1)
        self.data += raw + b"\x00"


def _default(base: str):
    if base in _PRIMITIVES:
        return _PRIMITIVES[base][2]
    if base == "string":
        return ""
    return {}


def _write(buf: _Buffer, base: str, value):
    if base in _PRIMITIVES:
        buf.primitive(base, value)
    elif base == "string":
        buf.string(value)
    elif base == "wstring":
        raise TypeError("wstring fields are not supported")
    else:
        _write_struct(buf, base, value)


def _write_struct(buf: _Buffer, type_key: str, value):
    if not isinstance(value, Mapping):
        raise TypeError(f"{type_key} needs a dict of its fields, got {type(value).__name__}")
    pkg, name = type_key.split("/")
    fields = _fields(pkg, name)
    unknown = set(value) - {f[0] for f in fields}
    if unknown:
        raise TypeError(f"{type_key} has no field(s) {sorted(unknown)}")
    for fname, base, kind, size in fields:
        v = value.get(fname)
        if kind == "one":
            _write(buf, base, _default(base) if v is None else v)
            continue
        items = [] if v is None else list(v)
        if kind == "fixed":
            if v is None:
                items = [_default(base)] * size
            if len(items) != size:
                raise TypeError(f"{type_key}.{fname} needs {size} elements, got {len(items)}")
        else:
            buf.primitive("uint32", len(items))
        for item in items:
            _write(buf, base, item)


def reference_encoder(type_name: str) -> Callable[[Mapping[str, Any]], bytes]:
    """A function dict -> CDR bytes for ``pkg/msg/Type``, field by field (cached)."""
    pkg, name = split_type_name(type_name)
    key = f"{pkg}/{name}"
    enc = _reference_encoders.get(key)
    if enc is None:
        _fields(pkg, name)                        # fails now if the definition is missing

        def enc(message, _key=key):
            buf = _Buffer()
            _write_struct(buf, _key, message)
            return bytes(buf.data)

        _reference_encoders[key] = enc
    return enc


def encoder(type_name: str) -> Callable[[Mapping[str, Any]], bytes]:
    """A function dict -> CDR bytes for ``pkg/msg/Type`` (compiled where it can be; cached)."""
    enc = _encoders.get(type_name)
    if enc is None:
        ref = reference_encoder(type_name)
        pkg, name = split_type_name(type_name)
        enc = _compile(f"{pkg}/{name}", ref) or ref
        _encoders[type_name] = enc
    return enc


def encode(type_name: str, message: Mapping[str, Any]) -> bytes:
    """CDR bytes of one message dict (see the module docstring)."""
    return encoder(type_name)(message)


class _Unsupported(Exception):
    """A type the compiler leaves to the reference encoder."""


def _run_struct(prims: List[str], start: int, lead: int = 0) -> struct.Struct:
    """One Struct packing primitives (struct codes) from offset ``start``, after ``lead`` zeros."""
    fmt, pos = ["<", "x" * lead], start + lead
    for code in prims:
        size = struct.calcsize("<" + code)
        pad = (-pos) % size
        fmt.append("x" * pad + code)
        pos += pad + size
    return struct.Struct("".join(fmt))


def _compile(type_key: str, reference: Callable) -> Optional[Callable]:
    """
    The compiled encoder of ``type_key`` (see the module docstring), or None if it has fields
    the compiler does not handle.

    The generated function first reads every leaf into a local (a missing or None field takes
    its default, exactly as :func:`_write_struct`), then concatenates runs of ``Struct.pack``
    and the strings' bytes.  The offset is known at compile time up to the first string; after
    one it is tracked at run time (``o``) and selects the run's Struct for ``o % 8``.
    """
    names: Dict[str, Any] = {"_reference": reference, "_EMPTY": {}, "_NUL": b"\x00"}
    lines: List[str] = []
    items: List[tuple] = []             # ("p", struct code, value) | ("s", encoded-bytes var)
    counter = [0]

    def new(prefix):
        counter[0] += 1
        return f"{prefix}{counter[0]}"

    def walk(key: str, var: str):
        pkg, name = key.split("/")
        fields = _fields(pkg, name)
        keys = new("K")
        names[keys] = frozenset(f[0] for f in fields)
        lines.append(f"if type({var}) is not dict or not {keys}.issuperset({var}): "
                     "raise _Unsupported")
        for fname, base, kind, _size in fields:
            if kind != "one" or base == "wstring":
                raise _Unsupported(f"{key}.{fname}")
            v = new("v")
            lines.append(f"{v} = {var}.get({fname!r})")
            if base in _PRIMITIVES:
                lines.append(f"if {v} is None: {v} = {_PRIMITIVES[base][2]!r}")
                items.append(("p", _PRIMITIVES[base][0], v))
            elif base == "string":
                raw = new("r")
                lines.append(f"if {v} is None: {v} = ''")
                lines.append(f"if type({v}) is not str: raise _Unsupported")
                lines.append(f"{raw} = {v}.encode('utf-8')")
                items.append(("p", "I", f"len({raw}) + 1"))
                items.append(("s", raw))
            else:
                lines.append(f"if {v} is None: {v} = _EMPTY")
                walk(base, v)

    try:
        walk(type_key, "m")
    except _Unsupported:
        return None
    names["_Unsupported"] = _Unsupported

    # assemble: runs of primitives, each ending at a string's bytes (or at the end)
    parts: List[str] = []
    offset: Optional[int] = 0          # known offset (None: after a string, tracked in o)
    after_string = False               # the previous string's NUL is still to be written
    run: List[tuple] = []

    def flush_run(final: bool):
        nonlocal offset, after_string
        codes = [c for _, c, _ in run]
        args = ", ".join(v for _, _, v in run)
        lead = 1 if after_string else 0
        if codes:
            s_name = new("S")
            if offset is not None:
                st = _run_struct(codes, offset, lead)
                names[s_name] = st
                parts.append(f"{s_name}.pack({args})")
                offset += st.size
            else:
                variants = tuple(_run_struct(codes, p, lead) for p in range(8))
                names[s_name] = variants
                lines_assemble.append(f"{s_name}_ = {s_name}[o & 7]")
                lines_assemble.append(f"o += {s_name}_.size")
                parts.append(f"{s_name}_.pack({args})")
            after_string = False
        elif final and after_string:
            parts.append("_NUL")
            after_string = False
        run.clear()

    lines_assemble: List[str] = []
    for item in items:
        if item[0] == "p":
            run.append(item)
            continue
        flush_run(False)
        raw = item[1]
        parts.append(raw)
        if offset is not None:
            lines_assemble.append(f"o = {offset} + len({raw})")
            offset = None
        else:
            lines_assemble.append(f"o += len({raw})")
        after_string = True
    flush_run(True)
    body = ["def _encode(m):", "    try:"]
    body += ["        " + line for line in lines + lines_assemble]
    body.append("        return " + " + ".join(["_HEADER"] + parts))
    body += ["    except Exception:", "        return _reference(m)"]
    names["_HEADER"] = _HEADER
    exec("\n".join(body), names)                                    # noqa: S102
    return names["_encode"]
