"""A thread calling a function at absolute deadlines (the stage's needle_state, the heartbeat)."""

from __future__ import annotations

import math
import threading
import time


class DeadlineLoop:
    """
    Calls ``tick()`` in its own thread at absolute deadlines t0 + k * period (time.monotonic).

    Each deadline is computed from the grid, never from the previous wake-up, so oversleeping does
    not accumulate into drift. A tick that ends after later deadlines have passed skips them (no
    burst of catch-up ticks) and counts them in ``missed``. ``period_s`` may change while running
    (a new grid starts at the change). ``realtime_priority`` > 0 runs the thread under
    ``SCHED_FIFO`` at that priority where the OS permits it (``runtime.raise_priority``).
    """

    _MAX_SLEEP_S = 0.05        # longest single sleep, so stop() is prompt at low rates

    def __init__(self, tick, period_s: float, name: str = "deadline_loop",
                 realtime_priority: int = 0):
        self._tick = tick
        self._realtime_priority = int(realtime_priority)
        self.scheduling = ""
        self.period_s = float(period_s)
        self.ticks = 0
        self.missed = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self):
        self._thread.start()

    def stop(self, timeout_s: float = 2.0) -> bool:
        """Stop and join; True when the thread has ended."""
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout_s)
        return not self._thread.is_alive()

    @property
    def running(self) -> bool:
        return self._thread.is_alive()

    def _run(self):
        if self._realtime_priority > 0:       # this thread only (Linux: per-thread policies)
            from .runtime import raise_priority
            self.scheduling = raise_priority(self._realtime_priority)
        period = self.period_s
        t0, k = time.monotonic(), 1
        while not self._stop.is_set():
            if self.period_s != period:
                period = self.period_s
                t0, k = time.monotonic(), 1
            deadline = t0 + k * period
            while True:
                delay = deadline - time.monotonic()
                if delay <= 0 or self._stop.is_set():
                    break
                time.sleep(min(delay, self._MAX_SLEEP_S))
            if self._stop.is_set():
                break
            self._tick()
            self.ticks += 1
            # the next deadline still ahead of us (those already passed are skipped and counted)
            late = time.monotonic() - (t0 + (k + 1) * period)
            skipped = math.floor(late / period) + 1 if late >= 0 else 0
            self.missed += skipped
            k += 1 + skipped
