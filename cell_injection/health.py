"""
Node health as plain values (no ROS): rate monitors and the statuses the nodes report.

Every node publishes its health on ``/diagnostics`` (diagnostic_msgs/DiagnosticArray, once a
second; :mod:`cell_injection.nodes.diagnostics` is the thin ROS adapter).  What is measured is
here, so that it is tested without ROS:

- :class:`RateMonitor`: events of a periodic stream (a published or received message) on the
  node's clock.  Per report period: the achieved rate, the longest interval, and the *missed
  deadlines*: the nominal ticks that fell into gaps, an interval of ``dt`` counting
  ``round(dt / period) - 1`` (a 1 kHz stream that skips one sample misses one deadline).
- :class:`Status`: one ``DiagnosticStatus`` (level, name, message, key/value pairs).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import Dict, Optional

OK, WARN, ERROR, STALE = 0, 1, 2, 3            # diagnostic_msgs/DiagnosticStatus levels

#: a stream below this fraction of its nominal rate over a report period is a warning
MIN_RATE_FRACTION = 0.9
#: so is one whose missed deadlines exceed this fraction of its nominal ticks
MAX_MISSED_FRACTION = 0.05


@dataclass
class Status:
    """A DiagnosticStatus as plain values; ``values`` keep their insertion order."""

    name: str
    level: int = OK
    message: str = "ok"
    values: Dict[str, str] = field(default_factory=dict)

    def add(self, key: str, value) -> "Status":
        if isinstance(value, float):
            value = f"{value:.6g}"
        self.values[key] = str(value)
        return self

    def worsen(self, level: int, message: str) -> "Status":
        """Raise the level to ``level`` (never lower it); messages of equal level are joined."""
        if level > self.level:
            self.level, self.message = level, message
        elif level == self.level and level != OK:
            self.message = f"{self.message}; {message}"
        return self


class RateMonitor:
    """
    Achieved rate and missed deadlines of a stream of events, per report period.

    ``tick(t_s)`` at every event (any thread), ``report(now_s)`` once per report period: it
    returns the figures since the previous report and starts a new period.  Times are seconds on
    one clock (the node's).  Thread-safe.
    """

    def __init__(self, nominal_Hz: float):
        if not nominal_Hz > 0:
            raise ValueError("nominal_Hz must be > 0")
        self.nominal_Hz = float(nominal_Hz)
        self._lock = threading.Lock()
        self._last: Optional[float] = None     # time of the last event
        self._since: Optional[float] = None    # start of the report period
        self._n = 0
        self._missed = 0
        self._max_dt = 0.0
        self.total = 0
        self.total_missed = 0

    def tick(self, t_s: float):
        with self._lock:
            last = self._last
            if last is not None and t_s > last:
                dt = t_s - last
                skipped = int(round(dt * self.nominal_Hz)) - 1
                if skipped > 0:
                    self._missed += skipped
                    self.total_missed += skipped
                if dt > self._max_dt:
                    self._max_dt = dt
            self._last = t_s
            self._n += 1
            self.total += 1
            if self._since is None:
                self._since = t_s

    def report(self, now_s: float) -> dict:
        """
        {'rate_Hz', 'events', 'missed_deadlines', 'max_interval_s', 'period_s', 'age_s'}:
        the figures since the previous report (the period starts at the first event ever).
        """
        with self._lock:
            since, n, missed, max_dt, last = self._since, self._n, self._missed, self._max_dt, \
                self._last
            self._since, self._n, self._missed, self._max_dt = now_s, 0, 0, 0.0
        span = now_s - since if since is not None else 0.0
        return {"rate_Hz": n / span if span > 0 else 0.0, "events": n,
                "missed_deadlines": missed, "max_interval_s": max_dt, "period_s": span,
                "age_s": now_s - last if last is not None else math.inf}

    def status(self, name: str, now_s: float) -> Status:
        """The period's figures as a Status: WARN when the stream is silent, slow or gappy."""
        r = self.report(now_s)
        s = Status(name)
        s.add("rate_Hz", r["rate_Hz"]).add("nominal_rate_Hz", self.nominal_Hz)
        s.add("messages", r["events"]).add("missed_deadlines", r["missed_deadlines"])
        s.add("max_interval_ms", 1e3 * r["max_interval_s"])
        s.add("messages_total", self.total).add("missed_deadlines_total", self.total_missed)
        expected = self.nominal_Hz * r["period_s"]
        if r["events"] == 0:
            s.worsen(WARN, "no messages" if self.total == 0 else
                     f"no message for {r['age_s']:.3g} s")
        elif r["rate_Hz"] < MIN_RATE_FRACTION * self.nominal_Hz:
            s.worsen(WARN, f"{r['rate_Hz']:.4g} Hz of {self.nominal_Hz:g} Hz")
        if expected > 0 and r["missed_deadlines"] > MAX_MISSED_FRACTION * expected:
            s.worsen(WARN, f"{r['missed_deadlines']} missed deadlines")
        return s


class AgeHistogram:
    """
    The distribution of an age (the stage's newest heartbeat while a move runs), in bins of
    ``bin_s`` up to ``max_s`` and one overflow bin: the count, quantiles (upper bin edges, so
    never below the true quantile by more than one bin) and the exact maximum.  Thread-safe.
    """

    def __init__(self, bin_s: float = 1e-3, max_s: float = 1.0):
        if not (bin_s > 0 and max_s > bin_s):
            raise ValueError("need 0 < bin_s < max_s")
        self.bin_s = float(bin_s)
        self._bins = [0] * (int(math.ceil(max_s / bin_s)) + 1)
        self._lock = threading.Lock()
        self.count = 0
        self.max_s = 0.0

    def add(self, age_s: float):
        k = min(max(int(age_s / self.bin_s), 0), len(self._bins) - 1)
        with self._lock:
            self._bins[k] += 1
            self.count += 1
            self.max_s = max(self.max_s, float(age_s))

    def quantile(self, q: float) -> float:
        """The upper edge of the bin holding the q-quantile [s] (inf in the overflow bin)."""
        if not 0.0 <= q <= 1.0:
            raise ValueError("q must lie in [0, 1]")
        with self._lock:
            if self.count == 0:
                return math.nan
            need, seen = q * self.count, 0
            for k, n in enumerate(self._bins):
                seen += n
                if seen >= need and n:
                    return math.inf if k == len(self._bins) - 1 else (k + 1) * self.bin_s
        return math.inf

    def above(self, age_s: float) -> int:
        """How many ages fell into bins starting at or above ``age_s``."""
        k0 = int(math.ceil(age_s / self.bin_s - 1e-9))
        with self._lock:
            return sum(self._bins[k0:])
