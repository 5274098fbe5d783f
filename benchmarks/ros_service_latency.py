"""
predict_state round trip: p50 / p99 latency of force-only and full-shape requests.

The model node runs in its own process (``python -m cell_injection.nodes.model_node``) on a
private DDS domain with loopback discovery; this process calls it N times per kind and times
each call from ``call_async`` to the response (the client is spun by a background executor, as
a real client would be).

- force-only: random deformation in (0, 0.8 x reach) and velocity in [0, 5] mm/s; answered from
  the master curve.  Target p99 <= 2 ms.
- full-shape: every ``want_*`` flag, the server's default sample count, ``--shape-depths``
  distinct deformations at random velocities: the first call at each depth is a solve, the rest
  are LRU hits rescaled to the new C1.  Target p99 <= 20 ms.  The cold solves are reported
  separately as well as inside the distribution.

Run: ``python benchmarks/ros_service_latency.py [--calls 1000] [-p name:=value ...]``
Writes benchmarks/results/ros_service_latency.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import threading
import time
from pathlib import Path

import node_processes

import numpy as np

HERE = Path(__file__).resolve().parent
TARGET_P99_MS = {"force_only": 2.0, "full_shape": 20.0}


def start_node(cmd, domain, ros_params, log_dir):
    argv = [sys.executable] + cmd.split()
    if ros_params:
        argv += ["--ros-args"] + [x for p in ros_params for x in ("-p", p)]
    return node_processes.start(argv, domain, log_dir, "model_node")


def stats_ms(samples_s):
    a = np.asarray(samples_s) * 1e3
    return {"n": int(a.size), "p50_ms": float(np.percentile(a, 50)),
            "p90_ms": float(np.percentile(a, 90)), "p99_ms": float(np.percentile(a, 99)),
            "max_ms": float(a.max()), "mean_ms": float(a.mean())}


def compute_stats(calls, reach_m):
    """The model node's own work for a force-only request, in this process and without ROS."""
    from cell_injection.nodes.model_parameters import build_model
    from cell_injection.mechanics.prediction import PredictionService, StateRequest

    service = PredictionService(build_model({}))
    service.warm_up()
    rng = np.random.default_rng(7)
    out = []
    for _ in range(calls):
        req = StateRequest(deformation_m=float(rng.uniform(0.01, 0.8) * reach_m),
                           velocity_m_s=float(rng.uniform(0.0, 5e-3)))
        t0 = time.perf_counter()
        service.predict(req)
        out.append(time.perf_counter() - t0)
    return stats_ms(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--calls", type=int, default=1000)
    ap.add_argument("--shape-depths", type=int, default=10)
    ap.add_argument("--domain-id", type=int, default=97)
    ap.add_argument("--ready-timeout-s", type=float, default=900.0,
                    help="wait this long for the node (its start-up builds the master curve)")
    ap.add_argument("-p", "--param", action="append", default=[], metavar="NAME:=VALUE",
                    help="model_node parameter")
    ap.add_argument("--node-cmd", default="-m cell_injection.nodes.model_node",
                    help="python arguments that start the node (default: %(default)s)")
    ap.add_argument("--out", default=str(HERE / "results" / "ros_service_latency.json"))
    args = ap.parse_args(argv)

    os.environ.update(ROS_DOMAIN_ID=str(args.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    log_dir = tempfile.mkdtemp(prefix="bench_latency_")
    os.environ["ROS_LOG_DIR"] = log_dir

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from rcl_interfaces.srv import GetParameters

    from cell_injection_msgs.srv import PredictState

    proc, out = start_node(args.node_cmd, args.domain_id, args.param, log_dir)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=args.domain_id)
    node = Node("latency_bench", context=ctx)
    cli = node.create_client(PredictState, "predict_state")
    params_cli = node.create_client(GetParameters, "/model_node/get_parameters")
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    th = threading.Thread(target=ex.spin, daemon=True)
    th.start()

    def call(client=cli, request_type=PredictState, **fields):
        t0 = time.perf_counter()
        fut = client.call_async(request_type.Request(**fields))
        done = threading.Event()
        fut.add_done_callback(lambda _f: done.set())
        if not done.wait(120.0):
            raise TimeoutError("predict_state did not answer in 120 s")
        return time.perf_counter() - t0, fut.result()

    rng = np.random.default_rng(12345)
    result = {}
    try:
        t_ready = time.perf_counter()
        deadline = time.monotonic() + args.ready_timeout_s
        while not cli.wait_for_service(timeout_sec=1.0):
            if proc.poll() is not None or time.monotonic() > deadline:
                out.flush()
                print((Path(log_dir) / "model_node.out").read_text()[-3000:], file=sys.stderr)
                raise RuntimeError("model_node did not come up")
        startup_s = time.perf_counter() - t_ready
        _, probe = call(deformation_m=1e-6)
        if not probe.success:
            raise RuntimeError(f"model node refuses a force-only request: {probe.message}")
        # reach of the model: the master curve answers at growing depths until it refuses
        reach, beyond = 1e-6, None
        while beyond is None:
            _, r = call(deformation_m=reach * 2.0)
            if r.success:
                reach *= 2.0
            else:
                beyond = reach * 2.0
        for _ in range(12):                                   # bisect to 0.02 %
            mid = 0.5 * (reach + beyond)
            _, r = call(deformation_m=mid)
            reach, beyond = (mid, beyond) if r.success else (reach, mid)
        for _ in range(200):                                  # warm-up
            call(deformation_m=0.5 * reach)

        force_t = []
        for _ in range(args.calls):
            dt, r = call(deformation_m=float(rng.uniform(0.01, 0.8) * reach),
                         velocity_m_s=float(rng.uniform(0.0, 5e-3)))
            assert r.success and r.from_cache, r.message
            force_t.append(dt)

        # the floor: a trivial rclpy service of the same node process (its parameter service)
        assert params_cli.wait_for_service(timeout_sec=10.0)
        floor_t = [call(params_cli, GetParameters, names=["tip_radius_um"])[0]
                   for _ in range(args.calls)]

        depths = np.linspace(0.2, 0.7, args.shape_depths) * reach
        shape_t, cold_t, failures = [], [], 0
        seen = set()
        for i in range(args.calls):
            d = float(depths[i % len(depths)])
            dt, r = call(deformation_m=d, velocity_m_s=float(rng.uniform(0.0, 5e-3)),
                         want_shape=True, want_stretches=True, want_tensions=True,
                         want_stresses=True)
            if not r.success:
                failures += 1
                continue
            shape_t.append(dt)
            if d not in seen:
                seen.add(d)
                cold_t.append(dt)
        n_samples = len(r.rho_m) if r.success else 0
        force_t2 = []                     # force-only again, after the shape phase
        for _ in range(args.calls):
            dt, r = call(deformation_m=float(rng.uniform(0.01, 0.8) * reach),
                         velocity_m_s=float(rng.uniform(0.0, 5e-3)))
            force_t2.append(dt)

        warm = shape_t[len(cold_t):]
        result = {
            "benchmark": "ros_service_latency",
            "machine": {
                "python": platform.python_version(),
                "cpus": os.cpu_count(),
                "platform": platform.platform(),
                "load_average": os.getloadavg(),
            },
            "node_cmd": args.node_cmd,
            "model_params": args.param,
            "startup_s": startup_s,
            "reach_m": reach,
            "force_only": stats_ms(force_t),
            "force_only_second_pass": stats_ms(force_t2),
            "floor_get_parameters": stats_ms(floor_t),
            "force_only_compute": compute_stats(args.calls, reach),
            "full_shape": {
                **stats_ms(shape_t),
                "samples_per_array": n_samples,
                "distinct_depths": len(seen),
                "failed_calls": failures,
            },
            "full_shape_warm": stats_ms(warm) if warm else None,
            "full_shape_cold_solves": stats_ms(cold_t) if cold_t else None,
            "targets_p99_ms": TARGET_P99_MS,
        }
    finally:
        ex.shutdown(timeout_sec=2.0)
        node.destroy_node()
        ctx.try_shutdown()
        code = node_processes.stop(proc)
        out.close()
    result["node_exit_code"] = code

    rows = [
        ("floor: get_parameters", result["floor_get_parameters"], None),
        ("force-only compute, no ROS", result["force_only_compute"], None),
        ("force-only (master curve)", result["force_only"], TARGET_P99_MS["force_only"]),
        ("force-only, second pass", result["force_only_second_pass"], TARGET_P99_MS["force_only"]),
        ("full-shape, all calls", result["full_shape"], TARGET_P99_MS["full_shape"]),
    ]
    if result["full_shape_warm"]:
        rows.append(
            ("full-shape, LRU hits", result["full_shape_warm"], TARGET_P99_MS["full_shape"])
        )
    if result["full_shape_cold_solves"]:
        rows.append(("full-shape, cold solves", result["full_shape_cold_solves"], None))
    print(f"predict_state round trip, cross-process, loopback DDS ({os.cpu_count()} CPUs, "
          f"load {os.getloadavg()[0]:.1f})")
    print(
        f"{'request':28s} {'n':>5s} {'p50 ms':>9s} {'p99 ms':>9s} {'max ms':>9s} "
        f"{'target p99':>11s}"
    )
    for label, s, target in rows:
        tgt = f"<= {target:g}" if target else "-"
        verdict = "" if target is None else ("  met" if s["p99_ms"] <= target else
                                             f"  MISSED by {s['p99_ms'] - target:.2f} ms")
        print(f"{label:28s} {s['n']:5d} {s['p50_ms']:9.3f} {s['p99_ms']:9.3f} {s['max_ms']:9.3f} "
              f"{tgt:>11s}{verdict}")
    print(
        f"node start-up (incl. master curve) {result['startup_s']:.1f} s; reach "
        f"{reach * 1e6:.1f} um; "
        f"{result['full_shape']['samples_per_array']} samples per array"
    )
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
