"""
``cell-injection demo`` end to end: the four real nodes in their own processes, one injection.

The demo is run as a user runs it (a subprocess, JSON on stdout, progress on stderr) on this
test's own DDS domain.  The checks are what the run must show whatever the timing of the machine:
it ends done, the summary's numbers agree with the rate law (Eq. (27)) and with the model node,
and the log is a standard MCAP that an independent reader (rosbags) opens.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("rclpy")
pytest.importorskip("cell_injection_msgs")

from cell_injection.mechanics.rate_law import ZEBRAFISH  # noqa: E402

KEYS = ("contact_position_m", "puncture_force_N", "puncture_deformation_m", "peak_pressure_Pa",
        "c1_Pa", "velocity_mm_s", "acceleration_mm_s2", "log_path", "status")


def run_demo(tmp_path, domain, *extra, timeout_s=240):
    env = dict(os.environ, ROS_LOG_DIR=str(tmp_path / "roslog"))
    env.pop("ROS_AUTOMATIC_DISCOVERY_RANGE", None)       # the demo must default it itself
    cmd = [sys.executable, "-m", "cell_injection.cli", "demo", "--json", "--log-dir",
           str(tmp_path / "logs"), "--domain-id", str(domain), "--timeout-s", "120", *extra]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout_s)
    return proc


MODES = {"velocity": ("--pierce-velocity-mm-s", "1.0"),
         "acceleration": ("--pierce-acceleration-mm-s2", "5.0"), "planned": ("--plan",)}


#: how many demo runs a fixture tries before failing (aborts under load come in bursts)
MAX_DEMO_RUNS = 8


@pytest.fixture(scope="module", params=sorted(MODES))
def demo_run(request, tmp_path_factory):
    from rosutil import domain_id

    from rosutil import LOAD_ABORT_REASONS, named_load_abort

    # on a loaded machine a run may abort for a named reason (a stall of a node longer than the
    # stage's deadman lease, or than an input timeout): that is the safe behaviour, not a failure,
    # and the run is repeated (bounded); anything else fails at once
    aborts = []
    for attempt in range(MAX_DEMO_RUNS):
        tmp = tmp_path_factory.mktemp("demo")
        proc = run_demo(tmp, domain_id(), *MODES[request.param])
        if proc.returncode == 0:
            return json.loads(proc.stdout), proc.stderr, request.param
        summary = json.loads(proc.stdout) if proc.stdout.strip().startswith("{") else {}
        assert named_load_abort(summary), (f"demo failed ({proc.returncode}), not one of "
                                           f"{LOAD_ABORT_REASONS}:\n{proc.stdout}\n"
                                           f"{proc.stderr[-4000:]}")
        aborts.append(summary["reason"])
    pytest.fail(f"{MAX_DEMO_RUNS} runs aborted (each for a named reason): {aborts}")


def test_summary_has_every_key_with_units(demo_run):
    summary, stderr, _ = demo_run
    for key in KEYS:
        assert key in summary, key
    assert summary["status"] == "done"
    assert "[demo" in stderr and "supervisor: done" in stderr      # progress lines on stderr


def test_puncture_follows_the_rate_law_and_the_model(demo_run):
    s, _, mode = demo_run
    assert s["contact_position_m"] == 0.0                  # the cell top of the demo's scenario
    assert 0.0 < s["puncture_deformation_m"] < 2 * 500e-6
    assert s["puncture_force_N"] > 0 and s["peak_pressure_Pa"] > 0
    # Eq. (27) with the zebrafish coefficients, in the paper's units (mm/s, mm/s^2, MPa)
    v, a = s["velocity_mm_s"], s["acceleration_mm_s2"]
    c1 = 1e6 * (ZEBRAFISH.k2 * v * v + ZEBRAFISH.k1 * v + ZEBRAFISH.k0) * (
        ZEBRAFISH.g0 + 1.0 / (ZEBRAFISH.g1 + ZEBRAFISH.g2 * a))
    assert s["c1_Pa"] == pytest.approx(c1, rel=1e-9)
    if mode == "velocity":      # one constant velocity through contact and puncture
        assert v == pytest.approx(1.0, rel=1e-6) and a == 0.0
    elif mode == "planned":     # at the end of the S-curve's ramp: at most its cruise speed
        cruise = s["plan"]["profile"]["cruise_velocity_mm_s"]
        assert 0.8 * cruise <= v <= cruise * (1 + 1e-9)
        assert 0.0 <= a <= s["plan"]["profile"]["acceleration_mm_s2"] * (1 + 1e-9)
    else:                       # the commanded constant acceleration; eps(a) < 1 lowers C1
        assert a == pytest.approx(5.0) and v > 0
        assert s["c1_Pa"] < 1e6 * (ZEBRAFISH.k2 * v * v + ZEBRAFISH.k1 * v + ZEBRAFISH.k0) * (
            ZEBRAFISH.g0 + 1.0 / ZEBRAFISH.g1)
    # the model node and the sensor node describe the same cell: same C1, same force
    assert s["model_c1_Pa"] == pytest.approx(s["c1_Pa"], rel=1e-12)
    assert s["model_force_at_puncture_N"] == pytest.approx(s["puncture_force_N"], rel=1e-9)


def test_planned_injection_breaks_the_cell_where_the_plan_predicts(demo_run):
    """
    The plan's deformation at puncture against the simulated cell's: the membrane broke between
    two sensor samples, and the prediction lies between their deformations (5 % either side: the
    target of the planner's comparison); on a machine whose sensor kept 1 kHz there, the last
    intact sample is within 5 % of the prediction.
    """
    s, _, mode = demo_run
    if mode != "planned":
        return
    lo, hi = s["puncture_bracket_m"]
    d_pred = s["plan"]["predicted_deformation_m"]
    assert s["puncture_deformation_m"] == lo < hi
    assert 0.95 * lo <= d_pred <= 1.05 * hi, (lo, d_pred, hi)
    if s["puncture_sample_gap_s"] <= 1.5e-3:
        assert abs(s["plan"]["deformation_rel"]) <= 0.05


def test_the_log_analysis_recovers_the_simulated_cell(demo_run):
    """
    The demo analyses its own log as ``cell-injection analyze`` does, from the force record
    alone: the contact point within 4 of its standard errors (and an encoder count) of the true
    cell top, where the online detection comes 100 um and more late; at constant velocity (C1
    constant in contact) C1 within 4 of the run's Cramer-Rao bounds of the simulated cell's
    (each a miss by chance in about 1 of 16 000 runs).
    """
    s, _, mode = demo_run
    a = s["analysis"]
    assert "error" not in a, a
    assert abs(a["contact_position_m"] - s["contact_position_m"]) <= \
        4 * a["contact_position_stderr_m"] + 0.5e-6, a
    if mode == "velocity":
        assert abs(a["c1_Pa"] - s["c1_Pa"]) <= 4 * a["c1_bound_Pa"], a
        lo, hi = a["c1_ci95_Pa"]
        assert lo < a["c1_Pa"] < hi


def test_supervisor_detection_is_consistent_with_the_truth(demo_run):
    d = demo_run[0]["detected"]
    # contact cannot be detected before the needle touches the cell (z decreases into it)
    assert d["contact_position_m"] <= demo_run[0]["contact_position_m"] + 1e-6
    assert d["puncture_position_m"] < d["contact_position_m"]
    assert 0 < d["puncture_force_N"] <= d["peak_force_N"] * (1 + 1e-12)


def test_log_opens_with_an_independent_reader(demo_run):
    rosbags = pytest.importorskip("rosbags.highlevel")
    from rosbags.typesys import Stores, get_typestore

    path = Path(demo_run[0]["log_path"])
    # a rosbag2 bag: the folder, read by rosbags' directory reader through its metadata.yaml
    assert path.is_dir() and (path / "metadata.yaml").is_file()
    counts, phases = {}, []
    with rosbags.AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for conn, _, raw in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic == "/supervisor_status":
                phases.append(reader.deserialize(raw, conn.msgtype).phase_name)
    assert counts.get("/needle_state", 0) > 100 and counts.get("/injection_force", 0) > 100
    assert "pierce" in phases and phases[-1] == "done"


def test_bad_option_is_refused_before_anything_starts(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "cell_injection.cli", "demo",
                           "--pierce-velocity-mm-s", "-2", "--log-dir", str(tmp_path)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "pierce_velocity_mm_s" in proc.stderr and "mm/s" in proc.stderr
    assert not any(tmp_path.iterdir())                # no log, no node started


def test_timeout_stops_every_node_and_reports_it(tmp_path):
    from rosutil import domain_id

    env = dict(os.environ, ROS_LOG_DIR=str(tmp_path / "roslog"))
    # the nodes keep running for the log's tail and while they are stopped: at the default
    # 1 mm/s the log of a 0.5 s run has held a puncture (a full suite on a loaded machine); at
    # 0.01 mm/s the puncture (the standoff, then tens of um into the cell) is seconds away
    cmd = [sys.executable, "-m", "cell_injection.cli", "demo", "--json", "--log-dir",
           str(tmp_path / "logs"), "--domain-id", str(domain_id()), "--timeout-s", "0.5",
           "--pierce-velocity-mm-s", "0.01"]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1
    summary = json.loads(proc.stdout)
    assert summary["status"] == "timeout" and "0.5 s" in summary["reason"]
    assert summary["puncture_force_N"] is None and summary["peak_pressure_Pa"] is None
    exit_line = [line for line in proc.stderr.splitlines() if "exit codes:" in line]
    assert exit_line, proc.stderr[-3000:]
    for name in ("model_node", "stage_node", "sensor_node", "supervisor_node"):
        assert name in exit_line[-1]                  # each one was stopped and reaped


def test_two_demos_at_once_on_one_domain_each_report_their_own_run(tmp_path):
    """
    Two demos on one DDS domain, each in its own namespace: each reports its own run (its own
    log, one needle stream in it, its own pierce velocity) and ends done, or (a loaded machine)
    aborted for a named reason; a demo that saw the other's graph would refuse to start (two
    stages answer), mix two needle streams in its log or report the other's numbers.
    """
    from cell_injection.recording.reader import read_log
    from rosutil import LOAD_ABORT_REASONS, domain_id, named_load_abort

    speeds = {"a": 1.0, "b": 0.5}
    procs = {}
    for name, v in speeds.items():
        env = dict(os.environ, ROS_LOG_DIR=str(tmp_path / f"roslog_{name}"))
        cmd = [sys.executable, "-m", "cell_injection.cli", "demo", "--json", "--log-dir",
               str(tmp_path / "logs"), "--domain-id", str(domain_id()), "--timeout-s", "120",
               "--pierce-velocity-mm-s", str(v)]
        procs[name] = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE,
                                       stderr=subprocess.PIPE, text=True)
    out = {name: p.communicate(timeout=300) for name, p in procs.items()}
    summaries = {name: json.loads(stdout) for name, (stdout, _) in out.items()}
    assert summaries["a"]["namespace"] != summaries["b"]["namespace"]
    assert summaries["a"]["log_path"] != summaries["b"]["log_path"]
    for name, s in summaries.items():
        why = f"{name}: {s['status']} ({s['reason']}), not one of {LOAD_ABORT_REASONS}"
        assert s["status"] == "done" or named_load_abort(s), f"{why}\n{out[name][1]}"
        # a run aborted for a load reason may end within its first 0.1 s (a deadman lapse in
        # the approach), before its first force sample: its log still holds every needle sample
        # it counted, in order
        log = read_log(s["log_path"], required=("needle_state",) if s["status"] != "done"
                       else ("needle_state", "injection_force"))
        z, t = log.needle.z_m, log.needle.stamp_ns * 1e-9
        floor = 100 if s["status"] == "done" else 1
        assert len(z) == s["needle_samples"] > floor and (t[1:] > t[:-1]).all()
        # no step faster than the stage can move (5 mm/s) plus an encoder count
        assert (abs(z[1:] - z[:-1]) <= 5e-3 * (t[1:] - t[:-1]) + 0.5e-6).all(), \
            "the needle jumped between samples: two stages in one log"
        if s["status"] == "done":
            # the cell saw this demo's own pierce (at or, in the ramp, below the command)
            assert 0.75 * speeds[name] < s["velocity_mm_s"] <= speeds[name] + 1e-9, \
                (name, s["velocity_mm_s"])
