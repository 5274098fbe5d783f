"""
The live estimate of a run (:mod:`cell_injection.analysis.live`) as the supervisor runs it.

- :func:`rig_estimator`: the :class:`~cell_injection.analysis.live.LiveEstimator` of a run,
  from the model and simulated cell the sensor's parameters describe, the sensor chain and the
  supervisor's parameters (the contact searched from the standoff down to the search depth
  below the expected cell top, the microscope's spread as the contact prior; a planned
  injection's S-curve as the forecast of the motion);
- :class:`LiveFeed`: force samples taken one at a time with the needle state of their stamp
  (an append, cheap enough for a 1 kHz callback), fed to the estimator in blocks that end every
  ``period_s`` of the samples' own time, one estimate per block.  A caller that is late (a
  loaded machine) gets every block's estimate when it comes back, up to ``max_blocks`` (older
  blocks are fed without an estimate of their own), so the estimates keep the data's rate.
"""

from __future__ import annotations

import math
from collections import deque
from typing import List, Optional, Tuple

import numpy as np

from ..analysis.live import (STATUS_UNDETERMINED, LiveEstimate, LiveEstimator,
                             PunctureCriterion, rate_law_shape)
from ..errors import ParameterError
from ..validation import positive
from .state_machine import Phase

#: the phases in which the supervisor runs the live estimate (until the puncture is detected)
ESTIMATED_PHASES = (Phase.APPROACH, Phase.CONTACT, Phase.PIERCE)


def cell_curve(model):
    """The fit's :class:`~cell_injection.analysis.fit.CellCurve` of a model (its master curve)."""
    from ..analysis.fit import CellCurve

    g = getattr(model, "geometry", model)    # a stand-in model carries cell_radius_m ... itself
    mc = model.master_curve
    delta_max = float(mc.delta_max)

    def phi(delta, _f=mc.force, _dm=delta_max):      # held at its last value beyond the reach
        return np.asarray(_f(np.clip(np.asarray(delta, float), 0.0, _dm)), float)

    return CellCurve(g.cell_radius_m, g.membrane_thickness_m, g.tip_radius_m,
                     float(getattr(getattr(model, "law", None), "alpha", math.nan)), phi,
                     delta_max, "CellModel master curve")


def rig_estimator(model, cell, sensor, supervisor) -> LiveEstimator:
    """
    The estimator of one run: ``model`` and ``cell`` (a SimulatedCell: its puncture criterion),
    ``sensor`` a :class:`~cell_injection.sensing.pvdf.SensorParameters`, ``supervisor`` a
    :class:`~cell_injection.supervision.parameters.SupervisorParameters`.
    """
    from ..analysis.chain import ChainSpec, ForwardChain

    chain = ForwardChain(ChainSpec(sample_rate_Hz=sensor.sample_rate_Hz,
                                   lowpass_cutoff_Hz=sensor.lowpass_cutoff_Hz,
                                   lowpass_order=sensor.lowpass_order,
                                   amplifier_time_constant_s=sensor.amplifier_time_constant_s))
    top = supervisor.expected_cell_top_z_m
    prior = (top, supervisor.cell_top_std_m) if supervisor.cell_top_std_m > 0 else None
    z_start = top + supervisor.standoff_m
    forecast = None
    if supervisor.pierce_mode == "planned":
        from ..motion.planning import SCurve
        forecast = _planned_forecast(SCurve(supervisor.planned_velocity_m_s,
                                            supervisor.planned_acceleration_m_s2,
                                            supervisor.planned_jerk_m_s3), z_start)
    return LiveEstimator(cell_curve(model), chain, PunctureCriterion.of_cell(cell),
                         z_top_m=z_start, z_bottom_m=top - supervisor.search_depth_m,
                         c1_shape=rate_law_shape(model.rate_law), contact_prior=prior,
                         max_velocity_m_s=supervisor.pierce_max_velocity_m_s,
                         planned_rate=forecast)


def _planned_forecast(profile, z_start_m: float):
    """
    The rest of a planned S-curve from rest at ``z_start_m``: (speed, acceleration) at tip z.
    The stage labels its accelerating pieces constant acceleration, so the cell sees it.
    """
    def forecast(tip_z_m):
        return profile.rate_along_path(z_start_m - np.asarray(tip_z_m, float), True)
    return forecast


class LiveFeed:
    """
    Samples pushed one at a time, estimated in blocks of ``period_s`` (see the module notes).

    ``estimator`` may be attached later (a model still loading): the samples wait, and until
    then each block's estimate says why it has no numbers.
    """

    def __init__(self, period_s: float, estimator: Optional[LiveEstimator] = None,
                 max_blocks: int = 10):
        self.period_s = positive("period_s", period_s, "s")
        if isinstance(max_blocks, bool) or not isinstance(max_blocks, int) or max_blocks < 1:
            raise ParameterError("max_blocks", max_blocks, "", "must be a positive integer")
        self.max_blocks = max_blocks
        self.estimator = estimator
        self._pending = deque()          # (stamp_ns, z, vz, az, force, motion)
        self._t0_ns = None               # stamp of the first sample
        self._block_end_ns = None        # the current block takes samples stamped before this
        self._blocks = []                # complete blocks not estimated yet (lists of samples)
        self._backlog = []               # complete blocks waiting for the estimator
        self._latest_ns = None           # the latest stamp pushed
        self.updates = 0

    def push(self, stamp_ns: int, tip_z_m: float, velocity_m_s: float, acceleration_m_s2: float,
             force_N: float, motion: int = 0):
        """One force sample with the needle state it was computed from."""
        stamp_ns = int(stamp_ns)
        self._pending.append((stamp_ns, tip_z_m, velocity_m_s, acceleration_m_s2, force_N,
                              motion))
        if self._latest_ns is None or stamp_ns > self._latest_ns:
            self._latest_ns = stamp_ns

    def _split(self):
        """Move the pending samples into blocks; the last (open) block stays pending."""
        period_ns = int(round(self.period_s * 1e9))
        block = []
        while self._pending:
            s = self._pending[0]
            if self._t0_ns is None:
                self._t0_ns = s[0]
                self._block_end_ns = s[0] + period_ns
            if s[0] >= self._block_end_ns:
                if block:
                    self._blocks.append(block)
                    block = []
                # a gap in the samples: the next block starts at the sample
                n = max(1, (s[0] - self._block_end_ns) // period_ns + 1)
                self._block_end_ns += n * period_ns
                continue
            block.append(self._pending.popleft())
        if block:                         # the open block: back to the front of the queue
            self._pending.extendleft(reversed(block))

    def _feed(self, block):
        a = np.array(block, dtype=float)
        self.estimator.add((a[:, 0] - self._t0_ns) * 1e-9, a[:, 1], a[:, 2], a[:, 3], a[:, 4],
                           a[:, 5].astype(int))

    def update(self) -> List[Tuple[int, LiveEstimate]]:
        """
        The estimate of every block completed since the last call, each with the stamp [ns] of
        its last sample.
        """
        if (self._block_end_ns is not None and self._latest_ns < self._block_end_ns
                and not self._blocks and not self._backlog):
            return []                     # the open block is still open: nothing to do
        self._split()
        blocks, self._blocks = self._blocks, []
        out = []
        if self.estimator is None:
            self._backlog.extend(blocks)
            for b in blocks[-self.max_blocks:]:
                out.append((b[-1][0], LiveEstimate(
                    STATUS_UNDETERMINED, (b[-1][0] - self._t0_ns) * 1e-9, 0,
                    "the cell model is not loaded yet")))
            return out
        if self._backlog:                 # already answered without numbers: fed, not estimated
            self._feed([s for b in self._backlog for s in b])
            self._backlog = []
        if len(blocks) > self.max_blocks:
            old = [s for b in blocks[:-self.max_blocks] for s in b]
            self._feed(old)
            blocks = blocks[-self.max_blocks:]
        for b in blocks:
            self._feed(b)
            out.append((b[-1][0], self.estimator.estimate()))
            self.updates += 1
        return out
