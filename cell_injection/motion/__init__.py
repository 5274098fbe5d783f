"""
Motion layer: kinematics of the XYZ micro-positioning stage (pure Python, no ROS).

API (SI units; vectors are (x, y, z) in stage coordinates, the needle pierces towards -z)::

    from cell_injection.motion import StageLimits, StageSimulator, Profile, Motion, MoveRejected

    limits = StageLimits(lower_m=(-0.015,) * 3, upper_m=(0.015,) * 3,    # travel per axis
                         max_velocity_m_s=5e-3, max_acceleration_m_s2=5e-2,
                         encoder_resolution_m=0.25e-6)                    # reported-position step
    stage = StageSimulator(limits, position_m=(0.0, 0.0, 2e-3))          # default: box centre
    plan = stage.start_move(target_m, Profile.CONSTANT_VELOCITY,
                            velocity_m_s=1e-4, acceleration_m_s2=1e-2, stop_at_target=True)
    s = stage.step(1e-3)        # StageSample: time_s, position_m (encoder), true_position_m,
                                # velocity_m_s, acceleration_m_s2, motion, move_id, moving
    t, s, v = SCurve(3e-3, 40e-3, 0.75).sampled(900e-6)                 # motion.planning
    stage.start_move(target_m, Profile.TRAJECTORY, trajectory=(t, s, v))  # a sampled trajectory
    stage.stop()                # emergency brake at max_acceleration_m_s2
    stage.sample(); stage.remaining_m(); stage.advance_to(t); stage.braking_distance_m()
    plan.state(t) -> (position, velocity, acceleration, motion); plan.duration_s; plan.t_end_s

- ``start_move`` raises :class:`MoveRejected` (a ``ParameterError`` naming the parameter and
  unit) when the target is out of travel, velocity/acceleration exceed the limits, the profile is
  infeasible (e.g. a constant-velocity move too short to reach its velocity). A rejected move
  leaves the current motion untouched.
- ``Profile.TRAJECTORY``: samples (time, path position, path speed) from rest where the stage is
  to rest at the target, executed as the Hermite cubic through them
  (:class:`~.profiles.SampledPath`), refused naming the limit when a piece breaks the velocity,
  acceleration or jerk limit (``max_jerk_m_s3``) or leaves the straight path.
- A new move while one runs replaces it, starting from the current velocity; if the stage moves
  along another direction (e.g. a retract right after a stop), it first brakes to rest at
  ``max_acceleration_m_s2`` and the new move starts from the rest point.
- Kinematics are exact piecewise polynomials (:mod:`.profiles`): ``step`` only moves the clock,
  so any step size gives the same states at the same times. ``Motion`` codes equal
  ``NeedleState.MOTION_*``; ``Profile`` values equal ``MoveStage.Goal.PROFILE_*``.
"""

from .limits import AXES, MoveRejected, StageLimits
from .profiles import Motion, MovePlan, Profile, SampledPath, Segment, plan_brake, plan_path
from .stage import StageSample, StageSimulator

__all__ = ["AXES", "Motion", "MovePlan", "MoveRejected", "Profile", "SampledPath", "Segment",
           "StageLimits", "StageSample", "StageSimulator", "plan_brake", "plan_path"]
