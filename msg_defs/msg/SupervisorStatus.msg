# Phase of the injection supervisor.

uint8 PHASE_IDLE=0
uint8 PHASE_APPROACH=1
uint8 PHASE_CONTACT=2
uint8 PHASE_PIERCE=3
uint8 PHASE_PUNCTURED=4
uint8 PHASE_RETRACT=5
uint8 PHASE_DONE=6
uint8 PHASE_ABORTED=7

std_msgs/Header header
uint8 phase                   # one of PHASE_*
string phase_name             # "idle", "approach", ... (lower case)
string reason                 # why the supervisor entered this phase (empty if routine)
float64 contact_position_m    # needle z at detected contact [m] (NaN until detected)
float64 puncture_position_m   # needle z at detected puncture [m] (NaN until detected)
float64 puncture_force_n      # force at detected puncture [N] (NaN until detected)
float64 peak_force_n          # largest force seen so far in this run [N]
float64 predicted_puncture_position_m # the live estimate's predicted needle z at puncture [m] (NaN: none yet)
float64 puncture_probability          # probability that the needle has passed it (NaN: none yet)
