# Parameters of the stage_node (generated from cell_injection/motion/parameters.py
# by defaults_yaml(); a test checks that this file matches the tables).
# keyed /**/<node>: applies under any namespace (-r __ns:=/rig1, the launch file)
/**/stage_node:
  ros__parameters:
    # rate of needle_state messages [Hz]; in [1, 10000] Hz
    publish_rate_Hz: 1000.0
    # what drives the needle_state publisher; one of: thread, timer; start-up only
    publish_mode: "thread"
    # rate of MoveStage feedback during a move [Hz]; in [1, 1000] Hz
    feedback_rate_Hz: 50.0
    # lower travel limit of each axis (x, y, z) [m]; each in [-1, 1] m
    travel_lower_m: [-0.015, -0.015, -0.015]
    # upper travel limit of each axis (x, y, z); must exceed the lower one [m]; each in [-1, 1] m
    travel_upper_m: [0.015, 0.015, 0.015]
    # position of the needle tip at start-up (inside the travel limits) [m]; each in [-1, 1] m; start-up only
    initial_position_m: [0.0, 0.0, 0.002]
    # speed limit along the path of a move [m/s]; in [1e-09, 1] m/s
    max_velocity_m_s: 0.005
    # acceleration limit; also the deceleration of an emergency stop [m/s^2]; in [1e-09, 100] m/s^2
    max_acceleration_m_s2: 0.05
    # jerk limit of a sampled trajectory (MoveStage PROFILE_TRAJECTORY; the other profiles are constant-acceleration segments) [m/s^3]; in [1e-06, 1e+06] m/s^3
    max_jerk_m_s3: 2.0
    # step of the reported position (the stage's positioning accuracy) [m]; in [1e-12, 0.001] m
    encoder_resolution_m: 2.5e-07
    # hard floor: z of the dish plane the cell lies on (cell top minus the cell diameter); no move, stop or lease brake takes the tip below it [m]; in [-1, 1] m
    dish_z_m: -0.001
    # deadman lease of every move: the commanding client renews it on ~/heartbeat; when no heartbeat came for this long the stage brakes to rest at max_acceleration_m_s2 [s]; in [0.005, 0.1] s
    lease_s: 0.1
    # frame_id of the published needle_state
    frame_id: "stage"
