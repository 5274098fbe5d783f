"""
The cell drawn in 3D: predicted membrane shapes as triangle meshes, coloured by stress (pure).

- :class:`ShapeTable`: the dimensionless meridians (rho, eta and the largest principal stress
  over C1, bottom pole A to top pole F) of solved states at a grid of d/r0, each resampled to
  the same number of points by arc length, so that the shape at any depth is a linear
  interpolation between two neighbours (the shape does not depend on the speed: C1 only scales
  the stress).
- :func:`revolve`: a meridian revolved about the cell's axis into a triangle list.
- :func:`stress_colours`: stress to RGBA on a fixed scale (blue at 0, red at the top of the
  scale, e.g. the stress at which the membrane breaks).
- :func:`marker_array_cdr`: a visualization_msgs/MarkerArray serialised to CDR with numpy.
  Building a Marker of thousands of geometry_msgs/Point objects costs about 100 ms in rclpy;
  this costs about 1 ms, and rclpy publishes the bytes as they are.  A test decodes the bytes
  with rclpy and compares every field.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import List, Sequence

import numpy as np

#: Marker.type values (visualization_msgs/Marker)
CUBE, CYLINDER, TRIANGLE_LIST = 1, 3, 11


class ShapeTable:
    """Meridians of solved states at increasing d/r0, resampled to ``points`` by arc length."""

    def __init__(self, delta: Sequence[float], solutions, points: int = 36):
        rows = []
        for d, sol in zip(delta, solutions):
            f = getattr(sol, "fields", None)
            if not getattr(sol, "converged", False) or f is None:
                continue
            rows.append((float(d),) + _resample(f.rho, f.eta,
                                                np.maximum(f.stress_m, f.stress_c), points))
        if len(rows) < 2:
            raise ValueError("a shape table needs at least two converged states with fields")
        rows.sort(key=lambda r: r[0])
        self.delta = np.array([r[0] for r in rows])
        self.rho = np.array([r[1] for r in rows])          # (n, points), in r0
        self.eta = np.array([r[2] for r in rows])          # height above the substrate, in r0
        self.stress = np.array([r[3] for r in rows])       # largest principal stress / C1

    def at(self, delta: float):
        """
        (rho, eta, stress / C1) at d/r0 = delta, interpolated; None below the first state
        (the cell is then drawn undeformed) and the last state beyond the table.
        """
        if delta < self.delta[0]:
            return None
        j = int(np.searchsorted(self.delta, delta))
        if j >= self.delta.size:
            return self.rho[-1], self.eta[-1], self.stress[-1]
        w = (delta - self.delta[j - 1]) / (self.delta[j] - self.delta[j - 1]) if j else 1.0
        i = max(j - 1, 0)
        return tuple((1 - w) * a[i] + w * a[j] for a in (self.rho, self.eta, self.stress))


def shape_solutions(model):
    """(d/r0 grid, solutions with fields) for a ShapeTable, solved by a solver of its own."""
    reach = float(model.master_curve.delta_max)
    grid = np.asarray(getattr(model, "table", np.linspace(0.02, reach, 24)), float)
    grid = grid[grid <= reach]
    law = getattr(model, "law", None)
    if law is not None:                    # a CellModel: a fresh backend, its own warm starts
        from .mechanics.formulations import backend
        solver = backend(model.formulation, model.geometry.tip_ratio, law,
                         **getattr(model, "solver_options", {}))
        return grid, solver.curve(grid)
    return grid, [model.backend.solve(float(d), fields=True, samples=101) for d in grid]


def solve_shape_table(model, points: int):
    """The ShapeTable of ``model`` (the model node runs it in a child process of its own)."""
    return ShapeTable(*shape_solutions(model), points=points)


def _resample(rho, eta, values, points):
    """Poles added (rho = 0 at both ends), then ``points`` samples equally spaced in arc length."""
    rho, eta, values = (np.asarray(a, float) for a in (rho, eta, values))
    rho = np.concatenate([[0.0], rho, [0.0]])
    eta = np.concatenate([[eta[0]], eta, [eta[-1]]])
    values = np.concatenate([[values[0]], values, [values[-1]]])
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(rho), np.diff(eta)))])
    t = np.linspace(0.0, s[-1], points)
    return np.interp(t, s, rho), np.interp(t, s, eta), np.interp(t, s, values)


def sphere_meridian(points: int = 36):
    """The undeformed cell: rho = sin(psi), eta = 1 - cos(psi), psi from 0 (bottom) to pi."""
    psi = np.linspace(0.0, np.pi, points)
    return np.sin(psi), 1.0 - np.cos(psi), np.zeros(points)


def revolve(rho, z, values, segments: int = 36):
    """
    Triangle list of the surface of revolution of the meridian (rho, z) about the z axis.

    Returns (vertices (3 T, 3), vertex values (3 T,)) with T = 2 (K - 1) segments triangles
    for K meridian points, wound counter-clockwise seen from outside.
    """
    rho, z, values = (np.asarray(a, float) for a in (rho, z, values))
    theta = np.linspace(0.0, 2 * np.pi, segments + 1)[:-1]
    c, s = np.cos(theta), np.sin(theta)
    ring = np.stack([rho[:, None] * c, rho[:, None] * s,
                     np.broadcast_to(z[:, None], (rho.size, segments))], axis=-1)   # (K, S, 3)
    k = np.arange(rho.size - 1)[:, None]
    j = np.arange(segments)[None, :]
    j1 = (j + 1) % segments
    # two triangles per quad (k, j) - (k, j1) - (k+1, j1) - (k+1, j)
    a, b, cc, d = (k, j), (k, j1), (k + 1, j1), (k + 1, j)
    tri = [a, b, cc, a, cc, d]
    idx_k = np.stack([np.broadcast_to(t[0], (k.size, segments)) for t in tri], axis=-1)
    idx_j = np.stack([np.broadcast_to(t[1], (k.size, segments)) for t in tri], axis=-1)
    verts = ring[idx_k, idx_j].reshape(-1, 3)
    vals = values[idx_k].reshape(-1)
    return verts, vals


_STOPS = np.array([[0.00, 0.10, 0.25, 0.90], [0.25, 0.00, 0.75, 1.00], [0.50, 0.20, 0.85, 0.30],
                   [0.75, 1.00, 0.80, 0.00], [1.00, 0.85, 0.05, 0.05]])


def stress_colours(values, scale, alpha: float = 1.0) -> np.ndarray:
    """RGBA (n, 4) float32: blue at 0, through cyan, green and yellow, red at ``scale``."""
    x = np.clip(np.asarray(values, float) / scale, 0.0, 1.0) if scale > 0 else \
        np.zeros(np.shape(values))
    rgb = np.stack([np.interp(x, _STOPS[:, 0], _STOPS[:, i]) for i in (1, 2, 3)], axis=-1)
    return np.concatenate([rgb, np.full(rgb.shape[:-1] + (1,), alpha)], axis=-1).astype("<f4")


@dataclass
class Marker:
    """The fields of a visualization_msgs/Marker this package fills (the rest stay empty)."""

    ns: str
    id: int
    type: int
    frame_id: str
    position: tuple = (0.0, 0.0, 0.0)
    orientation: tuple = (0.0, 0.0, 0.0, 1.0)      # x, y, z, w
    scale: tuple = (1.0, 1.0, 1.0)
    color: tuple = (1.0, 1.0, 1.0, 1.0)
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    colors: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), "<f4"))
    text: str = ""


class _Cdr:
    """Little-endian XCDR1: primitives aligned to their size, counted from after the header."""

    def __init__(self):
        self.buf = bytearray(b"\x00\x01\x00\x00")

    def align(self, n):
        pad = (-(len(self.buf) - 4)) % n
        self.buf += b"\x00" * pad

    def pack(self, fmt, *values):
        self.align(struct.calcsize("<" + fmt.lstrip("0123456789")[0]))
        self.buf += struct.pack("<" + fmt, *values)

    def string(self, text):
        data = text.encode("utf-8") + b"\x00"
        self.pack("I", len(data))
        self.buf += data

    def array(self, a, dtype, width):
        a = np.ascontiguousarray(a, dtype=dtype).reshape(-1, width)
        self.pack("I", a.shape[0])
        if a.shape[0]:
            self.align(np.dtype(dtype).itemsize)
            self.buf += a.tobytes()


def marker_array_cdr(markers: List[Marker], stamp_ns: int) -> bytes:
    """The CDR bytes of a visualization_msgs/MarkerArray (ROS 2 Jazzy's definition)."""
    w = _Cdr()
    w.pack("I", len(markers))
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    for m in markers:
        w.pack("iI", sec, nanosec)                          # header.stamp
        w.string(m.frame_id)
        w.string(m.ns)
        w.pack("iii", m.id, m.type, 0)                      # id, type, action ADD
        w.pack("3d", *m.position)
        w.pack("4d", *m.orientation)
        w.pack("3d", *m.scale)
        w.pack("4f", *m.color)
        w.pack("iI", 0, 0)                                  # lifetime: forever
        w.pack("?", False)                                  # frame_locked
        w.array(m.points, "<f8", 3)
        w.array(m.colors, "<f4", 4)
        w.string("")                                        # texture_resource
        w.pack("iI", 0, 0)                                  # texture.header.stamp
        w.string("")                                        # texture.header.frame_id
        w.string("")                                        # texture.format
        w.array(np.zeros(0), "u1", 1)                       # texture.data
        w.array(np.zeros((0, 2)), "<f4", 2)                 # uv_coordinates
        w.string(m.text)
        w.string("")                                        # mesh_resource
        w.string("")                                        # mesh_file.filename
        w.array(np.zeros(0), "u1", 1)                       # mesh_file.data
        w.pack("?", False)                                  # mesh_use_embedded_materials
    return bytes(w.buf)
