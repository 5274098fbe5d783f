"""
A 1 kHz input read by a thread of its own, outside the node's executor.

Why. Each time rclpy's executor wakes it rebuilds its wait set from every entity of the node
(parameter services, timers, the action server, ...) and runs the callback as a task: about
0.1 ms of Python per message. For a 1 kHz stream that is the larger part of a node's CPU (the
sensor node at about 60 % of a core, of which the model and the chain took a tenth), and with
three such nodes a 2-core machine has nothing left: the streams fall behind. Here the
subscriptions belong to a :class:`~cell_injection.nodes.runtime.NeverExecuted` group (the
executor never waits on them) and a thread waits on a wait set holding only them and a stop
guard; when any has a message it calls ``on_ready()``, which takes what has arrived
(:func:`~cell_injection.nodes.runtime.take_all`, raw CDR bytes, in arrival order). With
``min_period_s`` > 0 the thread then waits that long since the previous call before it looks
again, so that a node reading several streams takes them in batches (the supervisor: one wake
per 2 ms for 2 kHz of messages). The executor keeps the node's slow traffic (services,
parameters, timers).

``on_ready`` runs in this thread: it shares the node's state with the executor's callbacks
under the node's own lock, as any callback of a second thread does.  One that raises is counted
(``failures``, ``error``, for the node's diagnostics) and the thread goes on.
"""

from __future__ import annotations

import contextlib
import threading
import time
from typing import Callable, Sequence

from rclpy.guard_condition import GuardCondition
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

_WAIT_NS = 50_000_000        # longest wait: how late a stop is seen at most without the guard


class InputThread:
    """
    Calls ``on_ready()`` from a thread of its own whenever a message waits on any of
    ``subscriptions`` (see the module docstring), at most once per ``min_period_s``.
    """

    def __init__(self, node, subscriptions: Sequence, on_ready: Callable[[], None], name: str,
                 min_period_s: float = 0.0):
        self._context = node.context
        self._subscriptions = tuple(subscriptions)
        self._on_ready = on_ready
        self.min_period_s = float(min_period_s)
        self._stop = threading.Event()
        self._guard = GuardCondition(None, None, context=self._context)
        self.wakes = 0
        self.failures = 0                    # calls of on_ready that raised
        self.error = ""                      # the last failure (or why the thread ended early)
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self):
        self._thread.start()

    @property
    def running(self) -> bool:
        return self._thread.is_alive()

    def stop(self, timeout_s: float = 2.0) -> bool:
        """Stop and join; True when the thread has ended."""
        self._stop.set()
        try:
            self._guard.trigger()
        except Exception:                    # the context is already gone: the wait times out
            pass
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout_s)
        ended = not self._thread.is_alive()
        if ended:
            try:
                self._guard.destroy()
            except Exception:
                pass
        return ended

    def _wait(self, wait_set) -> bool:
        """Wait for a message or the stop guard; False once the entities are gone."""
        try:
            with contextlib.ExitStack() as handles:
                for sub in self._subscriptions:
                    handles.enter_context(sub.handle)
                handles.enter_context(self._guard.handle)
                handles.enter_context(self._context.handle)
                wait_set.clear_entities()
                for sub in self._subscriptions:
                    wait_set.add_subscription(sub.handle)
                wait_set.add_guard_condition(self._guard.handle)
                wait_set.wait(_WAIT_NS)
            return True
        except Exception:                    # shutdown destroyed a subscription or the context
            return False

    def _run(self):
        try:
            with self._context.handle:
                wait_set = _rclpy.WaitSet(len(self._subscriptions), 1, 0, 0, 0, 0,
                                          self._context.handle)
        except Exception as exc:
            self.error = f"no wait set: {exc}"
            return
        last = -float("inf")
        while not self._stop.is_set():
            pause = last + self.min_period_s - time.monotonic()
            if pause > 0 and self._stop.wait(pause):
                break
            if not self._wait(wait_set) or self._stop.is_set():
                break
            last = time.monotonic()
            self.wakes += 1
            try:
                self._on_ready()
            except Exception as exc:         # a bad batch never ends the stream
                self.failures += 1
                self.error = f"{type(exc).__name__}: {exc}"
