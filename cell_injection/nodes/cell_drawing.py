"""
The model node's live drawing of the cell: ``cell_markers`` (visualization_msgs/MarkerArray).

At ``topics.CELL_MARKERS.rate_Hz`` (15 Hz), and only while something subscribes to
``cell_markers``: the predicted membrane at the needle's current depth (``cell_top_z_m`` minus
the tip z of the latest ``stage -> needle`` transform on ``/tf``), its meridian revolved into a
triangle mesh coloured by the largest principal membrane stress (blue at 0, red at
``critical_stress_Pa``; C1 at the speed and acceleration fitted to the last 0.25 s of
transforms), with the needle and the substrate, all in the ``stage`` frame.  Nothing runs
without a subscriber: no /tf subscription, no shapes, no messages.

Why /tf (50 Hz, the stage node's stage -> needle) and not needle_state: the drawing needs the
tip 15 times a second; a 1 kHz subscription would wake the node's executor 1000 times a second.

Speed: the shapes come from a :class:`cell_injection.drawing.ShapeTable` solved once per model
(a continuation over the model's deformation table, about as long as a master-curve build) in
a separate process at a lower priority (:mod:`.child_process`; ended at once on shutdown), so
the solve (seconds to tens of seconds of CPU-bound Python and numpy) takes neither the node's
GIL nor its priority; until it is ready the cell is drawn undeformed.  A frame is then an
interpolation, a mesh and a CDR encoding: about 1-2 ms (benchmarks/ros_cell_markers.py).
"""

from __future__ import annotations

import threading
import time
from collections import deque

import numpy as np
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

from .. import drawing, topics
from ..sensing.cell_contact import injection_rate
from .child_process import ChildFailed, ChildProcess
from .qos import qos_profile

MERIDIAN_POINTS, SEGMENTS = 36, 36


class CellDrawing:
    def __init__(self, node, current_service, values):
        self._node = node
        self._current_service = current_service       # () -> PredictionService
        self._values = values                          # () -> the node's parameter values
        self._pub = node.create_publisher(MarkerArray, topics.CELL_MARKERS.name,
                                          qos_profile(topics.CELL_MARKERS.qos))
        self._group = MutuallyExclusiveCallbackGroup()
        node.create_timer(1.0 / topics.CELL_MARKERS.rate_Hz, self._tick,
                          callback_group=self._group)
        self._lock = threading.Lock()
        self._needle_sub = None
        self._tip = deque(maxlen=64)             # (t [s], x, y, z [m]) of stage -> needle
        self._tables = {}                        # id(model) -> ShapeTable | None (building)
        self._errors = {}                        # id(model) -> why the table failed
        self._worker = None                      # the shape worker process, once needed
        self.frames = 0
        self.frame_time_s = 0.0                  # of the last frame

    # --- state for the diagnostics ------------------------------------------------------------
    def state(self) -> dict:
        model = self._current_service().model
        key = id(model)
        table = self._tables.get(key, "none")
        shapes = ("solving" if table is None else "not solved (no subscriber yet)"
                  if table == "none" else f"{table.delta.size} states")
        return {"subscribers": self._pub.get_subscription_count(), "frames": self.frames,
                "shapes": self._errors.get(key, shapes),
                "last_frame_ms": 1e3 * self.frame_time_s}

    # --- the frame timer -----------------------------------------------------------------------
    def _tick(self):
        if self._pub.get_subscription_count() == 0:
            if self._needle_sub is not None:         # nobody looks: no input stream either
                self._node.destroy_subscription(self._needle_sub)
                self._needle_sub = None
                self._tip.clear()
            return
        if self._needle_sub is None:
            self._needle_sub = self._node.create_subscription(
                TFMessage, topics.TF.name, self._on_tf, qos_profile(topics.TF.qos),
                callback_group=MutuallyExclusiveCallbackGroup())
        t0 = time.perf_counter()
        service = self._current_service()
        data = self.frame(service.model, self._values(), self.needle_motion(),
                          self._node.get_clock().now().nanoseconds)
        self._pub.publish(data)
        self.frames += 1
        self.frame_time_s = time.perf_counter() - t0

    def _on_tf(self, msg):
        for tf in msg.transforms:
            if tf.child_frame_id == topics.NEEDLE_FRAME:
                t, p = tf.header.stamp, tf.transform.translation
                self._tip.append((t.sec + 1e-9 * t.nanosec, p.x, p.y, p.z))

    def needle_motion(self, window_s: float = 0.25):
        """
        (x, y, z [m], injection speed [m/s], acceleration [m/s^2]) of the tip from the
        transforms of the last ``window_s`` (a quadratic fit in time), or None before any.
        """
        samples = list(self._tip)
        if not samples:
            return None
        t, x, y, z = (np.array(c) for c in zip(*samples))
        keep = t >= t[-1] - window_s
        t, z = t[keep] - t[-1], z[keep]
        v = a = 0.0
        if t.size >= 3 and t[0] < -0.04:
            c2, c1, _ = np.polyfit(t, z, 2)
            v, a = -c1, -2.0 * c2                   # into the cell: towards -z
        elif t.size == 2:
            v = -(z[1] - z[0]) / (t[1] - t[0])
        return x[-1], y[-1], z[-1], v, a

    def _table(self, model):
        key = id(model)
        with self._lock:
            if key in self._tables:
                return self._tables[key]
            self._tables = {key: None}               # one model at a time: drop old tables
            if self._worker is not None:
                self._worker.end()                   # a previous model's table: not needed
            try:
                self._worker = ChildProcess(drawing.solve_shape_table, model, MERIDIAN_POINTS,
                                            name="cell_shapes")
            except Exception as exc:             # noqa: BLE001 (drawn undeformed instead)
                self._errors[key] = f"failed: {type(exc).__name__}: {exc}"
                self._worker = None
                return None
            threading.Thread(target=self._receive, args=(key, self._worker),
                             daemon=True).start()
        return None

    def _receive(self, key, worker):
        try:
            status, value = "ok", worker.result()
        except ChildFailed as exc:                   # failed, terminated, or died
            status, value = "error", str(exc)
        with self._lock:
            if status != "ok":
                self._errors[key] = f"failed: {value}"      # drawn undeformed instead
            elif key in self._tables:
                self._tables[key] = value

    def close(self):
        """End the shape worker process (on node shutdown): a solve in progress is dropped."""
        worker, self._worker = self._worker, None
        if worker is not None:
            worker.end()

    # --- one frame -----------------------------------------------------------------------------
    def frame(self, model, values, needle, stamp_ns) -> bytes:
        """
        The MarkerArray bytes of the cell with the needle at ``needle`` = (x, y, z, speed,
        acceleration) (None: the cell undeformed, the needle above it).
        """
        g = model.geometry
        r0, frame = g.cell_radius_m, topics.STAGE_FRAME
        top = values["cell_top_z_m"]
        x = y = 0.0
        tip_z, v, a = top + 0.2 * r0, 0.0, 0.0
        if needle is not None:
            x, y, tip_z = needle[:3]
            v, a = injection_rate(*needle[3:])
        delta = (top - tip_z) / r0
        table = self._table(model)                     # solved from the first frame on
        shape = table.at(delta) if table is not None and delta > 0 else None
        rho, eta, stress = shape if shape is not None else drawing.sphere_meridian(
            MERIDIAN_POINTS)
        scale = values["critical_stress_Pa"]
        c1 = float(model.c1_Pa(v, a))
        verts, vals = drawing.revolve(rho * r0, eta * r0, stress * c1, SEGMENTS)
        bottom = top - 2.0 * r0                          # the substrate under the cell
        verts += (x, y, bottom)
        needle_len = 0.6 * r0
        markers = [
            drawing.Marker("cell", 0, drawing.TRIANGLE_LIST, frame, points=verts,
                           colors=drawing.stress_colours(vals, scale, alpha=0.9)),
            drawing.Marker("needle", 1, drawing.CYLINDER, frame,
                           position=(x, y, tip_z + 0.5 * needle_len),
                           scale=(2 * g.tip_radius_m, 2 * g.tip_radius_m, needle_len),
                           color=(0.75, 0.75, 0.8, 1.0)),
            drawing.Marker("substrate", 2, drawing.CUBE, frame,
                           position=(x, y, bottom - 0.01 * r0),
                           scale=(3 * r0, 3 * r0, 0.02 * r0), color=(0.4, 0.4, 0.4, 0.6)),
        ]
        return drawing.marker_array_cdr(markers, stamp_ns)
