"""
MCAP logs: round trip through read_log and the independent rosbags reader, metadata, recovery.
"""

import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from cell_injection.errors import ParameterError
from cell_injection.recording.reader import LogReadError, read_log
from cell_injection.recording.schemas import (
    BUNDLED_DEFINITIONS,
    LOGGED_TYPES,
    installed_definition,
    ros2msg_schema,
)
from cell_injection.recording.writer import McapLogWriter, metadata_record

sys.path.insert(0, str(Path(__file__).parent))
from recording_samples import (FORCE, NEEDLE, STATUS, T0_NS, TRUTH, force, needle,  # noqa: E402
                               status, truth, write_run)

REPO = Path(__file__).resolve().parents[1]

METADATA = {
    "cell": {"cell_radius_m": 500e-6, "membrane_thickness_m": 3e-6},
    "needle": {"tip_radius_m": 50e-6},
    "rate_law": {"rate_law": "zebrafish", "k0": 0.0624},
    "sensor": {"sensitivity_N_per_V": 0.0102, "amplifier_time_constant_s": math.inf, "seed": None,
               "lowpass_order": 2},
    "stage": {"range_m": 0.03, "frame": "stage"},
    "supervisor": {"abort_on_timeout": True, "thresholds": {"contact_N": 1e-5}},
}


def write_log(path, n=500, **kw):
    with McapLogWriter(path, METADATA, **kw) as w:
        write_run(w, n)
    return path


def test_schema_text_carries_every_dependency():
    text = ros2msg_schema(NEEDLE)
    for dep in (
        "std_msgs/Header",
        "builtin_interfaces/Time",
        "geometry_msgs/Point",
        "geometry_msgs/Vector3",
    ):
        assert text.count(f"MSG: {dep}\n") == 1
    # the top-level definition is the project's own file, verbatim
    own = (REPO / "msg_defs" / "msg" / "NeedleState.msg").read_text()
    assert text.startswith(own.rstrip("\n") + "\n")


def test_project_definitions_found_outside_the_source_tree(tmp_path, monkeypatch):
    import shutil

    from cell_injection.recording import schemas

    share = tmp_path / "prefix" / "share" / "cell_injection_msgs" / "msg"
    share.mkdir(parents=True)
    for f in (REPO / "msg_defs" / "msg").glob("*.msg"):
        shutil.copy(f, share / f.name)
    (share / "NeedleState.msg").write_text("float64 only_here\n")
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path / "prefix"))
    # the source tree wins; without it the installed share directory is used
    assert "only_here" not in schemas.definition_text(NEEDLE)
    monkeypatch.setattr(
        schemas,
        "project_msg_dirs",
        lambda: [tmp_path / "nowhere"] + list(schemas._share_dirs("cell_injection_msgs")),
    )
    assert schemas.definition_text(NEEDLE) == "float64 only_here\n"
    with pytest.raises(FileNotFoundError, match="NoSuchType"):
        schemas.definition_text("cell_injection_msgs/msg/NoSuchType")


@pytest.mark.parametrize("type_name", LOGGED_TYPES)
def test_schemas_parse_with_the_ros2_decoder(type_name):
    from mcap_ros2._dynamic import generate_dynamic

    assert type_name in generate_dynamic(type_name, ros2msg_schema(type_name))


@pytest.mark.parametrize("key", sorted(BUNDLED_DEFINITIONS))
def test_bundled_definitions_match_installed_ros(key):
    installed = installed_definition(key)
    if installed is None:
        pytest.skip(f"ROS message package for {key} not installed")
    assert BUNDLED_DEFINITIONS[key] == installed.read_text()


def test_round_trip_with_read_log(tmp_path):
    n = 500
    log = read_log(write_log(tmp_path / "run.mcap", n))
    assert not log.recovered and log.note == ""
    assert len(log.needle) == n and len(log.force) == n and len(log.status) == n // 100
    assert log.topics["/injection_force"].message_count == n
    # content: the needle descends 1 um per sample, the force grows 0.1 uN per sample
    np.testing.assert_allclose(np.diff(log.needle.z_m), -1e-6, rtol=1e-9)
    np.testing.assert_allclose(log.force.force_N, np.arange(n) * 1e-7, rtol=1e-15)
    assert log.needle.velocity_z_m_s[0] == -1e-3 and log.needle.move_id[0] == 7
    assert log.topics["/injection_force"].type_name == "geometry_msgs/msg/WrenchStamped"
    assert log.truth.in_contact.dtype == bool and log.truth.in_contact.sum() == n - 4
    assert log.truth.punctured.sum() == n - 51
    np.testing.assert_array_equal(log.truth.stamp_ns, log.force.stamp_ns)
    np.testing.assert_allclose(log.truth.true_force_N, np.arange(n) * 1.01e-7, rtol=1e-15)
    np.testing.assert_allclose(log.truth.filtered_voltage_V, np.arange(n) * 0.98e-5, rtol=1e-15)
    assert log.status.phase_name[0] == "pierce" and log.status.reason[1] == "step 100"
    assert np.isnan(log.status.puncture_force_N).all()
    # time from the header stamps, relative to the first one
    assert log.t0_ns == T0_NS
    np.testing.assert_allclose(log.needle.t_s, np.arange(n) * 1e-3, atol=1e-12)


def test_metadata_round_trip(tmp_path):
    log = read_log(write_log(tmp_path / "run.mcap"))
    assert set(log.metadata) == set(METADATA)
    assert log.metadata_value("sensor", "sensitivity_N_per_V") == 0.0102
    assert log.metadata_value("sensor", "amplifier_time_constant_s") == math.inf
    assert log.metadata_value("sensor", "seed") is None
    assert log.metadata_value("sensor", "lowpass_order") == 2
    assert log.metadata_value("rate_law", "rate_law") == "zebrafish"
    assert log.metadata_value("supervisor", "abort_on_timeout") is True
    assert log.metadata_value("supervisor", "thresholds.contact_N") == 1e-5
    with pytest.raises(LogReadError, match="metadata stage.missing"):
        log.metadata_value("stage", "missing")


def test_independent_reader_rosbags(tmp_path):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    n = 300
    path = write_log(tmp_path / "run.mcap", n)
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        counts = {c.topic: c.msgcount for c in r.connections}
        types = {c.topic: c.msgtype for c in r.connections}
        got = {}
        for c, stamp, raw in r.messages():
            got.setdefault(c.topic, []).append((stamp, r.deserialize(raw, c.msgtype)))
    assert counts == {"/needle_state": n, "/injection_force": n, "/simulation_truth": n,
                      "/supervisor_status": n // 100}
    assert types["/needle_state"] == NEEDLE and types["/supervisor_status"] == STATUS
    assert types["/injection_force"] == FORCE and types["/simulation_truth"] == TRUTH
    i = 123
    stamp, m = got["/injection_force"][i]
    assert stamp == T0_NS + i * 1_000_000
    assert m.wrench.force.z == force(i, stamp)["wrench"]["force"]["z"] and m.wrench.torque.x == 0
    assert m.header.frame_id == "needle" and m.header.stamp.nanosec == stamp % 1_000_000_000
    _, tr = got["/simulation_truth"][i]
    ref = truth(i, stamp)
    for key in ("voltage_v", "filtered_voltage_v", "true_force_n", "deformation_m", "c1_pa",
                "max_stress_pa", "in_contact", "punctured"):
        assert getattr(tr, key) == ref[key], key
    _, s = got["/needle_state"][i]
    assert s.position_m.z == needle(i, stamp)["position_m"]["z"] and s.motion == 1
    _, st = got["/supervisor_status"][2]
    assert st.phase == 3 and st.phase_name == "pierce" and math.isnan(st.puncture_position_m)


def test_rclpy_messages_are_written_with_rclpy_serialisation(tmp_path):
    pytest.importorskip("rclpy")
    msgs = pytest.importorskip("cell_injection_msgs.msg")
    from geometry_msgs.msg import WrenchStamped

    path = tmp_path / "rclpy.mcap"
    with McapLogWriter(path, METADATA) as w:
        for i in range(20):
            m = WrenchStamped()
            m.wrench.force.z = i * 1e-6
            m.header.stamp.sec, m.header.stamp.nanosec = 100, i * 1000
            tr = msgs.SimulationTruth(header=m.header, punctured=i > 10)
            w.write("/injection_force", FORCE, m, 100 * 10**9 + i * 1000)
            w.write("/simulation_truth", TRUTH, tr, 100 * 10**9 + i * 1000)
            w.write(
                "/needle_state", NEEDLE, needle(i, 100 * 10**9 + i * 1000), 100 * 10**9 + i * 1000
            )
    log = read_log(path)
    np.testing.assert_array_equal(log.force.force_N, np.arange(20) * 1e-6)
    assert log.truth.punctured.sum() == 9


def test_cdr_bytes_are_written_as_they_are(tmp_path):
    from mcap_ros2._dynamic import serialize_dynamic

    encode = serialize_dynamic(FORCE, ros2msg_schema(FORCE))[FORCE]
    path = tmp_path / "raw.mcap"
    with McapLogWriter(path, METADATA) as w:
        for i in range(5):
            t = T0_NS + i
            w.write("/injection_force", FORCE, memoryview(encode(force(i, t))), t)
            w.write("/needle_state", NEEDLE, needle(i, t), t)
    np.testing.assert_array_equal(read_log(path).force.force_N, np.arange(5) * 1e-7)


def test_vectorised_columns_equal_the_generic_decoder(tmp_path):
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader
    from mcap_ros2.decoder import DecoderFactory

    from cell_injection.recording.columns import (FIELDS, columns_from_messages, decode_columns,
                                                  sample_decoder)

    rng = np.random.default_rng(4)
    path = tmp_path / "mixed.mcap"
    frames = ["", "a", "stage", "needle_tip_frame_7"]          # string lengths change the padding
    with McapLogWriter(path, METADATA) as w:
        for i in range(200):
            t = T0_NS + i * 997
            n = needle(i, t)
            n["header"]["frame_id"] = frames[i % 4]
            n["position_m"] = dict(zip("xyz", rng.normal(size=3)))
            n["motion"], n["move_id"] = int(rng.integers(0, 5)), int(rng.integers(0, 2**32))
            w.write("/needle_state", NEEDLE, n, t)
            f = force(i, t)
            f["header"]["frame_id"] = frames[(i // 3) % 4]
            f["wrench"] = {k: dict(zip("xyz", rng.normal(size=3))) for k in ("force", "torque")}
            w.write("/injection_force", FORCE, f, t)
            tr = truth(i, t)
            tr["header"]["frame_id"] = frames[(i // 2) % 4]
            tr.update(true_force_n=float(rng.normal()), c1_pa=float(rng.normal()),
                      in_contact=bool(i % 3), punctured=bool(i % 5), voltage_v=float(rng.normal()))
            w.write("/simulation_truth", TRUTH, tr, t)
    schemas, channels, payloads = {}, {}, {}
    with open(path, "rb") as fh:
        for r in StreamReader(fh).records:
            if isinstance(r, Schema):
                schemas[r.id] = r
            elif isinstance(r, Channel):
                channels[r.id] = r
            elif isinstance(r, Message):
                payloads.setdefault(r.channel_id, []).append(r.data)
    for cid, datas in payloads.items():
        schema = schemas[channels[cid].schema_id]
        fast = decode_columns(schema.name, schema.data.decode(), datas)
        assert fast is not None, schema.name
        dec = DecoderFactory().decoder_for("cdr", schema)
        slow = columns_from_messages(schema.name, [dec(d) for d in datas])
        for name in ["header.stamp.sec", "header.stamp.nanosec", "header.frame_id"] + [
                n for n, _ in FIELDS[schema.name]]:
            np.testing.assert_array_equal(
                np.asarray(fast[name]), np.asarray(slow[name]), err_msg=name
            )
        # the nodes' per-message decoder: the same values, message by message
        one = sample_decoder(schema.name)
        for k, d in enumerate(datas):
            s = one(d)
            assert s.stamp_ns == int(slow["header.stamp.sec"][k]) * 10**9 + int(
                slow["header.stamp.nanosec"][k])
            assert s.frame_id == slow["header.frame_id"][k]
            for n, _ in FIELDS[schema.name]:
                assert getattr(s, n.replace(".", "_")) == np.asarray(slow[n])[k], n
        # bytes of another layout are refused, not misread
        assert one(datas[0][:15]) is None
        assert one(datas[0][:-1]) is None
        assert one(b"\x00\x00" + bytes(datas[0][2:])) is None       # big-endian CDR


def write_with_schemas(path, library, schemas, steps):
    """
    An MCAP file written by another library: ``schemas`` topic -> (type name, definition text),
    each message serialised from that text; ``steps``: (t_ns, {topic: message dict}) in order.
    """
    from mcap.writer import Writer
    from mcap_ros2._dynamic import serialize_dynamic

    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="ros2", library=library)
        chans = {}
        for topic, (name, text) in schemas.items():
            sid = w.register_schema(name, "ros2msg", text.encode())
            chans[topic] = (w.register_channel(topic, "cdr", sid),
                            serialize_dynamic(name, text)[name])
        for t, messages in steps:
            for topic, msg in messages.items():
                ch, encode = chans[topic]
                w.add_message(ch, log_time=t, publish_time=t, data=encode(msg))
        w.finish()


def test_foreign_schema_is_read_through_the_generic_decoder(tmp_path):
    # a WrenchStamped from a driver whose definition text differs (comments of another
    # distribution) and a SimulationTruth of another version of the interface (one more field)
    force_text = ros2msg_schema(FORCE).replace("# A wrench", "# Another distribution's wrench", 1)
    truth_text = ros2msg_schema(TRUTH).replace("bool punctured",
                                               "bool punctured\nfloat64 extra_n", 1)
    assert force_text != ros2msg_schema(FORCE) and truth_text != ros2msg_schema(TRUTH)
    path = tmp_path / "foreign.mcap"
    write_with_schemas(path, "other", {"/injection_force": (FORCE, force_text),
                                       "/simulation_truth": (TRUTH, truth_text),
                                       "/needle_state": (NEEDLE, ros2msg_schema(NEEDLE))},
                       [(T0_NS + i, {"/injection_force": force(i, T0_NS + i),
                                     "/simulation_truth": {**truth(i, T0_NS + i), "extra_n": 1.0},
                                     "/needle_state": needle(i, T0_NS + i)}) for i in range(10)])
    log = read_log(path)
    np.testing.assert_array_equal(log.force.force_N, np.arange(10) * 1e-7)
    assert log.truth.punctured.sum() == 0 and log.library == "other"
    np.testing.assert_array_equal(log.truth.true_force_N, np.arange(10) * 1.01e-7)


def chunk_ends_and_counts(path):
    """
    (end offset, force messages in the chunks up to this one) per chunk, from mcap's own index.
    """
    from mcap.records import Chunk, Message
    from mcap.stream_reader import StreamReader, breakup_chunk

    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    force_channel = next(c.id for c in summary.channels.values() if c.topic == "/injection_force")
    ends = sorted(ci.chunk_start_offset + ci.chunk_length for ci in summary.chunk_indexes)
    with open(path, "rb") as f:
        chunks = [r for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)]
    assert len(chunks) == len(ends)
    out, total = [], 0
    for end, chunk in zip(ends, chunks):
        total += sum(1 for r in breakup_chunk(chunk)
                     if isinstance(r, Message) and r.channel_id == force_channel)
        out.append((end, total))
    return out


def test_truncated_file_recovers_every_complete_chunk(tmp_path):
    n = 400
    full = write_log(tmp_path / "full.mcap", n, chunk_size=2048)
    data = full.read_bytes()
    chunks = chunk_ends_and_counts(full)
    assert len(chunks) >= 8 and chunks[-1][1] == n
    cuts = [chunks[1][0] + 5, chunks[3][0], chunks[3][0] + 1, (chunks[5][0] + chunks[6][0]) // 2,
            chunks[-1][0] - 3, chunks[-1][0] + 40, len(data) - 9]
    for cut in cuts:
        part = tmp_path / f"cut_{cut}.mcap"
        part.write_bytes(data[:cut])
        log = read_log(part)
        assert log.recovered and "incomplete" in log.note
        # every message of every chunk that ends before the cut, and nothing else
        expected = [count for end, count in chunks if end <= cut][-1]
        assert len(log.force) == expected, cut
        assert abs(len(log.needle) - expected) <= 1, cut     # a chunk may end between the two
        np.testing.assert_allclose(log.force.force_N, np.arange(expected) * 1e-7, rtol=1e-15)
        assert set(log.metadata) == set(METADATA)      # metadata comes before the first chunk


def test_damaged_chunk_is_reported_and_the_chunks_before_it_are_kept(tmp_path):
    n = 400
    full = write_log(tmp_path / "full.mcap", n, chunk_size=2048, compression="none")
    chunks = chunk_ends_and_counts(full)
    data = bytearray(full.read_bytes())
    data[chunks[4][0] - 200] ^= 0xFF             # flip a byte inside the fifth chunk's messages
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    log = read_log(bad)
    assert log.recovered and "CRC" in log.note
    assert len(log.force) == chunks[3][1]


def test_writer_hands_each_chunk_to_the_os_at_once(tmp_path):
    path = tmp_path / "live.mcap"
    w = McapLogWriter(path, METADATA, chunk_size=2048)
    write_run(w, 200)
    # while the writer is still open, another reader sees the chunks written so far
    log = read_log(path)
    assert log.recovered and 0 < len(log.force) < 200
    w.close()
    assert len(read_log(path).force) == 200


def test_flush_interval_bounds_the_time_a_chunk_stays_open(tmp_path):
    path = tmp_path / "slow.mcap"
    # a huge chunk size relative to the data
    w = McapLogWriter(path, METADATA, flush_interval_s=0.5)
    for i in range(30):
        t = T0_NS + i * 100_000_000                                 # 10 Hz
        w.write("/injection_force", FORCE, force(i, t), t)
        w.write("/needle_state", NEEDLE, needle(i, t), t)
    log = read_log(path)
    # a chunk is closed once it spans 0.5 s of log time: at most 5 samples can still be pending
    assert log.recovered and len(log.force) >= 30 - 6
    w.close()


WRITER_SCRIPT = textwrap.dedent("""
    import sys, time
    sys.path.insert(0, {test_dir!r})
    from cell_injection.recording.writer import McapLogWriter, install_signal_handlers
    from recording_samples import write_run, T0_NS, NEEDLE, FORCE, needle, force
    w = McapLogWriter(sys.argv[1], {{"sensor": {{"seed": 1}}}}, chunk_size=4096)
    mode = sys.argv[2]
    # Python's own SIGINT handler, whatever this process inherited (a shell's background job
    # starts with SIGINT ignored, and an ignored SIGINT stays ignored: the log closes, nothing
    # is raised)
    import signal
    signal.signal(signal.SIGINT, signal.SIG_IGN if mode == "ign" else signal.default_int_handler)
    if mode != "kill":
        install_signal_handlers(w)
    print("ready", flush=True)
    i = 0
    try:
        while i < 2_000_000:                     # bounded; the test stops it long before
            t = T0_NS + i * 1_000_000
            w.write("/needle_state", NEEDLE, needle(i, t), t)
            w.write("/injection_force", FORCE, force(i, t), t)
            i += 1
            if i % 500 == 0:
                time.sleep(0.01)
    except KeyboardInterrupt:
        print("interrupted", i, flush=True)
        sys.exit(3)
    except Exception as exc:           # an ignored SIGINT: the log closed, the program went on
        print("closed", i, type(exc).__name__, flush=True)
        sys.exit(4)
""")


def run_writer(tmp_path, mode):
    path = tmp_path / f"{mode}.mcap"
    script = WRITER_SCRIPT.format(test_dir=str(Path(__file__).parent))
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.Popen([sys.executable, "-c", script, str(path), mode], env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "ready"
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and (not path.exists() or path.stat().st_size < 60_000):
            time.sleep(0.02)
        assert path.stat().st_size >= 60_000, (
            p.stderr.read() if p.poll() is not None else "too slow"
        )
        p.send_signal({"kill": signal.SIGKILL, "term": signal.SIGTERM, "int": signal.SIGINT,
                       "ign": signal.SIGINT}[mode])
        out, err = p.communicate(timeout=20)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    return path, p.returncode, out, err


def test_kill_9_leaves_a_readable_log(tmp_path):
    path, rc, _, _ = run_writer(tmp_path, "kill")
    assert rc == -signal.SIGKILL
    log = read_log(path)
    assert log.recovered
    n = len(log.force)
    assert n > 100 and abs(len(log.needle) - n) <= 1
    # what is there is a gap-free prefix of what was written
    np.testing.assert_allclose(log.force.force_N, np.arange(n) * 1e-7, rtol=1e-15)
    assert log.metadata == {"sensor": {"seed": "1"}}


def test_sigterm_closes_the_log_and_still_terminates(tmp_path):
    path, rc, _, err = run_writer(tmp_path, "term")
    assert rc == -signal.SIGTERM, err           # the signal was passed on, not swallowed
    log = read_log(path)
    assert not log.recovered and len(log.force) > 100


def test_sigint_closes_the_log_and_raises_keyboardinterrupt(tmp_path):
    path, rc, out, err = run_writer(tmp_path, "int")
    assert rc == 3 and "interrupted" in out, err
    log = read_log(path)
    assert not log.recovered
    written = int(out.split()[-1])
    assert abs(len(log.force) - written) <= 1


def test_bad_logs_get_clear_errors(tmp_path):
    with pytest.raises(LogReadError, match="no such file"):
        read_log(tmp_path / "nope.mcap")
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(LogReadError, match=r"empty.mcap.*empty"):
        read_log(empty)
    text = tmp_path / "notes.mcap"
    text.write_text("time,force\n0,1\n")
    with pytest.raises(LogReadError, match=r"notes.mcap.*not an MCAP file"):
        read_log(text)
    nomsg = tmp_path / "nomsg.mcap"
    McapLogWriter(nomsg, METADATA).close()
    with pytest.raises(LogReadError, match="no messages"):
        read_log(nomsg)
    onlyforce = tmp_path / "onlyforce.mcap"
    with McapLogWriter(onlyforce, METADATA) as w:
        w.write("/injection_force", FORCE, force(0, T0_NS), T0_NS)
    with pytest.raises(
        LogReadError, match=r"onlyforce.mcap.*required topic missing: needle_state"
    ):
        read_log(onlyforce)
    assert len(read_log(onlyforce, required=("injection_force",)).force) == 1


def test_writer_rejects_bad_input(tmp_path):
    with pytest.raises(ParameterError, match="path"):
        McapLogWriter(tmp_path / "no_dir" / "x.mcap")
    with McapLogWriter(tmp_path / "x.mcap", METADATA) as w:
        with pytest.raises(ParameterError, match="stamp_ns"):
            w.write("/injection_force", FORCE, force(0, T0_NS), -5)
        with pytest.raises(ParameterError, match="message"):
            w.write("/injection_force", FORCE, {"wrench": {"force": {"z": "heavy"}}}, T0_NS)
        w.write("/injection_force", FORCE, force(0, T0_NS), T0_NS)
        with pytest.raises(ParameterError, match="already carries"):
            w.write("/injection_force", NEEDLE, needle(0, T0_NS), T0_NS)
        with pytest.raises(ParameterError, match="type_name"):
            w.write("/x", "NotAType", {}, T0_NS)
    with pytest.raises(ParameterError, match="closed"):
        w.write("/injection_force", FORCE, force(1, T0_NS), T0_NS)


def test_metadata_record_is_text():
    rec = metadata_record(
        {"a": 1.5, "b": "x", "c": [1, 2], "d": {"e": False}, "f": np.float64(0.25)}
    )
    assert rec == {"a": "1.5", "b": "x", "c": "[1, 2]", "d.e": "false", "f": "0.25"}
    with pytest.raises(ParameterError):
        metadata_record(3.0)


def test_an_ignored_sigint_still_closes_the_log_and_stays_ignored(tmp_path):
    path, rc, out, err = run_writer(tmp_path, "ign")
    # the program kept running (the signal stayed ignored) and its next write found the log
    # closed, complete and readable
    assert rc == 4 and "ParameterError" in out, (rc, out, err)
    log = read_log(path)
    assert not log.recovered and len(log.force) > 100


def test_the_status_summary_of_the_live_estimate_is_read_and_older_logs_read_nan(tmp_path):
    """
    supervisor_status carries the live estimate's summary (predicted puncture z, probability
    that the needle passed it): read back as written; a log from before those fields existed
    (its SupervisorStatus definition lacks them) still reads, with NaN there.
    """
    path = tmp_path / "new.mcap"
    with McapLogWriter(path, METADATA) as w:
        for i in range(6):
            t = T0_NS + i * 1000
            s = status(i, t)
            s.update(predicted_puncture_position_m=-2e-4 - i * 1e-6,
                     puncture_probability=i / 10)
            w.write("/supervisor_status", STATUS, s, t)
            w.write("/needle_state", NEEDLE, needle(i, t), t)
            w.write("/injection_force", FORCE, force(i, t), t)
    st = read_log(path).status
    np.testing.assert_array_equal(st.predicted_puncture_position_m, -2e-4 - np.arange(6) * 1e-6)
    np.testing.assert_array_equal(st.puncture_probability, np.arange(6) / 10)

    text = ros2msg_schema(STATUS)
    old = "\n".join(line for line in text.splitlines()
                    if not line.startswith(("float64 predicted_puncture_position_m",
                                            "float64 puncture_probability")))
    assert old != text and "puncture_probability" not in old.split("====")[0]
    path = tmp_path / "old.mcap"
    times = [T0_NS + i * 1000 for i in range(4)]
    write_with_schemas(path, "older", {"/supervisor_status": (STATUS, old),
                                       "/needle_state": (NEEDLE, ros2msg_schema(NEEDLE)),
                                       "/injection_force": (FORCE, ros2msg_schema(FORCE))},
                       [(t, {"/supervisor_status": status(i, t), "/needle_state": needle(i, t),
                             "/injection_force": force(i, t)}) for i, t in enumerate(times)])
    st = read_log(path).status
    assert st.phase.size == 4 and np.all(np.isnan(st.predicted_puncture_position_m))
    assert np.all(np.isnan(st.puncture_probability))
    np.testing.assert_array_equal(st.peak_force_N, np.arange(4) * 1e-7)
