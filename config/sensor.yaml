# Parameters of the sensor_node (generated from cell_injection/nodes/sensor_parameters.py
# by defaults_yaml(); a test checks that this file matches the tables).
# keyed /**/<node>: applies under any namespace (-r __ns:=/rig1, the launch file)
/**/sensor_node:
  ros__parameters:
    # radius r0 of the undeformed spherical cell [um]; in (0, 100000] um
    cell_radius_um: 500.0
    # membrane thickness h (< r0) [um]; in (0, 10000] um
    membrane_thickness_um: 3.0
    # radius rho0 of the flat needle tip (< r0) [um]; in (0, 10000] um
    tip_radius_um: 50.0
    # membrane strain-energy law, Eq. (24); one of: mooney-rivlin, neo-hookean
    law: "mooney-rivlin"
    # C2 / C1 of the Mooney-Rivlin law (ignored for neo-hookean); in [0, 10]
    alpha: 0.2
    # C1(v, a) of Eq. (27): a preset of the paper, 'constant' (c1_Pa, rate-independent) or 'custom' (the coefficients k0 ... g2); one of: zebrafish, simulation, constant, custom
    rate_law: "zebrafish"
    # elastic coefficient C1 when rate_law is 'constant' [Pa]; in (0, 1e+10] Pa
    c1_Pa: 62400.0
    # static stiffness k0 of Eq. (27) when rate_law is 'custom' (default: the zebrafish value) [MPa]; in [-1e+06, 1e+06] MPa
    k0: 0.0624
    # k1 (linear in v) of Eq. (27) when rate_law is 'custom' (default: the zebrafish value) [MPa s/mm]; in [-1e+06, 1e+06] MPa s/mm
    k1: 0.0359
    # k2 (quadratic in v) of Eq. (27) when rate_law is 'custom' (default: the zebrafish value) [MPa s^2/mm^2]; in [-1e+06, 1e+06] MPa s^2/mm^2
    k2: 0.0917
    # g0 of Eq. (27) when rate_law is 'custom' (default: the zebrafish value); in [-1e+06, 1e+06]
    g0: 0.6068
    # g1 of Eq. (27) when rate_law is 'custom' (default: the zebrafish value); in [-1e+06, 1e+06]
    g1: 2.5358
    # g2 (acceleration) of Eq. (27) when rate_law is 'custom' (default: the zebrafish value) [s^2/mm]; in [-1e+06, 1e+06] s^2/mm
    g2: 3.3214
    # which mathematical problem is solved: the paper's ODEs or an energy minimum (plain, or with the tension-field relaxation where the membrane wrinkles); one of: paper, energy, tension-field
    formulation: "tension-field"
    # stage z of the top of the cell, where the needle first touches it (the needle pierces towards -z) [m]; in [-1, 1] m
    cell_top_z_m: 0.0
    # strength of the membrane (the largest stress it bears before it breaks) when its C1 is strength_reference_c1_Pa (a sensor-node parameter); 0: the default calibration (the zebrafish preset breaks at 220 um when injected at 1 mm/s), replaced by its value at start-up [Pa]; in [0, 1e+12] Pa
    critical_stress_Pa: 0.0
    # the strength follows the rate-dependent stiffness as (C1 / strength_reference_c1_Pa) to this power: 0 a fixed critical stress, 1 a fixed critical stretch; in between a faster injection breaks at a smaller deformation and a larger force (the paper's Fig. 11); in [0, 2]
    strength_rate_exponent: 0.3
    # the C1 at which the strength is critical_stress_Pa; 0: the zebrafish preset's C1 at 1 mm/s, replaced by its value at start-up [Pa]; in [0, 1e+12] Pa
    strength_reference_c1_Pa: 0.0
    # residual force after breakage, as a fraction of the force at breakage; in [0, 1]
    post_puncture_force_fraction: 0.1
    # time constant of the force drop after breakage [s]; in [0, 10] s
    relaxation_time_s: 0.005
    # calibrated sensitivity (paper: 0.0102 mN/mV) [N/V]; in (0, 1e+06] N/V
    sensitivity_N_per_V: 0.0102
    # charge-amplifier decay time constant (first-order high-pass) [s]; in (0, 1e+09] s
    amplifier_time_constant_s: 10.0
    # white noise on the amplifier output (1 mV: about 2 uN rms after the low-pass) [V]; in [0, 100] V
    noise_std_V: 0.001
    # Butterworth low-pass cut-off (paper: 20 Hz) [Hz]; in (0, 1e+06] Hz
    lowpass_cutoff_Hz: 20.0
    # Butterworth low-pass order; in [1, 8]
    lowpass_order: 2
    # rate of the needle states the chain is stepped with (the stage's publish_rate_Hz) [Hz]; in (0, 1e+06] Hz
    sample_rate_Hz: 1000.0
    # noise seed; -1: fresh entropy, replaced at start-up by the seed drawn; in [-1, 2147483647]
    seed: -1
    # frame_id of the published injection_force headers
    frame_id: "needle"
