"""
The supervisor's live estimate of the coming puncture, in a thread of its own.

The force callback only appends each sample with its needle state to the run's
:class:`~cell_injection.supervision.live_feed.LiveFeed` (``feed``); the thread
(:class:`~cell_injection.nodes.deadline_loop.DeadlineLoop`) feeds them to the estimator in blocks
of 1 / ``estimate_rate_Hz`` of the samples' time and publishes one estimate per block on
``puncture_estimate``.  It never takes the node's lock (the executor thread, busy with 2 kHz of
samples, would win it every time): the executor thread takes the estimates published
(:meth:`EstimateThread.take`) to log them and to give the latest to the state machine.

The estimator's model, its simulated cell and the sensor chain are those the sensor node's
parameters describe (:meth:`EstimateThread.use_sensor_values`), built aside
(:class:`~cell_injection.nodes.rebuild.AsideBuilder`): a build during a run would share the GIL
with the 1 kHz callbacks.  Until the model is there the feed has no estimator and the estimates
carry no numbers.
"""

from __future__ import annotations

import time
from collections import deque

import numpy as np
from rclpy.serialization import serialize_message

from cell_injection_msgs.msg import PunctureEstimate

from .. import health, messages, topics
from ..errors import ParameterError
from ..supervision.live_feed import LiveFeed, rig_estimator
from .deadline_loop import DeadlineLoop
from .messages import fill
from .qos import qos_profile
from .rebuild import AsideBuilder


class EstimateThread:
    """
    The live estimate of a supervisor node: the model, the run's feed, the thread publishing.

    ``rate_Hz`` 0: no thread, no estimate.  ``model_factory(values)``: the model from the sensor
    node's model values (None: the model node's
    :func:`~cell_injection.nodes.model_parameters.build_model`).  ``supervisor_parameters()``:
    the thresholds of a run's estimator.  ``lock``: the node's lock (the model and the feed
    change under it).
    """

    def __init__(self, node, rate_Hz: float, *, lock, model_factory=None,
                 supervisor_parameters):
        self._node = node
        self._lock = lock
        self._model_factory = model_factory
        self._supervisor_parameters = supervisor_parameters
        self.feed = None                 # LiveFeed of the current run
        self.rig = None                  # (sensor values, model, cell, SensorParameters)
        self.error = ""                  # why there is no model
        self._building = None            # the sensor values of the model being built
        self._builder = AsideBuilder(self._on_model_ready, self._on_model_failed,
                                     name="estimate_model")
        self._costs = deque(maxlen=500)  # per estimate: (wall, cpu) [s]
        self._count = 0
        self._last = None
        self.out = deque()               # (feed, estimate, CDR bytes) for the executor thread
        self._pub = node.create_publisher(PunctureEstimate, topics.PUNCTURE_ESTIMATE.name,
                                          qos_profile(topics.PUNCTURE_ESTIMATE.qos))
        self._loop = (DeadlineLoop(self._tick, 0.5 / rate_Hz, name="estimate")
                      if rate_Hz > 0 else None)

    @property
    def enabled(self) -> bool:
        """The thread exists (``estimate_rate_Hz`` was above 0 when the node started)."""
        return self._loop is not None

    @property
    def wants_model(self) -> bool:
        """Enabled and no model yet: the sensor node's parameters are wanted."""
        return self._loop is not None and self.rig is None

    @property
    def building(self) -> bool:
        return self._builder.busy

    def start(self):
        if self._loop is not None:
            self._loop.start()

    def close(self):
        if self._loop is not None:
            self._loop.stop()
        self._builder.close()

    # ------------------------------------------------------------------ the model
    def use_sensor_values(self, values):
        """Build the estimate's model from the sensor's parameters, aside, if they changed."""
        from . import sensor_parameters as sp

        values = {k: v for k, v in values.items() if k in sp.SPECS}
        with self._lock:
            if self.rig is not None and self.rig[0] == values:
                return
            if self._builder.busy and self._building == values:
                return                    # already on its way
            self._building = values
        factory = self._model_factory

        def build():
            setup = sp.build(values, model_factory=factory)
            return values, setup.model, setup.cell, setup.chain.params

        self._builder.submit(build, "sensor parameters")

    def _on_model_ready(self, _label, rig):
        with self._lock:
            self.rig, self.error = rig, ""
            feed = self.feed
            if feed is not None and feed.estimator is None:
                feed.estimator = self._estimator()

    def _on_model_failed(self, _label, exc):
        with self._lock:
            self.error = f"{type(exc).__name__}: {exc}"
        self._node.get_logger().error(f"no live estimate: the sensor's cell model failed: {exc}")

    def _estimator(self):
        """A fresh estimator for a run (None while the model is not there)."""
        if self.rig is None:
            return None
        _, model, cell, sensor = self.rig
        try:
            return rig_estimator(model, cell, sensor, self._supervisor_parameters())
        except (ParameterError, AttributeError, ValueError) as exc:
            self.error = f"{type(exc).__name__}: {exc}"
            return None

    # ------------------------------------------------------------------ a run
    def start_run(self, rate_Hz: float):
        """(Under the lock.)  A new feed for a run, in blocks of 1 / ``rate_Hz`` (0: none)."""
        self.feed = (LiveFeed(1.0 / rate_Hz, self._estimator())
                     if rate_Hz > 0 and self._loop is not None else None)

    def _tick(self):
        """The thread: the blocks completed since the last tick, estimated and published."""
        feed = self.feed
        if feed is None:
            return
        t0, c0 = time.perf_counter(), time.thread_time()
        out = feed.update()
        wall, cpu = time.perf_counter() - t0, time.thread_time() - c0
        if not out:
            return
        self._costs.append((wall / len(out), cpu / len(out)))
        self._count += len(out)
        self._last = out[-1][1]
        for stamp_ns, estimate in out:
            data = serialize_message(fill(PunctureEstimate(),
                                          messages.puncture_estimate(stamp_ns, estimate)))
            try:
                self._pub.publish(data)
            except Exception:              # the context went away at shutdown
                if self._node.context.ok():
                    raise
                return
            self.out.append((feed, estimate, data))

    def take(self):
        """
        (Executor thread, under the lock.)  The estimates of the current run published since
        the last call: a list of (estimate, CDR bytes), oldest first.
        """
        taken = []
        while self.out:
            feed, estimate, data = self.out.popleft()
            if feed is self.feed:
                taken.append((estimate, data))
        return taken

    # ------------------------------------------------------------------ diagnostics
    def health(self) -> health.Status:
        st = health.Status("live estimate")
        costs = list(self._costs)
        count, last, error = self._count, self._last, self.error
        loaded = self.rig is not None
        if self._loop is None:
            st.message = "off (estimate_rate_Hz 0)"
            return st
        st.message = last.status if last is not None else "no run yet"
        st.add("estimates", count).add("model", "loaded" if loaded else "not loaded")
        if costs:
            c = np.asarray(costs) * 1e3
            st.add("update_ms_median", f"{np.median(c[:, 0]):.3f}")
            st.add("update_ms_max", f"{c[:, 0].max():.3f}")
            st.add("update_cpu_ms_median", f"{np.median(c[:, 1]):.3f}")
            st.add("update_cpu_ms_max", f"{c[:, 1].max():.3f}")
        if error:
            st.worsen(health.WARN, f"no estimate: {error}")
        return st
