"""
rosbag2 bags: the folder layout rosbags' directory reader accepts, QoS, recovery after SIGKILL.
"""

import json
import os
import re
import signal
import struct
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from cell_injection import cli
from cell_injection.errors import ParameterError
from cell_injection.recording.bag import BagWriter, bag_paths, type_hash
from cell_injection.recording.cdr import encode
from cell_injection.recording.qos import TOPIC_QOS, QosProfile, offered_qos_text
from cell_injection.recording.reader import read_log
from cell_injection.recording.recover import recover
from cell_injection.recording.schemas import LOGGED_TYPES
from cell_injection.recording.writer import McapLogWriter

sys.path.insert(0, str(Path(__file__).parent))
from recording_samples import (ESTIMATE, FORCE, NEEDLE, STATUS, T0_NS, TRUTH,  # noqa: E402
                               estimate, force, needle, status, truth, write_run)

REPO = Path(__file__).resolve().parents[1]
STORE = get_typestore(Stores.ROS2_JAZZY)
BEST_EFFORT = QosProfile(history="unknown", depth=0, reliability="best_effort")


def read_folder(folder):
    """(connections by topic, decoded messages by topic) through rosbags' directory reader."""
    with AnyReader([Path(folder)], default_typestore=STORE) as r:
        conns = {c.topic: c for c in r.connections}
        msgs = {}
        for c, _, raw in r.messages():
            msgs.setdefault(c.topic, []).append(r.deserialize(raw, c.msgtype))
    return conns, msgs


def test_bag_folder_is_read_by_rosbags_directory_reader(tmp_path):
    folder = tmp_path / "run"
    with BagWriter(folder, {"sensor": {"seed": 1}},
                   offered_qos={"/needle_state": [BEST_EFFORT]}) as w:
        write_run(w, 300)
    assert sorted(p.name for p in folder.iterdir()) == ["metadata.yaml", "run_0.mcap"]
    conns, msgs = read_folder(folder)
    assert {t: c.msgcount for t, c in conns.items()} == {
        "/needle_state": 300,
        "/injection_force": 300,
        "/simulation_truth": 300,
        "/supervisor_status": 3,
    }
    assert [m.wrench.force.z for m in msgs["/injection_force"]] == pytest.approx(
        np.arange(300) * 1e-7, rel=1e-15
    )
    assert msgs["/supervisor_status"][-1].reason == "step 200"
    # the offered QoS given for a topic, and the default for the others, as rosbags parses them
    ne, fo = (
        conns["/needle_state"].ext.offered_qos_profiles,
        conns["/injection_force"].ext.offered_qos_profiles,
    )
    assert [q.reliability.name for q in ne] == ["BEST_EFFORT"] and ne[0].depth == 0
    assert [q.reliability.name for q in fo] == ["RELIABLE"] and fo[0].durability.name == "VOLATILE"
    assert fo[0].deadline.sec == 9223372036 and fo[0].deadline.nsec == 854775807   # rmw's infinite
    # the type hash of the installed interface (rosidl writes it into share/<pkg>/msg/<T>.json)
    digest = conns["/needle_state"].digest
    assert digest == type_hash(NEEDLE) and (
        digest == "" or re.fullmatch(r"RIHS01_[0-9a-f]{64}", digest)
    )


def test_metadata_yaml_agrees_with_the_mcap_file(tmp_path):
    folder = tmp_path / "run"
    with BagWriter(folder) as w:
        write_run(w, 50, dt_ns=2_000_000)
    text = (folder / "metadata.yaml").read_text()
    assert text.startswith(
        "rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: mcap\n"
    )
    assert "  message_count: 151\n" in text
    assert f"nanoseconds_since_epoch: {T0_NS}\n" in text and "nanoseconds: 98000000\n" in text
    with open(folder / "run_0.mcap", "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        records = {m.name: m.metadata for m in reader.iter_metadata()}
    assert header.profile == "ros2"
    assert summary.statistics.message_count == 151
    # rosbag2's MCAP storage also keeps the bag metadata in the file, without the top-level key
    body = "".join(line[2:] + "\n" for line in text.splitlines()[1:])
    assert records["rosbag2"]["serialized_metadata"] == body
    log = read_log(folder)                     # kept apart from the nodes' parameter records
    assert log.bag_metadata == body and "rosbag2" not in log.metadata
    for ch in summary.channels.values():
        assert ch.message_encoding == "cdr"
        assert ch.metadata["offered_qos_profiles"] == offered_qos_text(TOPIC_QOS[ch.topic])
        assert summary.schemas[ch.schema_id].encoding == "ros2msg"


def test_bag_is_never_overwritten_and_needs_its_parent(tmp_path):
    BagWriter(tmp_path / "a").close()
    with pytest.raises(ParameterError, match="already exists"):
        BagWriter(tmp_path / "a")
    with pytest.raises(ParameterError, match="directory does not exist"):
        BagWriter(tmp_path / "no" / "a")


def test_simulated_run_writes_the_bag_the_supervisor_writes(tmp_path):
    from supervision_fakes import fake_cell

    from cell_injection.supervision.simulate import simulate_injection

    sim = simulate_injection(cell=fake_cell(), pierce_velocity_m_s=1e-3, seed=3,
                             log_path=tmp_path / "v1")
    assert sim.log_path == str(tmp_path / "v1")
    conns, msgs = read_folder(tmp_path / "v1")
    assert set(conns) == set(TOPIC_QOS)
    assert len(msgs["/needle_state"]) == len(sim.time_s)
    assert [m.position_m.z for m in msgs["/needle_state"]] == list(sim.tip_z_m)
    assert msgs["/supervisor_status"][-1].phase_name == "done"
    for topic, c in conns.items():
        assert [q.reliability.name.lower() for q in c.ext.offered_qos_profiles] == [
            p.reliability for p in TOPIC_QOS[topic]]
    # the analysis reads the folder and the bare file alike
    a, b = read_log(tmp_path / "v1"), read_log(bag_paths(tmp_path / "v1")[0])
    assert np.array_equal(a.force.force_N, b.force.force_N) and len(a.force) == len(sim.time_s)


KILL_SCRIPT = textwrap.dedent("""
    import sys, time
    sys.path.insert(0, {test_dir!r})
    from cell_injection.recording.bag import BagWriter
    from recording_samples import T0_NS, NEEDLE, FORCE, needle, force
    w = BagWriter(sys.argv[1], {{"sensor": {{"seed": 1}}}})
    stop = int(sys.argv[2])
    for i in range(2_000_000):                 # bounded; the test kills it long before
        t = T0_NS + i * 1_000_000
        w.write("/needle_state", NEEDLE, needle(i, t), t)
        w.write("/injection_force", FORCE, force(i, t), t)
        if i % 200 == 0 or i + 1 == stop:
            print(i + 1, flush=True)           # this many of each were logged
        if i + 1 == stop:
            time.sleep(60)                     # killed here
""")


def run_and_kill(folder, stop):
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.Popen(
        [
            sys.executable,
            "-c",
            KILL_SCRIPT.format(test_dir=str(Path(__file__).parent)),
            str(folder),
            str(stop),
        ],
        env=env,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        logged = 0
        for line in p.stdout:                  # bounded by the script's own loop
            logged = int(line)
            if logged >= min(stop, 3000):
                break
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=20)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == -signal.SIGKILL
    return logged


@pytest.mark.parametrize("stop", [1234, 10**9])
def test_sigkill_loses_no_logged_message_and_recover_completes_the_bag(tmp_path, stop):
    """stop=1234: killed while idle after logging 1234 samples; 10**9: killed while writing."""
    folder = tmp_path / "killed"
    logged = run_and_kill(folder, stop)
    assert not (folder / "metadata.yaml").exists()
    with pytest.raises(Exception, match="metadata"):
        read_folder(folder)                    # rosbags refuses the folder before recovery
    (res,) = recover(folder)
    assert not res.was_complete
    conns, msgs = read_folder(folder)
    forces = [m.wrench.force.z for m in msgs["/injection_force"]]
    if stop < 10**9:
        assert len(forces) == len(msgs["/needle_state"]) == stop      # nothing logged was lost
    else:
        assert len(forces) >= logged and abs(len(msgs["/needle_state"]) - len(forces)) <= 1
    assert forces == pytest.approx(np.arange(len(forces)) * 1e-7, rel=1e-15)   # a gap-free prefix
    assert conns["/injection_force"].msgcount == len(forces)
    assert read_log(folder).metadata["sensor"] == {"seed": "1"}
    # a second recovery finds the file complete and changes nothing in it
    before = bag_paths(folder)[0].read_bytes()
    (again,) = recover(folder)
    assert again.was_complete and bag_paths(folder)[0].read_bytes() == before


def record_ends(data: bytes):
    """(end offset, opcode) of every top-level record of an MCAP file."""
    out, pos = [], 8
    while pos + 9 <= len(data):
        op, length = data[pos], struct.unpack_from("<Q", data, pos + 1)[0]
        pos += 9 + length
        out.append((pos, op))
    return out


def test_recover_keeps_every_message_record_that_reached_the_disk(tmp_path):
    full = tmp_path / "full.mcap"
    with McapLogWriter(full, {"sensor": {"seed": 2}}, chunk_size=None) as w:
        write_run(w, 200)
    data = full.read_bytes()
    messages = [end for end, op in record_ends(data) if op == 0x05]
    for cut in (messages[0] - 1, messages[10], messages[10] + 7, messages[-1] - 1, len(data) - 20):
        part = tmp_path / f"cut{cut}.mcap"
        part.write_bytes(data[:cut])
        (res,) = recover(part)
        assert res.messages == sum(1 for end in messages if end <= cut), cut
        with open(part, "rb") as f:            # now a complete file, with its summary
            stats = make_reader(f).get_summary().statistics
        assert stats.message_count == res.messages


def test_recover_salvages_the_messages_of_a_cut_chunk(tmp_path):
    full = tmp_path / "full.mcap"
    with McapLogWriter(full, {"sensor": {"seed": 2}}, chunk_size=4096, compression="none") as w:
        write_run(w, 300)
    data = full.read_bytes()
    chunks = [(end, op) for end, op in record_ends(data) if op == 0x06]
    whole = read_log(full)
    cut = chunks[2][0] - 1000                  # inside the third chunk
    part = tmp_path / "cut.mcap"
    part.write_bytes(data[:cut])
    before = read_log(part)                    # the plain reader stops at the last whole chunk
    (res,) = recover(part)
    after = read_log(part)
    assert (
        res.salvaged_messages > 0
        and after.message_count == before.message_count + res.salvaged_messages
    )
    n = len(after.force)
    np.testing.assert_array_equal(after.force.force_N, whole.force.force_N[:n])


def test_log_recover_command(tmp_path, capsys):
    folder = tmp_path / "b"
    w = BagWriter(folder)
    write_run(w, 20)
    w._file.close()                            # as if killed: no summary, no metadata.yaml
    w._closed = True
    assert cli.main(["log", "recover", str(folder), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["files"][0]["messages"] == 61 and not out["files"][0]["was_complete"]
    assert (folder / "metadata.yaml").is_file()
    assert cli.main(["log", "recover", str(tmp_path / "missing")]) == 2
    assert "no such file or bag folder" in capsys.readouterr().err


@pytest.mark.parametrize("type_name", LOGGED_TYPES)
def test_cdr_encoding_is_what_rclpy_reads(type_name):
    rclpy_serialization = pytest.importorskip("rclpy.serialization")
    import importlib

    pkg, _, name = type_name.split("/")
    cls = getattr(importlib.import_module(f"{pkg}.msg"), name)
    sample = {NEEDLE: needle, FORCE: force, TRUTH: truth, STATUS: status,
              ESTIMATE: estimate}[type_name](
        7, T0_NS + 123
    )
    msg = rclpy_serialization.deserialize_message(encode(type_name, sample), cls)

    def check(m, d):
        for k, v in d.items():
            if isinstance(v, dict):
                check(getattr(m, k), v)
            elif isinstance(v, float) and v != v:
                assert getattr(m, k) != getattr(m, k)
            else:
                assert getattr(m, k) == v, k

    check(msg, sample)
    assert len(rclpy_serialization.serialize_message(msg)) == len(encode(type_name, sample))


def test_no_private_imports_from_other_libraries():
    pattern = re.compile(r"^\s*(?:from|import)\s+([A-Za-z]\w*)\.(?:\w+\.)*_\w+", re.M)
    found = []
    for f in (REPO / "cell_injection").rglob("*.py"):
        found += [
            f"{f.relative_to(REPO)}: {m.group(0).strip()}"
            for m in pattern.finditer(f.read_text())
            if m.group(1) != "cell_injection"
        ]
    assert not found, found
