"""bench/field_vs_sim.py: its statistics are those of the paired trials, a ratio outside the goal
is explained only by an ablation that accounts for it, and the bench runs end to end at a tiny
size, its report rendered again from its CSVs alone."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest

from in_process import run_here

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("field_vs_sim", ROOT / "bench" / "field_vs_sim.py")
fvs = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fvs)


def _trials(field, pred, robots=6, d="clustered", pass_through=None):
    rows = [{"trial": fvs.trial_name(robots, d, s + 1), "robots": robots, "distribution": d, "seed": s + 1,
             "pass_through": 0, "collected": f, "prediction": p, "status": "ok"} for s, (f, p) in enumerate(zip(field, pred))]
    for s, f in enumerate(pass_through or []):
        rows.append({"trial": fvs.trial_name(robots, d, s + 1, True), "robots": robots, "distribution": d,
                     "seed": s + 1, "pass_through": 1, "collected": f, "prediction": None, "status": "ok"})
    return rows


def test_the_ratio_is_the_means_and_its_interval_fiellers_for_the_pairs():
    rng = np.random.default_rng(3)
    pred = rng.uniform(40, 80, 8)
    field = pred * 0.8 + rng.normal(0, 3, 8)
    (cell,) = fvs.agreement(_trials(list(field), list(pred)), 60.0)
    assert cell["ratio"] == pytest.approx(field.mean() / pred.mean())
    assert cell["ratio_low"] < cell["ratio"] < cell["ratio_high"]
    # Fieller's interval: a − R·b has mean zero at its ends' paired t boundary, so R = 1 lies outside here
    assert cell["ratio_high"] < 1.0 and cell["within"] is False and cell["seeds"] == 8
    # 30-minute trials are counted per hour
    (half,) = fvs.agreement(_trials(list(field), list(pred)), 30.0)
    assert half["field_mean"] == pytest.approx(2 * field.mean()) and half["ratio"] == pytest.approx(cell["ratio"])


def test_a_gap_is_named_only_when_the_ablation_accounts_for_it():
    # the field collects 20 fewer an hour than predicted; its congestion costs 25, the simulator's 5
    trials = _trials([40, 42, 38, 41], [60, 61, 59, 62], pass_through=[65, 67, 63, 66])
    sim_rows = [{"trial": fvs.trial_name(6, "clustered", s), "robots": 6, "distribution": "clustered", "seed": s,
                 "effect": e, "prediction_all": p, "prediction_without": p + (5 if e == "congestion" else 1)}
                for s, p in zip(range(1, 5), [60, 61, 59, 62]) for e in fvs.EFFECTS]
    abl = fvs.ablation(trials, sim_rows, 60.0)
    cong = next(r for r in abl if r["effect"] == "congestion")
    assert cong["field_cost"] == pytest.approx(25.0) and cong["sim_cost"] == pytest.approx(5.0)
    assert all(r["field_cost"] is None for r in abl if r["effect"] != "congestion")  # not switchable in the field
    (cell,) = fvs.agreement(trials, 60.0)
    assert fvs.missing_effect(cell, abl) == "congestion: the field loses 20.0 tags an hour more to it than the simulator"
    # the same gap with a congestion the two worlds agree on: nothing switchable explains it
    agree = _trials([40, 42, 38, 41], [60, 61, 59, 62], pass_through=[45, 47, 43, 46])
    words = fvs.missing_effect(fvs.agreement(agree, 60.0)[0], fvs.ablation(agree, sim_rows, 60.0))
    assert "no switchable effect explains" in words


@pytest.mark.slow
def test_the_bench_runs_end_to_end_and_renders_from_its_csvs(tmp_path):
    """The bench's main in this process (tests/in_process.py: its files and exit status as the
    script's; the trials are processes of their own, as the batch runs them)."""
    work, out = tmp_path / "work", tmp_path / "out"
    argv = ["--robots", "2", "--distributions", "random", "--seeds", "1:2", "--minutes", "0.5", "--ablation-robots",
            "2", "--prediction-runs", "3", "--workers", "1", "--work", str(work), "--out", str(out)]
    done = run_here(fvs.main, argv, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    for name in ("trials.csv", "agreement.csv", "ablation.csv", "report.md", "agreement.png", "run.json"):
        assert (out / name).is_file(), name
    trials = fvs.read_csv(out / "trials.csv")
    assert len(trials) == 4 and sum(t["pass_through"] for t in trials) == 2
    assert all(t["prediction_model"].startswith("field reading iant-2015") for t in trials)
    assert all(("without congestion" in t["prediction_model"]) == bool(t["pass_through"]) for t in trials)
    (cell,) = fvs.read_csv(out / "agreement.csv")
    field = [t["collected"] * 120 for t in trials if not t["pass_through"]]
    assert cell["field_mean"] == pytest.approx(np.mean(field), abs=1e-3)
    report = (out / "report.md").read_text()
    assert json.loads((out / "run.json").read_text())["command"] == "python bench/field_vs_sim.py " + " ".join(argv)
    # the report again from the CSVs alone: the same tables
    (work / "trials").rename(work / "gone")
    again = run_here(fvs.main, argv + ["--render"], cwd=tmp_path)
    assert again.returncode == 0, again.stderr[-2000:]
    assert (out / "report.md").read_text() == report
    assert math.isfinite(cell["prediction_mean"])
