"""
ROS 2 adapter of the modelled PVDF force sensor (:mod:`cell_injection.sensing`; no physics here).

- subscribes ``needle_state`` (cell_injection_msgs/NeedleState); for every sample it steps the
  simulated cell (true force from the model at the current deformation, speed and acceleration;
  zero before contact; the drop after breakage) and then the sensor chain (sensitivity, amplifier
  decay, noise, 20 Hz low-pass), and publishes, stamped with the needle state's stamp,
- ``injection_force`` (geometry_msgs/WrenchStamped): the measured force, as a real force-sensor
  driver publishes it (``wrench.force.z``: the force of the cell on the needle, +z while pressing;
  the other components are zero: the PVDF film measures along the needle only);
- ``simulation_truth`` (cell_injection_msgs/SimulationTruth): the model's noise-free force,
  deformation, C1, peak stress, contact and puncture flags and the amplifier voltages;
- serves ``~/reset`` (std_srvs/Trigger): a new, intact cell under the needle (the amplifier and
  filter keep their state: the signal stays continuous).

Parameters come from one table (:mod:`cell_injection.nodes.sensor_parameters`,
``config/sensor.yaml``); every change is validated (a bad one is refused with the reason), and a
change of the cell model builds the new model aside while the old one keeps the stream going
(:mod:`.rebuild`), swapping it in when ready.  A needle state that cannot be processed (NaN) is
dropped with a
warning; the node keeps running.

Run: ``sensor_node [--ros-args --params-file config/sensor.yaml -p cell_top_z_m:=0.0]``
"""

from __future__ import annotations

import sys
import threading

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from cell_injection_msgs.msg import NeedleState, SimulationTruth
from geometry_msgs.msg import WrenchStamped

from .. import health, messages, topics
from ..errors import ParameterError
from ..sensing.cell_contact import default_critical_stress_Pa, default_strength_reference_c1_Pa
from ..sensing.simulated_sensor import sense
from ..recording.cdr import encoder
from ..recording.columns import sample_decoder
from . import model_parameters as mp
from . import sensor_parameters as params
from .diagnostics import DiagnosticsPublisher
from .input_thread import InputThread
from .parameters import declare_table, table_values
from .qos import qos_profile
from .rebuild import AsideBuilder, RebuiltAside
from .runtime import NeverExecuted, run_node, take_all


_NEEDLE = sample_decoder(topics.NEEDLE_STATE.type_name)
_ENCODE_FORCE = encoder(topics.INJECTION_FORCE.type_name)
_ENCODE_TRUTH = encoder(topics.SIMULATION_TRUTH.type_name)


class SensorNode(RebuiltAside, Node):
    """
    needle_state in, injection_force and simulation_truth out, through the simulated cell
    and the PVDF chain.
    """

    _BUILT = "cell model"
    _BUILD_KEYS = tuple(params.MODEL_KEYS)

    def __init__(self, node_name: str = "sensor_node", *, model_factory=None, **kwargs):
        super().__init__(node_name, **kwargs)
        self._model_factory = model_factory      # values -> CellModel (tests may pass another)
        declare_table(self, params.TABLE)
        self._lock = threading.Lock()
        self._resolve_defaults()
        values = table_values(self, params.TABLE)
        # a bad start-up configuration is a hard error (main reports it), unlike a bad change
        self._setup = params.build(values, model_factory)
        self._target_values = dict(self._setup.values)     # the latest accepted values
        self._pending = None
        self._reverting = False
        self._builder = AsideBuilder(self._swap, self._build_failed, name="sensor_model_build")
        self._dropped = 0
        self._rate_window = [None, 0, 0.0]     # last stamp [s], intervals seen, their sum [s]
        # needle-state stamps: the stream's own clock (the stage's), as the chain's filters see it
        self._rate = health.RateMonitor(self._setup.values["sample_rate_Hz"])
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._commit_parameters)

        group = MutuallyExclusiveCallbackGroup()
        self._pub = self.create_publisher(WrenchStamped, topics.INJECTION_FORCE.name,
                                          qos_profile(topics.INJECTION_FORCE.qos))
        self._truth_pub = self.create_publisher(SimulationTruth, topics.SIMULATION_TRUTH.name,
                                                qos_profile(topics.SIMULATION_TRUTH.qos))
        # reliable: the chain's filters assume every sample (a lost one is a gap in the signal).
        # Read by a thread of its own, in order (input_thread: the executor's wake per message
        # was most of this node's CPU); its messages are published as CDR bytes made by the
        # package's encoder (a third of the cost of filling and publishing an rclpy message)
        needle_sub = self.create_subscription(NeedleState, topics.NEEDLE_STATE.name,
                                              lambda _m: None,
                                              qos_profile(topics.NEEDLE_STATE.qos), raw=True,
                                              callback_group=NeverExecuted())
        self.create_service(Trigger, "~/reset", self._on_reset, callback_group=group)
        self._diagnostics = DiagnosticsPublisher(self, self._health)
        self._input = InputThread(
            self, [needle_sub],
            lambda: self._on_needle_states(take_all(needle_sub, NeedleState, True, 100)),
            name="needle_state_in")
        self._input.start()
        self.get_logger().info(f"sensor ready: {params.describe(self._setup)}")

    # --- parameters -------------------------------------------------------------------------
    def _resolve_defaults(self):
        """
        Replace "choose for me" values by what is used, so that the parameters (which the
        supervisor logs) say exactly how to reproduce a run: the noise seed drawn for seed = -1,
        the calibrated critical stress for critical_stress_Pa = 0 and the reference C1 for
        strength_reference_c1_Pa = 0.
        """
        resolved = []
        if self.get_parameter("seed").value < 0:
            drawn = int(np.random.SeedSequence().entropy % (2**31 - 1))
            resolved.append(Parameter("seed", value=drawn))
        if self.get_parameter("critical_stress_Pa").value == 0.0:
            resolved.append(
                Parameter("critical_stress_Pa", value=float(default_critical_stress_Pa()))
            )
        if self.get_parameter("strength_reference_c1_Pa").value == 0.0:
            resolved.append(Parameter("strength_reference_c1_Pa",
                                      value=float(default_strength_reference_c1_Pa())))
        if resolved:
            self.set_parameters(resolved)

    def _make_setup(self, values, model=None):
        return params.build(values, self._model_factory, model=model)

    def _validate_parameters(self, changed) -> SetParametersResult:
        """Cheap checks here (the table, the chain, the geometry); the model is built aside."""
        values = self._proposed_values(changed, params.SPECS)
        if values is None:
            return SetParametersResult(successful=True)
        try:
            values = params.TABLE.complete(values)
            params.sensor_parameters(values)
            same_model = all(values[k] == self._setup.values[k] for k in params.MODEL_KEYS)
            if same_model:       # quick: the cell and chain around the model in service
                pending = self._make_setup(values, model=self._setup.model)
            else:
                mp.build_model({k: values[k] for k in params.MODEL_KEYS})   # lazy: no curve
                pending = None
        except ParameterError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        except Exception as exc:           # a model that cannot be built is refused, not fatal
            return SetParametersResult(
                successful=False,
                reason=f"cannot build the cell model: {type(exc).__name__}: {exc}",
            )
        self._pending = (values, pending)
        return SetParametersResult(successful=True)

    def _commit_parameters(self, changed):
        if self._pending is None:
            return
        (values, setup), self._pending = self._pending, None
        self._target_values = values
        if setup is not None:
            self._swap("parameters", setup)
        else:
            # the old model keeps serving; the new one replaces it when built
            self.get_logger().info("building the new cell model aside")
            self._builder.submit(lambda: self._build_aside(values), "model change")

    def _build_aside(self, values):
        """The new setup, its master curve fetched in a build process (:mod:`.rebuild`)."""
        factory = self._model_factory or mp.build_model
        model = self._builder.master_curve(factory({k: values[k] for k in params.MODEL_KEYS}))
        return self._make_setup(values, model=model)

    def _swap(self, _label, setup):
        with self._lock:
            if setup.values["sample_rate_Hz"] != self._setup.values["sample_rate_Hz"]:
                self._rate = health.RateMonitor(setup.values["sample_rate_Hz"])
            self._setup = setup
        self.get_logger().info(f"sensor rebuilt: {params.describe(setup)}")

    def _serving_values(self) -> dict:
        return self._setup.values

    # --- data path --------------------------------------------------------------------------
    def _on_needle_states(self, batch):
        for data in batch:
            msg = _NEEDLE(data)
            if msg is None:
                self._drop(f"{len(data)} bytes that are not little-endian CDR of "
                           f"{topics.NEEDLE_STATE.type_name}")
                continue
            self._on_needle_state(msg)

    def _drop(self, why: str):
        self._dropped += 1
        self.get_logger().warning(f"needle state dropped ({self._dropped} so far): {why}",
                                  throttle_duration_sec=1.0)

    def _on_needle_state(self, msg):
        """One needle state (:func:`~cell_injection.recording.columns.sample_type`)."""
        t_ns = msg.stamp_ns
        t_s = t_ns // 1_000_000_000 + 1e-9 * (t_ns % 1_000_000_000)    # as sec + nanosec
        with self._lock:
            setup = self._setup
            try:
                r, s = sense(setup.cell, setup.chain, msg.position_m_z, msg.velocity_m_s_z,
                             msg.acceleration_m_s2_z, msg.motion, time_s=t_s)
            except ParameterError as exc:
                self._drop(str(exc))
                return
        self._check_rate(t_s, setup.values["sample_rate_Hz"])
        self._rate.tick(t_s)
        frame_id = setup.values["frame_id"]
        try:
            self._pub.publish(_ENCODE_FORCE(messages.injection_force(t_ns, s, frame_id)))
            self._truth_pub.publish(_ENCODE_TRUTH(messages.simulation_truth(t_ns, r, s,
                                                                            frame_id)))
        except Exception:
            if self.context.ok():
                raise                  # else: shutting down, the publishers are gone

    def close(self):
        """
        Stop reading needle states and end a model build still running (at shutdown, before
        the node goes).
        """
        if not self._input.stop():
            self.get_logger().warning("needle_state input thread did not stop")
        super().close()

    def destroy_node(self):
        self.close()
        return super().destroy_node()

    def _health(self, now_s):
        """Diagnostics: the needle_state input (rate on its stamps), the model and the cell."""
        with self._lock:
            setup, dropped, rate = self._setup, self._dropped, self._rate
            cell = setup.cell
            # stamps (stage clock) against the node clock: the same clock on one host or
            # under use_sim_time
            inputs = rate.status(f"{topics.NEEDLE_STATE.name} in", now_s)
            inputs.add("dropped_samples", dropped)
            inputs.add("input_thread", "running" if self._input.running else "stopped")
            if self._input.failures:
                inputs.add("failed_batches", self._input.failures)
                inputs.worsen(health.ERROR, f"needle states not processed: {self._input.error}")
            elif not self._input.running:
                inputs.worsen(health.ERROR, "needle_state input thread not running")
            model = health.Status("model")
            model.add("master_curve", getattr(setup.model, "master_curve_state", "n/a"))
            model.add("formulation", getattr(setup.model, "formulation", "n/a"))
            model.add("cell_punctured", bool(cell.punctured))
        if dropped:
            inputs.worsen(health.WARN, f"{dropped} needle states dropped (bad values)")
        return [inputs, model]

    def _check_rate(self, t_s, rate_Hz, window=1000):
        """
        The chain's filters assume one needle state every 1 / sample_rate_Hz: say so if the
        stream's mean interval over a window is off by more than 10 %.
        """
        w = self._rate_window
        if w[0] is not None and t_s > w[0]:
            w[1] += 1
            w[2] += t_s - w[0]
        w[0] = t_s
        if w[1] >= window:
            mean_dt, w[1], w[2] = w[2] / w[1], 0, 0.0
            if abs(mean_dt * rate_Hz - 1.0) > 0.1:
                self.get_logger().warning(
                    f"needle states arrive every {mean_dt * 1e3:.3f} ms on average but the sensor "
                    f"chain is designed for sample_rate_Hz = {rate_Hz:g}: filter times are off")

    def _on_reset(self, request, response):
        with self._lock:
            was = self._setup.cell.punctured
            self._setup.cell.reset()
        response.success = True
        response.message = "new intact cell" + (" (the previous one was punctured)" if was else "")
        return response


def main(args=None) -> int:
    return run_node(SensorNode, "sensor_node", args)


if __name__ == "__main__":
    sys.exit(main())
