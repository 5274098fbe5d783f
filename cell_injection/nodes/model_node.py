"""
ROS 2 adapter of the cell model: serves ``predict_state`` (cell_injection_msgs/srv/PredictState).

Parameters come from one table (:mod:`cell_injection.nodes.model_parameters`); every change is
validated before it is accepted (a negative radius, a tip wider than the cell are refused with
the reason), then the new model is built aside while the old one keeps serving, and swapped in
when ready (:mod:`.rebuild`); a build that fails leaves the old model and its parameters.
The answers themselves come
from :class:`cell_injection.mechanics.prediction.PredictionService` (no mechanics here).

Run: ``model_node [--ros-args --params-file config/model.yaml -p tip_radius_um:=40.0]``
"""

from __future__ import annotations

import array
import sys
import threading

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node

from cell_injection_msgs.srv import PredictState

from .. import health, topics
from ..errors import ParameterError
from ..sensing.cell_contact import default_critical_stress_Pa
from . import model_parameters as params
from .cell_drawing import CellDrawing
from .diagnostics import DiagnosticsPublisher
from ..mechanics.prediction import ALL_ARRAYS, PredictionService, StateRequest
from .parameters import declare_table
from .rebuild import AsideBuilder, RebuiltAside
from .runtime import run_node


class ModelNode(RebuiltAside, Node):
    """Serves ``predict_state`` from a CellModel built from the node's parameters."""

    _BUILT = "model"
    _BUILD_KEYS = tuple(params.SPECS)

    def __init__(
        self, node_name: str = "model_node", *, model_factory=params.build_model, **kwargs
    ):
        super().__init__(node_name, **kwargs)
        self._model_factory = model_factory     # values -> CellModel (tests may pass another)
        values = declare_table(self, params.TABLE)
        self._lock = threading.Lock()
        self._pending: dict | None = None       # values validated, not yet committed
        # a bad start-up configuration is a hard error (main reports it), unlike a bad request
        self._service = self._make_service(values)
        self._values = values
        self._target_values = dict(values)      # the latest accepted values
        self._reverting = False
        self._builder = AsideBuilder(self._swap, self._build_failed, name="model_build")
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._commit_parameters)
        # while a parameter change builds a new model aside (a new master curve can take
        # minutes), the old model keeps answering
        self.create_service(PredictState, "predict_state", self._on_predict)
        self._requests = self._refused = 0
        self.drawing = CellDrawing(self, lambda: self.service, self._drawing_values)
        self._diagnostics = DiagnosticsPublisher(self, self._health)
        self.get_logger().info(f"serving predict_state: {self._describe(values)}")

    # --- parameters -------------------------------------------------------------------------
    def _make_service(self, values, builder=None) -> PredictionService:
        """The service of ``values``' model; with ``builder``, its curve from a build process."""
        values = params.validate(values)
        model = self._model_factory({k: values[k] for k in params.MODEL_KEYS})
        if builder is not None:
            model = builder.master_curve(model)
        service = PredictionService(model, default_samples=values["default_samples"],
                                    max_samples=values["max_samples"],
                                    cache_size=values["shape_cache_size"])
        service.warm_up()
        return service

    @staticmethod
    def _describe(values) -> str:
        return ", ".join(f"{k}={values[k]}" for k in params.MODEL_KEYS)

    def _validate_parameters(self, changed) -> SetParametersResult:
        """Cheap checks here (the table, the geometry); the model itself is built aside."""
        values = self._proposed_values(changed, params.SPECS)
        if values is None:
            return SetParametersResult(successful=True)
        try:
            params.build_model({k: params.validate(values)[k] for k in params.MODEL_KEYS})
        except ParameterError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        except Exception as exc:          # a model that cannot be built is refused, not fatal
            return SetParametersResult(
                successful=False, reason=f"cannot build the model: {type(exc).__name__}: {exc}"
            )
        self._pending = values
        return SetParametersResult(successful=True)

    def _commit_parameters(self, changed):
        if self._pending is None:
            return
        values, self._pending = self._pending, None
        self._target_values = values
        # the old model keeps answering on the executor while the new one is built
        self._builder.submit(lambda: (values, self._make_service(values, self._builder)),
                             "parameter change")

    def _swap(self, _label, built):
        values, service = built
        with self._lock:
            self._values, self._service = values, service
        self.get_logger().info(f"model rebuilt: {self._describe(values)}")

    def _serving_values(self) -> dict:
        return self._values

    # --- service ----------------------------------------------------------------------------
    def _on_predict(self, request, response):
        with self._lock:
            service = self._service
        try:
            answer = service.predict(StateRequest.from_msg(request))
        # StateRequest itself cannot fail, but never let a request kill us
        except Exception as exc:
            answer = {"success": False, "message": f"internal error: {exc}"}
        for name, value in answer.items():
            if name in ALL_ARRAYS:      # array('d') is the fast path of a float64[] field
                value = array.array("d", np.asarray(value, dtype=float).tobytes())
            setattr(response, name, value)
        self._requests += 1
        if not response.success:
            self._refused += 1
            self.get_logger().warning(f"predict_state refused: {response.message}")
        return response

    def _health(self, now_s):
        """Diagnostics: requests served, the shape cache, the master curve."""
        service = self.service
        served = health.Status("predict_state")
        served.add("requests", self._requests).add("refused", self._refused)
        served.add("master_curve_answers", service.curve_answers)
        served.add("shape_solves", service.solves).add("shape_cache_hits", service.cache_hits)
        served.add("shape_cache_entries", service.cache_entries)
        served.add("shape_cache_size", service.cache_size)
        model = service.model
        curve = health.Status("master curve",
                              message=getattr(model, "master_curve_state", "n/a"))
        curve.add("formulation", getattr(model, "formulation", "n/a"))
        curve.add("error_bound", float(service.error_bound))
        curve.add("max_deformation_m", float(service.reach_m))
        build = getattr(getattr(model, "master_curve", None), "build_time_s", float("nan"))
        curve.add("build_time_s", float(build))
        drawn = health.Status(topics.CELL_MARKERS.name)
        for key, value in self.drawing.state().items():
            drawn.add(key, value)
        drawn.message = "drawing" if drawn.values["subscribers"] != "0" else "no subscriber"
        if drawn.values["shapes"].startswith("failed"):
            drawn.worsen(health.WARN, "shapes " + drawn.values["shapes"] + ": drawn undeformed")
        return [served, curve, drawn]

    def _drawing_values(self) -> dict:
        """cell_top_z_m and critical_stress_Pa (0: the default calibration, resolved here)."""
        with self._lock:
            values = dict(self._values)
        if values["critical_stress_Pa"] == 0.0:
            values["critical_stress_Pa"] = default_critical_stress_Pa()
        return values

    def destroy_node(self):
        self.drawing.close()
        return super().destroy_node()

    @property
    def service(self) -> PredictionService:
        """The current request handler (tests read its counters)."""
        with self._lock:
            return self._service


def main(args=None) -> int:
    return run_node(ModelNode, "model_node", args)


if __name__ == "__main__":
    sys.exit(main())
