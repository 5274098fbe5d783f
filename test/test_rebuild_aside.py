"""
A model rebuilt aside: the master curve in a child process, the node's thread only waiting.

No ROS graph here (the graph test is in test_sensing_node_ros.py): the child process runner
(nodes/child_process.py) and the builder (nodes/rebuild.py) with a real CellModel on a short
deformation table.
"""

import os
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from cell_injection.mechanics import CellModel
from cell_injection.mechanics.geometry import ZEBRAFISH_CELL
from cell_injection.mechanics.model import fetch_master_curve
from cell_injection.errors import ParameterError
from cell_injection.nodes.child_process import NICENESS, ChildFailed, ChildProcess
from cell_injection.nodes.rebuild import AsideBuilder

#: a real model whose master curve takes well under a second of CPU (5 states)
TABLE = (0.1, 0.15, 0.2, 0.25, 0.3)


def small_model(table=TABLE, **kw):
    """A model of its own table: a curve no earlier test has put in this process's memory."""
    return CellModel(ZEBRAFISH_CELL, formulation="tension-field", table=table, **kw)


@pytest.fixture
def no_disk_cache(monkeypatch, tmp_path):
    """Every curve built afresh (an empty cache directory of the test's own)."""
    monkeypatch.setenv("CELL_INJECTION_CACHE", str(tmp_path))
    return tmp_path


def test_child_process_runs_elsewhere_below_the_nodes_and_ordinary_processes():
    pid = ChildProcess(os.getpid, name="probe").result()
    assert pid != os.getpid()
    niceness = ChildProcess(os.getpriority, os.PRIO_PROCESS, 0).result()
    assert niceness == max(NICENESS, os.getpriority(os.PRIO_PROCESS, 0)) and NICENESS > 0


def task_niceness() -> dict:
    """The niceness of every thread of this process (run in a child): {tid: niceness}."""
    out = {}
    for task in Path("/proc/self/task").iterdir():
        fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
        out[int(task.name)] = int(fields[16])
    return out


def test_every_thread_of_a_child_runs_at_its_niceness():
    """
    Lowered by the parent the moment the child exists: the threads started while the child
    still imports (numpy's, here: this module is imported to unpickle the function) too.
    """
    niceness = ChildProcess(task_niceness).result()
    assert len(niceness) >= 1
    assert set(niceness.values()) == {max(NICENESS, os.getpriority(os.PRIO_PROCESS, 0))}


def test_child_process_reports_why_it_failed():
    with pytest.raises(ChildFailed, match="ValueError: invalid literal"):
        ChildProcess(int, "not a number").result()


def test_ending_a_child_ends_it_at_once_and_says_so():
    child = ChildProcess(time.sleep, 60.0, name="sleeper")
    assert child.alive
    t0 = time.monotonic()
    child.end()
    assert not child.alive and time.monotonic() - t0 < 5.0
    with pytest.raises(ChildFailed, match="sleeper process ended without a result"):
        child.result()


def test_the_curve_from_a_child_is_the_one_built_here(no_disk_cache):
    """
    The curve fetched in a child process is the same dimensionless curve as one solved in
    this process (same solver, same table), and the model says where it came from.
    """
    model = small_model()
    key, curve, origin = ChildProcess(fetch_master_curve, model).result()
    assert origin == "built" and key == model.master_curve_key
    here = small_model().build_master_curve()
    np.testing.assert_array_equal(curve.delta, here.delta)
    np.testing.assert_allclose(curve.force_table, here.force_table, rtol=1e-12)
    model.use_master_curve(curve, key, "built (in a build process)")
    assert model.master_curve_state == "built (in a build process)"
    assert model.force_N(0.2 * ZEBRAFISH_CELL.cell_radius_m) == pytest.approx(
        here.force(0.2) * ZEBRAFISH_CELL.force_scale_N(model.c1_Pa()), rel=1e-12)
    with pytest.raises(ParameterError, match="belongs to another model"):
        CellModel(ZEBRAFISH_CELL, formulation="energy", table=TABLE).use_master_curve(
            curve, key, "built")


class Handed:
    """What a builder handed over: (label, result) or (label, exception)."""

    def __init__(self):
        self.ready, self.failed, self.event = [], [], threading.Event()

    def on_ready(self, label, result):
        self.ready.append((label, result))
        self.event.set()

    def on_failed(self, label, exc):
        self.failed.append((label, exc))
        self.event.set()


def test_builder_solves_the_curve_in_a_child_not_in_its_thread(no_disk_cache):
    """
    The builder's thread spends a small part of the CPU a solve in it would: the curve is
    solved in the child (the thread waits on a pipe, holding no GIL, and unpickles a few kB).
    """
    table = TABLE[:-1] + (0.31,)
    t0 = time.thread_time()
    small_model(table).build_master_curve()
    solve_cpu_s = time.thread_time() - t0
    handed, cpu = Handed(), {}
    builder = AsideBuilder(handed.on_ready, handed.on_failed, name="test_build")

    def build():
        t = time.thread_time()
        model = builder.master_curve(small_model(table))
        cpu["thread_s"] = time.thread_time() - t
        return model
    builder.submit(build, "change")
    assert handed.event.wait(120.0) and not handed.failed
    (label, model), = handed.ready
    assert label == "change" and model.master_curve_state == "built (in a build process)"
    assert cpu["thread_s"] < 0.25 * solve_cpu_s, (cpu, solve_cpu_s)
    builder.close()


def test_a_failed_child_build_is_handed_over_with_its_reason(no_disk_cache):
    handed = Handed()
    builder = AsideBuilder(handed.on_ready, handed.on_failed, name="test_build")
    bad = CellModel(ZEBRAFISH_CELL, formulation="paper", table=TABLE,
                    solver_options={"no_such": 1})          # the paper solver refuses it
    builder.submit(lambda: builder.master_curve(bad), "bad")
    assert handed.event.wait(60.0) and not handed.ready
    (label, exc), = handed.failed
    assert label == "bad" and isinstance(exc, ChildFailed) and "no_such" in str(exc)
    builder.close()


def _slow_child_build(label):
    """A builder running a 60 s build in its child process: (handed, builder, the child's pid)."""
    handed = Handed()
    builder = AsideBuilder(handed.on_ready, handed.on_failed, name="test_build")
    builder.submit(lambda: builder.in_child(time.sleep, 60.0), label)
    assert _wait(lambda: builder.child_pids, 30.0), "no build process started"
    pid, = builder.child_pids
    return handed, builder, pid


def test_close_ends_a_build_process_at_once_and_hands_nothing_over():
    handed, builder, pid = _slow_child_build("slow")
    t0 = time.monotonic()
    builder.close()
    assert not _alive(pid) and time.monotonic() - t0 < 5.0
    assert not builder.busy
    assert not handed.event.wait(0.5) and not handed.ready and not handed.failed


def test_a_newer_request_ends_the_older_build_process():
    handed, builder, old = _slow_child_build("old")
    builder.submit(lambda: builder.in_child(os.getpid), "new")
    assert handed.event.wait(30.0)
    assert not _alive(old)
    (label, pid), = handed.ready
    assert label == "new" and pid not in (old, os.getpid()) and not handed.failed
    builder.close()


def _wait(predicate, timeout_s):
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def _alive(pid) -> bool:
    """True while process ``pid`` exists and is no zombie (it is reaped by its Process)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False
