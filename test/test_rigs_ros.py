"""
Two rigs in one DDS domain: every node of each under its own namespace (/rig1, /rig2), two
injections at once, no cross-talk.

Each rig is a stage and a supervisor in their own processes (``-r __ns:=/rigN``) and a cell in
this test's process: a spring that breaks (rig 1 at 100 um and 50 uN, rig 2 at 80 um and 80 uN),
answering its own rig's needle states. A supervisor that listened to the other rig would refuse
to start (two stages answer), see the other cell's puncture force, or log two needle streams.
"""

from __future__ import annotations

import threading

import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("cell_injection_msgs")

from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rclpy.node import Node  # noqa: E402

from cell_injection_msgs.msg import NeedleState, SupervisorStatus  # noqa: E402
from rosutil import LOAD_ABORT_REASONS, wait_until  # noqa: E402

RIGS = {"rig1": (0.5, 100e-6), "rig2": (1.0, 80e-6)}      # spring [N/m], breaks at [m]


class BreakingCell(Node):
    """F = k d below z = 0 until d reaches the break, then a tenth of the force at the break."""

    def __init__(self, namespace, k, d_break, **kwargs):
        super().__init__("cell", namespace=namespace, **kwargs)
        self.k, self.d_break, self.broken = k, d_break, False
        self.lock = threading.Lock()
        self.status = []
        self._pub = self.create_publisher(WrenchStamped, "injection_force", 50)
        self.create_subscription(NeedleState, "needle_state", self._on_needle, 1000)
        self.create_subscription(SupervisorStatus, "supervisor_status", self._on_status, 100)

    def _on_needle(self, m):
        d = max(0.0, -m.position_m.z)
        self.broken = self.broken or d >= self.d_break
        out = WrenchStamped()
        out.header.stamp = m.header.stamp
        out.wrench.force.z = 0.1 * self.k * self.d_break if self.broken else self.k * d
        self._pub.publish(out)

    def _on_status(self, m):
        with self.lock:
            self.status.append(m)

    def final(self):
        with self.lock:
            ends = [s for s in self.status if s.phase_name in ("done", "aborted")]
            return ends[0] if ends else None


def test_two_rigs_in_one_domain_inject_at_once_without_cross_talk(ros_context, spin,
                                                                  node_process, tmp_path):
    from cell_injection.recording.reader import read_log

    cells, sups = {}, {}
    for ns, (k, d_break) in RIGS.items():
        cells[ns] = spin(BreakingCell(f"/{ns}", k, d_break, context=ros_context))
        node_process("stage_node", ros_args=[
            "-r", f"__ns:=/{ns}", "-p", "initial_position_m:=[0.0, 0.0, 0.0003]",
            "-p", "publish_rate_Hz:=250.0"])
        sups[ns] = node_process("-m cell_injection.nodes.supervisor_node", ros_args=[
            "-r", f"__ns:=/{ns}", "-p", "autostart:=true", "-p", f"log_dir:={tmp_path / ns}",
            "-p", "log_name:=run", "-p", "peer_nodes:=stage_node",
            "-p", "force_timeout_s:=1.0", "-p", "needle_timeout_s:=1.0",
            "-p", "max_input_age_s:=1.0"])
    assert wait_until(lambda: all(c.final() is not None for c in cells.values()), 90.0), \
        {ns: [s.phase_name for s in c.status[-2:]] for ns, c in cells.items()}
    for ns, cell in cells.items():
        final = cell.final()
        k, d_break = RIGS[ns]
        if final.phase_name == "aborted":       # a loaded machine: only for a named reason
            assert any(r in final.reason for r in LOAD_ABORT_REASONS), (ns, final.reason)
        else:
            # this rig's own cell broke: its force at the break, not the other rig's
            assert final.puncture_force_n == pytest.approx(k * d_break, rel=0.1), ns
        # every needle state in its log came from its own stage (one stream, never faster than
        # the stage can move)
        assert sups[ns].stop() == 0
        log = read_log(tmp_path / ns / "run")
        z, t = log.needle.z_m, log.needle.stamp_ns * 1e-9
        # (a run aborted early under load has a short log; cross-talk shows in any two samples)
        assert len(z) > (50 if final.phase_name == "done" else 1) and (t[1:] > t[:-1]).all()
        assert (abs(z[1:] - z[:-1]) <= 5e-3 * (t[1:] - t[:-1]) + 0.5e-6).all(), ns
        assert float(log.metadata_value("stage", "publish_rate_Hz")) == 250.0
