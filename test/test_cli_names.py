"""
Every quantity flag of the command line is the name of its parameter-table row.

The flag of a quantity a node table holds (model, sensor, stage, supervisor) is the row's name
with dashes, the unit suffix free to change at the edge (``--cell-radius-um`` for
``cell_radius_um``, ``--c1-kpa`` for ``c1_Pa``, ``--pierce-velocity-mm-s`` for
``pierce_velocity_m_s``) but not its dimension.  Every other option is listed below with what it
is, so that a new flag is either a table's name or says why it is not one; the bare tails once
used for table quantities (``--radius-um`` beside ``cell_radius_um`` and ``tip_radius_um``) are
gone.
"""

import argparse

import pytest

from cell_injection.cli import build_parser
from cell_injection.motion import parameters as stage_table
from cell_injection.nodes import model_parameters, sensor_parameters
from cell_injection.supervision import parameters as supervisor_table

TABLES = {"model": model_parameters.TABLE, "sensor": sensor_parameters.TABLE,
          "stage": stage_table.TABLE, "supervisor": supervisor_table.NODE_TABLE}

#: unit suffixes (of names and flags, lower case) and their dimension
DIMENSIONS = {"n_per_v": "N/V", "mm_s2": "m/s^2", "m_s2": "m/s^2", "m_s3": "m/s^3",
              "um_s": "m/s", "mm_s": "m/s", "m_s": "m/s", "um": "m", "mm": "m", "m": "m",
              "hz": "1/s", "s": "s", "kpa": "Pa", "mpa": "Pa", "pa": "Pa", "un": "N", "mn": "N",
              "n": "N", "mv": "V", "v": "V"}

#: (subcommand, flag) -> what the option is, for every option that is no table row
NOT_A_TABLE_ROW = {
    ("predict", "--velocity-mm-s"): "the state asked for: PredictState's velocity_m_s",
    ("predict", "--acceleration-mm-s2"): "the state asked for: PredictState's acceleration_m_s2",
    ("predict", "--deformation-um"): "the state asked for: PredictState's deformation_m",
    ("predict", "--psi-b"): "the state asked for: PredictState's psi_b_rad",
    ("predict", "--fields"): "output: the meridian distributions",
    ("predict", "--json"): "output format",
    ("curve", "--velocity-mm-s"): "the states asked for: PredictState's velocity_m_s",
    ("curve", "--acceleration-mm-s2"): "the states asked for: PredictState's acceleration_m_s2",
    ("curve", "--min-deformation-um"): "the table's first deformation",
    ("curve", "--max-deformation-um"): "the table's last deformation",
    ("curve", "--points"): "rows of the table",
    ("curve", "--output"): "output file",
    ("curve", "--plot"): "output figure",
    ("demo", "--json"): "output format",
    ("demo", "--namespace"): "ROS namespace of the nodes",
    ("demo", "--domain-id"): "ROS_DOMAIN_ID of the nodes",
    ("demo", "--timeout-s"): "how long the demo may take",
    ("demo", "--node-param"): "any table row of any node, by its own name",
    ("analyze", "--csv"): "input files",
    ("analyze", "--json"): "output format",
    ("analyze", "--output"): "output file",
    ("analyze", "--plot-dir"): "output figures",
    ("analyze", "--acceleration-threshold-mm-s2"):
        "AnalysisOptions: which runs count as accelerated",
    ("analyze", "--initial-law"): "AnalysisOptions: the fit's starting rate law",
    ("analyze", "--contact-prior-um"): "AnalysisOptions: a prior on the contact point",
    ("analyze", "--contact-prior-file"): "AnalysisOptions: per-run priors",
    ("analyze", "--no-logged-prior"): "AnalysisOptions: ignore the log's cell_top_std_m",
    ("analyze", "--no-anchor"): "AnalysisOptions: fit g0 freely",
    ("analyze", "--quiet"): "no progress",
    ("campaign", "--out"): "output directory",
    ("campaign", "--design"): "plan instead of simulating",
    ("campaign", "--velocities-mm-s"): "the campaign's pierce_velocity_m_s settings",
    ("campaign", "--accelerations-mm-s2"): "the campaign's pierce_acceleration_m_s2 settings",
    ("campaign", "--runs-per-setting"): "CampaignSpec: embryos per setting",
    ("campaign", "--k"): "the model table's k0, k1, k2 at once",
    ("campaign", "--g"): "the model table's g0, g1, g2 at once",
    ("campaign", "--cell-radius-std-um"): "CampaignSpec: the population's spread of cell_radius",
    ("campaign", "--cell-radius-step-um"): "CampaignSpec: cell_radius rounded to this step",
    ("campaign", "--c1-factor-std"): "CampaignSpec: the population's spread of C1",
    ("campaign", "--workers"): "processes",
    ("campaign", "--quiet"): "no progress",
    ("demo", "--plan"): "pierce_mode 'planned' with the plan's speed, acceleration and jerk",
    ("plan", "--contact-margin-um"): "planning: how much earlier the contact may come",
    ("plan", "--mode-frequency-hz"): "planning: the end effector's mode",
    ("plan", "--mode-damping"): "planning: the end effector's mode",
    ("plan", "--max-vibration-um"): "planning: bound on the vibration",
    ("plan", "--no-acceleration-in-rate-law"): "planning: the ramp's acceleration",
    ("plan", "--json"): "output format",
    ("plan", "--plot"): "output figure",
    ("plan", "--csv"): "output file",
    ("design", "--precision"): "the precision wanted",
    ("design", "--k"): "the model table's k0, k1, k2 at once",
    ("design", "--g"): "the model table's g0, g1, g2 at once",
    ("design", "--pilot"): "input report",
    ("design", "--deformation-um"): "Protocol: the deformation at the puncture",
    ("design", "--noise-white-un"): "Protocol: the white force noise (noise_std_V times the "
                                    "sensitivity)",
    ("design", "--c1-factor-std"): "the population's spread of C1 (as campaign's)",
    ("design", "--velocities-mm-s"): "candidate pierce_velocity_m_s settings (as campaign's)",
    ("design", "--accelerations-mm-s2"): "candidate pierce_acceleration_m_s2 settings",
    ("design", "--max-runs"): "the run budget",
    ("design", "--json"): "output format",
    ("log recover", "--json"): "output format",
}


def _split(name: str):
    """(stem, unit suffix) of a name or flag, lower case; the suffix empty if it has none."""
    name = name.lower().replace("-", "_")
    for unit in DIMENSIONS:
        if name.endswith("_" + unit):
            return name[:-len(unit) - 1], unit
    return name, ""


def _rows():
    """stem -> [(table, row name, unit suffix)]."""
    out = {}
    for table, t in TABLES.items():
        for row in t.rows:
            stem, unit = _split(row.name)
            out.setdefault(stem, []).append((table, row.name, unit))
    return out


_NOT_OPTIONS = (argparse._HelpAction, argparse._VersionAction)


def _options(parser, prefix=""):
    """(subcommand path, long flag) of every option of every subcommand."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _options(sub, f"{prefix} {name}".strip())
        elif action.option_strings and not isinstance(action, _NOT_OPTIONS):
            yield prefix, [o for o in action.option_strings if o.startswith("--")][0]


def test_every_quantity_flag_is_its_table_row_name():
    rows = _rows()
    options = list(_options(build_parser()))
    assert len(options) > 80, "the parsers were not walked"
    unexplained, wrong_unit = [], []
    for command, flag in options:
        stem, unit = _split(flag[2:])
        if (command, flag) in NOT_A_TABLE_ROW:
            assert stem not in rows, f"{command} {flag} is a table row ({rows[stem]})"
            continue
        if stem not in rows:
            unexplained.append(f"{command} {flag}")
            continue
        if unit and all(DIMENSIONS[unit] != DIMENSIONS.get(u) for _, _, u in rows[stem]):
            wrong_unit.append(f"{command} {flag} against {rows[stem]}")
    assert not unexplained, ("flags that are no table row's name (rename them after the row, "
                             f"or say in NOT_A_TABLE_ROW what they are): {unexplained}")
    assert not wrong_unit, f"flags whose unit is not their row's dimension: {wrong_unit}"
    # the bare tails of a table name that the flags once used for a table's quantity
    synonyms = {"radius", "thickness", "amplifier_tau", "prior", "population_sd", "speeds",
                "tip", "radius_std", "radius_step"}
    assert not [o for o in options if _split(o[1][2:])[0] in synonyms]
    stale = set(NOT_A_TABLE_ROW) - set(options)
    assert not stale, f"NOT_A_TABLE_ROW names options that no longer exist: {sorted(stale)}"


def test_a_renamed_flag_is_refused_and_the_table_name_taken():
    """The old spellings are gone (one name per quantity), the table names parse."""
    parser = build_parser()
    args = parser.parse_args(["analyze", "--cell-radius-um", "480", "--membrane-thickness-um",
                              "2.5", "--tip-radius-um", "45", "--lowpass-cutoff-hz", "25",
                              "--amplifier-time-constant-s", "8"])
    assert (args.cell_radius_um, args.membrane_thickness_um, args.tip_radius_um,
            args.lowpass_cutoff_Hz, args.amplifier_time_constant_s) == (480, 2.5, 45, 25, 8)
    for old in (["analyze", "--radius-um", "480"], ["analyze", "--thickness-um", "2"],
                ["analyze", "--amplifier-tau-s", "8"], ["demo", "--velocity-mm-s", "1"],
                ["design", "--precision", "20", "--prior-um", "5"],
                ["campaign", "--radius-std-um", "10"]):
        try:
            parser.parse_args(old)
        except SystemExit:
            continue
        raise AssertionError(f"{old} still parses")


def test_velocity_tip_radius_and_cutoff_travel_by_one_name(tmp_path):
    """
    The issue's three quantities from the edge to the log and back into the analysis: one name
    each (pierce_velocity_m_s, tip_radius_um, lowpass_cutoff_Hz), one unit conversion at an edge.
    """
    import sys
    from pathlib import Path

    import numpy as np

    from cell_injection.analysis import specs
    from cell_injection.analysis.cli import options_from_args
    from cell_injection.analysis.loaders import load_mcap
    from cell_injection.recording.reader import read_log
    from cell_injection.sensing import SensorParameters
    from cell_injection.supervision.simulate import simulate_injection

    sys.path.insert(0, str(Path(__file__).parent))
    from supervision_fakes import fake_cell

    model = {**model_parameters.defaults(), "tip_radius_um": 45.0}       # the model node's row
    log_path = tmp_path / "run"
    simulate_injection(cell=fake_cell(), pierce_velocity_m_s=0.8e-3, seed=2, log_path=log_path,
                       sensor=SensorParameters(lowpass_cutoff_Hz=25.0), model_record=model)
    log = read_log(log_path)
    # the log's records carry the table names and units
    assert log.metadata_value("supervisor", "pierce_velocity_m_s") == 0.8e-3
    assert log.metadata_value("model", "tip_radius_um") == 45.0
    assert log.metadata_value("sensor", "lowpass_cutoff_Hz") == 25.0
    # the analysis reads them by the same names (um -> m its one conversion)
    assert specs.cell_spec(log.metadata, "run").tip_radius_m == pytest.approx(45e-6, rel=1e-15)
    assert specs.chain_spec(log.metadata, 1000.0).lowpass_cutoff_Hz == 25.0
    # and measures the velocity from the logged needle states (m/s), as commanded
    run = load_mcap(log_path)
    pierce = run.velocity_m_s[run.time_s > run.phase_time("pierce") + 0.05]
    pierce = pierce[pierce < 0]
    assert np.median(pierce) == pytest.approx(-0.8e-3, rel=1e-6)
    # the command line overrides by the table names (um, Hz at the edge)
    args = build_parser().parse_args(["analyze", "--tip-radius-um", "40",
                                      "--lowpass-cutoff-hz", "30", str(log_path)])
    opts = options_from_args(args)
    assert opts.cell == {"tip_radius_m": pytest.approx(40e-6, rel=1e-15)}
    assert opts.chain == {"lowpass_cutoff_Hz": 30.0}
    overridden = specs.cell_spec(log.metadata, "run", opts.cell)
    assert overridden.tip_radius_m == opts.cell["tip_radius_m"]
