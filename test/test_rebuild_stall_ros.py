"""
A model rebuild does not stall the 1 kHz force stream (stage and sensor as separate processes).

The sensor node switches to the ``energy`` formulation at run time with no disk cache: a new
master curve, seconds of CPU. The stream's arrival intervals while it builds are compared with
those in quiet windows before and after, and the sensor process's own CPU with its build
process's (the build must run outside the process that serves the stream).
"""

import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from cell_injection_msgs.msg import SimulationTruth  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
import rosutil  # noqa: E402

DEPTH_M = 250e-6          # inside every formulation's reach (the paper's starts at 160 um)
#: how much larger a rebuild's intervals may be than the quiet windows' (a build in a thread of
#: the sensor process raised the p99 interval from 2.3 to 5.0 ms and the largest gap from 7 to
#: 25 ms on a quiet machine): the p99 interval, and the median over the seconds of each
#: second's largest gap (the largest gap of a whole window grows with its length and with a busy
#: machine's rare stalls; a build that takes the stream's GIL stretches every second). Relative
#: and absolute: on a machine loaded by other jobs the quiet p99 itself was 13 ms. The seconds'
#: largest gaps may grow by the issue's bound, 5 ms: on 2 cores the build process takes one of
#: them, and on an idle machine they went from 2.3 to 5.3 ms while it built (largest gap 7.0 ms).
RELATIVE_MARGIN = 1.25
P99_MARGIN_S = 0.001
SECOND_MAX_MARGIN_S = 0.005


class Listener(Node):
    """Arrival times of injection_force; the newest true force (it changes with the model)."""

    def __init__(self, **kw):
        super().__init__("rebuild_listener", **kw)
        self.lock = threading.Lock()
        self.arrivals = []
        self.true_force_n = None
        self.create_subscription(WrenchStamped, "injection_force", self._on_force, 1000,
                                 raw=True)
        self.create_subscription(SimulationTruth, "simulation_truth", self._on_truth, 100)
        self.set_params = self.create_client(SetParameters, "sensor_node/set_parameters")

    def _on_force(self, _raw):
        t = time.monotonic()
        with self.lock:
            self.arrivals.append(t)

    def _on_truth(self, m):
        self.true_force_n = m.true_force_n

    def window(self, duration_s):
        """The arrivals [s] over the next ``duration_s``."""
        with self.lock:
            self.arrivals.clear()
        time.sleep(duration_s)
        with self.lock:
            return np.array(self.arrivals)


def second_max(t):
    """Each whole second's largest arrival interval [s] (intervals binned by their end)."""
    d, ends = np.diff(t), t[1:] - t[0]
    n = int(ends[-1])
    return np.array([d[(ends >= k) & (ends < k + 1)].max() for k in range(n)
                     if np.any((ends >= k) & (ends < k + 1))])


def cpu_s(pid):
    """(own, reaped children's) CPU of process ``pid`` [s]."""
    import os

    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    tick = os.sysconf("SC_CLK_TCK")
    return (int(fields[11]) + int(fields[12])) / tick, (int(fields[13]) + int(fields[14])) / tick


def test_a_rebuild_does_not_stall_the_force_stream(node_process, ros_context, spin, tmp_path):
    env = {"CELL_INJECTION_CACHE": str(tmp_path)}          # no disk cache: a real build
    node_process([sys.executable, "-m", "cell_injection.nodes.stage_node"],
                 ros_args=["-p", f"initial_position_m:=[0.0, 0.0, {-DEPTH_M!r}]"], env=env)
    sensor = node_process([sys.executable, "-m", "cell_injection.nodes.sensor_node"],
                          ros_args=["-p", "critical_stress_Pa:=1e9"], env=env)
    listener = spin(Listener(context=ros_context))
    assert rosutil.wait_until(lambda: len(listener.arrivals) > 2000, 120.0), "no force stream"
    assert listener.set_params.wait_for_service(timeout_sec=10.0)
    time.sleep(1.0)
    cpu0 = cpu_s(sensor.proc.pid)
    before = listener.window(5.0)
    cpu1, t1 = cpu_s(sensor.proc.pid), time.monotonic()
    old_force = listener.true_force_n
    with listener.lock:
        listener.arrivals.clear()
    t0 = time.monotonic()
    req = SetParameters.Request(parameters=[
        Parameter("formulation", value="energy").to_parameter_msg()])
    assert rosutil.wait_future(listener.set_params.call_async(req), 10.0).results[0].successful
    # the new model answers: the (steady) true force changes to the energy formulation's
    assert rosutil.wait_until(lambda: listener.true_force_n != old_force, 240.0), "no rebuild"
    build_s = time.monotonic() - t0
    with listener.lock:
        during = np.array(listener.arrivals)
    cpu2, t2 = cpu_s(sensor.proc.pid), time.monotonic()
    after = listener.window(min(max(5.0, build_s), 15.0))
    assert before.size > 2000 and during.size > 100 and after.size > 2000
    quiet_p99 = max(np.percentile(np.diff(w), 99) for w in (before, after))
    quiet_second = np.median(np.concatenate([second_max(before), second_max(after)]))
    p99, second = np.percentile(np.diff(during), 99), np.median(second_max(during))
    report = (f"build {build_s:.1f} s; p99 interval {p99 * 1e3:.2f} ms against "
              f"{quiet_p99 * 1e3:.2f} ms quiet; median of each second's largest gap "
              f"{second * 1e3:.1f} ms against {quiet_second * 1e3:.1f} ms; largest gap "
              f"{np.diff(during).max() * 1e3:.1f} ms against "
              f"{max(np.diff(before).max(), np.diff(after).max()) * 1e3:.1f} ms")
    assert p99 <= RELATIVE_MARGIN * quiet_p99 + P99_MARGIN_S, report
    assert second <= RELATIVE_MARGIN * quiet_second + SECOND_MAX_MARGIN_S, report
    # where the build's CPU went: its process (seconds), not the node's own (as when quiet)
    own_rate_quiet = (cpu1[0] - cpu0[0]) / 5.0
    own_rate_during = (cpu2[0] - cpu1[0]) / (t2 - t1)
    # (a child's CPU is counted once it is reaped: it may still be exiting after the swap)
    assert rosutil.wait_until(lambda: cpu_s(sensor.proc.pid)[1] - cpu1[1] > 1.0, 30.0), (
        f"build process CPU {cpu_s(sensor.proc.pid)[1] - cpu1[1]:.2f} s")
    assert own_rate_during < own_rate_quiet + 0.15, (own_rate_quiet, own_rate_during, report)
