"""
call_answered: a query whose answer was dropped is sent again until it is answered or the
deadline passes (nodes/service_call.py; the DDS race it works around is described there).
"""

from __future__ import annotations

import threading
import time

import pytest
from rclpy.task import Future

from cell_injection.nodes.service_call import call_answered


class DroppingClient:
    """A stand-in client whose server answers only from the ``answer_from``-th request on."""

    def __init__(self, answer_from: int, delay_s: float = 0.0):
        self.answer_from = answer_from
        self.delay_s = delay_s
        self.sent = []               # the requests, in order
        self.pending = []            # futures not withdrawn
        self.withdrawn = 0

    def call_async(self, request):
        fut = Future()
        self.sent.append(request)
        self.pending.append(fut)
        if len(self.sent) >= self.answer_from:
            n = len(self.sent)
            threading.Timer(self.delay_s, lambda: fut.set_result(("answer", n))).start()
        return fut

    def remove_pending_request(self, fut):
        self.pending.remove(fut)
        self.withdrawn += 1


def test_an_answered_query_is_sent_once():
    client = DroppingClient(answer_from=1)
    assert call_answered(client, "q", timeout_s=5.0, resend_after_s=1.0) == ("answer", 1)
    assert client.sent == ["q"] and client.withdrawn == 0


def test_a_dropped_answer_is_asked_again_and_the_lost_request_withdrawn():
    client = DroppingClient(answer_from=3)
    t0 = time.monotonic()
    answer = call_answered(client, "q", timeout_s=5.0, resend_after_s=0.05)
    assert answer == ("answer", 3)                 # the third request's answer
    assert client.sent == ["q", "q", "q"] and client.withdrawn == 2
    assert time.monotonic() - t0 < 2.0


def test_no_answer_at_all_gives_none_at_the_deadline():
    client = DroppingClient(answer_from=10**9)
    t0 = time.monotonic()
    assert call_answered(client, "q", timeout_s=0.3, resend_after_s=0.1) is None
    took = time.monotonic() - t0
    assert 0.3 <= took < 2.0
    assert 3 <= len(client.sent) <= 4 and client.pending == []     # nothing left pending


def test_a_slow_answer_within_the_resend_time_is_not_asked_again():
    client = DroppingClient(answer_from=1, delay_s=0.2)
    assert call_answered(client, "q", timeout_s=5.0, resend_after_s=1.0) == ("answer", 1)
    assert len(client.sent) == 1


@pytest.mark.parametrize("name,kwargs", [("timeout_s", {"timeout_s": 0.0}),
                                         ("resend_after_s", {"timeout_s": 1.0,
                                                             "resend_after_s": -1.0})])
def test_bad_times_are_refused_by_name(name, kwargs):
    with pytest.raises(ValueError, match=name):
        call_answered(DroppingClient(1), "q", **kwargs)
