"""Every command under bad input: one line, exit status 2, nothing half-written.

Of 232 bad inputs across all commands, 30 gave tracebacks and 3 never finished."""

import json
from pathlib import Path

import pytest

from in_process import harvester_here
from sim import evolution, ga
from sim.engine import LocalExecutor, WorldConfig
from sim.worlds import BUILTIN

ROOT = Path(__file__).resolve().parents[2]
STRATEGY = ROOT / "firmware" / "default_strategy.json"


def _strategy(tmp_path, name, change):
    data = json.loads(STRATEGY.read_text())
    change(data)
    path = tmp_path / name
    path.write_text(json.dumps(data))
    return path


def _cases(tmp_path):
    (tmp_path / "file.txt").write_text("not a run\n")
    (tmp_path / "deep.json").write_text("[" * 100_000 + "]" * 100_000)
    (tmp_path / "deep.toml").write_text("a = " + "[" * 100_000 + "]" * 100_000)
    seed_x = _strategy(tmp_path, "seed_x.json", lambda d: d.update(seed="x"))
    six = _strategy(tmp_path, "six.json", lambda d: d["conditions"].update(robots="six"))
    nan_fit = _strategy(tmp_path, "nan.json", lambda d: d.update(fitness=float("nan")))
    inject = _strategy(tmp_path, "inject.json", lambda d: d["conditions"].update(
        distribution='c"\n#define HEARTBEAT_DEFAULT_MS 10000\n"'))
    S = STRATEGY
    return [
        (["evaluate", S, "--runs", "2", "--csv", "/tmp"], "is a folder"),
        (["evaluate", S, "--runs", "2", "--csv", tmp_path], "is a folder"),
        (["header", S, "-o", "/proc/x.h"], "/proc/x.h"),
        (["header", S, "-o", tmp_path], "is a folder"),
        (["evolve", "--out", "/proc/x", "--population", "4", "--generations", "1", "--evaluations", "1"], "/proc/x"),
        (["evolve", "--out", tmp_path / "file.txt", "--population", "4"], "not a folder"),
        (["header", seed_x, "-o", tmp_path / "a.h"], "seed"),
        (["header", six, "-o", tmp_path / "a.h"], "conditions.robots"),
        (["header", nan_fit, "-o", tmp_path / "a.h"], "fitness"),
        (["header", inject, "-o", tmp_path / "a.h"], "conditions.distribution"),
        (["evaluate", six, "--runs", "2"], "conditions.robots"),
        (["render", seed_x, "-o", tmp_path / "r.png"], "seed"),
        (["header", tmp_path / "deep.json", "-o", tmp_path / "a.h"], "nested too deeply"),
        (["evaluate", S, "--runs", "2", "--distribution", tmp_path / "deep.json"], "recursion"),
        (["evaluate", S, "--runs", "2", "--error", tmp_path / "deep.toml"], "recursion"),
        (["plot", tmp_path / "file.txt", "-o", tmp_path / "p.png"], "not a run folder"),
        (["plot", STRATEGY], "not a run folder"),
        (["render", S, "-o", tmp_path / "r.png", "--frames", "100000000", "--gif", tmp_path / "r.gif"], "--frames"),
        (["render", S, "-o", tmp_path / "r.png", "--robots", "100000"], "at most"),
        (["tags", "print", "--ids", "0-99999999", "-o", tmp_path / "t.pdf"], "at most"),
        (["robot", "--virtual", "--speed", "nan", "--db", tmp_path / "v.db"], "--speed"),
        (["robot", "--virtual", "--speed", "inf", "--db", tmp_path / "v.db"], "--speed"),
        (["robot", "--virtual", "--minutes", "nan", "--db", tmp_path / "v.db"], "--minutes"),
        (["nest", "export", "t1", "--db", tmp_path / "none.db", "-o", "/etc/passwd"], "no such nest database"),
        (["nest", "serve", "--db", tmp_path / "n.db", "--tls-cert", "/etc/passwd", "--tls-key", "/etc/passwd"],
         "not a usable certificate"),
    ]


@pytest.mark.slow
def test_bad_inputs_end_in_one_line_and_status_2_leaving_nothing(tmp_path, monkeypatch):
    work = tmp_path / "work"
    work.mkdir()
    cases = _cases(tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())
    failures = []
    monkeypatch.chdir(work)
    for args, words in cases:  # in this process (tests/in_process.py): the same main, its exit status
        proc = harvester_here(*args)
        lines = proc.stderr.strip().splitlines()
        if proc.returncode != 2 or "Traceback" in proc.stderr or len(lines) != 1 or words not in proc.stderr:
            failures.append(f"{' '.join(map(str, args))[:120]} -> {proc.returncode}: {proc.stderr[-300:]}")
    assert not failures, "\n".join(failures)
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written beside the inputs
    assert not list(work.iterdir()) and not [p for p in Path("/tmp").glob(".tmp.*.tmp")]


def test_an_evolution_killed_before_its_first_checkpoint_resumes_by_starting_over(tmp_path):
    cfg = ga.GAConfig(population=8, generations=3, evaluations=2, seed=5)
    world = WorldConfig(distribution=BUILTIN["powerlaw"])
    with LocalExecutor(2) as ex:
        evolution.run(cfg, world, tmp_path / "whole", ex, show_progress=False)
        assert evolution.run(cfg, world, tmp_path / "cut", ex, stop_after=0, show_progress=False) is None
        assert sorted(p.name for p in (tmp_path / "cut").iterdir()) == ["config.json"]  # as if killed here
        # used to say "nothing to resume"; a rerun without --resume says "not empty"
        evolution.run(None, None, tmp_path / "cut", ex, resume=True, show_progress=False)
    for name in ("strategy.json", "generations.csv", "cpfa_params.h"):
        assert (tmp_path / "cut" / name).read_text() == (tmp_path / "whole" / name).read_text(), name
