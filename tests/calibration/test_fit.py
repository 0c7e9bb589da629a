"""`harvester errormodel fit`: recovers a known σ(d) and known rates from synthetic observations,
writes what the simulator reads, and refuses bad input in one line with nothing written."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from sim.cli import main
from sim.errormodel import get_error_model
from sim.errormodel_fit import DETECTION_COLUMNS, POSITIONAL_COLUMNS, fit_folders, fit_rate, fit_sigma_line

TRUE = {"localisation_x": (0.12, 4.0), "localisation_y": (0.08, 6.0), "travel_x": (0.05, 2.0),
        "travel_y": (0.10, 1.0)}  # (slope, offset in cm)
RATES = {"resource_detection": 0.55, "neighbour_detection": 0.43}


def write_synthetic(folder, n=600, seed=1, rates=RATES):
    """Observations drawn from σ(d) = slope·d + offset per axis and Bernoulli detections."""
    rng = np.random.default_rng(seed)
    folder.mkdir(parents=True, exist_ok=True)
    for kind, columns in POSITIONAL_COLUMNS.items():
        d = rng.uniform(30, 470, n)
        ex = rng.normal(0, TRUE[f"{kind}_x"][0] * d + TRUE[f"{kind}_x"][1])
        ey = rng.normal(0, TRUE[f"{kind}_y"][0] * d + TRUE[f"{kind}_y"][1])
        with open(folder / f"{kind}.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(columns)
            for i in range(n):
                w.writerow(["r1", i, "T001", round(d[i], 3), round(ex[i], 3), round(ey[i], 3), 0, 0, 0, 0])
    for kind, columns in DETECTION_COLUMNS.items():
        hits = rng.uniform(size=n) < rates[kind]
        with open(folder / f"{kind}.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(columns)
            for i in range(n):
                w.writerow(["r1", i, "T001", 100 if kind == "resource_detection" else "T002", int(hits[i])])
    return folder


def test_a_known_linear_sigma_is_recovered_within_its_standard_errors():
    rng = np.random.default_rng(7)
    n = 2000
    d = rng.uniform(0, 500, n)
    e = rng.normal(0, 0.2 * d + 10.0)
    fit = fit_sigma_line(d, e)
    t = 1.9612  # the fit's 95 % intervals are ± t·se on 1998 degrees of freedom
    se_slope = (fit.slope_ci[1] - fit.slope_ci[0]) / (2 * t)
    se_offset = (fit.offset_ci[1] - fit.offset_ci[0]) / (2 * t)
    assert abs(fit.slope - 0.2) < 3 * se_slope
    assert abs(fit.offset - 10.0) < 3 * se_offset
    assert fit.p < 1e-10 and 0 < fit.r2 < 1


def test_a_known_rate_lies_in_its_wilson_interval_and_the_interval_is_wilsons():
    rng = np.random.default_rng(3)
    r = fit_rate(rng.uniform(size=400) < 0.3)
    assert r.ci[0] < 0.3 < r.ci[1]
    # Wilson's score interval, by its formula
    z, p, n = 1.959964, r.rate, r.n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    assert r.ci == pytest.approx((centre - half, centre + half), abs=1e-6)


def test_fit_recovers_every_field_and_writes_what_the_simulator_reads(tmp_path, capsys):
    folder = write_synthetic(tmp_path / "obs")
    out = tmp_path / "robot.toml"
    assert main(["errormodel", "fit", str(folder), "-o", str(out)]) == 0
    model = get_error_model(str(out))
    fit = fit_folders([folder])
    for k, (slope, offset) in TRUE.items():
        line = fit.lines[k]
        assert getattr(model, k)[0] == pytest.approx(line.slope, abs=1e-6)
        assert getattr(model, k)[1] == pytest.approx(line.offset / 8.0, abs=1e-6)  # cells in the file
        se = (line.slope_ci[1] - line.slope_ci[0]) / (2 * 1.9647)
        assert abs(line.slope - slope) < 3 * se, k
    for k, p in RATES.items():
        assert fit.rates[k].ci[0] < p < fit.rates[k].ci[1]
        assert getattr(model, k) == pytest.approx(fit.rates[k].rate, abs=1e-6)
    assert (tmp_path / "robot.png").stat().st_size > 10_000
    text = out.read_text()
    assert "[fit.travel_x]" in text and "n = 600" in text and "ci95" in text and "r2" in text
    assert "travel_x" in capsys.readouterr().out


def test_the_fitted_file_round_trips_through_evaluate_and_evolve(tmp_path, repo_root):
    folder = write_synthetic(tmp_path / "obs")
    out = tmp_path / "robot.toml"
    assert main(["errormodel", "fit", str(folder), "-o", str(out)]) == 0
    strategy = repo_root / "firmware" / "default_strategy.json"
    runs = tmp_path / "runs.csv"
    assert main(["evaluate", str(strategy), "--error", str(out), "--runs", "3", "--seed", "1",
                 "--csv", str(runs)]) == 0
    assert "robot" in runs.read_text()  # the model's name in every row's conditions
    run = tmp_path / "evo"
    assert main(["evolve", "--error", str(out), "--population", "4", "--generations", "1", "--evaluations", "1",
                 "--seed", "1", "--out", str(run), "--workers", "1"]) == 0
    config = json.loads((run / "config.json").read_text())
    world = json.dumps(config)
    model = get_error_model(str(out))
    assert '"error": "robot"' in world
    assert str(model.travel_y[0]) in world and str(model.resource_detection) in world


def _one_line_exit_2(argv, capsys, message):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1, err


def test_an_empty_trial_is_refused_naming_the_field(tmp_path, capsys):
    folder = tmp_path / "trial" / "calibration"
    folder.mkdir(parents=True)
    for kind, columns in {**POSITIONAL_COLUMNS, **DETECTION_COLUMNS}.items():
        (folder / f"{kind}.csv").write_text(",".join(columns) + "\n")
    out = tmp_path / "robot.toml"
    _one_line_exit_2(["errormodel", "fit", str(tmp_path / "trial"), "-o", str(out)], capsys, "localisation: 0 observation")
    assert list(tmp_path.iterdir()) == [tmp_path / "trial"]


def test_too_few_detections_name_their_field(tmp_path, capsys):
    folder = write_synthetic(tmp_path / "obs")
    lines = (folder / "neighbour_detection.csv").read_text().splitlines()
    (folder / "neighbour_detection.csv").write_text("\n".join(lines[:5]) + "\n")
    _one_line_exit_2(["errormodel", "fit", str(folder), "-o", str(tmp_path / "robot.toml")], capsys,
                     "neighbour_detection: 4 observation")
    assert not (tmp_path / "robot.toml").exists() and not (tmp_path / "robot.png").exists()


def test_a_folder_without_calibration_records_is_refused(tmp_path, capsys):
    (tmp_path / "trial").mkdir()
    (tmp_path / "trial" / "trial.json").write_text("{}")
    _one_line_exit_2(["errormodel", "fit", str(tmp_path / "trial"), "-o", str(tmp_path / "robot.toml")], capsys,
                     "no calibration records")
    _one_line_exit_2(["errormodel", "fit", str(tmp_path / "nowhere"), "-o", str(tmp_path / "robot.toml")], capsys,
                     "no such folder")
    assert not (tmp_path / "robot.toml").exists()


@pytest.mark.parametrize("header, row, message", [
    ("robot,round,tag,distance,error_x_cm,error_y_cm", "r1,0,T001,1,1,1", "the columns must be"),
    (None, "r1,0,T001,abc,1,1,0,0,0,0", "distance_cm must be a number"),
    (None, "r1,0,T001,nan,1,1,0,0,0,0", "distance_cm must lie in"),
    (None, "r1,0,T001,100,1", "expected 10 fields"),
])
def test_a_csv_with_the_wrong_columns_or_values_is_refused(tmp_path, capsys, header, row, message):
    folder = write_synthetic(tmp_path / "obs", n=30)
    header = header or ",".join(POSITIONAL_COLUMNS["travel"])
    (folder / "travel.csv").write_text(header + "\n" + row + "\n")
    _one_line_exit_2(["errormodel", "fit", str(folder), "-o", str(tmp_path / "robot.toml")], capsys, message)
    assert not (tmp_path / "robot.toml").exists()


def test_detected_must_be_one_or_zero(tmp_path, capsys):
    folder = write_synthetic(tmp_path / "obs", n=30)
    (folder / "resource_detection.csv").write_text(",".join(DETECTION_COLUMNS["resource_detection"])
                                                   + "\nr1,0,T001,100,yes\n")
    _one_line_exit_2(["errormodel", "fit", str(folder), "-o", str(tmp_path / "robot.toml")], capsys,
                     "detected must be 1 or 0")
