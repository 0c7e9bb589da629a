"""The report explains itself: the run's name, the plan's distribution and both predictions, the
ratio to 2 significant digits with its 95 % interval and a link to the README, every time's
clock, exact ticks, and each fault's window and cost."""

from __future__ import annotations

import csv
import json
import re

import numpy as np
import pytest

from harvester_common.errors import UserError
from host.field import faultcost
from host.field.report import ratio_interval, readme_link, two_digits
from sim.cli import main


@pytest.mark.parametrize("x, text", [(1.3586, "1.4"), (0.4436, "0.44"), (13.6, "14"), (0.996, "1.0"),
                                     (9.96, "10"), (1.0, "1.0"), (0.0436, "0.044"), (0.0, "0"), (None, "–")])
def test_a_ratio_has_two_significant_digits(x, text):
    assert two_digits(x) == text


def test_the_ratios_interval_holds_1_exactly_when_the_trial_is_within_the_simulators_spread():
    rng = np.random.default_rng(1)
    runs = rng.poisson(39.0, 100).astype(float)
    lo, hi = np.percentile(runs, [2.5, 97.5])
    prediction = {"mean": float(runs.mean()), "range95": [float(lo), float(hi)]}
    for collected in range(0, 90):
        a, b = ratio_interval(collected, prediction)
        assert a <= collected / prediction["mean"] <= b
        assert (a <= 1 <= b) == (lo <= collected <= hi), collected
    assert ratio_interval(5, {"mean": 2.0, "range95": [0.0, 4.0]}) == [1.25, None]  # unbounded above
    assert ratio_interval(5, None) is None


def test_the_link_goes_to_the_readmes_section(repo_root, tmp_path):
    link = readme_link(tmp_path / "runs" / "trial-3")
    m = re.fullmatch(r"\[Why the ratio is not 1\]\((.+)#(.+)\)", link)
    assert m, link
    target = (tmp_path / "runs" / "trial-3" / m[1]).resolve()
    assert target == (repo_root / "README.md").resolve()
    headings = [line.lstrip("#").strip() for line in target.read_text().splitlines() if line.startswith("#")]
    slugs = {re.sub(r"[^a-z0-9 -]", "", h.lower()).replace(" ", "-") for h in headings}
    assert m[2] in slugs  # a heading, as a Markdown viewer anchors it


def test_fault_windows_and_their_cost_against_the_rate():
    log = [{"kind": "kill-app", "phase": "begin", "t": 60.0, "robot": "r2"},
           {"kind": "hide-beacon", "phase": "begin", "t": 100.0, "robot": None},
           {"kind": "kill-app", "phase": "end", "t": 90.0, "robot": "r2"},
           {"kind": "hide-beacon", "phase": "end", "t": 180.0, "robot": None, "at_trial_end": True}]
    ws = faultcost.windows(log, 180.0)
    assert [(w["kind"], w["robot"], w["start_s"], w["end_s"], w["at_trial_end"]) for w in ws] == \
        [("kill-app", "r2", 60.0, 90.0, False), ("hide-beacon", None, 100.0, 180.0, True)]
    claims = [{"tag": f"T{i:03d}", "robot": r, "tick": t / 0.5} for i, (r, t) in
              enumerate([("r2", 10), ("r2", 30), ("r1", 70), ("r2", 95), ("r1", 120), ("r2", 150)])]
    rows = faultcost.costs({"claims": claims}, ws, 180.0, None)
    kill, hide = rows
    assert kill["whose"] == "r2" and kill["during"] == 0 and kill["rate_before_per_min"] == 2.0  # 2 in a minute
    assert kill["rate_during_per_min"] == 0.0
    assert hide["whose"] == "the swarm" and hide["during"] == 2 and hide["rate_before_per_min"] == pytest.approx(2.4)
    text = "\n".join(faultcost.markdown(rows, {"r1": 0, "r2": 1}, "simulated"))
    assert "| kill-app: the robot's app killed, then started again | 60–90 | r2 | 2.00 | 0.00 | 0 |" in text
    assert "100–180 (the trial's end)" in text and "Restarts of a robot's app: r2 1." in text


def test_the_cost_against_a_fault_free_sibling(tmp_path):
    same = {"seed": 3, "robots": 2, "minutes": 3.0, "firmware": "standin", "strategy": "f89b7b8a",
            "plan_sha256": "ab" * 32, "distribution": "powerlaw", "tags_in_plan": 256, "robot_profile": {"name": "x"}}
    free = [{"tag": "T001", "robot": "r2", "tick": 130.0}, {"tag": "T002", "robot": "r2", "tick": 200.0},
            {"tag": "T003", "robot": "r1", "tick": 250.0}]
    mine = [{"tag": "T004", "robot": "r1", "tick": 250.0}]
    for name, rec in (("t3", {**same, "faults": [], "claims": free}), ("t3-other-seed", {**same, "seed": 4,
                                                                                        "faults": [], "claims": []})):
        (tmp_path / name).mkdir()
        (tmp_path / name / "trial.json").write_text(json.dumps(rec))
    (tmp_path / "t3-kill").mkdir()
    rec = {**same, "claims": mine, "faults": [{"kind": "kill-app"}]}
    found = faultcost.fault_free_sibling(tmp_path / "t3-kill", rec)
    assert found is not None and found[0].name == "t3"
    ws = [{"kind": "kill-app", "robot": "r2", "start_s": 60.0, "end_s": 90.0, "at_trial_end": False}]
    (row,) = faultcost.costs(rec, ws, 180.0, found)
    assert (row["during"], row["baseline_during"], row["from_start"], row["baseline_from_start"]) == (0, 1, 0, 2)
    assert row["cost_tags"] == 2 and row["baseline"] == "t3"
    assert faultcost.fault_free_sibling(tmp_path / "t3-kill", {**rec, "seed": 5}) is None


def test_a_run_name_is_the_folder_or_named_and_checked(tmp_path):
    from host.field.trial import TrialOptions, run_name
    from host.plan.layout import Plan, PlanTag

    plan = Plan([PlanTag("T000", 100.0, 0.0)])
    assert run_name(TrialOptions(robots=1, plan=plan, seed=3, minutes=1, out=tmp_path / "trial-3-kill")) == \
        "trial-3-kill"
    assert run_name(TrialOptions(robots=1, plan=plan, seed=3, minutes=1, out=tmp_path / "trial 3 (hide)")) == \
        "trial-3-hide-"
    assert run_name(TrialOptions(robots=1, plan=plan, seed=3, minutes=1, out=tmp_path / "x", run_name="lab-7")) == \
        "lab-7"
    for bad in ("-x", "a b", "x" * 65, "bad\n"):
        with pytest.raises(UserError, match="--run"):
            run_name(TrialOptions(robots=1, plan=plan, seed=3, minutes=1, out=tmp_path / "x", run_name=bad))


# ----------------------------------------------------------------------------- whole trials

@pytest.fixture(scope="module")
def planned_trials(tmp_path_factory):
    """A plan made by field plan; a trial of it, the same trial with a killed app beside it."""
    root = tmp_path_factory.mktemp("trials")
    assert main(["field", "plan", "--distribution", "powerlaw", "--seed", "3", "-o", str(root / "plan")]) == 0
    common = ["trial", "--virtual", "--robots", "2", "--plan", str(root / "plan" / "plan.csv"), "--seed", "3",
              "--minutes", "2", "--prediction-runs", "10"]
    assert main([*common, "--out", str(root / "runs" / "trial-3")]) == 0
    assert main([*common, "--out", str(root / "runs" / "trial-3-kill"), "--fault", "kill-app@30+40:2"]) == 0
    return root


@pytest.mark.slow
def test_a_trial_with_plan_reports_its_distribution_and_both_predictions(planned_trials):
    out = planned_trials / "runs" / "trial-3"
    rec = json.loads((out / "trial.json").read_text())
    report = (out / "report.md").read_text()
    assert rec["run"] == "trial-3" and rec["distribution"] == "powerlaw"
    assert rec["plan"]["source"]["name"] == "powerlaw" and rec["plan"]["seed"] == 3
    assert rec["sim_prediction"]["layouts"] == "fresh layouts of the distribution"
    assert rec["sim_prediction_on_plan"]["layouts"] == "the plan's own layout"
    assert "a plan of powerlaw, layout seed 3 (its plan.json)" in report
    assert "| simulator's prediction |" in report and "| simulator on this plan's own layout |" in report
    lo, hi = rec["ratio_interval_95"]
    assert f"| ratio collected / predicted | {two_digits(rec['ratio'])} (95 % interval" in report
    assert "[Why the ratio is not 1](" in report
    assert lo <= rec["ratio"] and (hi is None or rec["ratio"] <= hi)
    # every time says its clock; the export's run.json too; the ticks carry no float noise
    assert "on the virtual trial's simulated clock" in report
    run = json.loads((out / "export" / "run.json").read_text())
    assert run["clock"]["name"] == "simulated" and rec["clock"]["name"] == "simulated"
    assert rec["clock"]["wall_s"] == rec["wall_seconds"] and rec["clock"]["simulated_s"] == pytest.approx(120, abs=0.1)
    with (out / "export" / "claims.csv").open() as f:
        ticks = [row["tick"] for row in csv.DictReader(f)]
    assert ticks and all(re.fullmatch(r"\d+(\.\d{1,3})?", t) for t in ticks), ticks


@pytest.mark.slow
def test_a_fault_is_shaded_and_costed_against_the_fault_free_trial_beside_it(planned_trials):
    out = planned_trials / "runs" / "trial-3-kill"
    rec = json.loads((out / "trial.json").read_text())
    free = json.loads((planned_trials / "runs" / "trial-3" / "trial.json").read_text())
    assert rec["run"] == "trial-3-kill" != free["run"]
    (row,) = rec["fault_costs"]
    assert (row["kind"], row["robot"], row["start_s"], row["end_s"]) == ("kill-app", "r2", 30.0, 70.0)
    assert row["baseline"] == "trial-3"
    in_window = lambda claims: sum(30.0 <= c["tick"] * 0.5 < 70.0 and c["robot"] == "r2" for c in claims)
    assert row["during"] == in_window(rec["claims"]) == 0  # its app was dead
    assert row["baseline_during"] == in_window(free["claims"])
    # the same seed: the same trial up to the fault
    assert [c for c in rec["claims"] if c["tick"] * 0.5 < 30.0] == [c for c in free["claims"] if c["tick"] * 0.5 < 30.0]
    report = (out / "report.md").read_text()
    assert "## Faults (1)" in report and f"against `trial-3`" in report and "Restarts of a robot's app: r2 1." in report
    for name in ("trial.png", "collection.png"):
        assert (out / name).stat().st_size > 1000


@pytest.mark.slow
def test_trial_report_reads_the_plans_origin_and_refuses_another_distribution(planned_trials, tmp_path, capsys):
    out = planned_trials / "runs" / "trial-3"
    plan = planned_trials / "plan" / "plan.csv"
    argv = ["trial", "report", "--run", "trial-3", "--db", str(out / "nest.db"), "--plan", str(plan),
            "--prediction-runs", "5"]
    assert main([*argv, "-o", str(tmp_path / "r")]) == 0
    rec = json.loads((tmp_path / "r" / "trial.json").read_text())
    assert rec["sim_prediction"]["layouts"] == "fresh layouts of the distribution" and rec["distribution"] == "powerlaw"
    assert rec["clock"]["name"] == "simulated"  # a virtual trial's nest, reported again, keeps its clock
    capsys.readouterr()
    assert main([*argv, "-o", str(tmp_path / "r2"), "--distribution", "clustered"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "clustered" in err and "powerlaw" in err
