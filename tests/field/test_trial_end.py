"""A trial's end loses nothing: every outbox is delivered before the run stops, a fault that
outlasts the trial ends with it (and says so), and what is lost anyway is counted and makes the
trial's exit status say so. Faults that overlap, a bad --port or too short a trial are refused
before anything is written."""

from __future__ import annotations

import json
import socket
import sqlite3

import pytest

from host.field.trial import Fault, Trial, TrialOptions
from host.plan.layout import make_plan
from host.robot.nest_client import Outbox
from sim.cli import main


def _refused(outbox_path):
    """What an outbox set aside, less claims answered "already read" (an answer, not a loss)."""
    ob = Outbox(outbox_path)
    try:
        return [r for r in ob.set_aside()
                if not (r["kind"] == "claim" and r["status"] == 409 and r["answer"].get("granted") is False)], len(ob)
    finally:
        ob.close()


@pytest.mark.slow
def test_a_normal_end_settles_nothing_as_refused(tmp_path):
    rec = Trial(TrialOptions(robots=3, plan=make_plan("clustered", 4), seed=4, minutes=1.0, out=tmp_path,
                             progress=False, prediction_runs=5)).run()
    for name in ("r1", "r2", "r3"):
        refused, queued = _refused(tmp_path / "robots" / name / "outbox.sqlite")
        assert refused == [] and queued == 0, (name, refused[:3])
    assert rec["lost"] == {} and rec["complete"] is True
    with sqlite3.connect(tmp_path / "nest.db") as conn:
        # every robot's last word (the idle pose it queued as its app stopped) reached the run
        last = conn.execute("SELECT robot, state FROM poses p WHERE seq = (SELECT MAX(seq) FROM poses q "
                            "WHERE q.robot = p.robot) ORDER BY robot").fetchall()
        stopped = conn.execute("SELECT stopped_at FROM runs").fetchone()[0]
    assert last == [("r1", "idle"), ("r2", "idle"), ("r3", "idle")]
    assert stopped is not None


@pytest.mark.slow
def test_a_nest_outage_past_the_end_loses_nothing(tmp_path, capsys):
    out = tmp_path / "t"
    assert main(["trial", "--virtual", "--robots", "2", "--minutes", "1", "--fault", "kill-nest@20+1000",
                 "--prediction-runs", "5", "--out", str(out)]) == 0
    rec = json.loads((out / "trial.json").read_text())
    assert [(f["phase"], f["t"], f.get("at_trial_end", False)) for f in rec["faults"]] == \
        [("begin", 20.0, False), ("end", 60.0, True)]
    assert rec["lost"] == {} and rec["complete"] is True
    with sqlite3.connect(out / "nest.db") as conn:
        during = conn.execute("SELECT COUNT(*) FROM poses WHERE t > 21 AND t < 59").fetchone()[0]
        for name in ("r1", "r2"):
            seqs = [r[0] for r in conn.execute("SELECT seq FROM poses WHERE robot = ? ORDER BY seq", (name,))]
            assert seqs == list(range(len(seqs)))  # none missing
    assert during > 20  # the outage's telemetry reached the nest at the end
    for name in ("r1", "r2"):
        assert _refused(out / "robots" / name / "outbox.sqlite") == ([], 0)


@pytest.mark.slow
def test_records_that_never_reach_the_nest_are_counted_and_the_exit_status_says_so(tmp_path, capsys):
    out = tmp_path / "t"
    # r1's outbox holds a pose of a run this nest never had (an outbox reused from another nest)
    ob = Outbox(out / "robots" / "r1" / "outbox.sqlite")
    ob.put("pose", "another-nests-run", {"seq": 0, "t": 1.0, "x": 0.0, "y": 0.0, "heading_deg": 0.0,
                                         "state": "at_nest"})
    ob.close()
    assert main(["trial", "--virtual", "--robots", "1", "--minutes", "0.5", "--prediction-runs", "2",
                 "--out", str(out)]) == 1
    printed = capsys.readouterr().out
    assert "incomplete: records that never reached the nest: pose 1" in printed
    rec = json.loads((out / "trial.json").read_text())
    assert rec["lost"] == {"pose": 1} and rec["complete"] is False
    assert "**Incomplete:**" in (out / "report.md").read_text() and "1 pose." in (out / "report.md").read_text()


@pytest.mark.parametrize("faults", [
    ["kill-nest@10+30", "kill-nest@20+5"],
    ["hide-beacon@0+50", "hide-beacon@49+1"],
    ["kill-app@10+30:1", "unplug@30+5:1"],
])
def test_overlapping_faults_are_refused_before_anything_is_written(tmp_path, capsys, faults):
    out = tmp_path / "t"
    argv = ["trial", "--virtual", "--minutes", "1", "--out", str(out)]
    for f in faults:
        argv += ["--fault", f]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "overlap" in err and err.count("\n") == 1
    assert not out.exists()


def test_faults_one_after_the_other_or_on_different_robots_are_taken():
    TrialOptions(robots=2, plan=None, seed=1, minutes=1.0, out=None,
                 faults=[Fault("kill-nest", 10, 10), Fault("kill-nest", 20, 5), Fault("kill-app", 10, 30, 0),
                         Fault("kill-app", 10, 30, 1)]).check()


@pytest.mark.parametrize("argv, message", [
    (["--port", "-1"], "--port -1 is out of range"),
    (["--port", "99999"], "--port 99999 is out of range"),
    (["--minutes", "0.05"], "--minutes must be"),
    (["--fault", "kill-nest@60+5"], "begins at or after the trial's end"),
])
def test_bad_trial_options_are_refused_before_anything_is_written(tmp_path, capsys, argv, message):
    out = tmp_path / "t"
    assert main(["trial", "--virtual", "--minutes", "1", "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not out.exists()


def test_a_busy_port_is_refused_before_anything_is_written(tmp_path, capsys):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        assert main(["trial", "--virtual", "--minutes", "1", "--port", str(port), "--out", str(tmp_path / "t")]) == 2
    err = capsys.readouterr().err
    assert f"--port {port}: cannot listen on 127.0.0.1:{port}" in err and err.count("\n") == 1
    assert not (tmp_path / "t").exists()


def _running_run(tmp_path):
    from host.nest import db, store
    from harvester_common.params import as_dict
    from sim.strategy import load_strategy
    from host.field.trial import DEFAULT_STRATEGY

    path = tmp_path / "nest.db"
    conn = db.connect(path)
    conn.execute("BEGIN IMMEDIATE")
    store.start_run(conn, 1000.0, name="open", started_by="test", distribution="clustered",
                    parameters=as_dict(load_strategy(DEFAULT_STRATEGY).vector))
    conn.execute("COMMIT")
    conn.close()
    plan = tmp_path / "plan.csv"
    plan.write_text("tag,x_cm,y_cm\nT000,0,100\n")
    return path, plan


def test_trial_report_refuses_a_run_never_stopped(tmp_path, capsys):
    path, plan = _running_run(tmp_path)
    assert main(["trial", "report", "--run", "open", "--db", str(path), "--plan", str(plan),
                 "-o", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "has not been stopped" in err and err.count("\n") == 1
    assert not (tmp_path / "r").exists()


def test_trial_report_refuses_a_broken_distribution_file(tmp_path, capsys):
    from host.nest import db, store

    path, plan = _running_run(tmp_path)
    conn = db.connect(path, create=False)
    conn.execute("BEGIN IMMEDIATE")
    store.stop_run(conn, 1060.0, "open")
    conn.execute("COMMIT")
    conn.close()
    broken = tmp_path / "d.toml"
    broken.write_text("grid = [125, \n")
    assert main(["trial", "report", "--run", "open", "--db", str(path), "--plan", str(plan),
                 "--distribution", str(broken), "--prediction-runs", "2", "-o", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "d.toml: not valid TOML" in err and err.count("\n") == 1
    assert not (tmp_path / "r").exists()
