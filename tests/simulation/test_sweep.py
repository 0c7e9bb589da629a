"""`harvester sweep`: the --set parser, the plan, resuming, the tidy table and its figure."""

import csv
import json
import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_cli import harvester, harvester_process
from in_process import harvester_here

from harvester_common.errors import UserError
from harvester_common.params import NAMES
from sim import sweep
from sim.baselines import resolve_strategy
from sim.engine import evaluate_strategy
from sim.kernel import STAT_NAMES


def small_plan(runs=3, seed=4, sample=None, sets=("probability_return_to_nest=0:0.2:3", "robots=1,3"),
               distributions="clustered,random"):
    axes = [sweep.parse_axis(s, sample is not None) for s in sets]
    if distributions:
        axes.append(sweep.parse_axis(f"distribution={distributions}"))
    label, strategy, info = resolve_strategy("argos-example")
    return sweep.make_plan((label, strategy), axes, sweep._base_fixed(strategy, info), runs, seed, sample)


def test_parse_axis_grid_list_and_single_value():
    a = sweep.parse_axis("probability_return_to_nest=0:0.2:5")
    assert a.values == pytest.approx((0.0, 0.05, 0.1, 0.15, 0.2))
    assert sweep.parse_axis("robots=1,3,6").values == (1, 3, 6)
    assert sweep.parse_axis("robots=2:8:4").values == (2, 4, 6, 8)
    assert sweep.parse_axis("distribution=clustered,powerlaw").values == ("clustered", "powerlaw")
    assert sweep.parse_axis("uninformed_search_variation=0.5").values == (0.5,)
    r = sweep.parse_axis("rate_site_fidelity=0:20", sample=True)
    assert (r.low, r.high, r.values) == (0.0, 20.0, ())


BAD_SETS = [
    ("p_x=0:1:3", "unknown setting"),
    ("probability_return_to_nest=0:0.2:0", "empty range"),
    ("probability_return_to_nest=", "empty range"),
    ("probability_return_to_nest=0.2:0:3", "empty range"),
    ("probability_return_to_nest=0:2:3", "outside the parameter's bounds"),
    ("uninformed_search_variation=-1,1", "outside the parameter's bounds"),
    ("robots=0,3", "outside"),
    ("robots=1.5", "whole number"),
    ("information=maybe", "neither on nor off"),
    ("robots", "expected NAME=VALUES"),
    ("rate_site_fidelity=1,1", "twice"),
    ("rate_site_fidelity=0:1", "start:stop:count"),
    ("rate_site_fidelity=a,b", "not a number"),
    ("rate_site_fidelity=nan", "finite"),
]


@pytest.mark.parametrize("text,message", BAD_SETS)
def test_parse_axis_refuses_bad_sets(text, message):
    with pytest.raises(UserError, match=message):
        sweep.parse_axis(text)


@given(st.text(max_size=40))
@settings(max_examples=300, deadline=None)
def test_parse_axis_on_any_text_gives_an_axis_or_a_user_error(text):
    try:
        a = sweep.parse_axis("rate_laying_pheromone=" + text)
    except UserError:
        return
    assert a.values and all(isinstance(v, float) and math.isfinite(v) and v >= 0 for v in a.values)


@given(st.floats(0, 1), st.floats(0, 1), st.integers(1, 50))
@settings(max_examples=200, deadline=None)
def test_a_range_inside_the_bounds_gives_its_count_of_values_between_its_ends(a, b, n):
    lo, hi = min(a, b), max(a, b)
    if len(set(np.linspace(lo, hi, n).tolist())) < n:  # lo == hi, or too close for n floats
        with pytest.raises(UserError, match="twice"):
            sweep.parse_axis(f"probability_return_to_nest={lo!r}:{hi!r}:{n}")
        return
    axis = sweep.parse_axis(f"probability_return_to_nest={lo!r}:{hi!r}:{n}")
    assert len(axis.values) == n
    assert all(lo <= v <= hi for v in axis.values)
    assert axis.values[0] == lo  # a count of 1 gives the start alone
    if n > 1:
        assert axis.values[-1] == pytest.approx(hi)


def test_the_grid_is_every_combination_first_axis_slowest():
    plan = small_plan()
    assert len(plan.points) == 3 * 2 * 2
    assert plan.points[0] == {"probability_return_to_nest": 0.0, "robots": 1, "distribution": "clustered"}
    assert plan.points[1] == {"probability_return_to_nest": 0.0, "robots": 1, "distribution": "random"}
    assert plan.points[-1] == {"probability_return_to_nest": 0.2, "robots": 3, "distribution": "random"}
    assert plan.swept() == ["probability_return_to_nest", "robots", "distribution"]


def test_a_random_sample_is_seeded_and_inside_its_ranges():
    sets = ("rate_site_fidelity=2:8", "robots=1:6", "distribution=clustered,powerlaw")
    a = small_plan(sample=20, sets=sets, distributions=None)
    b = small_plan(sample=20, sets=sets, distributions=None)
    c = small_plan(sample=20, sets=sets, distributions=None, seed=5)
    assert a.points == b.points and a.points != c.points
    assert all(2 <= p["rate_site_fidelity"] <= 8 and 1 <= p["robots"] <= 6 for p in a.points)
    assert {p["distribution"] for p in a.points} == {"clustered", "powerlaw"}


def test_table_has_a_row_per_planned_run_and_every_condition_column(tmp_path):
    plan = small_plan()
    path = sweep.run(plan, tmp_path / "s")
    rows = list(csv.DictReader(path.open()))
    assert len(rows) == len(plan.points) * plan.runs
    for name in ["point", "run", "seed", "strategy", "strategy_hash", *sweep.WORLD_SETTINGS, *NAMES,
                 *STAT_NAMES, "per_robot"]:
        assert all(r[name] != "" for r in rows), name
    assert [(int(r["point"]), int(r["run"])) for r in rows] == [
        (i, k) for i in range(len(plan.points)) for k in range(plan.runs)]
    # each row's settings are its point's
    for r in rows:
        p = plan.points[int(r["point"])]
        assert float(r["probability_return_to_nest"]) == p["probability_return_to_nest"]
        assert int(r["robots"]) == p["robots"] and r["distribution"] == p["distribution"]
    assert (tmp_path / "s" / "sweep.png").stat().st_size > 10_000
    parquet = pd.read_parquet(tmp_path / "s" / "runs.parquet")
    frame = pd.read_csv(path)
    pd.testing.assert_frame_equal(parquet, frame, check_dtype=False)


def test_a_point_measures_what_evaluate_measures_with_the_same_seed(tmp_path):
    plan = small_plan(runs=6, sets=("robots=2,4",), distributions="powerlaw")
    sweep.run(plan, tmp_path / "s")
    frame = pd.read_csv(tmp_path / "s" / "runs.csv")
    _, strategy, _ = resolve_strategy("argos-example")
    world = sweep.world_of(plan.settings(1))
    counts, _ = evaluate_strategy(strategy.vector, world, 6, 4)
    assert frame[frame.point == 1].collected.tolist() == counts.tolist()


def test_an_interrupted_and_resumed_sweep_writes_the_uninterrupted_table(tmp_path):
    plan = small_plan()
    whole = sweep.run(plan, tmp_path / "whole")
    assert sweep.run(plan, tmp_path / "cut", stop_after=4) is None
    assert not (tmp_path / "cut" / "runs.csv").exists()
    (tmp_path / "cut" / "points" / "00002.json").write_text('{"point": 2, "cou')  # killed mid-write
    assert sweep.run(plan, tmp_path / "cut", resume=True, stop_after=3) is None
    resumed = sweep.run(plan, tmp_path / "cut", resume=True)
    assert resumed.read_bytes() == whole.read_bytes()
    assert (tmp_path / "cut" / "runs.parquet").read_bytes() == (tmp_path / "whole" / "runs.parquet").read_bytes()


@pytest.mark.slow
def test_the_command_resumes_after_a_kill(tmp_path):
    out = tmp_path / "s"
    args = ["sweep", "--set", "probability_switch_to_search=0.2:0.8:3", "--distributions", "clustered,random",
            "--runs", "4", "--seed", "2", "--workers", "2", "--out", out]
    harvester(*args)
    whole = (out / "runs.csv").read_bytes()
    for p in sorted((out / "points").glob("*.json"))[2:]:
        p.unlink()  # as if killed after two points
    (out / "runs.csv").unlink()
    again = harvester("sweep", "--out", out, "--resume")
    assert "6 points × 4 runs" in again.stdout
    assert (out / "runs.csv").read_bytes() == whole
    p = harvester_here(*args, "--resume", "--runs", "5")
    assert p.returncode == 2 and "another plan" in p.stderr


@pytest.mark.parametrize("args,message", [
    (["--set", "p_x=0:1:3"], "unknown setting"),
    (["--set", "probability_return_to_nest=0:0.2:0"], "empty range"),
    (["--set", "probability_return_to_nest=0:2:3"], "outside the parameter's bounds"),
    (["--set", "robots=1,3", "--distributions", "clustered,spiral"], "unknown distribution"),
    ([], "at least one --set"),
    (["--set", "robots=1,3", "--runs", "0"], "--runs"),
    (["--set", "robots=1,3", "--sample", "0"], "--sample"),
])
def test_sweep_bad_input_gets_one_line_and_status_2(tmp_path, args, message):
    p = harvester_here("sweep", *args, "--out", tmp_path / "s")
    assert p.returncode == 2, p.stderr
    assert message in p.stderr and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "s").exists()  # refused before anything is written


def test_sweep_refuses_a_non_empty_folder_and_a_missing_plan(tmp_path):
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "keep.txt").write_text("keep")
    p = harvester_here("sweep", "--set", "robots=1,2", "--out", tmp_path / "full")
    assert p.returncode == 2 and "not empty" in p.stderr
    p = harvester_here("sweep", "--out", tmp_path / "none", "--resume")
    assert p.returncode == 2 and "nothing to resume" in p.stderr
    assert (tmp_path / "full" / "keep.txt").read_text() == "keep"


def test_one_swept_setting_draws_a_line(tmp_path):
    plan = small_plan(sets=("uninformed_search_variation=0.1:1.5:4",), distributions=None)
    sweep.run(plan, tmp_path / "s")
    assert plan.swept() == ["uninformed_search_variation"]
    assert (tmp_path / "s" / "sweep.png").stat().st_size > 10_000
    data = json.loads((tmp_path / "s" / "plan.json").read_text())
    assert data["fixed"]["distribution"] == "clustered" and data["base"] == "argos-example"
    assert np.allclose([p["uninformed_search_variation"] for p in data["points"]], np.linspace(0.1, 1.5, 4))


@pytest.mark.slow
def test_a_killed_sweep_resumes_to_the_uninterrupted_table(tmp_path):
    """SIGKILL of the real command while it works, then `--resume` (and the same on Dask)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    args = ["sweep", "--set", "probability_return_to_nest=0:0.1:8", "--set", "robots=3,6", "--runs", "60",
            "--seed", "6"]
    harvester(*args, "--workers", "2", "--out", tmp_path / "whole")
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "sim.cli", *args, "--workers", "1", "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env={**os.environ, "CI": "true"})
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and len(list(out.glob("points/*.json"))) < 2:
            time.sleep(0.01)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL, "the sweep finished before it could be killed"
    assert not (out / "runs.csv").exists()
    harvester_process("sweep", "--out", out, "--resume", "--dask-local", "2")
    assert (out / "runs.csv").read_bytes() == (tmp_path / "whole" / "runs.csv").read_bytes()


def test_a_large_random_sample_draws_every_point(tmp_path):
    plan = small_plan(runs=1, sample=45, sets=("rate_site_fidelity=0:20", "robots=1:4"), distributions=None)
    sweep.run(plan, tmp_path / "s")
    frame = pd.read_csv(tmp_path / "s" / "runs.csv")
    assert len(frame) == 45 and frame.rate_site_fidelity.nunique() == 45
    assert (tmp_path / "s" / "sweep.png").stat().st_size > 10_000
