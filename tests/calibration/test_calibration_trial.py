"""The known answers of a calibration in the virtual field: its fit agrees with the field's
ground truth within the fit's own intervals; doubling the wheel and compass noise raises the
travel slope; halving the camera's detection probability halves the detection rate; the real
run's extraction (nest + plan + the operator's sheet) gives exactly the virtual trial's tables."""

from __future__ import annotations

import math

import pytest

from host.field.noise import DEFAULT_NOISE
from host.field.plan import PLAN_RADIUS_CM, make_plan
from host.field.trial import Trial, TrialOptions
from sim.cli import main
from sim.errormodel_fit import KINDS, fit_folders

pytestmark = pytest.mark.slow
MINUTES = 30


def _calibrate(out, noise):
    # calibration rounds do not keep the fence: the plan within it (this one, the floor the
    # known answers were first drawn on: 470 cm, 30 cm clear of the beacon)
    plan = make_plan("powerlaw", 1, radius_cm=PLAN_RADIUS_CM, clear_cm=30.0)
    options = TrialOptions(robots=6, plan=plan, seed=1, minutes=MINUTES, out=out,
                           progress=False, prediction_runs=1, noise=noise, calibration=True)
    return Trial(options).run()


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    out = tmp_path_factory.mktemp("cal-base")
    return out, _calibrate(out, DEFAULT_NOISE)


@pytest.fixture(scope="module")
def noisier(tmp_path_factory):
    """Twice the wheel and compass errors, half the camera's detection probability."""
    out = tmp_path_factory.mktemp("cal-noisier")
    return out, _calibrate(out, DEFAULT_NOISE.scaled(motion=2.0, detection=0.5))


def _se(ci, n):
    from scipy import stats

    return (ci[1] - ci[0]) / (2 * stats.t.ppf(0.975, n - 2))


def test_the_protocols_fit_agrees_with_the_ground_truths_within_its_interval(base):
    out, rec = base
    fit = fit_folders([out])
    truth = fit_folders([out / "calibration" / "truth"])
    assert rec["calibration"]["rounds"] > 100
    for k, line in fit.lines.items():
        assert line.n >= 60, k
        assert line.slope_ci[0] <= truth.lines[k].slope <= line.slope_ci[1], k
        assert line.offset_ci[0] <= truth.lines[k].offset <= line.offset_ci[1], k
        assert line.p < 0.05, k  # the error grows with the distance
    for k, r in fit.rates.items():
        assert r.n >= 30, k
        assert r.ci[0] <= truth.rates[k].rate <= r.ci[1], k


def _pooled_travel_line(folder):
    """σ against d from both axes' travel errors together (x and y are each a draw of σ)."""
    import numpy as np

    from sim.errormodel_fit import fit_sigma_line, read_observations

    obs = read_observations(folder / "calibration" / "travel.csv", "travel")
    d = np.array([o["distance_cm"] for o in obs])
    e = np.array([o["error_x_cm"] for o in obs] + [o["error_y_cm"] for o in obs])
    return fit_sigma_line(np.r_[d, d], e)


def test_doubling_wheel_and_compass_noise_raises_the_travel_slope(base, noisier):
    a, b = fit_folders([base[0]]), fit_folders([noisier[0]])
    for k in ("travel_x", "travel_y"):
        assert b.lines[k].slope > a.lines[k].slope, k
    la, lb = _pooled_travel_line(base[0]), _pooled_travel_line(noisier[0])
    se = math.hypot(_se(la.slope_ci, la.n), _se(lb.slope_ci, lb.n))
    assert lb.slope - la.slope > 2 * se, (la.slope, lb.slope, se)


def test_halving_the_detection_probability_halves_the_detection_rate(base, noisier):
    a = fit_folders([base[0]]).rates["resource_detection"]
    b = fit_folders([noisier[0]]).rates["resource_detection"]
    se = math.sqrt(b.rate * (1 - b.rate) / b.n + (a.rate * (1 - a.rate) / a.n) / 4)
    assert abs(b.rate - a.rate / 2) < 2 * se, (a, b)
    assert b.ci[0] <= a.rate / 2 <= b.ci[1]


def test_a_real_runs_extraction_gives_the_virtual_trials_tables(base, tmp_path, capsys):
    out, rec = base
    cal = out / "calibration"
    assert main(["calibration", "extract", "--run", "trial-1", "--db", str(out / "nest.db"), "--plan",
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
    assert "round 0: stopped short of T" in out and "done: 1 calibration rounds" in out
    from host.calibration.records import calibration_notes
    from host.field.report import read_run
    import sqlite3

    with sqlite3.connect(tmp_path / "nest.db") as conn:
        run = conn.execute("SELECT name FROM runs").fetchone()[0]
    notes = calibration_notes(read_run(tmp_path / "nest.db", run)["events"])
    assert list(notes) == [("virtual-1", 0)] and {"stop", "pass"} <= set(notes[("virtual-1", 0)])
