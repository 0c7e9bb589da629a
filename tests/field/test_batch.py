"""A batch of virtual field trials (`trial --virtual --seeds`, host.field.batch): each trial a unit
on the executor, in its own process and folder, the same trial as when run alone; one table; a
batch killed with SIGKILL resumes where it was; contradicting options are refused."""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from harvester_common.bounds import MAX_SEED, MAX_TRIALS
from harvester_common.errors import UserError
from host.field.batch import COLUMNS, TrialSpec, parse_seeds, repeat_seeds, run_batch
from sim.cli import main

# Small enough to run in seconds, large enough that tags are collected.
COMMON = ["--robots", "2", "--minutes", "1", "--prediction-runs", "5"]
SEEDS = (1, 2)


def _spec(seed: int, **kw) -> TrialSpec:
    return TrialSpec(seed=seed, robots=2, minutes=1, prediction_runs=5, **kw)


def _trial(folder) -> dict:
    return json.loads((folder / "trial.json").read_text())


def _table(out) -> list[dict]:
    with (out / "trials.csv").open() as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    out = tmp_path_factory.mktemp("batch") / "b"
    assert main(["trial", "--virtual", "--seeds", "1:2", *COMMON, "--workers", "2", "--out", str(out)]) == 0
    return out


@pytest.mark.slow
def test_a_batch_gives_each_trial_as_when_it_runs_alone(batch, tmp_path):
    for seed in SEEDS:
        alone = tmp_path / f"alone-{seed}"
        assert main(["trial", "--virtual", "--seed", str(seed), *COMMON, "--out", str(alone)]) == 0
        a, b = _trial(alone), _trial(batch / f"seed-{seed}")
        for key in ("seed", "robots", "minutes", "strategy", "collected", "collected_per_robot", "claims",
                    "sim_prediction", "sim_prediction_on_plan", "robot_constants"):
            assert a[key] == b[key], (seed, key)
    assert sum(_trial(batch / f"seed-{s}")["collected"] for s in SEEDS) > 0  # the comparison is not of nothing


@pytest.mark.slow
def test_the_table_has_a_row_per_trial_from_its_record(batch):
    rows = _table(batch)
    assert list(rows[0]) == list(COLUMNS)
    assert [r["trial"] for r in rows] == ["seed-1", "seed-2"]
    for r in rows:
        rec = _trial(batch / r["trial"])
        unit = json.loads((batch / r["trial"] / "unit.json").read_text())
        assert int(r["seed"]) == rec["seed"] and r["strategy"] == rec["strategy"]
        assert r["robot_profile"] == rec["robot_profile"]["name"] == "iant-2015"
        assert int(r["robots"]) == 2 and float(r["minutes"]) == 1.0 and r["distribution"] == "clustered"
        assert r["speed"] == "max" and r["plan"] == "" and r["firmware"] == "standin"
        assert int(r["collected"]) == rec["collected"]
        assert float(r["prediction_mean"]) == rec["sim_prediction"]["mean"]
        assert float(r["prediction_sd"]) == rec["sim_prediction"]["sd"]
        assert int(r["prediction_runs"]) == 5
        assert float(r["wall_s"]) == unit["wall_s"] >= float(r["trial_wall_s"]) == rec["wall_seconds"]
        assert r["status"] == "ok" and r["resumed"] == "False" and r["error"] == "" and r["lost"] == "0"
    assert not (batch / ".partial").exists()  # nothing left under way
    pd = pytest.importorskip("pandas")
    pytest.importorskip("pyarrow")
    frame = pd.read_parquet(batch / "trials.parquet")
    assert list(frame.columns) == list(COLUMNS)
    assert frame["collected"].tolist() == [int(r["collected"]) for r in rows]


@pytest.mark.slow
def test_a_rerun_skips_the_finished_trials_and_refuses_contradicting_options(batch, capsys):
    before = {s: os.stat(batch / f"seed-{s}" / "trial.json").st_mtime_ns for s in SEEDS}
    rows_before = _table(batch)
    # the same batch again (--speed and --workers do not change a trial's result)
    assert main(["trial", "--virtual", "--seeds", "1:2", *COMMON, "--speed", "500", "--workers", "1",
                 "--out", str(batch)]) == 0
    assert "2 finished before, 0 now" in capsys.readouterr().out
    assert {s: os.stat(batch / f"seed-{s}" / "trial.json").st_mtime_ns for s in SEEDS} == before
    rows = _table(batch)
    assert [r["resumed"] for r in rows] == ["True", "True"]
    assert [{k: v for k, v in r.items() if k != "resumed"} for r in rows] == \
        [{k: v for k, v in r.items() if k != "resumed"} for r in rows_before]
    # options that contradict the batch's: one line naming the difference, nothing changed
    for extra, words in ((["--robots", "3", "--minutes", "1", "--prediction-runs", "5"], "robots 2, not 3"),
                         ([*COMMON, "--robot-profile", "ideal"], "robot profile iant-2015, not ideal"),
                         ([*COMMON, "--distribution", "powerlaw"], "clustered, not powerlaw"),
                         ([*COMMON[:4], "--prediction-runs", "6"], "prediction runs 5, not 6")):
        assert main(["trial", "--virtual", "--seeds", "1:3", *extra, "--out", str(batch)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and words in err, err
    assert not (batch / "seed-3").exists() and not (batch / ".partial").exists()
    assert {s: os.stat(batch / f"seed-{s}" / "trial.json").st_mtime_ns for s in SEEDS} == before


@pytest.mark.slow
def test_a_mixed_batch_checks_each_finished_trial_against_its_spec(batch, tmp_path):
    out = tmp_path / "mixed"
    out.mkdir()
    shutil.copytree(batch / "seed-1", out / "one")
    (out / "batch.json").write_text(json.dumps({"format": 1, "conditions": None}))
    rows = run_batch([_spec(1, name="one")], out)  # finished: nothing runs
    assert rows[0]["resumed"] is True and rows[0]["collected"] == _trial(batch / "seed-1")["collected"]
    with pytest.raises(UserError, match="robot profile iant-2015, not ideal"):
        run_batch([_spec(1, name="one", robot_profile="ideal")], out)
    from host.field.trial import DEFAULT_STRATEGY

    other = tmp_path / "strategy.json"
    s = json.loads(DEFAULT_STRATEGY.read_text())
    s["parameters"]["probability_switch_to_search"] = 0.5
    s.pop("hash", None)
    other.write_text(json.dumps(s))
    with pytest.raises(UserError, match=r"strategy \w{8}, not \w{8}"):
        run_batch([_spec(1, name="one", strategy=str(other))], out)
    with pytest.raises(UserError, match="holds a batch of mixed trials"):
        run_batch([_spec(1, name="one")], out, uniform=True)


def _wait(predicate, seconds: float, what: str) -> None:
    t0 = time.monotonic()
    while not predicate():
        if time.monotonic() - t0 > seconds:
            raise AssertionError(f"not within {seconds:g} s: {what}")
        time.sleep(0.1)


@pytest.mark.slow
def test_a_batch_killed_with_sigkill_resumes_skipping_what_finished(batch, tmp_path, repo_root, capsys):
    out = tmp_path / "killed"
    argv = ["trial", "--virtual", "--seeds", "1:2", *COMMON, "--workers", "1", "--out", str(out)]
    p = subprocess.Popen([sys.executable, "-m", "sim.cli", *argv], cwd=repo_root, stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL, env={**os.environ, "CI": "true"})
    try:
        _wait(lambda: (out / "seed-1").exists() or p.poll() is not None, 300, "the first trial finished")
        os.kill(p.pid, signal.SIGKILL)  # the batch dies mid-way: seed-2 under way in its own process
    finally:
        p.kill()
        p.wait()
    assert (out / ".partial" / "seed-2").is_dir() and not (out / "seed-2").exists()
    finished_at = os.stat(out / "seed-1" / "trial.json").st_mtime_ns
    # the trial process of seed-2 ends with its batch (its stdin closed), so the re-run can take it
    import fcntl

    def lock_free() -> bool:
        fd = os.open(out / ".partial" / "seed-2.lock", os.O_RDWR)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return True
        except BlockingIOError:
            return False
        finally:
            os.close(fd)

    _wait(lock_free, 30, "the orphaned trial process ended")
    assert main(argv) == 0
    assert "1 finished before, 1 now" in capsys.readouterr().out
    assert os.stat(out / "seed-1" / "trial.json").st_mtime_ns == finished_at
    rows = _table(out)
    assert [(r["trial"], r["resumed"], r["status"]) for r in rows] == [("seed-1", "True", "ok"),
                                                                        ("seed-2", "False", "ok")]
    for s in SEEDS:  # the same trials as the batch that was never killed
        assert _trial(out / f"seed-{s}")["claims"] == _trial(batch / f"seed-{s}")["claims"]
    assert not (out / ".partial").exists()


@pytest.mark.slow
def test_a_batch_runs_on_a_dask_cluster_too(batch, tmp_path):
    from sim.executors import open_executor

    out = tmp_path / "dask"
    out.mkdir()
    shutil.copytree(batch / "seed-1", out / "seed-1")  # finished before: only seed-2 runs on the cluster
    shutil.copy(batch / "batch.json", out / "batch.json")
    done = []
    with open_executor(dask_local=1) as executor:
        rows = run_batch([_spec(1), _spec(2)], out, executor, progress=done.append, uniform=True)
    assert done == [1, 1]
    assert [r["resumed"] for r in rows] == [True, False]
    assert _trial(out / "seed-2")["claims"] == _trial(batch / "seed-2")["claims"]


@pytest.mark.parametrize("argv, words", [
    (["--seeds", "5:1"], "runs down; write 1:5"),
    (["--seeds", "x"], "write A:B"),
    (["--seeds", "1:"], "write A:B"),
    (["--seeds=-3:2"], "write A:B"),
    (["--seeds", "1:1000000000000"], f"a batch takes at most {MAX_TRIALS}"),
    (["--seeds", f"1,{MAX_SEED + 1}"], "out of range"),
    (["--seeds", "1:3,2"], "seed 2 is given twice"),
    (["--seeds", "1:2", "--seed", "4"], "leave out --seed"),
    (["--seed", str(MAX_SEED), "--repeat", "2"], "passes"),
    (["--repeat", "0"], "--repeat 0 is out of range"),
    (["--seeds", "1:2", "--port", "8000"], "--port"),
    (["--workers", "2"], "go with a batch"),
    (["--seeds", "1:2", "--foxglove", "8765"], "a batch streams none of its trials live"),
    (["--seeds", "1:2", "--robots", "100"], "--robots must be 1…64"),
    (["--seeds", "1:2", "--minutes", "0.1"], "--minutes must be"),
    (["--seeds", "1:2", "--fault", "kill-app@10+5:9", "--robots", "2"], "name a robot 1…2"),
    (["--seeds", "1:2", "--strategy", "missing.json"], "missing.json: no such file"),
])
def test_a_bad_batch_is_one_line_and_exit_2_leaving_nothing(tmp_path, monkeypatch, capsys, argv, words):
    monkeypatch.chdir(tmp_path)
    assert main(["trial", "--virtual", *argv, "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err and words in err, err
    assert list(tmp_path.iterdir()) == []


def test_a_batch_needs_its_folder(tmp_path, capsys):
    assert main(["trial", "--virtual", "--seeds", "1:2"]) == 2
    assert "needs --out" in capsys.readouterr().err
    (tmp_path / "t").mkdir()
    (tmp_path / "t" / "nest.db").write_text("")
    assert main(["trial", "--virtual", "--seeds", "1:2", *COMMON, "--out", str(tmp_path / "t")]) == 2
    assert "not a batch's folder" in capsys.readouterr().err
    assert sorted(p.name for p in (tmp_path / "t").iterdir()) == ["nest.db"]


# ----------------------------------------------------------------------------- --seeds, by hypothesis

def _render(items) -> str:
    return ",".join(str(a) if a == b else f"{a}:{b}" for a, b in items)


@st.composite
def seed_lists(draw):
    """Disjoint ranges and single seeds in any order: the text and the seeds it means."""
    starts = draw(st.lists(st.integers(0, 10**6), min_size=1, max_size=8, unique=True))
    items = []
    taken: set[int] = set()
    for a in starts:
        b = a + draw(st.integers(0, 20))
        if taken & set(range(a, b + 1)):
            continue
        taken |= set(range(a, b + 1))
        items.append((a, b))
    return items


@given(seed_lists())
@settings(max_examples=200, deadline=None)
def test_seeds_read_as_written(items):
    want = [s for a, b in items for s in range(a, b + 1)]
    assert parse_seeds(_render(items)) == want
    assert parse_seeds(_render(items).replace(",", " , ")) == want  # spaces round the commas


@given(st.text(max_size=40))
@settings(max_examples=500, deadline=None)
def test_any_seeds_text_is_seeds_or_one_line_of_error(text):
    try:
        seeds = parse_seeds(text)
    except UserError as exc:
        assert "\n" not in str(exc) and str(exc).startswith("--seeds")
        return
    assert seeds and len(set(seeds)) == len(seeds) <= MAX_TRIALS
    assert all(isinstance(s, int) and 0 <= s <= MAX_SEED for s in seeds)


@given(st.integers(0, MAX_SEED), st.integers(-5, MAX_TRIALS + 5))
@settings(max_examples=200, deadline=None)
def test_repeat_is_consecutive_seeds_or_refused(first, n):
    try:
        seeds = repeat_seeds(first, n)
    except UserError:
        assert not 1 <= n <= MAX_TRIALS or first + n - 1 > MAX_SEED
        return
    assert seeds == list(range(first, first + n))


def test_a_huge_range_is_refused_before_it_is_built():
    # counted, not listed: 2**63 seeds would never fit in memory
    with pytest.raises(UserError, match=f"a batch takes at most {MAX_TRIALS}"):
        parse_seeds(f"0:{MAX_SEED}")
    with pytest.raises(UserError, match="characters"):
        parse_seeds(",".join(str(k) for k in range(5000)))


@pytest.mark.slow
def test_a_trial_that_fails_is_a_row_that_says_why_and_is_run_again_later(tmp_path):
    from host.plan.layout import make_plan

    plan = tmp_path / "plan.csv"
    plan.write_text(make_plan("clustered", 4).csv_text())
    specs = [TrialSpec(seed=s, robots=1, minutes=0.5, prediction_runs=2, plan=str(plan)) for s in (1, 2)]
    out = tmp_path / "b"
    # the plan is checked before anything runs, then taken away after the first trial
    rows = run_batch(specs, out, on_row=lambda r: plan.unlink(missing_ok=True))
    assert [r["status"] for r in rows] == ["ok", "failed"]
    assert "no such plan file" in rows[1]["error"] and rows[1]["collected"] is None
    assert rows[1]["strategy"] == rows[0]["strategy"] and rows[1]["robot_profile"] == "iant-2015"
    assert (out / "seed-1" / "trial.json").exists() and not (out / "seed-2").exists()
    assert json.loads((out / ".partial" / "seed-2" / "unit.json").read_text())["status"] == "failed"
    assert [r["status"] for r in _table(out)] == ["ok", "failed"]
    with pytest.raises(UserError, match="no such plan file"):  # a re-run checks the plan first
        run_batch(specs, out)
    plan.write_text(make_plan("clustered", 4).csv_text())
    rows = run_batch(specs, out)  # the failed trial afresh, the finished one kept
    assert [(r["status"], r["resumed"]) for r in rows] == [("ok", True), ("ok", False)]
    assert not (out / ".partial").exists()


def test_a_spec_made_in_python_is_checked_in_one_line(tmp_path):
    for spec, words in ((TrialSpec(seed="1"), "seed must be an integer"),
                        (TrialSpec(seed=1, robots=2.5), "robots must be an integer"),
                        (TrialSpec(seed=1, minutes=float("nan")), "minutes must be a finite number"),
                        (TrialSpec(seed=1, distribution="clustered", plan="p.csv"), "not both"),
                        (TrialSpec(seed=1, faults="kill-app@1+1:1"), "faults must be a list"),
                        (TrialSpec(seed=1, name="../up"), "trial name"),
                        (TrialSpec(seed=-1), "the seed must be")):
        with pytest.raises(UserError, match=words):
            run_batch([spec], tmp_path / "b")
    with pytest.raises(UserError, match="named seed-1"):
        run_batch([TrialSpec(seed=1), TrialSpec(seed=1)], tmp_path / "b")
    assert not (tmp_path / "b").exists()


def test_a_batch_gives_each_trial_its_durability_and_nest_hop(tmp_path, monkeypatch):
    """--durability and --robots-over-tcp reach each trial of a batch as they reach a single trial
    (they change its cost, not its result: a resumed batch may change them). A batch's trials commit
    without fsync unless asked (it runs an unfinished trial again); a single trial fsyncs, as a robot."""
    import host.field.trial
    from host.field.commands import batch_specs
    from sim.cli import build_parser, main

    base = ["trial", "--virtual", "--robots", "2", "--minutes", "1", "--seeds", "3:4", "--out", str(tmp_path / "b")]
    for extra, durability, tcp in (([], "crash", False), (["--durability", "power-loss"], "power-loss", False),
                                   (["--robots-over-tcp"], "crash", True)):
        specs = batch_specs(build_parser().parse_args(base + extra))
        assert [s.seed for s in specs] == [3, 4]
        for spec in specs:
            assert (spec.durability, spec.robots_over_tcp) == (durability, tcp)
            again = TrialSpec.from_json(json.loads(json.dumps(spec.to_json())))  # as a unit gets it
            o = again.options(tmp_path / "t")
            assert (o.durability, o.robots_over_tcp) == (durability, tcp)
    seen = []

    class Stop(Exception):
        pass

    class Caught:  # the single trial's options, taken before anything runs
        def __init__(self, options):
            seen.append(options.durability)
            raise Stop

    monkeypatch.setattr(host.field.trial, "Trial", Caught)
    for extra, durability in (([], "power-loss"), (["--durability", "crash"], "crash")):
        with pytest.raises(Stop):
            main(["trial", "--virtual", "--robots", "1", "--minutes", "1", "--out", str(tmp_path / "one"), *extra])
    assert seen == ["power-loss", "crash"]
    with pytest.raises(UserError, match="durability"):
        TrialSpec(seed=1, durability="sometimes").options(tmp_path / "t")
    with pytest.raises(UserError, match="durability must be text"):
        TrialSpec(seed=1, durability=3).check_types()


def test_a_finished_trials_folder_is_fsynced_whole(tmp_path, monkeypatch):
    """Before a trial's folder takes its name, every file and folder in it is fsynced: its databases
    may have committed without fsync (a batch's durability), its figures were written plainly."""
    import os

    from host.field import batch as batch_mod

    tree = tmp_path / "seed-1"
    (tree / "robots" / "r1").mkdir(parents=True)
    files = [tree / "nest.db", tree / "trial.png", tree / "robots" / "r1" / "outbox.sqlite"]
    for f in files:
        f.write_bytes(b"x")
    (tree / "link").symlink_to(tmp_path / "elsewhere")  # a link to nowhere is not followed
    synced = []
    real_fsync = os.fsync

    def spy(fd):
        synced.append(os.readlink(f"/proc/self/fd/{fd}"))
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", spy)
    batch_mod._fsync_tree(tree)
    assert sorted(synced) == sorted(map(str, files + [tree, tree / "robots", tree / "robots" / "r1"]))
