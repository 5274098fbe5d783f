"""
Stored dimensionless tension-field states: the cold start of the collocation solver.

A first state of a new cell needs its region structure (slack cores, wrinkled band) and rough
fields; read off an element solution, that costs a prestressed element cold start (about
0.1-0.15 s, most of a cold solve).  The dimensionless state depends only on (alpha, rho0/r0,
d/r0) for the Mooney-Rivlin law, and Newton's method on the collocation equations converges
from a state of a neighbouring cell (alpha 0.2 -> 0.5, rho0/r0 x 2, d/r0 0.6 -> 0.8 tried),
so a small table of converged states over a grid of those three numbers, stored on few
Chebyshev points (resolution 0.5, float32), seeds a cold solve: the nearest stored states are
tried in turn, and where none converges to an admissible state the element seed takes over.

The table is built by :func:`build` (``python -m cell_injection.mechanics.tension_field_seeds``
rewrites ``data/tension_field_seeds.npz``); each entry is a collocation state of its own
geometry, solved from an element seed and continued in d/r0.
"""

from __future__ import annotations

import json
import math
from functools import lru_cache
from pathlib import Path

import numpy as np

from .constitutive import MooneyRivlin
from .tension_field_collocation import Layout, RawState, Topology, resample

PATH = Path(__file__).resolve().parent / "data" / "tension_field_seeds.npz"
ALPHAS = (0.0, 0.5, 1.0)
TIP_RATIOS = (0.02, 0.05, 0.12, 0.3, 0.5)
DEFORMATIONS = (0.012, 0.02, 0.034, 0.06, 0.1, 0.17, 0.3, 0.5, 0.8)
#: stored on this resolution (the solver resamples to its own)
STORED_RESOLUTION = 0.5
#: how many of the nearest stored states a cold start tries
TRIES = 3


def _scaled(alpha, tip_ratio, deformation):
    """Coordinates in which the grid is about evenly spaced (alpha linear, the rest in log)."""
    return np.array([alpha / 0.5, math.log(tip_ratio) / math.log(2.5),
                     math.log(deformation) / math.log(1.7)])


@lru_cache(maxsize=1)
def table():
    """(entries, coordinates) of the stored states; empty if the file is absent."""
    if not PATH.is_file():
        return (), np.zeros((0, 3))
    with np.load(PATH, allow_pickle=False) as data:
        meta = json.loads(str(data["meta"]))
        z = data["z"].astype(float)
    entries = []
    for m in meta:
        topo = Topology(bool(m["substrate_core"]), tuple(m["free"]), bool(m["needle_core"]),
                        bool(m.get("face_contact", False)))
        lay = Layout.build(topo, STORED_RESOLUTION, tuple(m["sizes"]), tuple(m["b_cuts"]),
                           m.get("e_cuts"))
        zi = z[m["start"]: m["start"] + lay.size]
        entries.append((m["alpha"], m["tip_ratio"], m["deformation"], lay, zi))
    coords = np.array([_scaled(a, t, d) for a, t, d, _, _ in entries]).reshape(-1, 3)
    return tuple(entries), coords


def nearest(law, tip_ratio, deformation, count=TRIES):
    """
    Up to ``count`` stored states nearest to the cell, as RawStates at ``deformation``
    (none for a law other than Mooney-Rivlin and neo-Hookean).
    """
    if not isinstance(law, MooneyRivlin):
        return []
    entries, coords = table()
    if not entries:
        return []
    dist = np.linalg.norm(coords - _scaled(law.alpha, tip_ratio, deformation), axis=1)
    out = []
    for i in np.argsort(dist, kind="stable")[:count]:
        a, t, d, lay, z = entries[i]
        out.append((f"stored state alpha {a:g}, rho0/r0 {t:g}, d/r0 {d:g}",
                    RawState(lay, z.copy(), float(deformation),
                             extra={"stored_deformation": float(d)})))
    return out


def build(path=PATH, alphas=ALPHAS, tip_ratios=TIP_RATIOS, deformations=DEFORMATIONS):
    """Solve the grid (element seeds, continuation in d/r0) and write the table."""
    from .tension_field_collocation import CollocationSolver

    meta, zs, start = [], [], 0
    for alpha in alphas:
        for tip in tip_ratios:
            solver = CollocationSolver(tip, MooneyRivlin(alpha), stored_seeds=False)
            order = sorted(deformations, key=lambda d: abs(d - 0.3))
            for d in order:
                sol = solver.solve(d, fields=False)
                if not sol.converged:
                    print(f"alpha {alpha:g}, rho0/r0 {tip:g}, d/r0 {d:g}: {sol.message}")
                    continue
                raw = resample(sol.diagnostics["warm_start"]["collocation"],
                               STORED_RESOLUTION)
                topo = raw.layout.topology
                meta.append({"alpha": alpha, "tip_ratio": tip, "deformation": d,
                             "substrate_core": topo.substrate_core, "free": list(topo.free),
                             "needle_core": topo.needle_core, "sizes": list(raw.layout.sizes),
                             "face_contact": topo.face_contact,
                             "b_cuts": [float(c) for c in raw.layout.b_cuts],
                             "e_cuts": (None if raw.layout.e_cuts is None else
                                        [float(c) for c in raw.layout.e_cuts]),
                             "start": start})
                zs.append(raw.z)
                start += raw.z.size
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, z=np.concatenate(zs).astype(np.float32), meta=json.dumps(meta))
    table.cache_clear()
    return len(meta)


if __name__ == "__main__":                                    # pragma: no cover
    print(f"{build()} states written to {PATH}")
