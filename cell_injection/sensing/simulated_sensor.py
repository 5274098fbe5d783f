"""
One sample of the simulated force sensor: the cell pressed by the needle, its force through the
PVDF chain.

The sensor node runs it for every needle state it receives and the simulated-time runner for
every step, so the two cannot differ in what a needle state makes of the force.
"""

from __future__ import annotations

from typing import Optional, Tuple

from .cell_contact import CellResponse, SimulatedCell
from .pvdf import SensorChain, SensorSample


def sense(cell: SimulatedCell, chain: SensorChain, tip_z_m: float, velocity_z_m_s: float,
          acceleration_z_m_s2: float, motion: int,
          time_s: Optional[float] = None) -> Tuple[CellResponse, SensorSample]:
    """
    The cell's response to one needle state in the stage frame (z components and the motion
    code, :meth:`SimulatedCell.step_stage`) and the chain's reading of its true force.

    ``time_s`` (the needle state's stamp) times the post-puncture relaxation; without it the
    cell counts one sample period per call.
    """
    response = cell.step_stage(tip_z_m, velocity_z_m_s, acceleration_z_m_s2, motion,
                               time_s=time_s)
    return response, chain.step(response.true_force_N)
