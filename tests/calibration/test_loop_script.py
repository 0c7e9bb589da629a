"""tools/calibration_loop.py runs the whole documented loop (a tiny size here): calibrate, fit,
evolve for the fit with the field effects on and without error, the simulator's view and the
paired field trials as one batch; the summary's numbers are recomputed here from the tables."""

from __future__ import annotations

import csv
import importlib.util
import json
import math
import subprocess
import sys

import numpy as np
import pytest
from scipy import stats

from in_process import run_here

pytestmark = pytest.mark.slow

TINY = ["--robots", "2", "--calibration-robots", "2", "--calibration-rounds", "9", "--calibration-minutes", "30",
        "--trials", "2", "--trial-minutes", "2", "--sim-runs", "3", "--population", "4", "--generations", "1",
        "--evaluations", "1", "--workers", "2"]
PAIRS = (("fitted", "iant"), ("fitted", "no-error"))


@pytest.fixture(scope="module")
def script(repo_root):
    spec = importlib.util.spec_from_file_location("calibration_loop", repo_root / "tools" / "calibration_loop.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _loop(script, work, out, extra=()):
    """The script's main in this process (tests/in_process.py): its output, files and exit status as
    `python tools/calibration_loop.py ARGS` gives them; its steps are `harvester` processes of their own."""
    return run_here(script.main, ["--work", str(work), "--out", str(out), *TINY, *extra], cwd=script.ROOT)


@pytest.fixture(scope="module")
def loop(script, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("loop")
    done = _loop(script, tmp / "work", tmp / "out")
    assert done.returncode == 0, done.stderr[-3000:]
    return tmp, done


def _table(path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _interval(x: np.ndarray) -> tuple[float, float, float]:
    """mean and 95 % t interval, computed here (a constant difference: the interval is the point)."""
    m, sd = x.mean(), x.std(ddof=1)
    half = stats.t.ppf(0.975, x.size - 1) * sd / math.sqrt(x.size)
    return m, m - half, m + half


def _words(d: np.ndarray) -> str:
    m, lo, hi = _interval(d)
    text = f"{m:+.1f} tags, 95 % CI [{lo:+.1f}, {hi:+.1f}], paired t({d.size - 1}) = "
    if d.std(ddof=1) > 0:
        t = stats.ttest_rel(d, np.zeros_like(d))
        p = t.pvalue
        text += f"{t.statistic:.2f}, p = " + (f"{p:.2g}" if p >= 0.001 else f"{p:.1e}")
    return text


def test_the_loop_writes_its_outputs_and_its_summary_agrees_with_the_trials(loop):
    tmp, _ = loop
    out = tmp / "out"
    for name in ("robot.toml", "robot.png", "trials.csv", "trials-batch.csv", "summary.md", "loop.png", "loop.json",
                 "simulated-fitted.csv", "simulated-iant.csv", "observations/travel.csv",
                 *(f"strategy-{n}.json" for n in ("fitted", "no-error", "iant")),
                 *(f"cpfa_params-{n}.h" for n in ("fitted", "no-error", "iant"))):
        assert (out / name).is_file(), name
    rows = _table(out / "trials.csv")
    assert [int(r["seed"]) for r in rows] == [1, 2]
    batch = _table(out / "trials-batch.csv")
    assert sorted(r["trial"] for r in batch) == sorted(f"{n}-{s}" for n in ("fitted", "no-error", "iant")
                                                       for s in (1, 2))
    assert {r["minutes"] for r in batch} == {"2.0"} and {r["robot_profile"] for r in batch} == {"iant-2015"}
    assert {r["robots"] for r in batch} == {"2"} and {r["speed"] for r in batch} == {"max"}
    by_trial = {r["trial"]: int(r["collected"]) for r in batch}
    for r in rows:  # trials.csv is the batch's counts, paired by seed
        for n in ("fitted", "no-error", "iant"):
            assert int(r[n]) == by_trial[f"{n}-{r['seed']}"]
    summary = (out / "summary.md").read_text()
    for x, y in PAIRS:
        d = np.array([int(r[x]) - int(r[y]) for r in rows], float)
        line = next(ln for ln in summary.splitlines() if ln.startswith(f"| {x} − {y} |"))
        assert _words(d) in line.split("|")[2], (line, _words(d))
        wins, ties, losses = int((d > 0).sum()), int((d == 0).sum()), int((d < 0).sum())
        assert f"| {wins} / {ties} / {losses} |" in line
    assert "harvester errormodel fit" in summary and "--field-effects all --field-preset iant-2015" in summary


def test_the_simulators_differences_are_those_of_its_hours(loop):
    tmp, _ = loop
    out = tmp / "out"
    summary = (out / "summary.md").read_text()
    for column, world in ((4, "fitted"), (5, "iant")):
        rows = _table(out / f"simulated-{world}.csv")
        labels = list(dict.fromkeys(r["strategy"] for r in rows))
        assert [label.rsplit("/", 1)[-1] for label in labels] == [f"strategy-{n}.json" for n in
                                                                   ("fitted", "no-error", "iant")]
        assert {r["field_effects"] for r in rows} == ({"all"} if world == "fitted" else {"none"})
        assert {r["error"] for r in rows} == ({"robot"} if world == "fitted" else {"iant"})
        hours = {n: np.array([float(r["collected"]) for r in rows if r["strategy"] == label])
                 for n, label in zip(("fitted", "no-error", "iant"), labels)}
        assert all(h.size == 3 for h in hours.values())
        for x, y in PAIRS:
            line = next(ln for ln in summary.splitlines() if ln.startswith(f"| {x} − {y} |"))
            assert _words(hours[x] - hours[y]) in line.split("|")[column]


def test_each_strategy_was_evolved_in_its_own_world(loop, repo_root):
    tmp, _ = loop
    out = tmp / "out"
    fitted = json.loads((out / "strategy-fitted.json").read_text())["conditions"]
    assert (fitted["error"], fitted["field_effects"], fitted["field_preset"]) == ("robot", "all", "iant-2015")
    plain = json.loads((out / "strategy-no-error.json").read_text())["conditions"]
    assert plain["error"] == "none" and "field_effects" not in plain
    for c in (fitted, plain):  # the same GA and seed for both
        assert (c["population"], c["generations"], c["evaluations_per_generation"], c["robots"]) == (4, 1, 1, 2)
    assert json.loads((out / "strategy-iant.json").read_text()) == \
        json.loads((repo_root / "firmware" / "default_strategy.json").read_text())


def test_a_second_run_resumes_and_a_contradicting_one_is_refused(loop, script):
    tmp, _ = loop
    out = tmp / "out"
    before = (out / "trials.csv").read_text(), json.loads((out / "loop.json").read_text())
    again = _loop(script, tmp / "work", out)
    assert again.returncode == 0, again.stderr[-3000:]
    assert again.stdout.count("(done before)") == 3  # the calibration and both evolutions
    assert "6 trials (6 finished before, 0 now)" in again.stdout
    assert (out / "trials.csv").read_text() == before[0]
    assert json.loads((out / "loop.json").read_text())["field"] == before[1]["field"]
    other = _loop(script, tmp / "work", out, ["--population", "5"])
    assert other.returncode == 2
    assert other.stderr.strip().splitlines()[-1].endswith(
        "evolve-fitted: made with population 4, not 5; remove it (or give another --work) to run that step again")
    assert "harvester " not in other.stdout  # refused before any step ran (the calibration's fit takes seconds)


def test_the_readme_block_is_rendered_from_loop_json(loop, script, tmp_path):
    tmp, _ = loop
    data = json.loads((tmp / "out" / "loop.json").read_text())
    readme = tmp_path / "README.md"
    readme.write_text("before\n<!-- loop:begin -->\nold\n<!-- loop:end -->\nafter\n")
    script.write_readme(script.readme_block(data), readme)
    text = readme.read_text()
    assert text.startswith("before\n<!-- loop:begin -->\n") and text.endswith("\n<!-- loop:end -->\nafter\n")
    assert "old" not in text
    lam = data["strategies"]["iant"]["parameters"]["rate_laying_pheromone"]
    # the laying chance is the CPFA's rule, Pois(c, λ_lp) = P(N ≤ c), N ~ Poisson(λ_lp)
    assert f"{stats.poisson.cdf(1, lam):.2f} at c = 1" in text and f"| {stats.poisson.cdf(4, lam):.2f} |" in text
    for x, y in PAIRS:
        d = data["field"][f"{x} - {y}"]
        assert f"**{x} − {y}**, in the virtual field: {d['mean']:+.1f} tags" in text


def test_report_only_rewrites_the_summary_from_loop_json(loop, script, repo_root):
    tmp, _ = loop
    out = tmp / "out"
    before = (out / "summary.md").read_text()
    (out / "summary.md").unlink()
    # the script itself, as a file run by Python (the other tests run its main in this process)
    done = subprocess.run([sys.executable, str(repo_root / "tools" / "calibration_loop.py"), "--out", str(out),
                           "--report-only"], check=False, capture_output=True, text=True, timeout=300, cwd=repo_root)
    assert done.returncode == 0, done.stderr[-2000:]
    assert (out / "summary.md").read_text() == before
    missing = run_here(script.main, ["--out", str(tmp / "nowhere"), "--report-only"], cwd=script.ROOT)
    assert missing.returncode == 2 and "no loop.json" in missing.stderr and "Traceback" not in missing.stderr
