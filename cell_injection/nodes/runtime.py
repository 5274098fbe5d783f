"""
How every node process runs: one SingleThreadedExecutor, own signal handlers, ordered exit.

The executor. In these rclpy 7.1 wheels a ``MultiThreadedExecutor`` spinning a timer beside a
subscription at times ran a 500 Hz timer at 1-3 Hz, while a ``SingleThreadedExecutor`` on the same
machine at the same moment held 994 Hz; the collapse is intermittent and its cause unknown. Every
node therefore runs one ``SingleThreadedExecutor``, and no callback blocks it: the stage's goal
execution is a coroutine awaiting a future (``stage_node``), parameter changes that rebuild a
model build it aside and swap it in when ready (``sensor_node``, ``model_node``).

The signals. rclpy's own SIGINT handler shuts the context down while a callback is still using
it (``TypeError`` in ``deserialize_message``, ``RCLError: failed to initialize wait set``), and
a SIGTERM is not handled at all. Here SIGINT and SIGTERM only set a flag; the spin loop ends
within one wait (``_WAIT_S``) and the shutdown runs in order: the node's ``close()`` (publisher
threads, goals, logs), the callbacks already taken, the executor, the node, the context. The
process then exits 0.

The GIL. A node's executor thread shares the interpreter with a publisher thread (the stage's
needle_state, the supervisor's heartbeat) or a model build (sensor, model); the switch interval
is set to 0.5 ms (CPython: 5 ms) so a thread that wakes for a deadline or a message waits at most
about that long for the other one.

The priority. The nodes are the controller of a needle. With the four nodes running, a 2-core
machine is about 95 % busy, and under the normal (CFS) scheduler a thread that wakes from a 5 ms
sleep then waited up to 66 ms at niceness -10 and 82 ms at 0 (a bare sleeper beside a demo run),
while one under ``SCHED_FIFO`` waited at most 5 ms; the supervisor's heartbeat thread woke up to
92 ms late. A heartbeat that late lapses the stage's 0.1 s deadman lease, so that one thread
runs real-time (``SCHED_FIFO`` at ``REALTIME_PRIORITY``) where the OS permits it (root or
CAP_SYS_NICE): it sleeps between its 50 Hz deadlines and needs next to no CPU. The busy threads
do not: a stage run real-time (80 % of a core) left the sensor and the supervisor so little that
their samples came late (contact and puncture missed); a heartbeat from a process of its own
(a separate DDS participant) reached the stage later than one from the supervisor's
(10 demo runs each, the heartbeat's age read at the stage as ``benchmarks/ros_heartbeat_age.py``
does: 4 deadman aborts against 1; that variant was not kept, so the benchmark now measures the
thread only). Node processes lower their niceness to ``NICENESS``. Where neither is permitted
a thread runs as started, and says so (the process in its first log line, the heartbeat in the
supervisor's diagnostics).
"""

from __future__ import annotations

import os
import signal
import sys
import threading

import rclpy
from rclpy.callback_groups import CallbackGroup
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from ..errors import ParameterError
from .rebuild import SWITCH_INTERVAL_S

_WAIT_S = 0.05            # longest wait of the spin loop: how late a signal is seen at most
#: the niceness a node process asks for (where permitted: root or CAP_SYS_NICE); see the docstring
NICENESS = -10
#: the SCHED_FIFO priority of the supervisor's heartbeat thread (1..99; see the docstring)
REALTIME_PRIORITY = 20


class NeverExecuted(CallbackGroup):
    """
    A callback group no executor runs: its entities are read by the node itself (``take``), and
    the executor does not wake for them (an executor wake costs about 0.1 ms of Python per
    message at 1 kHz).
    """

    def can_execute(self, entity) -> bool:
        return False

    def beginning_execution(self, entity) -> bool:
        return False

    def ending_execution(self, entity) -> None:
        pass


def take_all(subscription, message_type, raw: bool, limit: int):
    """
    Up to ``limit`` messages waiting on ``subscription`` (of a :class:`NeverExecuted` group), in
    arrival order: CDR bytes if ``raw``, else messages; [] once the subscription is gone.
    """
    out = []
    try:
        with subscription.handle:
            for _ in range(limit):
                taken = subscription.handle.take_message(message_type, raw)
                if taken is None:
                    break
                out.append(taken[0])
    except Exception:                 # the subscription went away at shutdown
        pass
    return out


def raise_priority(realtime_priority: int = 0) -> str:
    """
    Raise the calling thread's priority where the OS allows it (before any other thread starts,
    so that every later thread inherits it): ``SCHED_FIFO`` at ``realtime_priority`` when that
    is > 0, else (or when refused) niceness ``NICENESS``. Says how the process now runs.
    """
    if realtime_priority > 0 and hasattr(os, "sched_setscheduler"):
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(realtime_priority))
            return f"real-time (SCHED_FIFO, priority {realtime_priority})"
        except (OSError, ValueError):    # not permitted: fall back to the niceness
            pass
    try:
        if os.getpriority(os.PRIO_PROCESS, 0) > NICENESS:
            os.setpriority(os.PRIO_PROCESS, 0, NICENESS)
    except OSError:          # not permitted (no CAP_SYS_NICE): run at the niceness given
        pass
    niceness = os.getpriority(os.PRIO_PROCESS, 0)
    return f"niceness {niceness}" + ("" if niceness <= NICENESS else
                                     f" (could not lower it to {NICENESS})")


def run_node(make_node, name: str, args=None, realtime_priority: int = 0) -> int:
    """
    Run ``make_node()`` until SIGINT or SIGTERM; the exit status (0; 2: bad parameters).
    ``realtime_priority`` > 0 asks for SCHED_FIFO at that priority (see the module docstring).
    """
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set())
                for sig in (signal.SIGINT, signal.SIGTERM)}
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    # loopback-only discovery unless the environment says otherwise (read when rclpy starts DDS)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    scheduling = raise_priority(realtime_priority)
    code = 0
    node = None
    executor = None
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        executor = SingleThreadedExecutor()
        node = make_node()
        node.get_logger().info(f"process scheduling: {scheduling}")
        executor.add_node(node)
        while not stop.is_set() and rclpy.ok():        # bounded by the signal or the context
            executor.spin_once(timeout_sec=_WAIT_S)
    except ParameterError as exc:
        print(f"{name}: bad parameters: {exc}", file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if close is not None:
                close()
            for _ in range(20):          # let finished goals and answers go out
                executor.spin_once(timeout_sec=0.0)
        if executor is not None:
            executor.shutdown(timeout_sec=2.0)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return code
