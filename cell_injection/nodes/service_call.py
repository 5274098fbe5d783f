"""
One request to a ROS 2 service that gets an answer or a bounded failure:
:func:`call_answered`.

Why a request is sent again: with Fast DDS (``rmw_fastrtps``, the default middleware of these
wheels) the server's reply to a client it discovered only a moment ago can be dropped. Before it
writes a response, the server waits at most its response writer's ``max_blocking_time`` (100 ms)
for that writer to be matched with the client's response reader; when discovery is slower (a
busy machine, a process that has just started) the answer is given up ("client will not receive
response", ros2/rmw_fastrtps#842) and the client's future never completes, although
``wait_for_service`` said the service was there. The request was executed; only the answer is
lost. So an idempotent request (a query: the model's prediction, a node's parameters) whose
answer has not come within ``resend_after_s`` is withdrawn and sent again, until ``timeout_s``.
Never use it for a request with an effect that must not happen twice (start, stop).

Call it from a thread other than the one spinning the client's node (the executor completes the
future).
"""

from __future__ import annotations

import threading
import time


def call_answered(client, request, *, timeout_s: float, resend_after_s: float = 1.0):
    """
    The service's answer to ``request`` (idempotent), or None when none came in ``timeout_s``.

    Sends the request, waits up to ``resend_after_s`` for its answer, and while none came and
    the deadline is not reached, withdraws it (``remove_pending_request``) and sends it again.
    """
    if not timeout_s > 0:
        raise ValueError(f"timeout_s must be > 0 s, got {timeout_s!r}")
    if not resend_after_s > 0:
        raise ValueError(f"resend_after_s must be > 0 s, got {resend_after_s!r}")
    deadline = time.monotonic() + timeout_s
    while True:
        future = client.call_async(request)
        done = threading.Event()
        future.add_done_callback(lambda _f: done.set())
        left = deadline - time.monotonic()
        if done.wait(max(0.0, min(resend_after_s, left))):
            return future.result()
        client.remove_pending_request(future)
        if done.is_set():               # answered between the wait and the withdrawal
            return future.result()
        if time.monotonic() >= deadline:
            return None
