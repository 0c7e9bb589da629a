"""tools/calibration_loop.py runs the whole documented loop (a few steps of each here)."""

from __future__ import annotations

import csv
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow


def test_the_loop_runs_end_to_end_and_reports_the_paired_difference(tmp_path, repo_root):
    out = tmp_path / "out"
    done = subprocess.run([sys.executable, str(repo_root / "tools" / "calibration_loop.py"), "--work",
                           str(tmp_path / "work"), "--out", str(out), "--calibration-minutes", "10", "--trials", "2",
                           "--trial-minutes", "1", "--population", "4", "--generations", "1", "--evaluations", "1"],
                          capture_output=True, text=True, timeout=900, cwd=repo_root)
    assert done.returncode == 0, done.stderr[-2000:]
    for name in ("robot.toml", "robot.png", "strategy-fitted.json", "strategy-iant.json", "cpfa_params-fitted.h",
                 "cpfa_params-iant.h", "trials.csv", "summary.md", "loop.png"):
        assert (out / name).is_file(), name
    rows = list(csv.DictReader(open(out / "trials.csv")))
    assert [int(r["seed"]) for r in rows] == [1, 2]
    summary = (out / "summary.md").read_text()
    diff = sum(int(r["fitted"]) - int(r["iant"]) for r in rows) / 2
    assert f"Paired difference fitted − iant: {diff:+.1f} tags" in summary
    assert "harvester errormodel fit" in summary and "under the fitted model:" in summary
