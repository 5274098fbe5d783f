"""
The compiled CDR encoder against the field-by-field reference encoder, byte for byte.

The log writer uses :func:`cdr.encoder` (one precompiled ``struct.Struct`` per run of fixed-size
fields, one per alignment phase after a string); :func:`cdr.reference_encoder` walks the
definition for every message.  Both must give the same bytes for every message and refuse the
same ones with the same error.  That the reference's bytes are what ROS reads is shown in
test_recording_bag.py (rclpy) and test_recording_mcap.py (mcap_ros2, rosbags).
"""

import math
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

from cell_injection.recording import cdr
from cell_injection.recording.schemas import LOGGED_TYPES

sys.path.insert(0, str(Path(__file__).parent))
from recording_samples import STATUS, T0_NS, needle, status  # noqa: E402

_INT_RANGE = {"byte": (0, 255), "char": (0, 255), "int8": (-128, 127), "uint8": (0, 255),
              "int16": (-2**15, 2**15 - 1), "uint16": (0, 2**16 - 1),
              "int32": (-2**31, 2**31 - 1), "uint32": (0, 2**32 - 1),
              "int64": (-2**63, 2**63 - 1), "uint64": (0, 2**64 - 1)}

#: test-only types: every primitive after strings of every length, nested, arrays (reference)
SYNTHETIC = {
    "cdrtest/AllKinds": """\
uint8 FLAG=3
string first
bool b
int8 i8
float64 d
string second
uint16 u16
float32 f
int64 i64
cdrtest/Inner inner
char c
string<=8 bounded
uint64 u64
int32 i32
byte y
int16 i16
uint32 u32
string last
""",
    "cdrtest/Inner": "float32 f\nstring s\nfloat64 d\nuint8 u\n",
    "cdrtest/WithArrays": "string s\nfloat64[3] fixed\nint32[] seq\ncdrtest/Inner[<=2] inner\n",
}
TYPES = list(LOGGED_TYPES) + ["cdrtest/msg/AllKinds", "cdrtest/msg/Inner",
                              "cdrtest/msg/WithArrays"]


@pytest.fixture(autouse=True)
def synthetic_definitions(monkeypatch):
    real = cdr.definition_text
    monkeypatch.setattr(cdr, "definition_text",
                        lambda key: SYNTHETIC.get(key) or real(key))
    yield
    for cache in (cdr._definitions, cdr._encoders, cdr._reference_encoders):
        for key in [k for k in cache if k.startswith("cdrtest/")]:
            del cache[key]


def _float(rng):
    pick = rng.integers(0, 12)
    special = [math.nan, math.inf, -math.inf, -0.0, 5e-324, 1.7976931348623157e308]
    if pick < len(special):
        return special[pick]
    if pick == 6:
        return int(rng.integers(-10**6, 10**6))          # an int where a float goes
    if pick == 7:
        return bool(rng.integers(0, 2))
    if pick == 8:
        return np.float64(rng.standard_normal())
    if pick == 9:
        return np.float32(rng.standard_normal())
    return float(rng.standard_normal() * 10.0 ** rng.integers(-30, 30))


def _int(rng, base):
    lo, hi = _INT_RANGE[base]
    pick = rng.integers(0, 7)
    if pick == 0:
        return lo
    if pick == 1:
        return hi
    if pick == 2:
        return bool(rng.integers(0, 2))
    if pick == 3:
        return float(int(rng.integers(0, 100)))          # integral float: the reference's int()
    if pick == 4:
        return np.int64(rng.integers(0, 100))
    return int(rng.integers(lo, hi, endpoint=True, dtype=np.uint64 if lo == 0 else np.int64))


def _string(rng):
    alphabet = "abcXYZ09 _-\u00e9\u00df\u4e2d\U0001f600"
    return "".join(alphabet[k] for k in rng.integers(0, len(alphabet), rng.integers(0, 18)))


def _value(rng, base):
    if base in ("float32", "float64"):
        v = _float(rng)
        if base == "float32" and isinstance(v, float) and math.isfinite(v) and abs(v) > 3e38:
            v = 1e38
        return v
    if base == "bool":
        return [True, False, 0, 1, np.bool_(True)][rng.integers(0, 5)]
    if base in _INT_RANGE:
        return _int(rng, base)
    if base == "string":
        return _string(rng)
    return _message(rng, base)


def _message(rng, key):
    pkg, name = key.split("/")
    out = {}
    for fname, base, kind, size in cdr._fields(pkg, name):
        pick = rng.integers(0, 10)
        if pick == 0:
            continue                                          # missing: the default
        if pick == 1:
            out[fname] = None                                 # None: the default too
            continue
        if kind == "one":
            out[fname] = _value(rng, base)
        else:
            n = size if kind == "fixed" else int(rng.integers(0, 3))
            out[fname] = [_value(rng, base) for _ in range(n)]
    return out


@pytest.mark.parametrize("type_name", TYPES)
def test_compiled_encoder_gives_the_reference_bytes_on_random_messages(type_name):
    pkg, _, name = type_name.split("/")
    key = f"{pkg}/{name}"
    fast, ref = cdr.encoder(type_name), cdr.reference_encoder(type_name)
    if "WithArrays" not in type_name:
        assert fast is not ref                 # the compiled path is the one under test
    rng = np.random.default_rng(zlib.crc32(type_name.encode()))
    for _ in range(400):
        msg = _message(rng, key)
        assert fast(msg) == ref(msg), msg


def test_every_alignment_phase_after_a_string():
    """A string of each length 0..16 puts the fields after it at every offset mod 8."""
    for n in range(17):
        for m in range(9):
            msg = status(n, T0_NS + n)
            msg.update(phase_name="p" * n, reason="r" * m)
            msg["header"]["frame_id"] = "f" * ((n + m) % 9)
            assert cdr.encode(STATUS, msg) == cdr.reference_encoder(STATUS)(msg)
            kinds = {"first": "a" * n, "second": "b" * m, "last": "c" * (n % 5), "b": True,
                     "d": 1.5, "f": 2.5, "u64": 2**64 - 1, "inner": {"s": "s" * m, "d": 3.0}}
            assert (cdr.encode("cdrtest/msg/AllKinds", kinds)
                    == cdr.reference_encoder("cdrtest/msg/AllKinds")(kinds))


BAD = [
    ("unknown field", lambda m: m.update(no_such_field=1.0)),
    ("unknown nested field", lambda m: m["header"].update(seq=1)),
    ("nested not a mapping", lambda m: m.update(position_m=[1.0, 2.0, 3.0])),
    ("string not a str", lambda m: m["header"].update(frame_id=b"stage")),
    ("non-integral float for an int", lambda m: m.update(move_id=1.5)),
    ("negative unsigned", lambda m: m.update(move_id=-1)),
    ("out of range", lambda m: m.update(motion=256)),
    ("float not a number", lambda m: m["position_m"].update(z="x")),
    ("lone surrogate", lambda m: m["header"].update(frame_id="\ud800")),
]


@pytest.mark.parametrize("what,spoil", BAD, ids=[b[0] for b in BAD])
def test_both_encoders_refuse_the_same_messages(what, spoil):
    name = LOGGED_TYPES[0]
    msg = needle(3, T0_NS)
    spoil(msg)
    with pytest.raises(Exception) as ref_err:
        cdr.reference_encoder(name)(msg)
    with pytest.raises(Exception) as fast_err:
        cdr.encoder(name)(msg)
    assert type(fast_err.value) is type(ref_err.value)
    assert str(fast_err.value) == str(ref_err.value)


def test_other_mappings_and_numpy_values_encode_as_the_reference():
    from types import MappingProxyType

    msg = needle(5, T0_NS + 7)
    msg["position_m"] = MappingProxyType({"x": np.float32(0.1), "y": np.int16(-3), "z": 2})
    msg["motion"], msg["move_id"] = np.uint8(2), np.uint32(2**32 - 1)
    name = LOGGED_TYPES[0]
    assert cdr.encoder(name)(msg) == cdr.reference_encoder(name)(msg)
