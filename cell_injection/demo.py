"""
``cell-injection demo``: the four nodes, one full injection of the default cell, a summary.

Starts ``model_node``, ``stage_node``, ``sensor_node`` and ``supervisor_node`` as subprocesses
(``python -m cell_injection.nodes.<name>``) on one DDS domain with loopback discovery, lets the
supervisor run approach, contact, pierce, puncture and retract (it autostarts and logs every
topic to MCAP), waits for it to reach ``done`` or ``aborted``, stops every node with SIGINT
(SIGKILL after a bounded wait), then asks the model node for the state at the puncture
deformation and prints the summary.  Progress goes to stderr; the summary (or its JSON) to stdout.

Exit status: 0 when the run is done, 1 when it aborted, timed out or a node failed (any node
exiting other than 0 on SIGINT fails the demo, named in the reason), 2 for bad options.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from datetime import datetime, timezone
from pathlib import Path

from . import topics
from .errors import ParameterError
from .validation import in_range, positive

#: DDS domain of the demo unless --domain-id or ROS_DOMAIN_ID says otherwise (below the bases
#: 10, 20, ... 90 that tools/test claims, so a demo never joins a test run's graph)
DEMO_DOMAIN_ID = 5
NODES = ("model_node", "stage_node", "sensor_node", "supervisor_node")
# the log closes first
STOP_ORDER = ("supervisor_node", "sensor_node", "stage_node", "model_node")
_PHASE_DONE, _PHASE_ABORTED = 6, 7     # SupervisorStatus.PHASE_DONE / PHASE_ABORTED
#: stage z of the top of the cell (the needle starts 2 mm above it, stage default)
CELL_TOP_Z_M = 0.0
DEMO_FORCE_TIMEOUT_S = 0.5
_LOG_TAIL_S = 0.5          # the supervisor keeps logging log_tail_s (0.3 s) after the run ends


def add_parser(subparsers):
    p = subparsers.add_parser(
        "demo",
        help="run the four nodes and one simulated injection",
        description="Start model_node, stage_node, sensor_node and supervisor_node, run one full "
        "injection of the default cell (zebrafish embryo, paper Section 5.2), write the "
        "MCAP log and print a summary.",
    )
    p.add_argument(
        "--log-dir",
        default="injection_logs",
        help="directory of the log (a rosbag2 bag folder) " "(default: %(default)s)",
    )
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--pierce-velocity-mm-s", type=float, metavar="V",
                      help="pierce at constant velocity V [mm/s] (the default mode, 1 mm/s)")
    mode.add_argument("--pierce-acceleration-mm-s2", type=float, metavar="A",
                      help="pierce at constant acceleration A [mm/s^2]")
    mode.add_argument("--plan", action="store_true",
                      help="a planned injection: the plan of least deformation at puncture for "
                           "the demo's cell within the stage's limits (as cell-injection plan), "
                           "run as a sampled trajectory; prints the plan's prediction against the "
                           "simulated cell")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--namespace", metavar="NS",
                   help="ROS namespace of the nodes (default: demo_<process id>, so two demos on "
                        "one domain never see each other's graph)")
    p.add_argument(
        "--domain-id",
        type=int,
        metavar="N",
        help=f"ROS_DOMAIN_ID of the nodes (default: $ROS_DOMAIN_ID, else {DEMO_DOMAIN_ID})",
    )
    p.add_argument(
        "--timeout-s",
        type=float,
        default=120.0,
        metavar="T",
        help="give up when the run has not finished after T seconds (default: %(default)s)",
    )
    p.add_argument("--node-param", action="append", default=[], metavar="NODE:NAME:=VALUE",
                   help="extra ROS parameter for one node, e.g. supervisor_node:standoff_m:=5e-5 "
                        "(repeatable)")
    p.set_defaults(run=run)
    return p


# ------------------------------------------------------------------------------ options
def _scenario(args) -> dict:
    """Per-node ROS parameters of the run (``name:=value`` strings)."""
    timeout = positive("timeout_s", args.timeout_s, "s")
    sup = {"autostart": "true", "log_dir": str(Path(args.log_dir).expanduser().resolve()),
           # the process id too: two demos started together can read the same microsecond
           "log_name": f"{datetime.now(timezone.utc):demo_%Y%m%dT%H%M%S_%fZ}_{os.getpid()}",
           "expected_cell_top_z_m": repr(CELL_TOP_Z_M),
           # the nodes share a desktop with everything else (Python timers at 1 kHz on a busy
           # machine can pause for tens of ms); a rig keeps the supervisor's 0.1 s default
           "force_timeout_s": repr(DEMO_FORCE_TIMEOUT_S),
           "needle_timeout_s": repr(DEMO_FORCE_TIMEOUT_S)}
    plan = None
    if getattr(args, "plan", False):
        plan = _plan()
        p = plan.profile
        sup.update(pierce_mode="planned", planned_velocity_m_s=repr(p.cruise_velocity_m_s),
                   planned_acceleration_m_s2=repr(p.acceleration_m_s2),
                   planned_jerk_m_s3=repr(p.jerk_m_s3))
    elif args.pierce_acceleration_mm_s2 is not None:
        a = positive("pierce_acceleration_mm_s2", args.pierce_acceleration_mm_s2, "mm/s^2")
        in_range("pierce_acceleration_mm_s2", a, 1e-3, 1e4, "mm/s^2")
        sup.update(pierce_mode="acceleration", pierce_acceleration_m_s2=repr(a * 1e-3))
    else:
        v = 1.0 if args.pierce_velocity_mm_s is None else args.pierce_velocity_mm_s
        v = positive("pierce_velocity_mm_s", v, "mm/s")
        in_range("pierce_velocity_mm_s", v, 1e-3, 50.0, "mm/s")
        sup.update(pierce_mode="velocity", pierce_velocity_m_s=repr(v * 1e-3))
    out = {name: {} for name in NODES}
    out["supervisor_node"] = sup
    out["sensor_node"] = {"cell_top_z_m": repr(CELL_TOP_Z_M)}
    out["model_node"] = {"cell_top_z_m": repr(CELL_TOP_Z_M)}       # where it draws the cell
    for item in args.node_param:
        node, sep, rest = item.partition(":")
        name, sep2, value = rest.partition(":=")
        if not sep or not sep2 or node not in NODES or not name:
            raise ParameterError("node_param", item, "",
                                 f"must read NODE:NAME:=VALUE with NODE one of {', '.join(NODES)}")
        out[node][name] = value
    return {
        "params": out,
        "timeout_s": timeout,
        "log_path": str(Path(sup["log_dir"]) / sup["log_name"]),
        "plan": plan,
    }


def _plan():
    """
    The plan of least deformation for the demo's cell (the sensor node's default: its model and
    puncture criterion) within the stage node's default limits, from rest at the supervisor's
    standoff, the earliest contact 3 cell-top deviations above the expected top.
    """
    from .analysis.live import PunctureCriterion
    from .motion import parameters as stage_parameters
    from .motion.planning import InjectionPlanner, PlanLimits
    from .nodes import sensor_parameters
    from .supervision.parameters import SupervisorParameters

    t0 = time.perf_counter()
    setup = sensor_parameters.build({"cell_top_z_m": CELL_TOP_Z_M})
    sup = SupervisorParameters()
    planner = InjectionPlanner(
        setup.model, PunctureCriterion.of_cell(setup.cell),
        limits=PlanLimits.of_stage(stage_parameters.build_limits({})),
        standoff_m=sup.standoff_m, contact_margin_m=3.0 * sup.cell_top_std_m)
    plan = planner.plan()
    if not plan.feasible:
        raise ParameterError("plan", plan.reason, "", "no feasible planned injection")
    p = plan.profile
    _progress(f"plan ({time.perf_counter() - t0:.1f} s): S-curve to "
              f"{1e3 * p.cruise_velocity_m_s:.4g} mm/s, {1e3 * p.peak_acceleration_m_s2:.4g} "
              f"mm/s^2, jerk {p.jerk_m_s3:.4g} m/s^3; predicted puncture at "
              f"{1e6 * plan.puncture_deformation_m:.2f} um, {1e6 * plan.puncture_force_N:.2f} uN")
    return plan


def _domain_id(args) -> int:
    if args.domain_id is not None:
        value = args.domain_id
    else:
        value = os.environ.get("ROS_DOMAIN_ID", "") or DEMO_DOMAIN_ID
    try:
        value = int(value)
    except ValueError:
        raise ParameterError("domain_id", value, "", "must be an integer") from None
    # ROS 2's range; above 101 the DDS ports of a domain lie in Linux's ephemeral port range
    # (32768-60999), where another program may hold one now and then
    if not 0 <= value <= 232:
        raise ParameterError("domain_id", value, "", "must lie in [0, 232]")
    return value


def _namespace(args) -> str:
    """The nodes' namespace: --namespace, else demo_<pid> (unique among running demos)."""
    ns = args.namespace if args.namespace is not None else f"demo_{os.getpid()}"
    ns = "/" + ns.strip("/")
    parts = ns[1:].split("/")
    if not all(p and (p[0].isalpha() or p[0] == "_") and all(c.isalnum() or c == "_" for c in p)
               for p in parts):
        raise ParameterError("namespace", ns, "", "must be a ROS name: letters, digits and "
                             "underscores, each part starting with a letter or underscore")
    return ns


def _progress(msg: str):
    print(f"[demo {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


# ------------------------------------------------------------------------------ processes
class _Nodes:
    """The node subprocesses: started with their output in files, stopped with SIGINT."""

    def __init__(self, env: dict, out_dir: Path, namespace: str):
        self.env, self.out_dir, self.namespace = env, out_dir, namespace
        self.procs: dict[str, subprocess.Popen] = {}
        self._files = []

    def start(self, name: str, params: dict):
        argv = [sys.executable, "-m", f"cell_injection.nodes.{name}", "--ros-args",
                "-r", f"__ns:={self.namespace}"]
        if params:
            for key, value in params.items():
                argv += ["-p", f"{key}:={value}"]
        out = open(self.out_dir / f"{name}.out", "w")
        self._files.append(out)
        # Python's own SIGINT handler must be live in the child for rclpy to shut down on SIGINT:
        # Popen leaves SIGINT at its default, and the child starts its own process group so a
        # Ctrl-C at the terminal reaches the nodes through stop(), in order, not all at once.
        self.procs[name] = subprocess.Popen(
            argv,
            env=self.env,
            stdout=out,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )

    def exited(self):
        return {n: p.returncode for n, p in self.procs.items() if p.poll() is not None}

    def stop(self, names=STOP_ORDER, timeout_s: float = 10.0) -> dict:
        codes = {}
        for name in names:
            p = self.procs.get(name)
            if p is None:
                continue
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
                try:
                    p.wait(timeout=timeout_s)
                except subprocess.TimeoutExpired:
                    _progress(f"{name} ignored SIGINT for {timeout_s:g} s: SIGKILL")
                    p.kill()
                    p.wait(timeout=timeout_s)
            codes[name] = p.returncode
        return codes

    def close(self):
        for f in self._files:
            f.close()

    def tail(self, name: str, lines: int = 15) -> str:
        try:
            text = (self.out_dir / f"{name}.out").read_text(errors="replace")
        except OSError:
            return ""
        return "\n".join(text.splitlines()[-lines:])


# ------------------------------------------------------------------------------ the observer
class _Observer:
    """
    The demo's own node: watches supervisor_status and asks the model node at the end.

    It subscribes to nothing at 1 kHz (the nodes need the CPU): the needle and force samples
    are read back from the supervisor's log once the run is over.
    """

    def __init__(self, domain: int, namespace: str):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.qos import QoSProfile

        from cell_injection_msgs.msg import SupervisorStatus
        from cell_injection_msgs.srv import PredictState

        from .nodes.service_call import call_answered

        self._PredictState = PredictState
        self._call_answered = call_answered
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = Node("injection_demo", namespace=namespace, context=self.ctx)
        self.lock = threading.Lock()
        self.status = None                 # last SupervisorStatus
        self.final = None                  # the first done/aborted status
        self.node.create_subscription(SupervisorStatus, topics.SUPERVISOR_STATUS.name,
                                      self._on_status, QoSProfile(depth=100))
        self.client = self.node.create_client(PredictState, "predict_state")
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def _on_status(self, msg):
        with self.lock:
            self.status = msg
            if self.final is None and msg.phase in (_PHASE_DONE, _PHASE_ABORTED):
                self.final = msg

    def predict(self, deformation_m, velocity_m_s, acceleration_m_s2, timeout_s=10.0):
        if not self.client.wait_for_service(timeout_sec=timeout_s):
            return None
        req = self._PredictState.Request(deformation_m=float(deformation_m),
                                         velocity_m_s=float(velocity_m_s),
                                         acceleration_m_s2=float(acceleration_m_s2))
        # a query: sent again while unanswered (a just-discovered service can drop its answer)
        return self._call_answered(self.client, req, timeout_s=timeout_s)

    def close(self):
        self.executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        self.ctx.try_shutdown()
        self.thread.join(timeout=2.0)


# ------------------------------------------------------------------------------ the run
def run(args) -> int:
    scenario = _scenario(args)
    domain = _domain_id(args)
    namespace = _namespace(args)
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.pop("ROS_LOCALHOST_ONLY", None)     # deprecated; it would override the range
    env["ROS_DOMAIN_ID"] = str(domain)
    own_log_dir = not env.get("ROS_LOG_DIR")
    if own_log_dir:
        env["ROS_LOG_DIR"] = tempfile.mkdtemp(prefix="cell_injection_demo_roslog_")
    os.environ.update({k: env[k] for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID",
                                           "ROS_LOG_DIR")})
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    out_dir = Path(tempfile.mkdtemp(prefix="cell_injection_demo_out_"))
    log_path = Path(scenario["log_path"])
    log_path.parent.mkdir(parents=True, exist_ok=True)

    _progress(f"ROS_DOMAIN_ID={domain}, namespace {namespace}, discovery "
              f"{env['ROS_AUTOMATIC_DISCOVERY_RANGE']}, log {log_path}")
    _prepare_master_curve()
    nodes = _Nodes(env, out_dir, namespace)
    observer = None
    summary = {"status": "failed", "reason": ""}
    codes = {}
    try:
        observer = _Observer(domain, namespace)
        for name in NODES:
            nodes.start(name, scenario["params"][name])
        _progress("started " + ", ".join(NODES))
        summary = _wait_for_run(observer, nodes, scenario["timeout_s"])
        # the supervisor closes its log on SIGINT; the model node keeps serving for the summary
        time.sleep(_LOG_TAIL_S)
        codes.update(nodes.stop(["supervisor_node"]))
        # a run that timed out has no result: what the log holds after the deadline (the
        # needle goes on until the supervisor has stopped) is not reported as its numbers
        if log_path.is_dir() and summary["status"] != "timeout":
            summary.update(_from_log(log_path))
        if summary.get("puncture_deformation_m") is not None:
            _add_model_answer(observer, summary)
        if scenario["plan"] is not None:
            summary["plan"] = _plan_against_run(scenario["plan"], summary)
        if log_path.is_dir() and summary["status"] == "done":
            summary["analysis"] = _analysis_of(log_path)
    except KeyboardInterrupt:
        summary.update(status="interrupted", reason="interrupted by the user")
    finally:
        _progress("stopping the nodes (SIGINT)")
        codes.update(nodes.stop())
        nodes.close()
        if observer is not None:
            observer.close()
        _progress("exit codes: " + ", ".join(f"{n} {c}" for n, c in codes.items()))
        # every node exits 0 on SIGINT; anything else (a traceback, a SIGKILL) fails the demo
        bad = {n: c for n, c in codes.items() if c != 0}
        if bad and summary["status"] in ("done", "aborted"):
            names = "; ".join(f"{n} exited with code {c}" for n, c in bad.items())
            summary.update(status="failed", reason=f"{names} (run {summary['status']})")
        if bad or summary["status"] not in ("done", "aborted"):
            for name in NODES:
                text = nodes.tail(name)
                if text:
                    print(f"--- {name} (last lines) ---\n{text}", file=sys.stderr)
        shutil.rmtree(out_dir, ignore_errors=True)
        if own_log_dir:
            shutil.rmtree(env["ROS_LOG_DIR"], ignore_errors=True)
    summary["namespace"] = namespace
    summary["log_path"] = str(log_path) if log_path.is_dir() else None
    if summary["log_path"] is None and summary["status"] == "done":
        summary.update(status="failed", reason="the supervisor wrote no log")
    _print_summary(summary, args.json)
    return 0 if summary["status"] == "done" else 1


def _prepare_master_curve():
    """
    Build (or load) the default cell's master curve once, before the nodes start.

    The model and sensor nodes load it from the on-disk cache instead of each building it.
    """
    from .nodes.model_parameters import build_model

    t0 = time.perf_counter()
    try:
        build_model({}).master_curve
    except ParameterError as exc:
        _progress(f"master curve not available here ({exc}); the nodes will report it")
        return
    _progress(f"master curve ready ({time.perf_counter() - t0:.1f} s)")


def _wait_for_run(observer: _Observer, nodes: _Nodes, timeout_s: float) -> dict:
    deadline = time.monotonic() + timeout_s
    last_phase = None
    while time.monotonic() < deadline:
        with observer.lock:
            status, final = observer.status, observer.final
        if status is not None and status.phase_name != last_phase:
            last_phase = status.phase_name
            _progress(
                f"supervisor: {last_phase}" + (f" ({status.reason})" if status.reason else "")
            )
        if final is not None:
            return {
                "status": final.phase_name,
                "reason": final.reason,
                "detected": _detected(final),
            }
        exited = nodes.exited()
        if exited:
            name, code = next(iter(exited.items()))
            return {"status": "failed", "reason": f"{name} exited with code {code}",
                    "detected": _detected(status)}
        time.sleep(0.05)
    return {"status": "timeout", "reason": f"no done/aborted status after {timeout_s:g} s "
                                           f"(last phase: {last_phase})",
            "detected": _detected(status)}


def _nan_to_none(x):
    return None if x is None or not math.isfinite(x) else float(x)


def _detected(status) -> dict:
    """
    What the supervisor detected in the force signal (with the 20 Hz filter's lag and the
    noise floor: a soft cell is detected well after the first touch).
    """
    out = {"contact_position_m": None, "puncture_position_m": None, "puncture_force_N": None,
           "puncture_deformation_m": None, "peak_force_N": None}
    if status is not None:
        contact, puncture = status.contact_position_m, status.puncture_position_m
        out.update(contact_position_m=_nan_to_none(contact),
                   puncture_position_m=_nan_to_none(puncture),
                   puncture_force_N=_nan_to_none(status.puncture_force_n),
                   peak_force_N=_nan_to_none(status.peak_force_n),
                   # stage frame: the needle pierces towards -z, d = z_contact - z_tip
                   puncture_deformation_m=_nan_to_none(contact - puncture))
    return out


def _from_log(path: Path) -> dict:
    """
    The simulated cell's truth at the puncture, read back from the run's log.

    simulation_truth carries the model's noise-free force, the deformation and the C1 of every
    force sample; the puncture is the last intact sample in contact before the first broken one,
    and its needle state (same header stamp: the sensor stamps a force sample with the stamp of the
    needle state it was computed from) gives the speed and acceleration the cell saw.
    """
    import numpy as np

    from .recording.reader import read_log
    from .motion.profiles import along_injection
    from .sensing.cell_contact import injection_rate, rate_law_acceleration

    out = {"contact_position_m": CELL_TOP_Z_M, "puncture_force_N": None,
           "puncture_deformation_m": None, "c1_Pa": None, "velocity_mm_s": None,
           "acceleration_mm_s2": None}
    try:
        log = read_log(path)
    except ParameterError as exc:
        _progress(f"cannot read the log: {exc}")
        return out
    f, n = log.truth, log.needle
    out["force_samples"] = len(log.force) if log.force is not None else 0
    out["needle_samples"] = len(n)
    if f is None:
        _progress("the log has no simulation_truth topic")
        return out
    broken = np.flatnonzero(f.punctured)
    if broken.size == 0:
        return out
    intact = np.flatnonzero(f.in_contact[:broken[0]] & ~f.punctured[:broken[0]])
    if intact.size == 0:
        return out
    i = int(intact[-1])
    out.update(_live_prediction(log, int(broken[0])))
    # the breakage lies between this sample and the first broken one (the sensor's samples are
    # 1 ms apart on an idle machine, further apart when its timer is late)
    out.update(puncture_bracket_m=[float(f.deformation_m[i]), float(f.deformation_m[broken[0]])],
               puncture_sample_gap_s=(int(f.stamp_ns[broken[0]]) - int(f.stamp_ns[i])) * 1e-9)
    out.update(puncture_force_N=float(f.true_force_N[i]),
               puncture_deformation_m=float(f.deformation_m[i]), c1_Pa=float(f.c1_Pa[i]),
               max_stress_at_puncture_Pa=float(f.max_stress_Pa[i]))
    # the needle state the sample was computed from (same stamp); if the log lost that one
    # (a recording queue overflowing on a loaded machine), the one just before it
    k = int(np.searchsorted(n.stamp_ns, f.stamp_ns[i], side="right")) - 1
    if k >= 0 and f.stamp_ns[i] - n.stamp_ns[k] <= 5_000_000:
        # what the sensor node feeds the rate law (SimulatedCell.step_stage)
        acc = rate_law_acceleration(along_injection(float(n.acceleration_z_m_s2[k])),
                                    int(n.motion[k]))
        speed, acc = injection_rate(along_injection(float(n.velocity_z_m_s[k])), acc)
        out.update(velocity_mm_s=speed * 1e3, acceleration_mm_s2=acc * 1e3)
    return out


def _analysis_of(path: Path) -> dict:
    """
    What ``cell-injection analyze`` finds in the run's log from the force record alone (the
    same code as for a lab's logs; it never reads the simulation's truth): contact B and
    puncture C located after the fact, the lag-free force and deformation at C, C1 with its 95 %
    interval and the run's Cramer-Rao bound.
    """
    from .analysis.campaign import analyze
    from .analysis.loaders import load_mcap

    _progress("analysing the log (cell-injection analyze)")
    try:
        entry = analyze([(str(path), lambda: load_mcap(path))], progress=None).runs[0]
    except Exception as exc:                  # the demo still reports the run
        return {"error": f"{type(exc).__name__}: {exc}"}
    if entry.fit is None:
        return {"error": entry.error or entry.status}
    f = entry.fit
    return {"kind": entry.kind, "contact_position_m": _nan_to_none(f.contact_position_m),
            "contact_position_stderr_m": _nan_to_none(f.contact_position_stderr_m),
            "puncture_force_N": _nan_to_none(f.puncture_force_N),
            "puncture_deformation_m": _nan_to_none(f.puncture_deformation_m),
            "c1_Pa": _nan_to_none(f.c1_Pa),
            "c1_ci95_Pa": [_nan_to_none(x) for x in f.c1_ci95_Pa],
            "c1_bound_Pa": None if f.bound is None else _nan_to_none(f.bound.bound_Pa)}


def _plan_against_run(plan, summary: dict) -> dict:
    """The plan's prediction at puncture beside the simulated cell's (relative differences)."""
    out = {"profile": plan.as_dict(), "predicted_deformation_m": plan.puncture_deformation_m,
           "predicted_force_N": plan.puncture_force_N, "deformation_rel": None,
           "force_rel": None}
    d, f = summary.get("puncture_deformation_m"), summary.get("puncture_force_N")
    if d is not None:
        out["deformation_rel"] = d / plan.puncture_deformation_m - 1.0
        lo, hi = summary["puncture_bracket_m"]
        out["predicted_in_bracket"] = bool(lo <= plan.puncture_deformation_m <= hi)
    if f is not None:
        out["force_rel"] = f / plan.puncture_force_N - 1.0
    return out


def _live_prediction(log, i_break: int) -> dict:
    """The last live estimate with numbers before the membrane broke (the truth's sample)."""
    est = log.estimate
    out = {"live_estimates": 0 if est is None else len(est), "live_ok_estimates": 0,
           "live_deformation_m": None, "live_deformation_ci95_m": None,
           "live_lead_s": None}
    if est is None:
        return out
    t_break = int(log.truth.stamp_ns[i_break])
    ok = [k for k in range(len(est)) if est.status[k] == "ok" and est.stamp_ns[k] < t_break]
    out["live_ok_estimates"] = len(ok)
    if ok:
        k = ok[-1]
        out.update(live_deformation_m=float(est.puncture_deformation_m[k]),
                   live_deformation_ci95_m=[float(est.puncture_deformation_low_m[k]),
                                            float(est.puncture_deformation_high_m[k])],
                   live_lead_s=(t_break - int(est.stamp_ns[k])) * 1e-9)
    return out


def _add_model_answer(observer: _Observer, summary: dict):
    """
    Peak pressure: the model node's state at the puncture deformation, speed and acceleration.
    """
    d = summary.get("puncture_deformation_m")
    summary.setdefault("peak_pressure_Pa", None)
    if d is None:
        return
    v = (summary.get("velocity_mm_s") or 0.0) * 1e-3
    a = (summary.get("acceleration_mm_s2") or 0.0) * 1e-3
    r = observer.predict(d, v, a)
    if r is None:
        _progress("model node did not answer predict_state")
        return
    if not r.success:
        _progress(f"model node refused predict_state: {r.message}")
        return
    summary["peak_pressure_Pa"] = float(r.pressure_pa)
    summary["model_force_at_puncture_N"] = float(r.force_n)
    summary["model_c1_Pa"] = float(r.c1_pa)
    if summary.get("c1_Pa") is None:
        summary["c1_Pa"] = float(r.c1_pa)


_KEYS = ("status", "reason", "contact_position_m", "puncture_force_N", "puncture_deformation_m",
         "peak_pressure_Pa", "c1_Pa", "velocity_mm_s", "acceleration_mm_s2", "log_path")


def _print_summary(summary: dict, as_json: bool):
    for key in _KEYS:
        summary.setdefault(key, None)
    if as_json:
        ordered = {k: summary[k] for k in _KEYS}
        ordered.update({k: v for k, v in summary.items() if k not in ordered})
        print(json.dumps(ordered, indent=2))
        return

    detected = summary.get("detected") or {}
    analysis = summary.get("analysis") or {}

    def fmt(value, scale=1.0, unit="", digits=4):
        return "n/a" if value is None else f"{value * scale:.{digits}g} {unit}".rstrip()

    def row(label, key, scale, unit, digits=4):
        return (f"  {label:24s} {fmt(summary.get(key), scale, unit, digits):>16s}   "
                f"{fmt(detected.get(key), scale, unit, digits):>16s}   "
                f"{fmt(analysis.get(key), scale, unit, digits):>16s}")

    c1 = fmt(analysis.get("c1_Pa"), 1e-3, "kPa")
    if analysis.get("c1_Pa") is not None and None not in analysis["c1_ci95_Pa"]:
        lo, hi = analysis["c1_ci95_Pa"]
        c1 += f"   (95 % {1e-3 * lo:.1f}-{1e-3 * hi:.1f} kPa"
        if analysis.get("c1_bound_Pa") is not None:
            c1 += f"; the run's bound +-{1e-3 * analysis['c1_bound_Pa']:.1f} kPa"
        c1 += ")"
    lines = [
        f"injection {summary['status']}" + (f": {summary['reason']}" if summary["reason"] else ""),
        f"  {'':24s} {'simulated cell':>16s}   {'detected online':>16s}   "
        f"{'log analysis':>16s}",
        row("contact point (z)", "contact_position_m", 1e6, "um"),
        row("puncture force", "puncture_force_N", 1e3, "mN"),
        row("puncture deformation", "puncture_deformation_m", 1e6, "um"),
        f"  {'peak pressure (model)':24s} {fmt(summary.get('peak_pressure_Pa'), 1.0, 'Pa'):>16s}",
        f"  {'C1 at puncture':24s} {fmt(summary.get('c1_Pa'), 1e-3, 'kPa'):>16s}   "
        f"{'':>16s}   {c1}",
        f"  {'velocity at puncture':24s} {fmt(summary.get('velocity_mm_s'), 1.0, 'mm/s'):>16s}",
        f"  {'acceleration at puncture':24s} "
        f"{fmt(summary.get('acceleration_mm_s2'), 1.0, 'mm/s^2'):>16s}",
    ]
    if summary.get("live_deformation_m") is not None:
        lo, hi = summary["live_deformation_ci95_m"]
        live = fmt(summary["live_deformation_m"], 1e6, "um")
        lines.append(f"  {'live prediction':24s} {live:>16s}   (95 % {1e6 * lo:.1f}-"
                     f"{1e6 * hi:.1f} um, "
                     f"{1e3 * summary['live_lead_s']:.0f} ms before the puncture)")
    plan = summary.get("plan")
    if plan is not None:
        def rel(x):
            return "n/a" if x is None else f"{100 * x:+.2f} %"
        lines += [
            f"  planned injection: predicted {fmt(plan['predicted_deformation_m'], 1e6, 'um')}, "
            f"{fmt(plan['predicted_force_N'], 1e6, 'uN')} at puncture; simulated cell "
            f"{rel(plan['deformation_rel'])} (deformation), {rel(plan['force_rel'])} (force)"]
        if summary.get("puncture_bracket_m") is not None:
            lo, hi = summary["puncture_bracket_m"]
            lines.append(f"  the membrane broke between {1e6 * lo:.2f} and {1e6 * hi:.2f} um "
                         f"(sensor samples {1e3 * summary['puncture_sample_gap_s']:.1f} ms "
                         f"apart)")
    if analysis.get("error"):
        lines.append(f"  log analysis: {analysis['error']}")
    lines.append(f"  log {summary['log_path'] or 'none'}")
    print("\n".join(lines))
