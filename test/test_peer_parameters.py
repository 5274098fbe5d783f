"""
The supervisor's questions to its peers' parameter services (nodes/peer_parameters.py): a peer
whose answer was dropped is asked again while the run's log is open, and its record is written
once. Stand-in clients: the first answers of a just-discovered service can be lost in DDS
(nodes/service_call.py), which a live graph shows only now and then.
"""

from __future__ import annotations

import threading

from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import ListParameters
from rclpy.task import Future

from cell_injection.nodes.peer_parameters import PeerParameters

VALUES = {"cell_radius_um": 500.0, "tip_radius_um": 50.0}


class Client:
    """Answers ``call_async`` at once, except the requests numbered in ``drop`` (1-based)."""

    def __init__(self, srv_type, drop=()):
        self.srv_type, self.drop, self.sent = srv_type, set(drop), 0

    def service_is_ready(self):
        return True

    def call_async(self, request):
        self.sent += 1
        fut = Future()
        if self.sent not in self.drop:
            res = self.srv_type.Response()
            if self.srv_type is ListParameters:
                res.result.names = list(request.prefixes or VALUES)
            else:
                res.values = [ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                             double_value=VALUES[n])
                              for n in request.names]
            fut.set_result(res)
        return fut


class Logger:
    def info(self, _msg):
        pass

    warning = info


class Node:
    def __init__(self, drops):
        self.drops = drops            # service name -> requests dropped
        self.clients = {}

    def get_logger(self):
        return Logger()

    def create_client(self, srv_type, name, callback_group=None):
        self.clients[name] = Client(srv_type, self.drops.get(name, ()))
        return self.clients[name]


class Writer:
    closed = False

    def __init__(self):
        self.records = []

    def add_metadata(self, name, values):
        self.records.append((name, dict(values)))


def peers(drops, clock):
    writer = Writer()
    node = Node(drops)
    p = PeerParameters(node, ["model_node"], callback_group=None, lock=threading.RLock(),
                       now_s=lambda: clock[0], current_writer=lambda: writer,
                       on_cells_disagree=lambda why: None, on_sensor_values=lambda v: None)
    return p, node, writer


def test_an_answered_peer_is_asked_once_and_recorded_once():
    clock = [0.0]
    p, node, writer = peers({}, clock)
    p.fetch_for_run(writer, timeout_s=10.0)
    for t in (1.0, 3.0, 5.0):
        clock[0] = t
        p.ask_late_peers()
    assert writer.records == [("model", VALUES)]
    assert node.clients["model_node/list_parameters"].sent == 1


def test_a_dropped_answer_is_asked_again_after_the_resend_time_and_recorded_once():
    clock = [0.0]
    p, node, writer = peers({"model_node/get_parameters": (1,)}, clock)
    p.fetch_for_run(writer, timeout_s=10.0)
    assert writer.records == []
    clock[0] = 0.5 * PeerParameters.RESEND_S
    p.ask_late_peers()
    assert node.clients["model_node/list_parameters"].sent == 1      # not yet
    clock[0] = 1.01 * PeerParameters.RESEND_S
    p.ask_late_peers()
    assert writer.records == [("model", VALUES)]
    for k in range(2, 6):
        clock[0] = k * PeerParameters.RESEND_S
        p.ask_late_peers()
    assert writer.records == [("model", VALUES)]
    assert node.clients["model_node/list_parameters"].sent == 2


def test_a_peer_that_never_answers_is_given_up_at_the_run_timeout():
    clock = [0.0]
    p, node, writer = peers({"model_node/list_parameters": range(1, 1000)}, clock)
    p.fetch_for_run(writer, timeout_s=5.0)
    t = 0.0
    while t < 20.0:
        t += 0.25 * PeerParameters.RESEND_S
        clock[0] = t
        p.ask_late_peers()
    sent = node.clients["model_node/list_parameters"].sent
    most = 1 + int(5.0 / PeerParameters.RESEND_S)          # the first and one per RESEND_S
    assert most - 1 <= sent <= most
    assert writer.records == []
