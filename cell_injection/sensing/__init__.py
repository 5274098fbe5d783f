"""sensing layer: the PVDF force-sensor chain and the simulated cell the needle presses."""

from .pvdf import (SensorChain, SensorParameters, SensorSample, SensorTrace, lowpass_delay_s,
                   undo_decay)

__all__ = ["SensorChain", "SensorParameters", "SensorSample", "SensorTrace", "lowpass_delay_s",
           "undo_decay"]
