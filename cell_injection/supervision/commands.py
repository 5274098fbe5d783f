"""
The supervisor's commands executed on a stage, in order (pure logic: no ROS, no clock).

:class:`CommandPump` is what the supervisor node and the simulated-time runner both run between
:class:`~cell_injection.supervision.state_machine.InjectionSupervisor` and their stage: the node's
stage is the ``move_stage`` action and the ``~/stop`` service (answers come later, from callbacks),
the runner's a :class:`~cell_injection.motion.StageSimulator` (answers come at once).  The rules:

- commands run in the order the supervisor gave them; a stop must be answered before the next
  command is sent (a move sent behind a stop would race it);
- an answer (a move accepted, rejected or finished) goes to the supervisor at once, and the
  commands it answers with run before those still queued;
- a rejected goal's reason travels on its own topic (an action's goal response carries no text)
  and may come just before or just after the rejection: the pump pairs them
  (:data:`REJECTION_REASON_AGE_S`, :data:`REJECTION_REASON_WAIT_S`).

A stage for the pump has two methods: ``stop(reason)`` returns True when the stop is done (or
cannot be sent: nothing to wait for), False when its answer comes later (then call
:meth:`CommandPump.stop_answered`); ``move(command)`` starts a move, whose answer comes through
:meth:`CommandPump.accepted`, :meth:`~CommandPump.rejected` or :meth:`~CommandPump.finished`
(from within ``move`` or later).
"""

from __future__ import annotations

import math
from typing import List, Optional, Tuple

from .state_machine import Command, InjectionSupervisor, MoveCommand, StopCommand

#: a rejection reason received up to this long before the rejection is its reason [s]
REJECTION_REASON_AGE_S = 0.5
#: how long a rejection waits for its reason before it goes to the supervisor without one [s]
REJECTION_REASON_WAIT_S = 0.2
#: the reason of a rejection whose reason never came
NO_REASON = "the stage rejected the goal (no reason received)"


class CommandPump:
    """The commands of one run, executed on ``stage`` (see the module notes)."""

    def __init__(self, supervisor: InjectionSupervisor, stage):
        self.sm = supervisor
        self.stage = stage
        self._queue: List[Command] = []
        self._stop_pending = False        # a stop was sent and is not answered yet
        self._running = False             # inside the loop (an answer from within the stage)
        self._reason: Tuple[str, float] = ("", -math.inf)   # last rejection reason, its time
        self._rejection: Optional[Tuple[int, float]] = None  # (move id, time) awaiting a reason

    @property
    def idle(self) -> bool:
        """Nothing queued and no stop waiting for its answer."""
        return not self._queue and not self._stop_pending

    def execute(self, commands):
        """Queue ``commands`` behind those waiting and run what can run."""
        self._queue.extend(commands)
        self._pump()

    def _answer(self, commands):
        """The supervisor's commands in answer to a command: before those still queued."""
        self._queue[:0] = commands
        self._pump()

    def _pump(self):
        if self._running:
            return                        # the loop below takes them
        self._running = True
        try:
            while self._queue and not self._stop_pending:
                cmd = self._queue.pop(0)
                if isinstance(cmd, StopCommand):
                    self._stop_pending = not self.stage.stop(cmd.reason)
                elif isinstance(cmd, MoveCommand):
                    self.stage.move(cmd)
        finally:
            self._running = False

    # --- answers --------------------------------------------------------------------------
    def stop_answered(self):
        """The stage answered the stop sent last: the next command may go."""
        self._stop_pending = False
        self._pump()

    def accepted(self, time_s: float, move_id: int):
        self._answer(self.sm.on_move_accepted(time_s, move_id))

    def rejected(self, time_s: float, move_id: int, reason: str):
        self._answer(self.sm.on_move_rejected(time_s, move_id, reason))

    def finished(self, time_s: float, move_id: int, success: bool, message: str):
        self._answer(self.sm.on_move_finished(time_s, move_id, success, message))

    # --- a rejection whose reason comes separately -----------------------------------------
    def goal_rejected(self, time_s: float, move_id: int):
        """A goal was rejected without a reason: pair it with its reason (or wait for it)."""
        self._rejection = (move_id, time_s)
        text, t = self._reason
        if text and time_s - t < REJECTION_REASON_AGE_S:
            self._reject_waiting(time_s, text)

    def rejection_reason(self, time_s: float, text: str):
        """The stage's reason for a rejection, received at ``time_s``."""
        self._reason = (text, time_s)
        if self._rejection is not None:
            self._reject_waiting(time_s, text)

    def tick(self, time_s: float):
        """A rejection that waited too long for its reason goes without it."""
        if self._rejection is not None and time_s - self._rejection[1] > REJECTION_REASON_WAIT_S:
            self._reject_waiting(time_s, NO_REASON)

    def _reject_waiting(self, time_s: float, reason: str):
        move_id, _ = self._rejection
        self._rejection = None
        self.rejected(time_s, move_id, reason)


# --- the supervisor node's timing towards its stage ------------------------------------------
#: the heartbeat stops when the executor thread has run no callback for this long [s] (a hung
#: node must let the stage's deadman brake)
EXECUTOR_STALL_S = 0.5
#: how often a run checks that no second stage has appeared [s]
STAGE_CHECK_PERIOD_S = 0.25
#: needle states kept by stamp, so that a late force sample still finds where the needle was
NEEDLE_HISTORY = 5000
