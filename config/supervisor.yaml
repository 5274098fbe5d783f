# Parameters of the supervisor_node (generated from cell_injection/supervision/parameters.py
# by defaults_yaml(); a test checks that this file matches the tables).
# keyed /**/<node>: applies under any namespace (-r __ns:=/rig1, the launch file)
/**/supervisor_node:
  ros__parameters:
    # z of the top of the cell as expected from the set-up (the fast approach stops above it) [m]; in [-0.1, 0.1] m
    expected_cell_top_z_m: 0.0
    # standard deviation of expected_cell_top_z_m: how well the set-up (the microscope) knows the cell top [m]; in [0, 0.001] m
    cell_top_std_m: 5.0e-06
    # height above the expected cell top where the fast approach ends (at rest) and the one constant-velocity or constant-acceleration pierce move starts [m]; in [1e-06, 0.01] m
    standoff_m: 0.0001
    # the cell may be touched from this many cell_top_std_m above the expected cell top: the run's label (constant velocity or acceleration) is checked from there to the puncture; in [0, 100]
    contact_window_k_sigma: 5.0
    # safety: how far below the expected cell top the pierce may go without a detected contact or puncture (else the run aborts); beyond the deepest puncture (the zebrafish model's reach is 400 um) plus the travel during the detection's delay [m]; in [0, 0.01] m
    search_depth_m: 0.0005
    # z of the dish plane the cell lies on (default: the default cell, top at 0, 1 mm high); no move aims below it, and the search and pierce depths must end above it [m]; in [-0.1, 0.1] m
    dish_z_m: -0.001
    # cruise speed of the fast approach [m/s]; in [1e-06, 0.05] m/s
    approach_velocity_m_s: 0.002
    # acceleration of the fast approach and of the retract [m/s^2]; in [1e-06, 10] m/s^2
    approach_acceleration_m_s2: 0.02
    # force samples needed during the approach before the baseline and noise are trusted; in [2, 100000]
    baseline_min_samples: 50
    # contact when the force rises above the baseline by this many noise standard deviations; in [0.5, 1000]
    contact_k_sigma: 5.0
    # smallest rise above the baseline that counts as contact (guards a noise-free signal) [N]; in [0, 1] N
    contact_force_floor_N: 1.0e-06
    # consecutive samples above the contact threshold needed to declare contact; in [1, 10000]
    contact_samples: 5
    # the paper's two injection modes: constant velocity or constant acceleration; one of: velocity, acceleration
    pierce_mode: "velocity"
    # commanded pierce velocity (velocity mode) [m/s]; in [1e-06, 0.05] m/s
    pierce_velocity_m_s: 0.001
    # speed cap of the pierce in acceleration mode [m/s]; in [1e-06, 0.05] m/s
    pierce_max_velocity_m_s: 0.005
    # commanded pierce acceleration (acceleration mode) [m/s^2]; in [1e-06, 10] m/s^2
    pierce_acceleration_m_s2: 0.002
    # acceleration from rest at the standoff to the pierce velocity (velocity mode); the ramp must end above the contact window [m/s^2]; in [1e-06, 100] m/s^2
    pierce_ramp_acceleration_m_s2: 0.05
    # safety (pierce overrun): depth below the online contact at which the run aborts without a puncture; the pierce move ends search_depth_m + max_pierce_depth_m below the expected cell top (never below dish_z_m); must be smaller than the cell's height (expected_cell_top_z_m - dish_z_m) [m]; in [1e-06, 0.01] m
    max_pierce_depth_m: 0.00035
    # relative tolerance of the run's label over the contact interval: the logged velocity (velocity mode) or acceleration (acceleration mode) against the commanded one; in [1e-06, 0.5]
    label_tolerance: 0.01
    # puncture when the force above the baseline falls below this fraction of its running peak; in [0.01, 0.99]
    puncture_drop_fraction: 0.5
    # smallest force peak above the baseline that a drop can count as a puncture from [N]; in [0, 1] N
    puncture_min_peak_N: 5.0e-06
    # the peak a drop counts from must also rise this many baseline noise deviations above the baseline (a noise excursion that crossed the contact threshold is not a loaded membrane); in [0, 1000]
    puncture_min_peak_k_sigma: 10.0
    # the drop from the running peak must also exceed this many baseline noise deviations (a small early peak is not mistaken for a breakage by a noise dip); in [0, 1000]
    puncture_drop_k_sigma: 6.0
    # consecutive samples below the drop threshold needed to declare a puncture; in [1, 10000]
    puncture_samples: 3
    # stop the advance as soon as the live estimate says the tip has passed the predicted puncture with early_stop_probability and the force has fallen from its peak by early_stop_drop_k_sigma noise deviations (before the full drop above)
    early_stop: false
    # probability that the tip has passed the predicted puncture needed for an early stop; in [0.5, 0.999999]
    early_stop_probability: 0.99
    # an early stop needs the force this many baseline noise deviations below its running peak; in [0, 1000]
    early_stop_drop_k_sigma: 3.0
    # the retract (normal or after an abort) goes to this height above the expected cell top [m]; in [1e-06, 0.03] m
    retract_height_m: 0.001
    # cruise speed of the retract [m/s]; in [1e-06, 0.05] m/s
    retract_velocity_m_s: 0.002
    # safety limit: abort and retract when the force exceeds it [N]; in [1e-09, 10] N
    max_force_N: 0.005
    # abort and retract ("force signal lost") when no force sample arrived for this long while near the cell [s]; in [0.001, 60] s
    force_timeout_s: 0.1
    # abort ("needle state lost") when no needle state arrived for this long during a run [s]; in [0.001, 60] s
    needle_timeout_s: 0.1
    # abort ("inputs late") when a needle state or force sample judged during a run was taken longer ago than this (its header stamp against the node clock: a supervisor that falls behind its 1 kHz streams would judge the past); the heartbeat pauses too, so the stage brakes on its deadman [s]; in [0.001, 60] s
    max_input_age_s: 1.0
    # abort when the stage has not accepted a move within this time [s]; in [0.001, 60] s
    move_response_timeout_s: 2.0
    # start a run as soon as the needle state, the force and the stage action server are all there
    autostart: false
    # directory of the logs, a rosbag2 bag folder per run (created if missing)
    log_dir: "injection_logs"
    # bag folder of the next run (empty: injection_<UTC time>; a .mcap suffix is dropped)
    log_name: ""
    # keep logging this long after the run ends, then close the log [s]; in [0, 60] s
    log_tail_s: 0.3
    # rate of the periodic status (it is also sent on every phase change) [Hz]; in [0.1, 1000] Hz
    status_rate_Hz: 10.0
    # rate of the timeout checks [Hz]; in [1, 10000] Hz
    tick_rate_Hz: 200.0
    # rate at which the node takes every needle state and force sample that arrived (in order; one executor wake per batch instead of one per sample of the 1 kHz streams) [Hz]; in [10, 10000] Hz
    input_rate_Hz: 500.0
    # rate of the live puncture estimate on puncture_estimate, in the time of the force samples (0: no estimate) [Hz]; in [0, 1000] Hz
    estimate_rate_Hz: 50.0
    # name of the stage's MoveStage action
    stage_action: "move_stage"
    # the stage's emergency-stop Trigger service (relative names resolve in the supervisor's namespace, as every name of the graph)
    stage_stop_service: "stage_node/stop"
    # std_msgs/String topic where the stage explains a rejected goal
    stage_rejection_topic: "stage_node/move_rejected"
    # std_msgs/Header topic renewing the stage's deadman lease
    stage_heartbeat_topic: "stage_node/heartbeat"
    # rate of the heartbeat to the stage (its lease is at most 0.1 s; 20 Hz at the least) [Hz]; in [20, 1000] Hz
    heartbeat_rate_Hz: 50.0
    # comma-separated nodes whose parameters go into the log's metadata (record name: the node name without its _node suffix)
    peer_nodes: "stage_node,sensor_node,model_node"
    # how long to wait for a peer's parameters [s]; in [0.01, 60] s
    peer_timeout_s: 2.0
    # JSON object of further metadata records ({record: {parameter: value}})
    extra_metadata_json: ""
    # subscribe to needle_state and injection_force best effort (match a best-effort publisher)
    best_effort_inputs: false
