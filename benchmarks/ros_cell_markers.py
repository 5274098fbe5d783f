"""
The cell drawn live: shape-table build, frame cost and the rate a viewer receives.

The model node (real zebrafish model, in this process, MultiThreadedExecutor with 2 threads as
its ``main``) and a viewer node subscribing to ``cell_markers`` (raw: decoding 7560 Points into
Python objects would cost the viewer itself about 100 ms a frame); a publisher feeds the
needle's transform (stage -> needle on /tf, 100 um into the cell) at 50 Hz, as the stage node
does.  Measured: the time from the first subscription to a ready shape table, the node's own
time per frame (interpolation, mesh, CDR), the rate the viewer receives over ``--duration``
seconds once the table is ready, and force-only ``predict_state`` round trips before anyone
watches, while the table is solved and while drawing (the drawing must not stall the
service).  Also the cost of building the same MarkerArray from rclpy message objects.

Run: ``python benchmarks/ros_cell_markers.py [--duration 3] [--domain-id 121]``
Writes benchmarks/results/ros_cell_markers.json.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import threading
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def rclpy_build_ms(points):
    from geometry_msgs.msg import Point
    from std_msgs.msg import ColorRGBA
    from visualization_msgs.msg import Marker, MarkerArray

    t0 = time.perf_counter()
    m = Marker(type=Marker.TRIANGLE_LIST)
    m.points = [Point(x=a, y=b, z=c) for a, b, c in points.tolist()]
    m.colors = [ColorRGBA(r=1.0, g=0.5, b=0.2, a=1.0) for _ in range(len(points))]
    MarkerArray(markers=[m])
    return 1e3 * (time.perf_counter() - t0)


def main():
    ap = argparse.ArgumentParser(description=__doc__.strip().split("\n")[0])
    ap.add_argument("--duration", type=float, default=3.0)
    ap.add_argument("--domain-id", type=int, default=121)
    args = ap.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

    import rclpy
    from rclpy.executors import MultiThreadedExecutor
    from rclpy.node import Node
    from rclpy.serialization import deserialize_message
    from visualization_msgs.msg import MarkerArray

    from geometry_msgs.msg import TransformStamped
    from tf2_msgs.msg import TFMessage

    from cell_injection_msgs.srv import PredictState
    from cell_injection.nodes.model_node import ModelNode

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=args.domain_id)
    ex = MultiThreadedExecutor(num_threads=2, context=ctx)
    model = ModelNode(context=ctx)
    viewer = Node("viewer", context=ctx)
    ex.add_node(model)
    ex.add_node(viewer)
    threading.Thread(target=ex.spin, daemon=True).start()
    lock, arrivals, frames = threading.Lock(), [], []

    def on_markers(msg):
        with lock:
            arrivals.append(time.monotonic())
            frames.append(msg)

    needle = viewer.create_publisher(TFMessage, "/tf", 100)
    tf = TransformStamped()
    tf.header.frame_id, tf.child_frame_id = "stage", "needle"
    tf.transform.translation.z, tf.transform.rotation.w = -100e-6, 1.0
    feeding = threading.Event()

    def feed():
        while not feeding.is_set():
            tf.header.stamp = viewer.get_clock().now().to_msg()
            needle.publish(TFMessage(transforms=[tf]))
            time.sleep(0.02)

    threading.Thread(target=feed, daemon=True).start()
    client = viewer.create_client(PredictState, "predict_state")
    assert client.wait_for_service(timeout_sec=10.0)

    def call_ms():
        """One force-only predict_state round trip [ms] (2000 if unanswered after 2 s)."""
        t = time.monotonic()
        fut = client.call_async(PredictState.Request(deformation_m=100e-6, velocity_m_s=1e-3))
        done = threading.Event()
        fut.add_done_callback(lambda _f: done.set())
        return 1e3 * (time.monotonic() - t) if done.wait(2.0) else 2000.0

    latency = {"no viewer": [], "shapes solving": [], "drawing": []}
    for _ in range(20):                            # the needle feed runs, nobody draws
        latency["no viewer"].append(call_ms())
        time.sleep(0.05)
    t_sub = time.monotonic()
    # raw: decoding 7560 Points into Python objects would cost the viewer ~100 ms a frame
    viewer.create_subscription(MarkerArray, "cell_markers", on_markers, 5, raw=True)
    ready_s = None
    while time.monotonic() - t_sub < 180.0:        # bounded
        latency["shapes solving"].append(call_ms())
        if "states" in model.drawing.state()["shapes"]:
            ready_s = time.monotonic() - t_sub
            break
        time.sleep(0.05)
    with lock:
        n0 = len(arrivals)
    t0 = time.monotonic()
    times = []
    while time.monotonic() - t0 < args.duration:
        times.append(model.drawing.frame_time_s)
        latency["drawing"].append(call_ms())
        time.sleep(0.05)
    with lock:
        got = arrivals[n0:]
        last = frames[-1]
    feeding.set()
    rate = (len(got) - 1) / (got[-1] - got[0]) if len(got) > 1 else 0.0
    last = deserialize_message(last, MarkerArray)
    points = np.array([(p.x, p.y, p.z) for p in last.markers[0].points])
    result = {
        "shape_table_ready_s": ready_s, "states": model.drawing.state()["shapes"],
        "frame_ms_median": 1e3 * statistics.median(times),
        "frame_ms_max": 1e3 * max(times),
        "viewer_rate_Hz": rate, "nominal_rate_Hz": 15.0, "frames_received": len(got),
        "predict_state_ms": {k: {"calls": len(v), "p50": float(np.percentile(v, 50)),
                                 "p90": float(np.percentile(v, 90)), "max": float(max(v))}
                             for k, v in latency.items() if v},
        "vertices": int(points.shape[0]),
        "rclpy_message_build_ms": rclpy_build_ms(points),
        "load_average": os.getloadavg(),
    }
    ex.shutdown(timeout_sec=2.0)
    ctx.try_shutdown()
    print(json.dumps(result, indent=2))
    out = HERE / "results" / "ros_cell_markers.json"
    out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
