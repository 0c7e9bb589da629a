"""`harvester experiment field-tolerance` (host/field/tolerance.py): the best strategies of an
error-tolerance experiment run in the virtual field, paired by seed. The strategies taken are the
highest final GA fitness of each condition; the command runs end to end at a tiny size and
resumes; --render rewrites the report from its records; bad options are refused in one line; the
report's verdicts follow its stated rule."""

from __future__ import annotations

import csv
import gzip
import json
import math

import numpy as np
import pytest
from scipy import stats as scipy_stats

from harvester_common.errors import UserError
from harvester_common.params import PARAMETERS, parameter_hash
from host.field import tolerance
from host.field.tolerance import Settings, best_strategies
from host.field.tolerance_report import analyse
from sim.cli import main
from sim.experiments.settings import PRESETS
from sim.strategy import load_strategy

TINY = ["--trials", "1", "--robots", "2", "--minutes", "1", "--distributions", "clustered",
        "--prediction-runs", "5", "--workers", "2"]


# ----------------------------------------------------------------------------- a synthetic source

def _params(rng) -> dict:
    return {p.name: float(rng.uniform(p.lower, min(p.upper, p.lower + 1.0))) for p in PARAMETERS}


def _source(folder, fitness: dict, packed: bool = False, damage: str | None = None):
    """An error-tolerance experiment's folder with records only: fitness[(distribution, error)]
    lists each repeat's final fitness; every strategy has 3 measured hours of its own values."""
    rng = np.random.default_rng(7)
    settings = PRESETS["quick"].to_json() | {"distributions": sorted({d for d, _ in fitness})}
    (folder / "records").mkdir(parents=True)
    (folder / "experiment.json").write_text(json.dumps({"format": 1, "study": "error-tolerance", "preset": "quick",
                                                        "overrides": {}, "settings": settings, "sessions": []}))
    strategies, evaluations = [], []
    for (d, err), values in fitness.items():
        for repeat, fit in enumerate(values):
            p = _params(rng)
            unit = f"evolve/{d}/error-{err}/r{repeat:02d}"
            h = parameter_hash(np.array([p[q.name] for q in PARAMETERS]))
            strategies.append({"unit": unit, "distribution": d, "error": err, "robots": 6, "information": "on",
                               "repeat": repeat, **p, "fitness": fit, "hash": "deadbeef" if damage == unit else h,
                               "seed": 1000 + repeat})
            evaluations += [{"evolved_distribution": d, "evolved_error": err, "evolved_robots": 6,
                             "evolved_information": "on", "repeat": repeat, "distribution": d, "error": "iant",
                             "collected": 100 * repeat + k + (50 if err == "iant" else 0), "unit": unit}
                            for k in range(3)]
    for name, rows in (("strategies", strategies), ("evaluations", evaluations), ("generations", [])):
        text = "".join(json.dumps(r) + "\n" for r in rows)
        path = folder / "records" / f"{name}.jsonl"
        if packed:
            path.with_name(path.name + ".gz").write_bytes(gzip.compress(text.encode()))
        else:
            path.write_text(text)
    return folder


def test_the_strategies_taken_are_the_highest_final_fitness_of_each_condition(tmp_path):
    fitness = {("clustered", "none"): [10.0, 30.0, 20.0], ("clustered", "iant"): [5.0, 7.0, 9.0],
               ("random", "none"): [4.0, 8.0, 8.0],  # a tie: the lowest repeat, as the study's own report
               ("random", "iant"): [3.0, 1.0, 2.0]}
    src = _source(tmp_path / "src", fitness, packed=True)
    taken = {(t["distribution"], t["role"]): t for t in best_strategies(src, ["clustered", "random"])}
    want = {("clustered", "without-error"): 1, ("clustered", "with-error"): 2, ("random", "without-error"): 1,
            ("random", "with-error"): 0}
    records = [json.loads(x) for x in gzip.decompress((src / "records" / "strategies.jsonl.gz").read_bytes())
               .decode().splitlines()]
    for key, repeat in want.items():
        t = taken[key]
        err = "none" if key[1] == "without-error" else "iant"
        assert t["repeat"] == repeat and t["evolved_error"] == err, key
        rec = next(r for r in records if r["distribution"] == key[0] and r["error"] == err and r["repeat"] == repeat)
        assert t["fitness"] == max(fitness[(key[0], err)]) == rec["fitness"]
        # the strategy file holds that record's parameters, a strategy file every command reads
        path = tmp_path / f"{key[0]}-{key[1]}.json"
        path.write_text(json.dumps(t["strategy"]))
        s = load_strategy(path)
        assert s.hash == rec["hash"] == t["hash"]
        assert s.conditions["distribution"] == key[0] and s.conditions["error"] == err and s.fitness == rec["fitness"]
        assert np.allclose(s.vector, [rec[p.name] for p in PARAMETERS])
        # the hours beside it are that strategy's own measurement in the source
        assert t["simulated"]["hours"] == [100 * repeat + k + (50 if err == "iant" else 0) for k in range(3)]


def test_a_source_without_the_distribution_or_with_damaged_records_is_refused(tmp_path):
    fitness = {("clustered", "none"): [1.0, 2.0], ("clustered", "iant"): [1.0, 2.0]}
    src = _source(tmp_path / "src", fitness)
    with pytest.raises(UserError, match="no strategies evolved for random"):
        best_strategies(src, ["random"])
    bad = _source(tmp_path / "bad", fitness, damage="evolve/clustered/error-none/r01")
    with pytest.raises(UserError, match="damaged records"):
        best_strategies(bad, ["clustered"])
    with pytest.raises(UserError, match="--source: .*no experiment.json"):
        best_strategies(tmp_path, ["clustered"])


def test_the_committed_source_gives_the_best_strategies_its_report_names(repo_root):
    taken = {(t["distribution"], t["role"]): t for t in best_strategies(tolerance.DEFAULT_SOURCE,
                                                                        ["clustered", "powerlaw", "random"])}
    report = (repo_root / "results" / "paper-error-tolerance" / "report.md").read_text()
    for d in ("clustered", "powerlaw", "random"):
        rows = [line for line in report.splitlines() if line.startswith(f"| {d} | r")]
        assert rows, d  # the best-strategy table names each condition's best as rNN
        cells = [c.strip() for c in rows[0].split("|")]
        assert cells[2] == f"r{taken[(d, 'without-error')]['repeat']:02d}"
        assert cells[4] == f"r{taken[(d, 'with-error')]['repeat']:02d}"


# ----------------------------------------------------------------------------- the report's rule

def _rows(d: str, e1, e2, minutes: float = 60.0) -> list[dict]:
    out = []
    for seed, (a, b) in enumerate(zip(e1, e2), start=1):
        for role, v in (("without-error", a), ("with-error", b)):
            out.append({"distribution": d, "role": role, "seed": seed, "per_hour": float(v), "status": "ok",
                        "prediction_mean": float(v) * minutes / 60.0})
    return out


def test_the_tolerance_and_its_tests_are_those_of_the_paired_trials():
    s = Settings(trials=4, distributions=("clustered",))
    e1, e2 = [20.0, 30.0, 25.0, 35.0], [24.0, 33.0, 31.0, 37.0]
    a = analyse(_rows("clustered", e1, e2), s, "clustered")
    assert a["n"] == 4 and a["seeds"] == [1, 2, 3, 4]
    assert a["tolerance"] == pytest.approx((np.mean(e2) - np.mean(e1)) / np.mean(e1))
    # Student's t by hand: pooled variance, df 2n − 2
    sp = math.sqrt((np.var(e1, ddof=1) + np.var(e2, ddof=1)) / 2)
    t = (np.mean(e2) - np.mean(e1)) / (sp * math.sqrt(2 / 4))
    assert a["student"].t == pytest.approx(t) and a["student"].df == 6
    # the paired test is the one-sample t of the differences, df n − 1
    d = np.subtract(e2, e1)
    assert a["paired"].t == pytest.approx(d.mean() / (d.std(ddof=1) / 2)) and a["paired"].df == 3
    assert a["paired"].p == pytest.approx(2 * scipy_stats.t.sf(abs(a["paired"].t), 3))
    # the tolerance's interval holds the point and is Fieller's: at each bound the paired t of E2 − R·E1
    # is exactly the critical value
    lo, hi = a["ci_tolerance"]
    assert lo < a["tolerance"] < hi
    crit = scipy_stats.t.ppf(0.975, 3)
    for bound in (lo, hi):
        r = 1 + bound
        x = np.asarray(e2) - r * np.asarray(e1)
        assert abs(x.mean() / (x.std(ddof=1) / 2)) == pytest.approx(crit)


@pytest.mark.parametrize("d, e2_shift, verdict", [
    ("clustered", 5.0, True),    # positive and significant: as the paper's 14 %
    ("clustered", -5.0, False),  # significant, the other way
    ("clustered", 0.1, False),   # positive, not significant
    ("random", 0.1, True),       # the paper: no significant difference
    ("random", 5.0, False),
])
def test_the_verdict_follows_the_stated_rule(d, e2_shift, verdict):
    rng = np.random.default_rng(3)
    e1 = 100 + rng.normal(0, 1.0, 10)
    e2 = e1.mean() + e2_shift + rng.normal(0, 1.0, 10)
    a = analyse(_rows(d, e1, e2), Settings(trials=10, distributions=(d,)), d)
    assert a["holds"] is verdict, (a["tolerance"], a["student"])


def test_one_pair_is_not_tested_and_a_failed_trial_leaves_its_pair_out():
    s = Settings(trials=3, distributions=("powerlaw",))
    rows = _rows("powerlaw", [10, 11, 12], [12, 13, 14])
    assert analyse(rows[:2], s, "powerlaw")["holds"] is None
    rows[3]["status"] = "failed"  # seed 2, with error
    a = analyse(rows, s, "powerlaw")
    assert a["seeds"] == [1, 3] and a["E1"] == [10.0, 12.0]


# ----------------------------------------------------------------------------- the command

def _run(*argv) -> int:
    try:
        return main(list(argv))
    except SystemExit as exc:
        return exc.code


def _records(out) -> list[dict]:
    with (out / "records" / "trials.csv").open() as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("ftol") / "exp"
    assert _run("experiment", "field-tolerance", "--out", str(out), *TINY) == 0
    return out


@pytest.mark.slow
def test_the_command_runs_end_to_end_and_reports_the_table(tiny):
    report = (tiny / "report.md").read_text()
    assert "## Error tolerance in the virtual field (the paper's Fig. 6b)" in report
    row = next(line for line in report.splitlines() if line.startswith("| clustered | 1 |"))
    assert "14.0%" in row and "not tested" in row  # the paper's physical value beside it; one pair: no test
    assert "Smaller than the paper's trials" in report and (tiny / "tolerance.png").stat().st_size > 0
    recs = _records(tiny)
    assert [(r["distribution"], r["role"], r["seed"]) for r in recs] == [
        ("clustered", "without-error", "1"), ("clustered", "with-error", "1")]
    trials = {}
    for r in recs:  # each record is its trial's, and the trial ran the strategy taken for it
        trial = json.loads((tiny / "trials" / r["trial"] / "trial.json").read_text())
        strategy = load_strategy(tiny / "strategies" / f"clustered-{r['role']}.json")
        assert trial["strategy"] == strategy.hash == r["strategy"]
        assert int(r["collected"]) == trial["collected"] and float(r["per_hour"]) == trial["collected"] * 60.0
        assert trial["robots"] == 2 and trial["minutes"] == 1.0 and trial["robot_profile"]["name"] == "iant-2015"
        trials[r["role"]] = trial
    # the pair shares its seed, so its floor and its robots' own draws
    a, b = trials["without-error"], trials["with-error"]
    assert a["seed"] == b["seed"] and a["tags_in_plan"] == b["tags_in_plan"]
    assert a["robot_constants"] == b["robot_constants"]
    assert a["strategy"] != b["strategy"]
    desc = json.loads((tiny / "field-tolerance.json").read_text())
    assert desc["sessions"][0]["trials_run"] == 2 and desc["settings"]["robots"] == 2


@pytest.mark.slow
def test_render_rewrites_the_same_report_from_the_records_alone(tiny, tmp_path):
    import shutil

    packed = tmp_path / "packed"  # what a committed copy keeps: no trials/
    shutil.copytree(tiny, packed, ignore=shutil.ignore_patterns("trials"))
    (packed / "report.md").unlink()
    assert _run("experiment", "field-tolerance", "--out", str(packed), "--render") == 0
    want = (tiny / "report.md").read_text().replace(str(tiny), str(packed))
    assert (packed / "report.md").read_text() == want


@pytest.mark.slow
def test_a_resumed_experiment_keeps_its_settings_and_grows_by_trials(tiny, tmp_path, capsys):
    import shutil

    out = tmp_path / "exp"
    shutil.copytree(tiny, out)
    before = {r["trial"]: r for r in _records(out)}
    for argv, words in [(["--robots", "3"], "--robots 3 differs from the experiment's 2"),
                        (["--trials", "0"], "--trials"),
                        (["--distributions", "random"], "--distributions random differs"),
                        (["--minutes", "2"], "--minutes 2 differs")]:
        assert _run("experiment", "field-tolerance", "--out", str(out), "--resume", *argv) == 2
        err = capsys.readouterr().err
        assert words in err and err.count("\n") == 1, err
    assert _run("experiment", "field-tolerance", "--out", str(out), "--resume", "--trials", "2", "--workers", "2") == 0
    recs = _records(out)
    assert [r["seed"] for r in recs] == ["1", "1", "2", "2"]
    for r in recs[:2]:  # the first pair was not run again
        assert r["resumed"] == "True" and r["collected"] == before[r["trial"]]["collected"]
    desc = json.loads((out / "field-tolerance.json").read_text())
    assert desc["settings"]["trials"] == 2
    assert [(x["trials_run"], x["trials_skipped"]) for x in desc["sessions"]] == [(2, 0), (2, 2)]
    assert next(line for line in (out / "report.md").read_text().splitlines()
                if line.startswith("| clustered | 2 |"))
    assert _run("experiment", "field-tolerance", "--out", str(out), "--resume", "--trials", "1") == 2
    assert "fewer than the experiment's 2" in capsys.readouterr().err


@pytest.mark.parametrize("argv, words", [
    (["--distributions", "clustered,foo"], "'foo' is not one of the paper's"),
    (["--distributions", "random,random"], "named twice"),
    (["--robots", "65"], "--robots must be 1…64"),
    (["--minutes", "0.2"], "--minutes must be 0.5…1440"),
    (["--trials", "2000"], "a batch takes at most"),
    (["--robot-profile", "no-such-profile"], "robot profile"),
    (["--source", "."], "--source: "),
    (["--render", "--trials", "3"], "--render takes no setting"),
    (["--render", "--resume"], "exclude each other"),
    (["--resume"], "not a field-tolerance experiment's folder"),
    (["--render"], "not a field-tolerance experiment's folder"),
])
def test_bad_options_are_one_line_and_leave_nothing(tmp_path, capsys, argv, words):
    out = tmp_path / "exp"
    assert _run("experiment", "field-tolerance", "--out", str(out), *argv) == 2
    err = capsys.readouterr().err
    assert words in err and err.count("\n") == 1 and "Traceback" not in err, err
    assert not out.exists()


def test_a_folder_that_is_not_empty_needs_resume(tmp_path, capsys):
    out = tmp_path / "exp"
    out.mkdir()
    (out / "something").write_text("x")
    assert _run("experiment", "field-tolerance", "--out", str(out)) == 2
    assert "is not empty: use --resume" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["something"]
