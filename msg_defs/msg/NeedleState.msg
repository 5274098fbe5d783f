# State of the needle tip, as published by the motion stage. SI units throughout.
# Frame: stage coordinates; the injection axis is z, and the needle pierces by moving towards -z.

uint8 MOTION_IDLE=0                   # at rest
uint8 MOTION_CONSTANT_VELOCITY=1      # cruising at the commanded velocity
uint8 MOTION_CONSTANT_ACCELERATION=2  # accelerating at the commanded acceleration
uint8 MOTION_RAMP=3                   # accelerating or braking to/from a cruise velocity
uint8 MOTION_STOPPING=4               # emergency or end-of-move braking

std_msgs/Header header
geometry_msgs/Point position_m            # needle tip position [m]
geometry_msgs/Vector3 velocity_m_s        # [m/s]
geometry_msgs/Vector3 acceleration_m_s2   # [m/s^2]
uint8 motion                              # one of MOTION_*
uint32 move_id                            # id of the move being executed (0: none)
