"""The ``cell-injection`` command: version, help, closed pipes, output folders, bounds, units."""

import argparse
import io
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cell_injection import __version__, cli

REPO = Path(__file__).resolve().parents[1]


def run_cli(*args, **kw):
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "cell_injection.cli", *args], env=env,
                          capture_output=True, text=True, timeout=300, **kw)


def test_version_is_the_package_version(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"cell-injection {__version__}"
    assert f'version="{__version__}"' in (REPO / "setup.py").read_text()
    assert f"<version>{__version__}</version>" in (REPO / "package.xml").read_text()


def _parsers(parser, path=("cell-injection",)):
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _parsers(sub, path + (name,))


def test_every_option_of_every_command_has_help_text():
    missing = []
    for path, parser in _parsers(cli.build_parser()):
        for action in parser._actions:
            if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
                continue
            if not (action.help or "").strip():
                missing.append(
                    " ".join(path) + " " + "/".join(action.option_strings or [action.dest])
                )
    assert not missing, missing


def test_a_closed_pipe_ends_quietly():
    # 20000 rows (about 1 MB) overflow any pipe buffer: the writer meets the closed pipe
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "cell_injection.cli",
            "curve",
            "--points",
            "20000",
            "--rate-law",
            "simulation",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=dict(os.environ, PYTHONPATH=str(REPO)),
    )
    first = p.stdout.readline()
    p.stdout.close()                             # what `| head -1` does
    err = p.stderr.read().decode()
    p.wait(timeout=300)
    assert first.startswith(b"deformation_m,")
    assert "Traceback" not in err and "BrokenPipe" not in err, err
    assert p.returncode == 141


@pytest.mark.parametrize("args, name", [
    (["curve", "-o", "{missing}/curve.csv"], "output"),
    (["curve", "--plot", "{missing}/fig.png"], "plot"),
    (["analyze", "x", "--output", "{missing}/report.json"], "output"),
    (["analyze", "x", "--plot-dir", "{missing}/deeper/figs"], "plot_dir"),
])
def test_an_output_into_a_missing_folder_is_a_clear_error(tmp_path, capsys, args, name):
    missing = tmp_path / "no_such_folder"
    assert cli.main([a.format(missing=missing) for a in args]) == 2
    err = capsys.readouterr().err
    assert f"invalid {name}" in err and "does not exist" in err and str(missing) in err


def test_curve_points_are_bounded(capsys):
    assert cli.main(["curve", "--points", "100000000"]) == 2
    err = capsys.readouterr().err
    assert "invalid points" in err and "[2, 100000]" in err
    assert cli.main(["curve", "--points", "1"]) == 2


def test_analyze_speaks_one_unit_and_keeps_whole_file_names(tmp_path, capsys):
    from supervision_fakes import fake_cell
    from test_analysis_supervisor_log import stand_in_curve

    from cell_injection.analysis.campaign import AnalysisOptions, analyze
    from cell_injection.analysis.cli import _summary
    from cell_injection.analysis.curves import CurveCache
    from cell_injection.analysis.loaders import load_mcap
    from cell_injection.analysis.report import report
    from cell_injection.mechanics.rate_law import ZEBRAFISH
    from cell_injection.supervision.simulate import simulate_injection

    folder = tmp_path / ("a_rather_long_bag_folder_name_for_the_constant_velocity_run_at_1_mm_s")
    simulate_injection(cell=fake_cell(), pierce_velocity_m_s=1e-3, seed=3, log_path=folder)
    progress = io.StringIO()
    opts = AnalysisOptions(cell={"tip_radius_m": 50e-6}, initial_law=ZEBRAFISH, max_iterations=1)
    c = analyze([(str(folder), lambda: load_mcap(folder))], opts,
                curves=CurveCache(stand_in_curve), progress=progress)
    table = io.StringIO()
    _summary(c, table)
    (row,) = [line for line in table.getvalue().splitlines() if line.startswith(str(folder))]
    c1_kpa = row[len(str(folder)):].split()[1]
    # stderr's last word on the run, the table and the JSON report give the same C1
    last = [line for line in progress.getvalue().splitlines() if str(folder) in line][-1]
    assert re.search(rf"C1 = {re.escape(c1_kpa)} \+- [0-9.]+ kPa", last), (last, row)
    assert f"{1e-3 * report(c)['runs'][0]['c1_Pa']:.2f}" == c1_kpa
    assert np.isfinite(float(c1_kpa))


def test_the_subcommand_table_is_what_the_modules_register():
    """``cli.SUBCOMMANDS`` (names, modules, help) lists exactly the modules' own parsers."""
    full = next(a for a in cli.build_parser()._actions
                if isinstance(a, argparse._SubParsersAction))
    registered = [(a.dest, a.help) for a in full._choices_actions]
    assert registered == [(name, help_text) for name, _, help_text in cli.SUBCOMMANDS]

    def tree(parser):
        """Every (path, option) of a parser and its subcommands."""
        return sorted((path[1:], tuple(a.option_strings)) for path, p in _parsers(parser)
                      for a in p._actions if a.option_strings)

    for name, module, _ in cli.SUBCOMMANDS:
        # built alone, the subcommand is its module's whole parser ...
        lazy = next(a for a in cli.build_parser([name])._actions
                    if isinstance(a, argparse._SubParsersAction))
        assert tree(lazy.choices[name]) == tree(full.choices[name]), name
        # ... and the others are listed with no option but --help
        for other, other_module, _ in cli.SUBCOMMANDS:
            if other_module != module:
                assert tree(lazy.choices[other]) == [((), ("-h", "--help"))], (name, other)


def _modules_after(argv, env=None):
    """The modules a fresh interpreter holds after ``cell-injection ARGV`` (and its output)."""
    script = ("import json, sys\nfrom cell_injection import cli\n"
              "try:\n    code = cli.main(sys.argv[1:])\nexcept SystemExit as exc:\n"
              "    code = exc.code\n"
              "print(json.dumps(sorted(sys.modules)), file=sys.stderr)\n")
    env = dict(os.environ, PYTHONPATH=str(REPO), **(env or {}))
    p = subprocess.run([sys.executable, "-c", script, *argv], env=env, capture_output=True,
                       text=True, timeout=300)
    import json

    return set(json.loads(p.stderr.strip().splitlines()[-1])), p.stdout


HEAVY = ("scipy.integrate", "scipy.interpolate", "scipy.stats", "scipy.optimize", "matplotlib",
         "rclpy", "mcap")


def test_a_subcommand_imports_only_what_it_runs():
    loaded, out = _modules_after(["--help"])
    assert "predict" in out and "design" in out
    assert not [m for m in loaded if m.startswith(("numpy", "cell_injection.")) and
                m not in ("cell_injection.cli", "cell_injection.errors")], loaded
    loaded, out = _modules_after(["predict", "--help"])
    assert "--deformation-um" in out
    others = {module for _, module, _ in cli.SUBCOMMANDS} - {"cell_injection.mechanics.cli"}
    assert not loaded & others
    assert not [m for m in loaded if m.startswith(HEAVY)]


def test_a_request_outside_the_cached_paper_domain_is_answered_without_the_solver(tmp_path):
    """The domain read from the disk cache answers; the BVP solver is never imported."""
    import json
    from dataclasses import asdict

    from cell_injection.mechanics.cli import model_from_args
    from cell_injection.mechanics.ode_solver import PaperDomain

    argv = ["predict", "--deformation-um", "100", "--formulation", "paper", "--json"]
    solver = model_from_args(cli.build_parser(argv).parse_args(argv)).backend.solver
    # a stored domain of this cell (its values are the file's, not a computation's)
    dom = PaperDomain(solver.tip_ratio, repr(solver.law), 0.32, 1.02, 0.42, 0.63, 1.2e-4, 0.31,
                      "the free membrane penetrates the needle")
    (tmp_path / f"paper-domain-{solver._domain_key()}.json").write_text(
        json.dumps({"spec": solver._domain_spec(), "domain": asdict(dom)}))
    loaded, out = _modules_after(argv, env={"CELL_INJECTION_CACHE": str(tmp_path)})
    answer = json.loads(out)
    assert answer["status"] == "no_solution" and answer["force_N"] is None
    assert "[0.32, 1.02]" in answer["message"] and "[0.42, 0.63]" in answer["message"]
    assert not [m for m in loaded if m.startswith(HEAVY)], sorted(loaded)
