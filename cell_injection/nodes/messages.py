"""rclpy messages filled from the field dicts of :mod:`cell_injection.messages`."""

from __future__ import annotations


def fill(msg, fields):
    """
    Set ``msg``'s fields from ``fields`` (nested dicts for nested messages) and return ``msg``.

    A message may be reused from one sample to the next (the 1 kHz publishers do): every field
    the dict names is overwritten.
    """
    for name, value in fields.items():
        if type(value) is dict:
            fill(getattr(msg, name), value)
        else:
            setattr(msg, name, value)
    return msg
