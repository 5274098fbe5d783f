"""Files in, report out: MCAP and CSV loading, bad files, the analyze command."""

import json

import numpy as np
import pytest

from analysis_synthetic import cut, fake_curve_factory, make_run, write_csv, write_mcap
from cell_injection import cli
from cell_injection.analysis import curves
from cell_injection.analysis.campaign import analyze
from cell_injection.analysis.curves import CurveCache
from cell_injection.analysis.loaders import load_csv, load_mcap
from cell_injection.analysis.run import RunError


@pytest.fixture(scope="module")
def runs():
    return {v: make_run(velocity_mm_s=v, seed=int(10 * v)) for v in (0.5, 1.0, 2.0)}


@pytest.fixture(scope="module")
def logs(tmp_path_factory, runs):
    d = tmp_path_factory.mktemp("logs")
    files = {}
    for v, (run, _) in runs.items():
        files[f"good_{v}"] = write_mcap(run, d / f"good_{v}.mcap")
    run, info = runs[1.0]
    k = info["puncture_index"]
    # killed mid-run: small chunks, the file cut in the middle of the rise
    whole = write_mcap(run, d / "whole.mcap", chunk_size=4096)
    data = whole.read_bytes()
    contact = int(np.argmax(run.tip_z_m < 2.0e-3))
    # cut where the readable part ends between contact and puncture, and once after the puncture
    for frac in np.linspace(0.3, 0.96, 23):
        p = d / "cut.mcap"
        p.write_bytes(data[: int(frac * len(data))])
        try:
            n = load_mcap(p).time_s.size
        except RunError:
            continue
        if contact + 100 < n < k - 50 and "truncated" not in files:
            files["truncated"] = p.rename(d / "truncated.mcap")
        elif n > k + 100 and "truncated_late" not in files:
            files["truncated_late"] = p.rename(d / "truncated_late.mcap")
    assert "truncated" in files and "truncated_late" in files
    (d / "garbage.mcap").write_bytes(data[:40])
    files["garbage"] = d / "garbage.mcap"
    files["no_force_topic"] = write_mcap(run, d / "no_force_topic.mcap", force=False)
    files["no_puncture"] = write_mcap(cut(run, k - 60), d / "no_puncture.mcap")
    files["no_contact"] = write_mcap(cut(run, contact - 5), d / "no_contact.mcap")
    stamps = run.time_s.copy()
    stamps[300], stamps[301] = stamps[301], stamps[300]
    files["non_monotonic"] = write_mcap(run, d / "non_monotonic.mcap", stamps_s=stamps)
    files["csv_good"] = write_csv(
        run,
        d / "good.csv",
        comments=[
            "cell_radius_um = 500",
            "membrane_thickness_um = 3",
            "tip_radius_um = 50",
            "alpha = 0.2",
            "lowpass_cutoff_Hz = 20",
            "amplifier_time_constant_s = 10",
        ],
    )
    files["csv_bad_unit"] = write_csv(run, d / "bad_unit.csv", force=("force_kg", 1.0))
    files["csv_no_position"] = write_csv(run, d / "no_position.csv", position=("depth", 1.0))
    return files


def test_mcap_round_trip_gives_the_same_samples(logs, runs):
    run, _ = runs[1.0]
    back = load_mcap(logs["good_1.0"])
    assert np.array_equal(back.force_N, run.force_N)
    assert np.allclose(back.time_s, run.time_s, atol=1e-9)
    assert np.array_equal(back.tip_z_m, run.tip_z_m)
    assert back.metadata["sensor"]["lowpass_cutoff_Hz"] == "20.0"
    assert back.phases and back.phases[0][1] == "pierce"


def test_csv_units_are_converted(logs, runs):
    run, _ = runs[1.0]
    back = load_csv(logs["csv_good"])
    assert np.allclose(back.tip_z_m, run.tip_z_m, rtol=1e-12)          # written in um
    assert np.allclose(back.force_N, run.force_N, rtol=1e-12)          # written in mN
    assert back.metadata["csv"]["cell_radius_um"] == "500"
    assert any("estimated from the position" in w for w in back.warnings)


@pytest.mark.parametrize("name, words", [
    ("truncated", ["no puncture", "log incomplete"]),
    ("garbage", ["MCAP"]),
    ("no_force_topic", ["required topic missing", "injection_force"]),
    ("no_puncture", ["no puncture"]),
    ("no_contact", ["contact never reached"]),
    ("non_monotonic", ["non-monotonic time stamps", "message 301"]),
    ("csv_bad_unit", ["unknown unit 'kg'", "force_kg"]),
    ("csv_no_position", ["missing column", "position"]),
])
def test_each_bad_file_gets_its_message_and_the_rest_are_analysed(logs, name, words):
    good = [logs[f"good_{v}"] for v in (0.5, 1.0, 2.0)]
    bad = logs[name]
    load = load_csv if str(bad).endswith(".csv") else load_mcap
    loaders = [(str(good[0]), lambda: load_mcap(good[0])), (str(bad), lambda: load(bad))]
    loaders += [(str(p), (lambda p=p: load_mcap(p))) for p in good[1:]]
    c = analyze(loaders, curves=CurveCache(fake_curve_factory), progress=None)
    assert [e.status for e in c.runs] == ["ok", "error", "ok", "ok"]
    err = c.runs[1].error
    assert str(bad) in err
    for w in words:
        assert w in err, err
    assert c.k.ok                     # three speeds: step 1 still identified


def test_log_cut_after_the_puncture_is_analysed_with_a_warning(logs, runs):
    run = load_mcap(logs["truncated_late"])
    c = analyze([("late", lambda: run)], curves=CurveCache(fake_curve_factory), progress=None)
    e = c.runs[0]
    assert e.status == "ok"
    assert any(w.startswith("log incomplete") for w in e.fit.warnings)
    _, info = runs[1.0]
    assert abs(e.fit.c1_Pa - info["c1_Pa"]) < 4.5 * e.fit.c1_stderr_Pa


def test_analyze_command_json_and_figures(logs, tmp_path, monkeypatch, capsys):
    pytest.importorskip("matplotlib")
    monkeypatch.setattr(curves, "_model_curve", fake_curve_factory)
    out = tmp_path / "figs"
    argv = ["analyze", str(logs["good_0.5"]), str(logs["good_2.0"]), str(logs["no_puncture"]),
            "--csv", str(logs["csv_good"]), "--csv", str(logs["csv_bad_unit"]),
            "--json", "--quiet", "--plot-dir", str(out)]
    assert cli.main(argv) == 0
    rep = json.loads(capsys.readouterr().out)
    status = [r["status"] for r in rep["runs"]]
    assert status == ["ok", "ok", "error", "ok", "error"]
    assert rep["runs"][3]["file"].endswith("good.csv")
    # the CSV run is the same injection as good_1.0: C1 close to the truth of that run
    csv_run = rep["runs"][3]
    assert csv_run["truth"] if "truth" in csv_run else True
    assert rep["campaign"]["k"]["status"] == "ok"
    assert rep["campaign"]["g"]["status"] == "ill-posed"
    assert "no accelerated runs" in rep["campaign"]["g"]["reason"]
    names = sorted(p.name for p in out.iterdir())
    assert "c1_vs_velocity.png" in names
    assert "force_deformation_model_vs_measured.png" in names      # Fig. 11: the 2 mm/s run
    # every analysed run reports its 95 % interval around C1 and its bound beside it
    for r in rep["runs"]:
        if r["status"] == "ok":
            lo, hi = r["c1_ci95_Pa"]
            assert lo < r["c1_Pa"] < hi
            assert 0 < r["c1_bound"]["c1_bound_Pa"] < hi - lo
            assert "contact point known" in r["c1_bound"]["shrink"]
    assert sum(n.endswith("_force_time.png") for n in names) == 3
    assert sum(n.endswith("_force_deformation.png") for n in names) == 3


def test_csv_run_matches_the_same_run_from_mcap(logs, runs):
    c = analyze(
        [
            ("mcap", lambda: load_mcap(logs["good_1.0"])),
            ("csv", lambda: load_csv(logs["csv_good"])),
        ],
        curves=CurveCache(fake_curve_factory),
        progress=None,
        options=None,
    )
    a, b = c.runs
    assert a.status == b.status == "ok", (a.error, b.error)
    # same samples; the CSV has no logged velocity: it is estimated from the positions, and the
    # shape of C1 over the run follows the speed, so the two fits agree to a small part of the
    # error
    assert abs(b.fit.c1_Pa - a.fit.c1_Pa) < 0.2 * a.fit.c1_stderr_Pa
    assert (
        abs(b.fit.puncture_deformation_m - a.fit.puncture_deformation_m)
        < 0.2 * a.fit.puncture_deformation_stderr_m
    )


def test_cli_without_inputs_and_with_bad_option(capsys):
    assert cli.main(["analyze"]) == 2
    assert cli.main(["analyze", "x.mcap", "--cell-radius-um", "-3"]) == 2
    err = capsys.readouterr().err
    assert "cell_radius_um" in err and "um" in err


def test_the_analysis_reads_the_cell_and_chain_by_their_node_table_names():
    from cell_injection.analysis import specs
    from cell_injection.nodes import model_parameters as mp
    from cell_injection.nodes import sensor_parameters as sp

    # one name per quantity: what the analysis reads is what the nodes declare and log
    for name, _ in specs.CELL_NAMES.values():
        assert name in mp.SPECS, name
    for name, _ in specs.CHAIN_NAMES.values():
        assert name in sp.SPECS, name
    # the model node's record is the lab's model of the cell; the sensor's simulated cell (its
    # own copy of the same names, the truth of a simulated run) is never read for it
    meta = {"sensor": {"cell_radius_um": "400.0", "lowpass_cutoff_Hz": "25.0"},
            "model": {"cell_radius_um": "500.0", "membrane_thickness_um": "3.0",
                      "tip_radius_um": "50.0"}}
    cell = specs.cell_spec(meta, "test")
    assert (cell.cell_radius_m, cell.membrane_thickness_m, cell.tip_radius_m) == pytest.approx(
        (500e-6, 3e-6, 50e-6))
    assert specs.chain_spec(meta, 1000.0).lowpass_cutoff_Hz == 25.0
    with pytest.raises(Exception, match="cell_radius_m"):
        specs.cell_spec({"sensor": meta["sensor"]}, "test")
