"""
Clean shutdown of every node: SIGINT and SIGTERM, N times each, exit 0 and no traceback.

Each run starts one node process (its own ROS_DOMAIN_ID, loopback discovery), waits until it has
started spinning (its "process scheduling" log line), waits a random 0-300 ms more, sends the
signal and waits at most 10 s (then SIGKILL, counted as a failure). A run is clean when the exit
status is 0 and the output has no "Traceback", "Exception", "Error" or "Destroyable".

    .venv/bin/python benchmarks/ros_shutdown.py [--runs 50] [--nodes stage_node,...]

Writes benchmarks/results/ros_shutdown.json and .md.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

NODES = ("stage_node", "sensor_node", "model_node", "supervisor_node")
BAD = ("Traceback", "Exception", "Error", "Destroyable")
RESULTS = Path(__file__).resolve().parent / "results"


def one_run(node: str, sig: int, domain: int, rng: random.Random, env: dict) -> dict:
    argv = [sys.executable, "-m", f"cell_injection.nodes.{node}"]
    proc = subprocess.Popen(argv, env=dict(env, ROS_DOMAIN_ID=str(domain)), text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    lines, ready = [], threading.Event()

    def read():
        for line in proc.stdout:
            lines.append(line)
            if "process scheduling" in line:
                ready.set()
    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    t0 = time.monotonic()
    started = ready.wait(60.0)
    startup_s = time.monotonic() - t0
    time.sleep(rng.uniform(0.0, 0.3))
    proc.send_signal(sig)
    t1 = time.monotonic()
    try:
        code = proc.wait(timeout=10.0)
        killed = False
    except subprocess.TimeoutExpired:
        proc.kill()
        code = proc.wait(timeout=10.0)
        killed = True
    stop_s = time.monotonic() - t1
    reader.join(5.0)
    text = "".join(lines)
    bad = [w for w in BAD if w in text]
    return {"node": node, "signal": signal.Signals(sig).name, "started": started,
            "exit_code": code, "killed": killed, "bad_output": bad,
            "clean": started and code == 0 and not killed and not bad,
            "startup_s": round(startup_s, 3), "stop_s": round(stop_s, 3),
            "output_tail": "" if not bad and code == 0 else text[-2000:]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--runs", type=int, default=50, help="runs per node and signal")
    ap.add_argument("--nodes", default=",".join(NODES))
    ap.add_argument("--domain-id", type=int, default=160)
    ap.add_argument("--seed", type=int, default=13)
    ap.add_argument("--out", default=str(RESULTS / "ros_shutdown"))
    args = ap.parse_args(argv)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_LOG_DIR=tempfile.mkdtemp(prefix="ros_shutdown_"))
    env.pop("ROS_LOCALHOST_ONLY", None)
    rng = random.Random(args.seed)
    runs = []
    load_before = os.getloadavg()
    for node in args.nodes.split(","):
        for k in range(args.runs):
            for sig in (signal.SIGINT, signal.SIGTERM):
                r = one_run(node, sig, args.domain_id, rng, env)
                runs.append(r)
                if not r["clean"]:
                    print(f"{node} {r['signal']} run {k}: exit {r['exit_code']} {r['bad_output']}"
                          f"\n{r['output_tail']}", file=sys.stderr)
    rows = []
    for node in args.nodes.split(","):
        for sig in ("SIGINT", "SIGTERM"):
            rs = [r for r in runs if r["node"] == node and r["signal"] == sig]
            stops = sorted(r["stop_s"] for r in rs)
            rows.append({"node": node, "signal": sig, "runs": len(rs),
                         "clean": sum(r["clean"] for r in rs),
                         "median_stop_s": stops[len(stops) // 2],
                         "max_stop_s": stops[-1]})
    result = {"benchmark": "ros_shutdown", "runs_per_node_and_signal": args.runs,
              "load_average_before": load_before, "load_average_after": os.getloadavg(),
              "table": rows, "failures": [r for r in runs if not r["clean"]]}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(result, indent=2) + "\n")
    lines = ["| node | signal | clean / runs | median stop [s] | max stop [s] |",
             "|---|---|---|---|---|"]
    lines += [f"| {r['node']} | {r['signal']} | {r['clean']} / {r['runs']} | "
              f"{r['median_stop_s']:.3f} | {r['max_stop_s']:.3f} |" for r in rows]
    lines.append("")
    lines.append(f"load average before {load_before[0]:.1f}, after {os.getloadavg()[0]:.1f}")
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0 if all(r["clean"] == r["runs"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
