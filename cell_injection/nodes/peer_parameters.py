"""
The parameters of the supervisor's peer nodes, asked through their ``<node>/list_parameters``
and ``<node>/get_parameters`` services.

- for a run's log: every peer's parameters go into the run's metadata as a record named for the
  node (its name without the ``_node`` suffix), while that log is still the run's open log (a
  peer whose services are not up yet when the run starts, a node still starting, is asked as
  soon as they are, :meth:`PeerParameters.ask_late_peers`, as long as the log is open); once
  the model's and the sensor's records are both there, a disagreement between their cells is
  reported (:func:`~cell_injection.supervision.log_records.cell_disagreement`);
- between runs: the sensor node's parameters alone, so that the live estimate's model is built
  before a run needs it (asked again after ``timeout_s`` while none came).

A peer whose answer for the run's log has not come within ``RESEND_S`` is asked again (while the
log is open and the run's ``timeout_s`` lasts): a service that has just discovered the supervisor
can drop its answer (a DDS race, :mod:`.service_call`); a record is written once, whichever answer
comes first.

Every answer of the sensor node goes to ``on_sensor_values`` (outside the node's lock).
"""

from __future__ import annotations

import math
from typing import Callable

from rcl_interfaces.srv import GetParameters, ListParameters
from rclpy.parameter import parameter_value_to_python

from ..supervision.log_records import cell_disagreement


def record_name(node_name: str) -> str:
    """The metadata record of a node: its name without the ``_node`` suffix."""
    return node_name[:-5] if node_name.endswith("_node") else node_name


class PeerParameters:
    """
    The clients of the peers' parameter services and what they answered for the current run.

    ``now_s()``: the node clock; ``current_writer()``: the run's open log (or None);
    ``on_cells_disagree(why)``: called (under ``lock``) when the model's and the sensor's
    records describe different cells; ``on_sensor_values(values)``: every answer of the
    sensor node.
    """

    RESEND_S = 2.0      # [s] a request for the run's log unanswered this long is sent again

    def __init__(self, node, peer_names, *, callback_group, lock, now_s: Callable[[], float],
                 current_writer: Callable, on_cells_disagree: Callable[[str], None],
                 on_sensor_values: Callable[[dict], None]):
        self._logger = node.get_logger()
        self._lock = lock
        self._now_s = now_s
        self._current_writer = current_writer
        self._on_cells_disagree = on_cells_disagree
        self._on_sensor_values = on_sensor_values
        self.run_values = {}              # record -> the peer's parameters fetched for this run
        self._late = {}                   # node name -> (writer, timeout) still to be asked
        self._asked = {}                  # node name -> (writer, deadline, sent at) unanswered
        self._sensor_asked_s = -math.inf   # when the sensor's parameters were last asked for
        self._clients = {
            name: (node.create_client(ListParameters, f"{name}/list_parameters",
                                      callback_group=callback_group),
                   node.create_client(GetParameters, f"{name}/get_parameters",
                                      callback_group=callback_group))
            for name in peer_names}

    def fetch_for_run(self, writer, timeout_s: float):
        """Ask every peer for its parameters, for the metadata of the run logged by ``writer``."""
        self.run_values = {}
        self._late = {}
        self._asked = {}
        deadline = self._now_s() + timeout_s
        for node_name, (list_cli, get_cli) in self._clients.items():
            if not list_cli.service_is_ready() or not get_cli.service_is_ready():
                self._logger.info(f"parameters of {node_name}: no service yet; asked when it "
                                  f"comes up during the run")
                self._late[node_name] = (writer, timeout_s)
                continue
            self._ask_for_run(node_name, writer, deadline)

    def all_ready(self) -> bool:
        """Every peer's parameter services are up (a run started now logs all of them)."""
        return all(list_cli.service_is_ready() and get_cli.service_is_ready()
                   for list_cli, get_cli in self._clients.values())

    def ask_late_peers(self):
        """
        Ask the peers that had no service when the run started, once theirs are up (call it
        periodically; the run's log must still be open for their answer to go in).
        """
        for node_name, (writer, timeout_s) in list(self._late.items()):
            if writer is not self._current_writer() or writer is None or writer.closed:
                self._logger.warning(f"parameters of {node_name} are not in the run's log: its "
                                     f"services did not come up while the log was open")
                del self._late[node_name]
                continue
            list_cli, get_cli = self._clients[node_name]
            if list_cli.service_is_ready() and get_cli.service_is_ready():
                del self._late[node_name]
                self._ask_for_run(node_name, writer, self._now_s() + timeout_s)
        now = self._now_s()
        for node_name, (writer, deadline, sent_s) in list(self._asked.items()):
            with self._lock:
                answered = record_name(node_name) in self.run_values
            if answered or writer is not self._current_writer() or writer is None \
                    or writer.closed or now > deadline:
                del self._asked[node_name]
            elif now - sent_s >= self.RESEND_S:
                self._ask_for_run(node_name, writer, deadline)

    def _ask_for_run(self, node_name, writer, deadline):
        list_cli, get_cli = self._clients[node_name]
        self._asked[node_name] = (writer, deadline, self._now_s())
        self._ask(list_cli, get_cli, record_name(node_name), writer, deadline)

    def prefetch_sensor(self, now: float, timeout_s: float):
        """Between runs: ask the sensor node (no log), unless it was asked within timeout_s."""
        if now < self._sensor_asked_s + timeout_s:
            return
        for node_name, (list_cli, get_cli) in self._clients.items():
            if node_name.rsplit("/", 1)[-1] == "sensor_node" and list_cli.service_is_ready() \
                    and get_cli.service_is_ready():
                self._sensor_asked_s = now
                self._ask(list_cli, get_cli, "sensor", None, now + timeout_s)

    def sensor_may_answer(self, now: float, timeout_s: float) -> bool:
        """The sensor node was asked between runs within ``timeout_s``."""
        return now < self._sensor_asked_s + timeout_s

    def _ask(self, list_cli, get_cli, record, writer, deadline):
        list_cli.call_async(ListParameters.Request()).add_done_callback(
            lambda f: self._on_names(f, get_cli, record, writer, deadline))

    def _on_names(self, fut, get_cli, record, writer, deadline):
        res = fut.result()
        if res is None or self._now_s() > deadline:
            return
        names = list(res.result.names)
        fut2 = get_cli.call_async(GetParameters.Request(names=names))
        fut2.add_done_callback(lambda f: self._on_values(f, names, record, writer))

    def _on_values(self, fut, names, record, writer):
        res = fut.result()
        if res is None:
            return
        values = {n: parameter_value_to_python(v) for n, v in zip(names, res.values)}
        with self._lock:
            if writer is self._current_writer() and writer is not None and not writer.closed \
                    and record not in self.run_values:      # a resent request answered twice
                writer.add_metadata(record, values)
                self.run_values[record] = values
                self._check_one_cell()
        if record == "sensor":
            self._on_sensor_values(values)

    def _check_one_cell(self):
        """The simulated sensor and the model node of this run must describe one cell."""
        model, sensor = self.run_values.get("model"), self.run_values.get("sensor")
        if model is None or sensor is None:
            return
        why = cell_disagreement(model, sensor)
        if why is not None:
            self._on_cells_disagree(why)
