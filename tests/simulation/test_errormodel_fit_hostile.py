"""`harvester errormodel fit` under what a calibration can give: a robot that never erred, a slope
that falls, one path for both outputs, and a million observations (the figure draws a sample;
the statistics use them all)."""

from __future__ import annotations

import csv
import importlib.util
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from sim.cli import main
from sim.errormodel_fit import DETECTION_COLUMNS, POSITIONAL_COLUMNS, fit_folders, fit_sigma_line

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "calibration"))
from test_fit import write_synthetic  # noqa: E402  (the calibration tests' synthetic observations)

_spec = importlib.util.spec_from_file_location("errormodel_fit_bench",
                                               Path(__file__).resolve().parents[2] / "bench" / "errormodel_fit.py")
_bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_bench)
write_observations = _bench.write_observations  # the bench's million rows, timed there


def _write(folder, d, ex, ey, detected=None):
    folder.mkdir(parents=True, exist_ok=True)
    for kind, columns in POSITIONAL_COLUMNS.items():
        with open(folder / f"{kind}.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(columns)
            w.writerows(["r1", i, "T001", d[i], ex[i], ey[i], 0, 0, 0, 0] for i in range(len(d)))
    hits = detected if detected is not None else [i % 2 for i in range(len(d))]
    for kind, columns in DETECTION_COLUMNS.items():
        with open(folder / f"{kind}.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(columns)
            w.writerows(["r1", i, "T001", 100 if kind == "resource_detection" else "T002", hits[i]]
                        for i in range(len(hits)))
    return folder


def test_a_robot_that_never_erred_gets_an_exact_line_not_nan(tmp_path, capsys):
    d = np.linspace(30, 470, 40)
    folder = _write(tmp_path / "t", d, np.zeros(40), np.zeros(40))
    out = tmp_path / "robot.toml"
    assert main(["errormodel", "fit", str(folder), "-o", str(out)]) == 0
    text = out.read_text()
    assert "nan" not in text.lower()
    fit = tomllib.loads(text)["fit"]["localisation_x"]
    assert fit["slope"] == 0.0 and fit["offset_cm"] == 0.0 and fit["slope_ci95"] == [0.0, 0.0]
    line = fit_sigma_line(d, np.full(40, 3.0))  # a constant |error|: the line is that constant
    assert line.slope == 0.0 and line.offset == pytest.approx(3.0 * np.sqrt(np.pi / 2))


def test_a_sigma_that_clearly_falls_with_distance_is_refused(tmp_path, capsys):
    rng = np.random.default_rng(3)
    d = rng.uniform(30, 470, 400)
    sd = np.maximum(1.0, 60.0 - 0.12 * d)  # larger errors near the beacon: observations mixed up
    folder = _write(tmp_path / "t", d.round(2), rng.normal(0, sd).round(3), rng.normal(0, sd).round(3))
    out = tmp_path / "robot.toml"
    assert main(["errormodel", "fit", str(folder), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "σ falls with distance" in err and err.count("\n") == 1
    assert not out.exists() and not out.with_suffix(".png").exists()


def test_a_negative_slope_within_its_interval_of_zero_is_written_with_a_warning(tmp_path, capsys):
    rng = np.random.default_rng(0)
    d = rng.uniform(30, 470, 60)
    folder = _write(tmp_path / "t", d.round(2), rng.normal(0, 10, 60).round(3), rng.normal(0, 10, 60).round(3))
    fit = fit_folders([folder])
    negative = [k for k, v in fit.lines.items() if v.slope < 0]
    assert negative, "this seed's flat errors give at least one negative slope"
    out = tmp_path / "robot.toml"
    assert main(["errormodel", "fit", str(folder), "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert all(f"warning: {k}: the fitted slope is negative" in err for k in negative)
    assert len(tomllib.loads(out.read_text())["fit"]["warnings"]) == len(negative)


def test_the_model_and_the_figure_cannot_be_one_file(tmp_path, capsys):
    folder = write_synthetic(tmp_path / "t", n=50)
    out = tmp_path / "same.toml"
    assert main(["errormodel", "fit", str(folder), "-o", str(out), "--figure", str(out)]) == 2
    err = capsys.readouterr().err
    assert "the same file as the model" in err and err.count("\n") == 1
    assert not out.exists()


@pytest.mark.slow
def test_a_million_observations_are_fitted_every_one_counted(tmp_path, capsys):
    """The fit's scale: a million rows of each positional kind (how long it takes is
    bench/errormodel_fit.py's to say, timings stay out of the tests)."""
    n = 1_000_000
    folder = tmp_path / "t"
    folder.mkdir()
    write_observations(folder, n)
    assert main(["errormodel", "fit", str(folder), "-o", str(tmp_path / "robot.toml")]) == 0
    fit = tomllib.loads((tmp_path / "robot.toml").read_text())["fit"]
    assert fit["localisation_x"]["n"] == n  # statistics over every observation
    assert fit["localisation_x"]["slope"] == pytest.approx(0.1, abs=0.003)
