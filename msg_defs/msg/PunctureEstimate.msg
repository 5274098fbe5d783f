# The live estimate of the coming puncture (cell_injection.analysis.live), published by the
# supervisor during a run. SI units throughout; the stage frame (the needle pierces towards -z).
# The header stamp is that of the last force sample the estimate uses.
# Numbers only when status is "ok"; otherwise every number is NaN and message says why
# ("no contact yet": the force shows no contact; "not determined yet": the record does not
# determine the puncture yet).

std_msgs/Header header
string status                          # "ok", "no contact yet" or "not determined yet"
string message                         # why there are no numbers (empty when ok)
uint32 samples                         # force samples used
float64 c1_pa                          # elastic coefficient C1 now [Pa]
float64 c1_low_pa                      # its 95 % interval [Pa]
float64 c1_high_pa
float64 contact_position_m             # needle z at contact [m]
float64 contact_low_m                  # its 95 % interval [m]
float64 contact_high_m
float64 deformation_m                  # cell deformation now [m]
float64 puncture_deformation_m         # predicted deformation at puncture [m]
float64 puncture_deformation_low_m     # its 95 % interval [m]
float64 puncture_deformation_high_m
float64 puncture_force_n               # predicted force at puncture [N]
float64 puncture_force_low_n           # its 95 % interval [N]
float64 puncture_force_high_n
float64 puncture_position_m            # predicted needle z at puncture [m]
float64 puncture_position_low_m        # its 95 % interval [m]
float64 puncture_position_high_m
float64 puncture_probability           # probability that the needle has passed the puncture
