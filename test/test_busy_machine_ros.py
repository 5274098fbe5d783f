"""
A run on a busy machine completes correctly or aborts for a named reason, never anything else.

Two CPU hogs of this test's own (busy loops, one per core, each ending by itself after 60 s and
killed by its pid when the test ends) load the machine while a stage and a supervisor, each in
its own process, run one injection into a breaking cell (test_rigs_ros.BreakingCell).
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

pytest.importorskip("rclpy")
pytest.importorskip("cell_injection_msgs")

from rosutil import LOAD_ABORT_REASONS, wait_until  # noqa: E402
from test_rigs_ros import BreakingCell  # noqa: E402

HOG = "import time\nend = time.monotonic() + 60.0\nwhile time.monotonic() < end:\n    pass\n"
BAD = ("Traceback", "Exception", "Destroyable")


@pytest.fixture
def cpu_hogs():
    hogs = [subprocess.Popen([sys.executable, "-c", HOG]) for _ in range(os.cpu_count() or 2)]
    try:
        yield hogs
    finally:
        for h in hogs:                 # by pid, each one we started
            h.kill()
            h.wait(timeout=10)


def test_injection_under_a_cpu_hog_completes_or_aborts_for_a_named_reason(
        cpu_hogs, ros_context, spin, node_process, tmp_path):
    from cell_injection.recording.reader import read_log

    k, d_break = 0.5, 100e-6
    cell = spin(BreakingCell("/", k, d_break, context=ros_context))
    stage = node_process("stage_node", ros_args=[
        "-p", "initial_position_m:=[0.0, 0.0, 0.0003]", "-p", "publish_rate_Hz:=250.0"])
    sup = node_process("-m cell_injection.nodes.supervisor_node", ros_args=[
        "-p", "autostart:=true", "-p", f"log_dir:={tmp_path}", "-p", "log_name:=run",
        "-p", "peer_nodes:=stage_node", "-p", "approach_at_pierce_velocity:=false",
        "-p", "slow_approach_velocity_m_s:=0.2e-3"])     # default input timeouts (0.1 s)
    assert all(h.poll() is None for h in cpu_hogs), "the hogs must load the whole run"
    assert wait_until(lambda: cell.final() is not None, 50.0), \
        [s.phase_name for s in cell.status[-3:]]
    final = cell.final()
    assert all(h.poll() is None for h in cpu_hogs)
    if final.phase_name == "done":
        assert final.puncture_force_n == pytest.approx(k * d_break, rel=0.1)
    else:
        assert any(r in final.reason for r in LOAD_ABORT_REASONS), final.reason
    assert sup.stop() == 0 and stage.stop() == 0
    for proc in (sup, stage):
        out = proc.output()
        assert not [w for w in BAD if w in out], out[-3000:]
    log = read_log(tmp_path / "run")
    assert log.status.phase_name[-1] == final.phase_name
