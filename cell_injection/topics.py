"""
The ROS graph of the package: topic names, message types and QoS, in one place (no ROS).

Nodes, the simulated-time runner, the log reader and the demo import these names; nothing else
spells a topic or a type.  Names are relative (the nodes resolve them in their namespace) except
``/diagnostics``, ``/tf`` and ``/tf_static``, which are global by ROS convention.  A log names its
channels ``"/" + name`` (:attr:`Topic.log_name`).

Measurement and simulation are separate topics, so that a real rig replaces the simulated stage
and sensor without code changes: a stage driver publishes ``needle_state``, a force-sensor
driver ``injection_force`` as ``geometry_msgs/WrenchStamped`` (what force/torque drivers
publish); only the simulation publishes ``simulation_truth``, and nothing downstream needs it
(the analysis reads it, when present, only to report its errors against the truth).

QoS (:class:`Qos`): the 1 kHz streams are *offered* reliable with a depth of 1000 samples
(1 s: a recorder stalled by a loaded machine for up to a second still loses no sample).  A reliable
offer matches both reliable and best-effort subscriptions, so a viewer or
plot may subscribe with the sensor-data profile (best effort, depth 5: :data:`SENSOR_DATA`)
while the sensor and the supervisor, which record every sample, subscribe reliable (measured
with benchmarks/ros_stream_qos.py: best effort lost 9 % of a 1 kHz stream on loopback under
load, reliable none).
"""

from __future__ import annotations

from dataclasses import dataclass

RELIABLE, BEST_EFFORT = "reliable", "best_effort"
VOLATILE, TRANSIENT_LOCAL = "volatile", "transient_local"


@dataclass(frozen=True)
class Qos:
    """A QoS profile as plain values (history is always keep-last ``depth``)."""

    depth: int
    reliability: str = RELIABLE
    durability: str = VOLATILE


#: ROS's sensor-data profile (rmw_qos_profile_sensor_data): for viewers of the 1 kHz streams.
SENSOR_DATA = Qos(depth=5, reliability=BEST_EFFORT)
#: what the 1 kHz streams are offered with and what recording subscribers request
STREAM = Qos(depth=1000)
#: the deadman's heartbeat (``<stage>/heartbeat``, std_msgs/Header): best effort, keep the last
#: few: a late heartbeat is worth nothing, and a lost one must not hold back the next (a reliable
#: reader delivers in order, so it waits for the repair); a best-effort subscription matches a
#: reliable publisher too
HEARTBEAT = Qos(depth=5, reliability=BEST_EFFORT)
#: /tf_static: latched, so a late subscriber still gets the frames
LATCHED = Qos(depth=1, durability=TRANSIENT_LOCAL)


@dataclass(frozen=True)
class Topic:
    name: str
    type_name: str           # pkg/msg/Type
    qos: Qos
    rate_Hz: float = 0.0     # nominal rate (0: on change)

    @property
    def log_name(self) -> str:
        """The channel name in a log."""
        return self.name if self.name.startswith("/") else "/" + self.name


NEEDLE_STATE = Topic("needle_state", "cell_injection_msgs/msg/NeedleState", STREAM, 1000.0)
INJECTION_FORCE = Topic("injection_force", "geometry_msgs/msg/WrenchStamped", STREAM, 1000.0)
SIMULATION_TRUTH = Topic("simulation_truth", "cell_injection_msgs/msg/SimulationTruth", STREAM,
                         1000.0)
SUPERVISOR_STATUS = Topic("supervisor_status", "cell_injection_msgs/msg/SupervisorStatus",
                          Qos(depth=50))
#: the supervisor's live estimate of the coming puncture, one per estimate_rate_Hz of samples
PUNCTURE_ESTIMATE = Topic("puncture_estimate", "cell_injection_msgs/msg/PunctureEstimate",
                          Qos(depth=50), 50.0)
DIAGNOSTICS = Topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", Qos(depth=10), 1.0)
TF_STATIC = Topic("/tf_static", "tf2_msgs/msg/TFMessage", LATCHED)
TF = Topic("/tf", "tf2_msgs/msg/TFMessage", Qos(depth=100), 50.0)
CELL_MARKERS = Topic("cell_markers", "visualization_msgs/msg/MarkerArray", Qos(depth=2), 15.0)

#: what the supervisor records (and the simulated runner writes), in this order
RECORDED = (NEEDLE_STATE, INJECTION_FORCE, SIMULATION_TRUTH, SUPERVISOR_STATUS,
            PUNCTURE_ESTIMATE)

#: frames: "world" is the lab; "stage" the stage's fixed coordinate frame (injection axis z, the
#: needle pierces towards -z; world -> stage on /tf_static); "needle" is parallel to it with its
#: origin at the needle tip (stage -> needle on /tf).  A force sample's wrench is the force the
#: cell exerts on the needle, in "needle": +z while pressing.
WORLD_FRAME, STAGE_FRAME, NEEDLE_FRAME = "world", "stage", "needle"
