"""The known answers of a calibration in the virtual field: for an ideal robot, the 2015 iAnt and a
robot with twice its error, the protocol's fit (the robots' reports and the operator's sheet)
recovers the field's ground truth within its own 95 % intervals — the slopes and offsets of both
positional errors from the exact true positions, both detection rates from the read probability
the cameras really had — and the real run's extraction gives exactly the virtual trial's tables.
The truth never comes from the fit's own inputs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from host.field.profile import load_profile
from host.field.trial import Trial, TrialOptions
from host.plan.layout import fenced_plan
from sim.cli import main
from sim.errormodel_fit import KINDS, fit_folders, fit_sigma_line, read_observations

pytestmark = pytest.mark.slow
ROBOTS, ROUNDS = 6, 8


def _calibrate(out, profile):
    options = TrialOptions(robots=ROBOTS, plan=fenced_plan("powerlaw", 1), seed=1, minutes=120, out=out,
                           calibration_rounds=ROUNDS,
                           progress=False, prediction_runs=1, profile=profile, calibration=True)
    return Trial(options).run()


PROFILES = {"ideal": lambda: load_profile("ideal"), "iant-2015": lambda: load_profile("iant-2015"),
            "doubled": lambda: load_profile("iant-2015").scaled(motion=2.0, sensing=2.0)}


@pytest.fixture(scope="module", params=sorted(PROFILES))
def calibrated(request, tmp_path_factory):
    out = tmp_path_factory.mktemp(f"cal-{request.param}")
    return request.param, out, _calibrate(out, PROFILES[request.param]())


def _truth_line(out, kind, axis):
    obs = read_observations(out / "calibration" / "truth" / f"{kind}.csv", kind)
    return fit_sigma_line(np.array([o["distance_cm"] for o in obs]), np.array([o[f"error_{axis}_cm"] for o in obs]))


def test_the_protocols_fit_recovers_the_ground_truth_within_its_intervals(calibrated):
    name, out, rec = calibrated
    fit = fit_folders([out])
    for k, line in fit.lines.items():
        kind, axis = k.rsplit("_", 1)
        truth = _truth_line(out, kind, axis)
        assert line.n >= 20 and truth.n == line.n, (name, k)
        assert line.slope_ci[0] <= truth.slope <= line.slope_ci[1], (name, k, line, truth)
        assert line.offset_ci[0] <= truth.offset <= line.offset_ci[1], (name, k, line, truth)
    rates = json.loads((out / "calibration" / "truth" / "rates.json").read_text())
    for k, r in fit.rates.items():
        # (a tag on the footprint's edge may fall either side between the exact position and the mark)
        assert r.n >= 10 and abs(rates[k]["n"] - r.n) <= 0.1 * r.n, (name, k)
        assert r.ci[0] <= rates[k]["p"] <= r.ci[1], (name, k, r, rates[k])


def test_error_grows_with_distance_and_with_the_profile(calibrated):
    name, out, rec = calibrated
    fit = fit_folders([out])
    if name == "ideal":
        for k in ("travel_x", "travel_y"):  # an exact drive: only the millimetres of the marks
            assert abs(fit.lines[k].slope) < 0.01 and abs(fit.lines[k].offset) < 2.0, (k, fit.lines[k])
        for k in ("localisation_x", "localisation_y"):  # the camera's pixels only, beyond the ranger's reach
            line = fit.lines[k]
            assert line.slope * 400.0 + line.offset < 12.0, (k, line)
        for k, r in fit.rates.items():
            assert r.ci[1] >= 0.97, (k, r)
    else:
        for kind in ("travel", "localisation"):  # the error grows with the distance (both axes pooled)
            obs = read_observations(out / "calibration" / f"{kind}.csv", kind)
            d = np.array([o["distance_cm"] for o in obs])
            line = fit_sigma_line(np.r_[d, d], np.r_[[o["error_x_cm"] for o in obs], [o["error_y_cm"] for o in obs]])
            assert line.slope_ci[0] > 0 and line.p < 0.01, (name, kind, line)


def test_a_real_runs_extraction_gives_the_virtual_trials_tables(calibrated, tmp_path, capsys):
    name, out, rec = calibrated
    if name != "iant-2015":
        pytest.skip("one profile is enough for the extraction")
    cal = out / "calibration"
    assert main(["calibration", "extract", "--run", rec["run"], "--db", str(out / "nest.db"), "--plan",
                 str(cal / "plan.csv"), "--operator", str(cal / "operator.csv"), "-o", str(tmp_path / "x")]) == 0
    for kind in KINDS:
        assert (tmp_path / "x" / f"{kind}.csv").read_text() == (cal / f"{kind}.csv").read_text(), kind


def test_a_calibration_trial_is_refused_with_faults(tmp_path, capsys):
    assert main(["trial", "--virtual", "--calibration", "--fault", "kill-nest@10+5", "--out",
                 str(tmp_path / "t")]) == 2
    err = capsys.readouterr().err
    assert "--calibration takes no --fault" in err and err.count("\n") == 1


def test_the_robot_command_runs_the_same_rounds_on_its_own_robot(tmp_path, capsys):
    """`harvester robot --calibration-plan`: the rounds a real robot runs (here the virtual robot)."""
    assert main(["field", "plan", "--distribution", "powerlaw", "--seed", "1", "-o", str(tmp_path / "plan")]) == 0
    capsys.readouterr()
    assert main(["robot", "--virtual", "--calibration-plan", str(tmp_path / "plan" / "plan.csv"), "--trips", "1",
                 "--speed", "20", "--hold-seconds", "0", "--seed", "1", "--db", str(tmp_path / "nest.db")]) == 0
    out = capsys.readouterr().out
    assert "round 0: stopped at its target" in out and "set the robot down facing the nearest tag" in out
    assert "done: 1 calibration rounds" in out
    from host.calibration.records import calibration_notes
    from host.nest.records import read_run
    import sqlite3

    with sqlite3.connect(tmp_path / "nest.db") as conn:
        run = conn.execute("SELECT name FROM runs").fetchone()[0]
    notes = calibration_notes(read_run(tmp_path / "nest.db", run)["events"])
    assert list(notes) == [("virtual-1", 0)] and {"stop", "fix", "detection"} <= set(notes[("virtual-1", 0)])


def test_a_calibration_run_gets_its_own_report_with_the_fit(calibrated):
    """Not a failed foraging trial ("tags collected 0 of 256"): its rounds, the observations of each
    kind, the fit of this folder (robot.toml, robot.png, what `errormodel fit` writes) and robot.png."""
    from sim.errormodel import load_error_model
    from sim.errormodel_fit import toml_text

    name, out, rec = calibrated
    report = (out / "report.md").read_text()
    assert report.startswith(f"# Calibration run {rec['run']}")
    assert "tags collected" not in report and "ratio collected" not in report and "over 0 claims" not in report
    cal = rec["calibration"]
    assert f"{cal['rounds']} rounds in" in report and cal["rounds"] >= ROBOTS * ROUNDS
    for kind, n in cal["observations"].items():
        assert f"| {kind} | {n} |" in report
    assert cal["fit"]["model"] == "robot.toml" and (out / "robot.png").stat().st_size > 1000
    assert (out / "robot.toml").read_text() == toml_text(fit_folders([out]), "robot")
    model = load_error_model(out / "robot.toml")
    assert model.localisation_x[0] == pytest.approx(cal["fit"]["lines"]["localisation_x"]["slope"], abs=1e-4)
    assert "![the fit](robot.png)" in report and "| `resource_detection` |" in report
    assert rec["sim_prediction"] is None and not (out / "collection.png").exists()
    assert json.loads((out / "trial.json").read_text())["calibration"]["fit"] == cal["fit"]
