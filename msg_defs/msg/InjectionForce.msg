# One sample of the PVDF force-sensor chain. SI units throughout.

std_msgs/Header header
float64 force_n             # calibrated force: filtered amplifier voltage x sensitivity [N]
float64 voltage_v           # raw charge-amplifier output before the low-pass filter [V]
float64 filtered_voltage_v  # amplifier output after the low-pass filter [V]
float64 true_force_n        # the model's noise-free force on the needle [N] (simulation truth)
float64 deformation_m       # the model's cell deformation at this sample [m] (0 before contact)
float64 c1_pa               # elastic coefficient C1 used by the model at this sample [Pa]
float64 max_stress_pa       # largest membrane stress in the model at this sample [Pa]
bool in_contact             # the needle touches the cell (simulation truth)
bool punctured              # the membrane has broken (simulation truth)
