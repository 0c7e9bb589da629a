"""The three studies end to end (quick preset, reduced further), their statistics on fixed data,
resuming after an interruption, redrawing the figures, and bad input."""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from in_process import harvester_here
from sim import evolution
from sim.experiments import error_tolerance, flexibility, report, scalability, stats
from sim.experiments.commands import run_experiment
from sim.experiments.records import Records
from sim.experiments.settings import PRESETS, Settings, with_overrides
from sim.experiments.units import Evaluation, Evolution, folder, unit_seed

# An even smaller scale than the quick preset, so every study runs in seconds.
TINY = ["--preset", "quick", "--population", "6", "--generations", "2", "--evaluations", "1",
        "--repeats", "2", "--runs", "3", "--workers", "2"]
TINY_SETTINGS = {"population": 6, "generations": 2, "evaluations": 1, "repeats": 2, "runs": 3}
SCALABILITY = ["--standard-sizes", "1,3", "--sizes", "1,6,12"]


def harvester(*args, check=True):
    """The command line in this process (tests/in_process.py); a killed one is a process of its own."""
    return harvester_here(*args, check=check)


@pytest.fixture(scope="module")
def done(tmp_path_factory):
    """Each study run once, uninterrupted, through the command line."""
    base = tmp_path_factory.mktemp("experiments")
    out = {}
    for study, extra in (("error-tolerance", []), ("flexibility", []), ("scalability", SCALABILITY)):
        out[study] = base / study
        harvester("experiment", study, "--out", out[study], *TINY, *extra)
    return out


def read_records(root: Path) -> dict[str, bytes]:
    return {name: (root / "records" / f"{name}.jsonl").read_bytes()
            for name in ("evaluations", "generations", "strategies")}


def jsonl(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line]


# --- the report of each study ----------------------------------------------------------

EXPECTED = {
    "error-tolerance": (["Error tolerance: the best strategy of each condition (the paper's statistic)",
                         "Error tolerance across the evolutions", "Efficiency in a world with error",
                         "The paper's other numbers", "The paper's Fig. 7: laying and decay of pheromones",
                         "The abstract's claims", "Evolved parameters"],
                        ["fitness_curves.png", "efficiency.png", "parameters.png", "pheromones.png"]),
    "flexibility": (["Flexibility E2/E1: the best strategies (the paper's statistic)",
                     "Flexibility E2/E1 across the evolutions", "Efficiency across the evolutions",
                     "Is E2 different from E1?", "The paper's numbers", "The abstract's claims",
                     "Evolved parameters"], ["flexibility.png", "fitness_curves.png"]),
    "scalability": (["(a) Standard arena: the best strategy of each size (the paper's statistic)",
                     "(a) Standard arena, power law, with error, across the evolutions", "(a) Evolved parameters",
                     "(b) Large arena, evolved for each size: the best strategy (the paper's statistic)",
                     "The abstract's claims",
                     "(b) Large arena, with error", "(b) Evolved parameters against swarm size, information on",
                     "(b) Evolved parameters against swarm size, information off",
                     "(b) Dispersal: mean distance from the nest of searches and finds"],
                    ["standard_efficiency.png", "standard_fitness_curves.png", "large_efficiency_per_robot.png",
                     "large_parameters.png", "large_fitness_curves.png", "large_dispersal.png"]),
}


@pytest.mark.parametrize("study", sorted(EXPECTED))
@pytest.mark.slow
def test_report_has_every_table_and_figure(done, study):
    root = done[study]
    text = (root / "report.md").read_text()
    headings, pictures = EXPECTED[study]
    for h in headings + ["What was run", "Settings", "Figures", "Records"]:
        assert re.search(r"^## " + re.escape(h), text, re.M), h
    for name in pictures:
        assert f"]({name})" in text, name
        with Image.open(root / name) as im:
            assert im.format == "PNG" and im.size[0] > 300
    # every table is a well-formed markdown table (same number of cells on every row)
    for block in re.findall(r"((?:^\|.*\|\n)+)", text, re.M):
        widths = {line.count("|") for line in block.strip().splitlines()}
        assert len(widths) == 1, block
    data = json.loads((root / "experiment.json").read_text())
    assert data["study"] == study and data["preset"] == "quick"
    assert data["overrides"]["population"] == 6 and len(data["sessions"]) == 1
    assert "wall time of the command" in text and "preset `quick`" in text
    assert "- what preset `quick` gives up: " in text
    # a quick run is flagged, and says which statistic is which
    assert "**Not converged: GA smaller than the paper's**" in text.split("## What was run")[0]
    assert "**Which statistic is which.**" in text and "the paper's statistic" in text
    claims = text.split("## The abstract's claims")[1].split("\n## ")[0]
    assert re.search(r"\| (holds|does not hold|not tested) \|", claims), claims


@pytest.mark.parametrize("study", ["error-tolerance", "flexibility"])
@pytest.mark.slow
def test_quick_report_prints_the_paper_beside_the_measured(done, study):
    text = (done[study] / "report.md").read_text()
    head = [line for line in text.splitlines() if line.startswith("| ") and "paper" in line]
    assert head, "no table with a paper column"
    if study == "error-tolerance":
        row = next(line for line in text.splitlines() if line.startswith("| clustered | r"))
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert cells[6] == "14.0%" and cells[9] == "t(198) = 3.6, p < 0.001"
        assert cells[8].startswith("t(4) = ")  # Student over 3 + 3 hours of the best strategies
    else:
        assert "| up to 50% |" in text


@pytest.mark.parametrize("study", sorted(EXPECTED))
@pytest.mark.slow
def test_records_match_the_plan(done, study):
    """One evaluation record per planned hour, one strategy per evolution, generations of each."""
    root = done[study]
    s = report.settings_of(json.loads((root / "experiment.json").read_text()))
    plan = report.STUDIES[study].plan(s)
    evolutions = [u for u in plan if isinstance(u, Evolution)]
    evaluations = [u for u in plan if isinstance(u, Evaluation)]
    ev = jsonl(root / "records" / "evaluations.jsonl")
    assert len(ev) == sum(u.runs for u in evaluations) == len(evaluations) * 3
    assert len(jsonl(root / "records" / "strategies.jsonl")) == len(evolutions)
    assert len(jsonl(root / "records" / "generations.jsonl")) == len(evolutions) * 2
    for r in ev:
        assert r["per_robot"] == pytest.approx(r["collected"] / r["robots"])
        assert 0 <= r["collected"] <= r["finds"]
    for u in plan:
        assert (folder(root, u) / "done.json").is_file()
    for u in evolutions:
        assert (folder(root, u) / "cpfa_params.h").is_file()


@pytest.mark.slow
def test_error_tolerance_conditions(done):
    ev = jsonl(done["error-tolerance"] / "records" / "evaluations.jsonl")
    # evolved with and without error, always measured with error, 6 robots, 3 distributions
    assert {(r["evolved_error"], r["error"]) for r in ev} == {("none", "iant"), ("iant", "iant")}
    assert {r["distribution"] for r in ev} == {"clustered", "powerlaw", "random"}
    assert all(r["distribution"] == r["evolved_distribution"] and r["robots"] == 6 for r in ev)
    # the table's numbers are the records' numbers
    text = (done["error-tolerance"] / "report.md").read_text()
    e1 = np.mean([r["collected"] for r in ev if r["evolved_distribution"] == "random" and r["evolved_error"] == "none"])
    e2 = np.mean([r["collected"] for r in ev if r["evolved_distribution"] == "random" and r["evolved_error"] == "iant"])
    pooled = text.split("## Error tolerance across the evolutions")[1]
    row = next(line for line in pooled.splitlines() if line.startswith("| random | ") and "%" in line)
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == f"{e1:.1f}" and cells[2] == f"{e2:.1f}"
    assert cells[3] == f"{100 * (e2 - e1) / e1:.0f}%"


@pytest.mark.slow
def test_flexibility_covers_every_pair(done):
    ev = jsonl(done["flexibility"] / "records" / "evaluations.jsonl")
    pairs = {(r["evolved_distribution"], r["distribution"]) for r in ev}
    names = ("clustered", "powerlaw", "random")
    assert pairs == {(a, b) for a in names for b in names}
    text = (done["flexibility"] / "report.md").read_text()
    table = text.split("## Flexibility E2/E1")[1].split("\n\n")[1].splitlines()
    for i, line in enumerate(table[2:]):  # the diagonal is the reference: 100%
        assert [c.strip() for c in line.strip("|").split("|")][1 + i] == "100%"


@pytest.mark.slow
def test_scalability_curves(done):
    ev = jsonl(done["scalability"] / "records" / "evaluations.jsonl")
    large = [r for r in ev if r["part"] == "large"]
    # evolved for each size on its own size, info on and off; the 6-robot strategy on every size
    own = {(r["evolved_information"], r["robots"]) for r in large if r["evolved_robots"] == r["robots"]}
    assert own == {(i, n) for i in ("on", "off") for n in (1, 6, 12)}
    assert {r["robots"] for r in large if r["evolved_robots"] == 6} == {1, 6, 12}
    assert all(r["information"] == r["evolved_information"] for r in large)
    assert all(r["distribution"] == "large" and r["error"] == "iant" for r in large)
    assert {r["robots"] for r in ev if r["part"] == "standard"} == {1, 3}
    assert all(r["distribution"] == "powerlaw" for r in ev if r["part"] == "standard")
    # the large arena's hours also say how far from the nest they searched and found; the
    # standard arena's records are those of before the dispersal counters
    assert all(r["search_starts"] >= 1 and r["search_distance_sum"] >= 0 and r["find_distance_sum"] >= 0
               for r in large)
    assert all(r["find_distance_sum"] == 0 for r in large if r["finds"] == 0)
    assert not any("search_starts" in r for r in ev if r["part"] == "standard")


def test_dispersal_statistic_on_fixed_records():
    """Each strategy's distance is its summed distances over its count; ρ over the strategies."""
    s = Settings(repeats=1, large_sizes=(1, 6, 12), reference_size=6, parts=("large",))
    rows = []
    for n, hours in ((1, [(10.0, 5, 2.0, 1), (20.0, 5, 0.0, 0)]), (6, [(60.0, 4, 9.0, 3)]), (12, [(100.0, 2, 50.0, 5)])):
        for run, (search, starts, find, finds) in enumerate(hours):
            rows.append({"unit": f"u{n}", "part": "large", "evolved_information": "on", "information": "on",
                         "evolved_robots": n, "robots": n, "run": run, "search_distance_sum": search,
                         "search_starts": starts, "find_distance_sum": find, "finds": finds})
    recs = Records(rows, [], [])
    assert scalability.has_distances(recs)
    search = scalability.strategy_distances(recs, s, "own", "search")
    assert search == [(1, pytest.approx(0.08 * 30 / 10)), (6, pytest.approx(0.08 * 15)), (12, pytest.approx(0.08 * 50))]
    find = scalability.strategy_distances(recs, s, "own", "find")
    assert find == [(1, pytest.approx(0.08 * 2)), (6, pytest.approx(0.08 * 3)), (12, pytest.approx(0.08 * 10))]
    rho, p, k = scalability.distance_trend(search)
    assert (rho, k) == (pytest.approx(1.0), 3)
    # a strategy with no finds has no find distance, and drops out of the trend
    rows[3]["finds"] = 0
    assert math.isnan(scalability.strategy_distances(recs, s, "own", "find")[-1][1])
    assert scalability.distance_trend(scalability.strategy_distances(recs, s, "own", "find"))[2] == 2


# --- statistics on fixed data -----------------------------------------------------------

def test_ratio_and_tolerance():
    assert stats.ratio(90.0, 120.0) == pytest.approx(0.75)
    assert stats.tolerance(150.0, 120.0) == pytest.approx(0.25)
    assert stats.tolerance(60.0, 120.0) == pytest.approx(-0.5)
    assert math.isnan(stats.ratio(1.0, 0.0)) and math.isnan(stats.tolerance(1.0, 0.0))


def test_t_tests_against_closed_forms():
    # Student, n = 2 + 2 (df 2): t = (2 − 5)/sqrt(2·(1/2 + 1/2)); the t(2) CDF is 1/2 + t/(2√(2 + t²))
    r = stats.t_test([1, 3], [4, 6], welch=False)
    t = -3 / math.sqrt(2)
    assert r.t == pytest.approx(t) and r.df == pytest.approx(2)
    assert r.p == pytest.approx(1 - abs(t) / math.sqrt(2 + t * t))
    # Welch with equal n and variances is Student's
    w = stats.t_test([1, 3], [4, 6])
    assert (w.t, w.df, w.p) == pytest.approx((r.t, r.df, r.p))
    # Welch, unequal variances: t = −2.5/√(5/12 + 5/3), df by Welch–Satterthwaite
    w = stats.t_test([1, 2, 3, 4], [2, 4, 6, 8])
    va, vb = 5 / 3 / 4, 20 / 3 / 4
    assert w.t == pytest.approx(-2.5 / math.sqrt(va + vb))
    assert w.df == pytest.approx((va + vb) ** 2 / (va ** 2 / 3 + vb ** 2 / 3))
    # Student, unequal variances 8 and 2: pooled (8 + 2)/2 = 5, t = (2 − 10)/√(5·(1/2 + 1/2)), df 2
    s = stats.t_test([0, 4], [9, 11], welch=False)
    t2 = -8 / math.sqrt(5)
    assert s.t == pytest.approx(t2) and s.df == 2
    assert s.p == pytest.approx(1 - abs(t2) / math.sqrt(2 + t2 * t2))
    assert math.isnan(stats.t_test([1], [2, 3]).p)


def fake_records(values: dict[tuple, list[float]], keys: tuple[str, ...], runs_per_unit: int) -> Records:
    """Evaluation records: for every condition tuple, its values split into units of runs_per_unit."""
    rows = []
    for cond, vals in values.items():
        for u in range(len(vals) // runs_per_unit):
            for i, v in enumerate(vals[u * runs_per_unit:(u + 1) * runs_per_unit]):
                rec = dict(zip(keys, cond))
                rec.update(unit=f"{cond}/{u}", run=i, collected=v)
                rec.setdefault("robots", 6)
                rec["per_robot"] = v / rec["robots"]
                rows.append(rec)
    return Records(rows, [], [])


def test_error_tolerance_statistics_on_fixed_records():
    # two strategies per condition, two hours each: means of strategies 10, 14 (E1) and 15, 21 (E2)
    recs = fake_records({("clustered", "none"): [9, 11, 13, 15], ("clustered", "iant"): [14, 16, 20, 22]},
                        ("evolved_distribution", "evolved_error"), 2)
    (row,) = error_tolerance.tolerance_rows(recs, ["clustered"])
    assert row["E1"].mean == 12 and row["E2"].mean == 18
    assert row["tolerance"] == pytest.approx(0.5)
    # Welch over the strategy means [15, 21] vs [10, 14]: t = 6/√(18/2 + 8/2)
    assert row["test_strategies"].t == pytest.approx(6 / math.sqrt(13))
    assert row["test_strategies"].n_a == 2 and row["test_hours"].n_a == 4
    assert row["E1"].sd == pytest.approx(np.std([9, 11, 13, 15], ddof=1))


def test_flexibility_matrix_on_fixed_records():
    names = ["clustered", "random"]
    values = {("clustered", "clustered"): [100, 100], ("clustered", "random"): [80, 80],
              ("random", "random"): [50, 50], ("random", "clustered"): [60, 60]}
    # key order: (measured on, evolved for)
    recs = fake_records(values, ("distribution", "evolved_distribution"), 2)
    means, _, flex = flexibility.matrix(recs, names)
    assert means[0, 1] == 80 and means[1, 0] == 60
    assert flex == pytest.approx(np.array([[1.0, 0.8], [1.2, 1.0]]))


def test_scalability_per_robot_curve_on_fixed_records():
    rows = [{"robots": 1, "per_robot": 10.0}, {"robots": 1, "per_robot": 12.0},
            {"robots": 4, "per_robot": 8.0}, {"robots": 4, "per_robot": 14.0}]
    curve = scalability.per_robot_curve(rows, [1, 4])
    assert [c[1].mean for c in curve] == [11.0, 11.0]
    rows[2]["per_robot"] = 5.5  # mean 9.75 at 4 robots: E2/E1 = 9.75/11
    curve = scalability.per_robot_curve(rows, [1, 4])
    assert curve[1][2] == pytest.approx(9.75 / 11) and curve[0][2] == 1.0


# --- seeds, resume, replot --------------------------------------------------------------

def test_every_unit_has_its_own_seed():
    s = with_overrides(PRESETS["quick"], {"large_sizes": (1, 6, 12)})
    keys = [f"{u.study}/{u.key}" for m in (error_tolerance, flexibility, scalability) for u in m.plan(s)]
    assert len(set(keys)) == len(keys)
    seeds = {unit_seed(s.seed, k) for k in keys}
    assert len(seeds) == len(keys)
    assert unit_seed(1, keys[0]) == unit_seed(1, keys[0]) != unit_seed(2, keys[0])


@pytest.mark.slow
def test_resume_after_interruptions_gives_identical_records(done, tmp_path):
    """Stopped after some units, then in the middle of an evolution, then resumed twice."""
    root = tmp_path / "et"
    kw = dict(preset="quick", overrides=TINY_SETTINGS, log=lambda _: None)
    assert run_experiment("error-tolerance", root, stop_after=5, **kw) is None
    s = report.settings_of(json.loads((root / "experiment.json").read_text()))
    plan = error_tolerance.plan(s)
    nxt = next(u for u in plan if not (folder(root, u) / "done.json").exists())
    if isinstance(nxt, Evaluation):  # make the next unit an evolution interrupted after 1 generation
        assert run_experiment("error-tolerance", root, resume=True, stop_after=1, **kw) is None
        nxt = next(u for u in plan if not (folder(root, u) / "done.json").exists())
    assert isinstance(nxt, Evolution)
    assert evolution.run(s.ga(nxt.seed(s)), nxt.world, folder(root, nxt), None, stop_after=1,
                         show_progress=False) is None
    assert (folder(root, nxt) / "checkpoint.json").exists()
    path = run_experiment("error-tolerance", root, resume=True, **{**kw, "overrides": {}})
    assert path == root / "report.md"
    assert read_records(root) == read_records(done["error-tolerance"])
    data = json.loads((root / "experiment.json").read_text())
    assert len(data["sessions"]) == 3 and data["sessions"][-1]["units_skipped"] > 0


@pytest.mark.slow
def test_killed_command_resumes_to_the_same_records(done, tmp_path):
    """SIGKILL of the real command while it works, then `--resume`."""
    root = tmp_path / "flex"
    proc = subprocess.Popen([sys.executable, "-m", "sim.cli", "experiment", "flexibility", "--out", str(root),
                             *TINY], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env={**os.environ, "CI": "true"})
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and len(list(root.glob("units/*/*/*/done.json"))) < 3:
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL, "the command finished before it could be killed"
    assert not (root / "report.md").exists()
    harvester("experiment", "flexibility", "--out", root, "--resume", "--workers", "1")
    assert read_records(root) == read_records(done["flexibility"])


@pytest.mark.slow
def test_a_unit_gives_the_same_records_alone_and_on_dask(done, tmp_path):
    """One distribution only, on a local Dask cluster: its units are those of the full run."""
    root = tmp_path / "dask"
    tiny = TINY[:TINY.index("--workers")]
    harvester("experiment", "error-tolerance", "--out", root, *tiny, "--distributions", "random",
              "--dask-local", "1")
    full = [line for line in read_records(done["error-tolerance"])["evaluations"].decode().splitlines()
            if '"evolved_distribution": "random"' in line]
    assert read_records(root)["evaluations"].decode().splitlines() == full
    assert "Dask" in json.loads((root / "experiment.json").read_text())["sessions"][0]["executor"]


@pytest.mark.slow
def test_plot_redraws_every_figure_from_the_records(done, tmp_path):
    root = done["scalability"]
    names = EXPECTED["scalability"][1]
    p = harvester("plot", root, "-o", tmp_path / "again")
    for name in names:
        assert (tmp_path / "again" / name).is_file()
        assert f"again/{name}" in p.stdout
    # in place, after the figures are gone
    for name in names:
        (root / name).unlink()
    harvester("plot", root)
    assert all((root / name).is_file() for name in names)


# --- bad input ----------------------------------------------------------------------------

@pytest.mark.parametrize("args, message", [
    (["error-tolerance", "--repeats", "0"], "--repeats 0 is out of range"),
    (["scalability", "--sizes", "1,x"], "comma-separated whole numbers"),
    (["scalability", "--sizes", "1,3", "--reference-size", "6"], "reference swarm size 6"),
    (["flexibility", "--distributions", "clustered,nowhere"], "unknown distribution 'nowhere'"),
    (["error-tolerance", "--population", "1"], "population"),
    (["flexibility", "--resume"], "not an experiment's folder"),
    (["flexibility", "--error", "bogus"], "unknown error model 'bogus'"),
    (["error-tolerance", "--error", "none"], "not none"),
    (["scalability", "--turn", "bounce"], "invalid choice: 'bounce'"),
])
def test_bad_input_gets_a_clear_error(tmp_path, args, message):
    p = harvester_here("experiment", args[0], "--out", tmp_path / "x", *args[1:])
    assert p.returncode == 2, p.stderr
    assert message in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "x" / "units").exists()


@pytest.mark.slow
def test_distribution_files_name_their_units(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "a/../b"\ngrid = [60, 60]\npiles = [[4, 5]]\n')
    twin = tmp_path / "twin.toml"
    twin.write_text('name = "random"\ngrid = [60, 60]\npiles = [[1, 30]]\n')
    for dists, message in ((f"random,{bad}", "may hold only letters"), (f"random,{twin}", "share a unit folder")):
        p = harvester_here("experiment", "flexibility", "--out", tmp_path / "x", "--distributions", dists)
        assert p.returncode == 2 and message in p.stderr, p.stderr
        assert not (tmp_path / "x").exists()


@pytest.mark.slow
def test_refuses_to_mix_experiments_or_settings(done, tmp_path):
    root = done["error-tolerance"]
    before = read_records(root)
    for args, message in ([["error-tolerance"], "is not empty"],
                          [["flexibility", "--resume"], "holds a error-tolerance experiment"],
                          [["error-tolerance", "--resume", "--runs", "7"], "--runs 7 differs"],
                          [["error-tolerance", "--resume", "--turn", "wrap"],
                           "--turn wrap differs from the experiment's 'clip'"],
                          [["error-tolerance", "--resume", "--error", "paper"],
                           "--error paper differs from the experiment's 'iant'"],
                          [["error-tolerance", "--resume", "--preset", "paper"], "--preset paper differs"]):
        p = harvester_here("experiment", args[0], "--out", root, *args[1:])
        assert p.returncode == 2 and message in p.stderr, (args, p.stderr)
    assert read_records(root) == before
    # resuming a finished experiment runs nothing and rewrites the same records
    p = harvester("experiment", "error-tolerance", "--out", root, "--resume", "--population", "6")
    assert "[" not in p.stdout.split("wrote")[0]
    assert read_records(root) == before
    p = harvester_here("experiment")
    assert p.returncode == 2 and "error-tolerance" in p.stdout


def test_large_reduced_preset_runs_every_paper_size_with_a_smaller_ga():
    s, paper = PRESETS["large-reduced"], PRESETS["paper"]
    assert s.large_sizes == paper.large_sizes and s.parts == ("large",) and s.runs == paper.runs
    assert report.not_converged(s)  # so its report carries the banner
    # only the scale of the GA changes: the worlds, the readings and the operators are the paper's
    same = {k for k in paper.to_json() if k not in ("population", "generations", "evaluations", "repeats", "parts")}
    assert all(getattr(s, k) == getattr(paper, k) for k in same)


def test_the_folders_study_names_are_the_studies():
    from sim.experiments.folder import STUDY_NAMES

    assert sorted(STUDY_NAMES) == sorted(report.STUDIES)


# A refused command line costs no import of the studies (scipy, matplotlib) nor of the engine (numba).
PROBE = """
import json, sys
from sim.cli import main
code = main({argv!r})
print(json.dumps({{"code": code, "loaded": sorted(m for m in ("numba", "scipy", "matplotlib") if m in sys.modules)}}),
      file=sys.stderr)
"""


@pytest.mark.parametrize("args, message", [
    (["error-tolerance", "--out", "{full}"], "is not empty"),
    (["flexibility", "--out", "{old}", "--resume"], "holds a error-tolerance experiment"),
    (["error-tolerance", "--out", "{old}", "--resume", "--runs", "7"], "--runs 7 differs from the experiment's 3"),
    (["error-tolerance", "--out", "{old}", "--resume", "--preset", "paper"], "--preset paper differs"),
    (["error-tolerance", "--out", "{full}", "--resume"], "not an experiment's folder"),
    (["error-tolerance", "--out", "{old}", "--render", "--repeats", "2"], "--render takes no preset or setting"),
    (["flexibility", "--out", "{old}", "--render"], "holds a error-tolerance experiment"),
])
def test_a_refused_experiment_imports_none_of_the_heavy_modules(tmp_path, args, message):
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "keep.txt").write_text("keep")
    (tmp_path / "old").mkdir()
    settings = {**Settings().to_json(), "runs": 3}
    (tmp_path / "old" / "experiment.json").write_text(json.dumps(
        {"format": 1, "study": "error-tolerance", "preset": "quick", "overrides": {}, "settings": settings,
         "sessions": []}))
    argv = ["experiment", *(a.format(full=tmp_path / "full", old=tmp_path / "old") for a in args)]
    p = subprocess.run([sys.executable, "-c", PROBE.format(argv=argv)], capture_output=True, text=True, timeout=120,
                       env={**os.environ, "CI": "true"})
    *lines, last = p.stderr.strip().splitlines()
    assert json.loads(last) == {"code": 2, "loaded": []}, p.stderr[-800:]
    assert len(lines) == 1 and message in lines[0], lines
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["experiment.json", "full", "keep.txt", "old"]


def test_paper_preset_is_the_spec():
    s = PRESETS["paper"]
    assert (s.population, s.generations, s.evaluations, s.repeats, s.runs, s.robots) == (100, 100, 8, 10, 100, 6)
    assert s.large_sizes == (1, 3, 6, 12, 24, 48, 96, 192, 384, 768) and s.standard_sizes == (1, 3, 6)
    ga = s.ga(5)
    assert (ga.tournament_size, ga.mutation_rate, ga.mutation_sd, ga.elitism) == (2, 0.1, 0.05, 1)
    assert Settings.from_json(s.to_json()) == s


@pytest.mark.slow
def test_readings_are_recorded_and_the_defaults_change_nothing(done, tmp_path):
    root = tmp_path / "readings"
    harvester("experiment", "error-tolerance", "--out", root, *TINY, "--distributions", "random",
              "--error", "paper", "--turn", "wrap")
    data = json.loads((root / "experiment.json").read_text())
    assert data["settings"]["error"] == "paper" and data["settings"]["turn"] == "wrap"
    for err, model in (("paper", "paper"), ("none", "none")):
        cfg = json.loads((root / "units" / "evolve" / "random" / f"error-{err}" / "r00" / "config.json").read_text())
        assert cfg["world"]["switches"]["turn"] == "wrap" and cfg["world"]["error_model"]["name"] == model
    ev = jsonl(root / "records" / "evaluations.jsonl")
    assert {r["error"] for r in ev} == {"paper"} and {r["evolved_error"] for r in ev} == {"none", "paper"}
    text = (root / "report.md").read_text()
    assert "| `error` | paper |" in text and "| `turn` | wrap |" in text
    # the defaults given explicitly are the defaults: the same records, byte for byte
    again = tmp_path / "explicit"
    harvester("experiment", "error-tolerance", "--out", again, *TINY, "--error", "iant", "--turn", "clip")
    assert read_records(again) == read_records(done["error-tolerance"])
    cfg = json.loads((again / "units" / "evolve" / "random" / "error-iant" / "r00" / "config.json").read_text())
    assert cfg["world"]["switches"]["turn"] == "clip"
