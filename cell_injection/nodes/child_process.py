"""
A function run in a child process of its own: CPU-bound work that must not share a node's GIL.

Why. A master curve takes seconds (energy) to tens of seconds (paper) of Python and numpy. Run
in a thread of the sensor node's process it held the interpreter lock between switch intervals,
and the node's 1 kHz input thread, which takes and gives back the lock several times per sample
(the wait set, the take, the publishes), waited for it each time: ``injection_force`` arrived
with gaps of 25 ms during an energy rebuild, against 7 ms without one
(``benchmarks/ros_rebuild_stall.py``). Here ``fn(*args)`` runs in a freshly spawned interpreter
at niceness :data:`NICENESS`, below the node processes (-10) and an ordinary process (0) and
above batch jobs (19): a build at niceness 0 beside a receiver at 0 still stretched that
receiver's gaps (to 43 ms on a loaded machine), and one at 19 took 200 s beside other jobs at
19. It sends its result, pickled, or why it failed through a pipe. The node's thread that waits
for it holds no GIL while it waits; it only unpickles the result (a master curve: a few kB).

A spawned child first imports its parent's main module (a node module: rclpy, numpy, scipy;
about 0.5 s of CPU) before any code of its own runs, and it starts at the niceness of the
thread that started it (the node's, -10): the largest gaps of a rebuild came in its first
0.6 s (``benchmarks/ros_rebuild_stall.py`` prints when). So the parent lowers the child's
priority the moment it exists, and that of multiprocessing's resource tracker (a helper process
started with the first child) too.

Pure Python, no ROS import: the child imports what ``fn`` and its arguments need.
"""

from __future__ import annotations

import multiprocessing
import os

#: the child's niceness (see the module docstring)
NICENESS = 10


def lower_priority(pid) -> None:
    """Raise process ``pid``'s niceness to :data:`NICENESS` (no-op: None, gone, already)."""
    if pid is None:
        return
    try:
        if os.getpriority(os.PRIO_PROCESS, pid) < NICENESS:
            os.setpriority(os.PRIO_PROCESS, pid, NICENESS)
    except OSError:                               # gone, or not ours
        pass


class ChildFailed(RuntimeError):
    """The function raised in the child (the message says what), or the child ended early."""


def _main(fn, args, conn):
    """Child entry: send ("ok", fn(*args)) or ("error", why) through ``conn``."""
    lower_priority(os.getpid())                   # (the parent has done so already)
    try:
        reply = ("ok", fn(*args))
    except Exception as exc:                      # noqa: BLE001 (reported to the node)
        reply = ("error", f"{type(exc).__name__}: {exc}")
    try:
        conn.send(reply)
    except Exception as exc:                      # noqa: BLE001 (a result that cannot be sent)
        conn.send(("error", f"result not sent: {type(exc).__name__}: {exc}"))
    finally:
        conn.close()


class ChildProcess:
    """
    ``fn(*args)`` started at once in a spawned child process (``fn`` and ``args`` must pickle);
    :meth:`result` waits for its value, :meth:`end` stops it.
    """

    def __init__(self, fn, *args, name: str = "child"):
        self.name = name
        ctx = multiprocessing.get_context("spawn")
        self._receive, send = ctx.Pipe(duplex=False)
        self._process = ctx.Process(target=_main, args=(fn, args, send), daemon=True, name=name)
        try:
            self._process.start()                 # pickles fn and args for the new interpreter
        except BaseException:
            self._receive.close()
            raise
        finally:
            send.close()                          # the child's end: EOF here once it is gone
        lower_priority(self._process.pid)         # before it imports (see the module docstring)
        from multiprocessing import resource_tracker

        lower_priority(getattr(getattr(resource_tracker, "_resource_tracker", None), "_pid",
                               None))

    @property
    def alive(self) -> bool:
        return self._process.is_alive()

    @property
    def pid(self) -> int | None:
        return self._process.pid

    def result(self):
        """
        The function's value, once the child sends it (the calling thread holds no GIL while
        it waits); :class:`ChildFailed` when the function raised or the child ended first.
        """
        try:
            status, value = self._receive.recv()
        except (EOFError, OSError):               # ended (end(), a signal, a crash)
            self._process.join(1.0)
            raise ChildFailed(f"{self.name} process ended without a result "
                              f"(exit code {self._process.exitcode})") from None
        finally:
            self._receive.close()
        self._process.join(1.0)
        if status != "ok":
            raise ChildFailed(value)
        return value

    def end(self, timeout_s: float = 2.0) -> None:
        """Stop the child now (SIGTERM, then SIGKILL after ``timeout_s``); a no-op once ended."""
        if self._process.is_alive():
            self._process.terminate()
            self._process.join(timeout_s)
            if self._process.is_alive():
                self._process.kill()
                self._process.join(timeout_s)
