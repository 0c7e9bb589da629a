"""Virtual field trials end to end: N unmodified robot apps, each on its own stand-in firmware and
serial port, one floor of tags, one real nest server on the trial's clock; the faults a real
trial meets; the same seed gives the same trial at any speed."""

from __future__ import annotations

import csv
import json
import math
import sqlite3

import httpx
import pytest

from host.field.trial import Fault, Trial, TrialOptions
from host.plan.layout import make_plan
from sim.cli import main

pytestmark = pytest.mark.slow


def _claims(db):
    with sqlite3.connect(db) as conn:
        return conn.execute("SELECT tag, robot, tick FROM claims ORDER BY id").fetchall()


@pytest.fixture(scope="module")
def six_robot_trial(tmp_path_factory):
    out = tmp_path_factory.mktemp("trial6")
    assert main(["trial", "--virtual", "--robots", "6", "--distribution", "clustered", "--seed", "2",
                 "--minutes", "5", "--out", str(out)]) == 0
    return out


def test_a_six_robot_trial_records_what_the_nest_holds(six_robot_trial):
    out = six_robot_trial
    rec = json.loads((out / "trial.json").read_text())
    claims = _claims(out / "nest.db")
    tags = [c[0] for c in claims]
    assert len(tags) == len(set(tags)) == rec["collected"]  # every tag claimed at most once
    per_robot = {f"r{i}": 0 for i in range(1, 7)}
    for _, robot, _ in claims:
        per_robot[robot] += 1
    assert rec["collected_per_robot"] == per_robot
    assert [c["tag"] for c in rec["claims"]] == [c[0] for c in sorted(claims, key=lambda c: c[2])]
    assert rec["robots"] == 6 and rec["minutes"] == 5 and rec["distribution"] == "clustered" and rec["seed"] == 2
    assert rec["strategy"] == json.loads((out.parents[0] / out.name / "trial.json").read_text())["strategy"]
    assert len(rec["strategy"]) == 8
    pred = rec["sim_prediction"]
    assert pred["runs"] == 100 and pred["mean"] > 0 and pred["sd"] >= 0
    # the robots' profile (iant-2015, the default) has a field reading: the prediction says so
    assert pred["model"] == "field reading iant-2015" and pred["error"] == "iant-2015-fitted"
    assert pred["field_effects"] == "all" and pred["ci95"][0] <= pred["mean"] <= pred["ci95"][1]
    assert pred["range95"][0] <= pred["mean"] <= pred["range95"][1]
    assert rec["sim_prediction_on_plan"]["model"] == pred["model"]
    assert rec["ratio"] == pytest.approx(rec["collected"] / pred["mean"], rel=1e-3)
    # Every robot appears in the nest's export, and every robot ran the run's strategy.
    with (out / "export" / "poses.csv").open() as f:
        robots = {row["robot"] for row in csv.DictReader(f)}
    assert robots == set(per_robot)
    assert all(r["strategy"] == rec["strategy"] for r in rec["per_robot"].values())
    # The run ended with the trial; its clock followed the simulated one.
    with sqlite3.connect(out / "nest.db") as conn:
        started, stopped, tick_s = conn.execute("SELECT started_at, stopped_at, tick_seconds FROM runs").fetchone()
    assert stopped is not None and (stopped - started) == pytest.approx(300.0, abs=0.05)
    assert max(c[2] for c in claims) <= 600.0 if claims else True
    assert rec["collected"] > 0
    _kept_the_fence_by_their_reckoning(rec["ground_truth"])
    for name in ("report.md", "trial.png", "collection.png"):
        assert (out / name).stat().st_size > 1000
    report = (out / "report.md").read_text()
    assert "Per robot" in report and "| r6 |" in report and "simulator's prediction" in report


def _kept_the_fence_by_their_reckoning(truth):
    """The robots keep the fence on their own estimates (the plan lays tags beyond it, as the
    simulator does): where a true position went past it, the crossing is listed, and the robot's
    estimate then lay within it. "Kept" exactly when no crossing is listed."""
    assert truth["inside_fence"] == (truth["fence_crossing_count"] == 0 == len(truth["fence_crossings"]))
    for c in truth["fence_crossings"]:
        assert c["true_cm"] > truth["fence_cm"] >= c["estimate_cm"], c
    assert max(truth["farthest_cm"].values()) == max([c["true_cm"] for c in truth["fence_crossings"]],
                                                      default=max(truth["farthest_cm"].values()))


def test_the_same_seed_gives_the_same_trial_at_two_speeds_and_over_either_hop_to_the_nest(tmp_path):
    # the fast run's robots call the nest's app in process, the slow run's go over loopback TCP
    def run(speed, out):
        trial = Trial(TrialOptions(robots=3, plan=make_plan("clustered", 4), seed=4, minutes=1.0, out=out,
                                   speed=speed, progress=False, prediction_runs=10, robots_over_tcp=speed is not None))
        rec = trial.run()
        with (out / "export" / "poses.csv").open() as f:
            poses = [(r["robot"], r["seq"], r["tick"], r["x_m"], r["y_m"], r["state"]) for r in csv.DictReader(f)]
        return rec, poses, _claims(out / "nest.db")

    fast = run(None, tmp_path / "max")
    slow = run(10.0, tmp_path / "x10")
    # (the run is named by its folder; the clock holds the wall time it began and took)
    strip = lambda r: {k: v for k, v in r.items() if k not in ("speed", "wall_seconds", "dashboard", "run", "clock",
                                                                "nest_hop")}
    assert (fast[0]["nest_hop"], slow[0]["nest_hop"]) == ("in-process", "tcp")
    assert strip(fast[0]) == strip(slow[0])
    assert len(fast[1]) > 100 and fast[1] == slow[1]
    assert fast[2] == slow[2]


def test_the_run_clock_under_speed_20_decays_a_pheromone_at_the_strategys_rate(tmp_path):
    from sim.strategy import load_strategy
    from host.field.trial import DEFAULT_STRATEGY

    rate = load_strategy(DEFAULT_STRATEGY).vector[6]
    seen = {}

    def probe(trial):
        def part():
            auth = {"Authorization": f"Bearer {trial.tokens['r1']}"}
            view = {"Authorization": f"Bearer {trial.tokens['viewer']}"}
            base = f"{trial.url}/api/v1/runs/{trial.run_name}"
            trial.clock.sleep(10.0)
            r = httpx.post(f"{base}/robots/r1/pheromones", headers=auth, timeout=10,
                           json={"x": 2.0, "y": 2.0, "count": 3, "request_id": "probe-1"})
            assert r.status_code in (200, 201), r.text
            seen["laid"] = r.json()
            for t in (20.0, 50.0):
                trial.clock.sleep(t - trial.clock.now)
                w = httpx.get(f"{base}/pheromones", headers=view, timeout=10).json()
                seen[t] = (w["tick"], next(p["strength"] for p in w["waypoints"] if p["id"] == seen["laid"]["id"]))
        trial.clock.spawn("probe", part)

    Trial(TrialOptions(robots=1, plan=make_plan("random", 1), seed=1, minutes=1.0, out=tmp_path, speed=20.0,
                       progress=False, prediction_runs=5, on_start=probe)).run()
    assert seen["laid"]["laid_tick"] == pytest.approx(20.0, abs=1e-6)  # 10 s of the trial = 20 ticks
    (tick_a, s_a), (tick_b, s_b) = seen[20.0], seen[50.0]
    assert (tick_a, tick_b) == (pytest.approx(40.0, abs=1e-6), pytest.approx(100.0, abs=1e-6))
    assert s_a == pytest.approx(math.exp(-rate * 20.0), rel=1e-4)
    assert s_b / s_a == pytest.approx(math.exp(-rate * 60.0), rel=1e-4)


def test_a_killed_app_an_unplugged_cable_and_a_hidden_beacon(tmp_path):
    faults = [Fault("kill-app", 60.0, 20.0, robot=1), Fault("unplug", 100.0, 8.0, robot=2),
              Fault("hide-beacon", 30.0, 150.0)]
    trial = Trial(TrialOptions(robots=3, plan=make_plan("clustered", 3), seed=3, minutes=4.0, out=tmp_path,
                               faults=faults, progress=False, prediction_runs=5))
    rec = trial.run()
    assert rec["errors"] == []
    assert rec["restarts"] == {"r1": 0, "r2": 1, "r3": 0}
    with sqlite3.connect(tmp_path / "nest.db") as conn:
        def ticks(robot, lo, hi):
            return conn.execute("SELECT COUNT(*) FROM poses WHERE robot = ? AND tick > ? AND tick < ?",
                                (robot, lo / 0.5, hi / 0.5)).fetchone()[0]
        # r2's app was gone 60–80 s while the others went on; it rejoined the same run after.
        assert ticks("r2", 61.0, 79.0) == 0
        assert ticks("r1", 61.0, 79.0) > 0 and ticks("r3", 61.0, 79.0) > 0
        assert ticks("r2", 80.0, 240.0) > 0
        assert conn.execute("SELECT COUNT(*) FROM runs").fetchone()[0] == 1
        lost = conn.execute("SELECT COUNT(*) FROM events WHERE kind = 'error' AND data LIKE '%beacon lost%'"
                            " AND tick < ?", (180 / 0.5,)).fetchone()[0]
        strategies = conn.execute("SELECT COUNT(*) FROM events WHERE robot = 'r2' AND kind = 'strategy'").fetchone()[0]
    assert strategies == 2  # each start of r2's app told the nest what it runs
    # r3's cable: unplugged once, the link reconnected, r3 foraged on afterwards.
    assert trial.robots[2].port.unplugs == 1
    assert trial.apps[2].link.stats["reconnects"] >= 1
    with sqlite3.connect(tmp_path / "nest.db") as conn:
        assert conn.execute("SELECT COUNT(*) FROM poses WHERE robot = 'r3' AND tick > ?", (110 / 0.5,)).fetchone()[0] > 0
    # Without the beacon the robots could not localise, and still kept the fence by their reckoning.
    assert lost > 0
    _kept_the_fence_by_their_reckoning(rec["ground_truth"])


def test_the_nest_killed_mid_trial_loses_and_doubles_nothing(tmp_path):
    trial = Trial(TrialOptions(robots=3, plan=make_plan("clustered", 5), seed=5, minutes=4.0, out=tmp_path,
                               faults=[Fault("kill-nest", 50.0, 60.0)], progress=False, prediction_runs=5))
    rec = trial.run()
    assert rec["errors"] == []
    claims = _claims(tmp_path / "nest.db")
    assert len({c[0] for c in claims}) == len(claims) == rec["collected"]
    with sqlite3.connect(tmp_path / "nest.db") as conn:
        # telemetry from the outage reached the nest afterwards, from every robot's outbox
        outage = conn.execute("SELECT COUNT(DISTINCT robot) FROM poses WHERE t > 52 AND t < 108").fetchone()[0]
        assert outage == 3
        for name in ("r1", "r2", "r3"):
            seqs = [r[0] for r in conn.execute("SELECT seq FROM poses WHERE robot = ? ORDER BY seq", (name,))]
            assert seqs == list(range(len(seqs)))  # none missing, none twice
    # each robot's outbox: every claim it was granted is in the nest's table, once
    for name in ("r1", "r2", "r3"):
        with sqlite3.connect(tmp_path / "robots" / name / "outbox.sqlite") as ob:
            granted = [json.loads(a)["tag"] for a, s in
                       ob.execute("SELECT answer, status FROM settled WHERE kind = 'claim'") if s == 200]
            waiting = ob.execute("SELECT COUNT(*) FROM outbox WHERE kind = 'claim'").fetchone()[0]
        assert sorted(granted) == sorted(c[0] for c in claims if c[1] == name)
        assert waiting == 0
    assert [f["kind"] for f in rec["faults"]] == ["kill-nest", "kill-nest"]


@pytest.mark.parametrize("argv, message", [
    (["--distribution", "nowhere"], "unknown distribution"),
    (["--robots", "0"], "--robots"),
    (["--minutes", "nan"], "--minutes"),
    (["--speed", "0"], "--speed"),
    (["--out", "/proc/harvester-trial"], "cannot write"),
    (["--fault", "kill-app@10+5:9"], "robot 1…6"),
    (["--fault", "explode@1+1"], "choose from"),
])
def test_bad_input_is_a_one_line_error(tmp_path, argv, message, capsys):
    assert main(["trial", "--virtual", "--out", str(tmp_path / "t"), *argv]
                if "--out" not in argv else ["trial", "--virtual", *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


@pytest.mark.parametrize("text, message", [("tag,x_cm,y_cm\nT001,0,100\nT001,8,8\n", "duplicate tag id"),
                                           ("tag,x_cm,y_cm\nQ001,0,100\n", "unknown tag id")])
def test_a_bad_plan_is_a_one_line_error(tmp_path, text, message, capsys):
    plan = tmp_path / "plan.csv"
    plan.write_text(text)
    assert main(["trial", "--virtual", "--plan", str(plan), "--out", str(tmp_path / "t")]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "t" / "nest.db").exists()


def test_trial_report_for_a_run_from_the_nests_database(six_robot_trial, tmp_path, capsys):
    out = six_robot_trial
    plan = tmp_path / "plan"
    assert main(["field", "plan", "--distribution", "clustered", "--seed", "2", "-o", str(plan)]) == 0
    rec = json.loads((out / "trial.json").read_text())
    report = tmp_path / "report"
    assert main(["trial", "report", "--run", rec["run"], "--db", str(out / "nest.db"), "--plan",
                 str(plan / "plan.csv"), "-o", str(report)]) == 0
    again = json.loads((report / "trial.json").read_text())
    assert again["collected"] == rec["collected"] and again["collected_per_robot"] == rec["collected_per_robot"]
    assert "ground_truth" not in again and "What this report leaves out" in (report / "report.md").read_text()
    assert main(["trial", "report", "--run", "nope", "--db", str(out / "nest.db"), "--plan",
                 str(plan / "plan.csv"), "-o", str(report)]) == 2
