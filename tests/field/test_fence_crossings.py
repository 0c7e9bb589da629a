"""The fence in a virtual trial's ground truth: every crossing is an episode from the true poses
(seen after every step of the clock), matched with the robot's last reported estimate; a robot
whose wheels drift crosses the fence while its estimate keeps within it, a robot that steers by a
true estimate does not."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import pytest

from host.field.fence import FenceWatch, with_estimates
from host.field.profile import IDEAL, RobotProfile
from host.field.trial import Trial, TrialOptions
from host.plan.layout import make_plan


@dataclass
class _Body:
    x: float = 0.0
    y: float = 0.0


def _walk(watch, bodies, path, dt=0.05):
    """Moves body 0 along path (distances from the beacon, due north), a clock step each."""
    for k, d in enumerate(path):
        bodies[0].y = d
        watch.step(k * dt, (k + 1) * dt)


def test_a_crossing_begins_past_the_fence_and_ends_back_within_it():
    bodies = [_Body(), _Body(x=100.0)]
    watch = FenceWatch(["r1", "r2"], bodies, fence_cm=500.0)
    _walk(watch, bodies, [480, 499, 500, 501, 530, 520, 500, 490, 505, 512])
    c1, c2 = watch.crossings()
    assert c1.robot == "r1" and c1.true_cm == 530.0
    assert (c1.start_s, c1.end_s, c1.farthest_s) == pytest.approx((0.2, 0.35, 0.25))
    assert c2.start_s == pytest.approx(0.45) and c2.end_s is None and c2.true_cm == 512.0  # beyond at the end
    assert watch.farthest() == {"r1": 530.0, "r2": 100.0}
    assert FenceWatch(["r1"], [_Body(y=500.0)], 500.0).crossings() == []  # on the fence is within it


def test_the_estimate_is_the_last_pose_the_nest_had_at_the_farthest_point():
    bodies = [_Body()]
    watch = FenceWatch(["r1"], bodies, fence_cm=500.0)
    _walk(watch, bodies, [400] * 10 + [520] * 4 + [540] + [400] * 5)  # farthest at t = 0.75 s
    # the nest's rows: robot, tick (0.5 s), x and y in metres; another robot's rows are not its
    poses = [("r1", 0.0, 0.0, 0.5), ("r1", 1.0, 0.0, 4.5), ("r1", 1.5, 4.6, 0.0), ("r1", 1.6, 0.0, 1.0),
             ("r2", 1.5, 0.0, 4.9)]
    (c,) = with_estimates(watch.crossings(), poses)
    assert c.farthest_s == pytest.approx(0.75)
    assert c.estimate_cm == pytest.approx(460.0) and c.estimate_age_s == pytest.approx(0.0)
    (early,) = with_estimates(watch.crossings(), [("r1", 2.0, 0.0, 1.0)])
    assert early.estimate_cm is None  # nothing reported yet
    j = c.to_json()
    assert set(j) == {"robot", "start_s", "end_s", "farthest_s", "true_cm", "estimate_cm", "estimate_age_s"}
    assert json.loads(json.dumps(j)) == j


FAR = {"probability_switch_to_search": 0.004, "probability_return_to_nest": 0.01,
       "uninformed_search_variation": 0.3, "rate_informed_search_decay": 0.5, "rate_site_fidelity": 0.0,
       "rate_laying_pheromone": 0.0, "rate_pheromone_decay": 0.05}


def _trial(tmp_path, name, profile: RobotProfile):
    """Two robots with a strategy that travels far before it searches (p_s 0.004: about 20 m a
    leg), so every leg ends at the fence, for 6 simulated minutes."""
    strategy = tmp_path / "far.json"
    strategy.write_text(json.dumps({"parameters": FAR, "conditions": {"distribution": "random", "robots": 2}}))
    out = tmp_path / name
    trial = Trial(TrialOptions(robots=2, plan=make_plan("random", 3), seed=3, minutes=6.0, out=out,
                               strategy_path=strategy, profile=profile, progress=False, prediction_runs=3))
    rec = trial.run()
    assert rec == json.loads((out / "trial.json").read_text())
    return trial, rec, (out / "report.md").read_text()


@pytest.mark.slow
def test_a_drifting_robot_crosses_the_fence_while_its_estimate_keeps_within_it(tmp_path):
    """Wheels that cover 15 % more than a drive asks (every robot, nothing else in error): a leg to
    the fence by dead reckoning (470 cm less the distance from the last fix) ends beyond it. Every
    crossing is listed with a true distance beyond the fence and an estimate within it; with the
    ideal profile (no error of any kind), none."""
    trial, rec, report = _trial(tmp_path, "drift", RobotProfile(wheel_scale_mean=0.15, name="drift"))
    truth = rec["ground_truth"]
    crossings = truth["fence_crossings"]
    # the plan's tags beyond the fence, and a prediction that keeps the same fence
    assert rec["tags_beyond_fence"] == make_plan("random", 3).beyond() > 0 and rec["fence_cm"] == 500.0
    assert rec["sim_prediction"]["fence_cm"] == rec["sim_prediction_on_plan"]["fence_cm"] == 500.0
    assert f"| the plan's tags beyond the robots' fence (500 cm) | {rec['tags_beyond_fence']} |" in report
    assert len(crossings) >= 2 and truth["fence_crossing_count"] == len(crossings)
    assert not truth["inside_fence"] and "CROSSED" in report
    for c in crossings:
        assert c["true_cm"] > 500.0 and c["estimate_cm"] is not None and c["estimate_cm"] <= 500.0, c
        assert c["start_s"] <= c["farthest_s"] and (c["end_s"] is None or c["farthest_s"] < c["end_s"])
        assert f"| {c['robot']} | {c['start_s']:.1f} |" in report
    assert f"### Crossings of the fence ({len(crossings)})" in report
    assert max(c["true_cm"] for c in crossings) == max(truth["farthest_cm"].values())
    # every one of the truth's own samples (each second) beyond the fence lies in a listed crossing
    beyond = [(name, t) for name, pts in trial.truth.items() for t, x, y in pts if math.hypot(x, y) > 500.0]
    assert beyond
    for name, t in beyond:
        assert any(c["robot"] == name and c["start_s"] <= t + 1e-6 and (c["end_s"] is None or t < c["end_s"])
                   for c in crossings), (name, t)
    _, exact, report = _trial(tmp_path, "exact", IDEAL)
    assert exact["ground_truth"]["fence_crossings"] == [] and exact["ground_truth"]["inside_fence"]
    assert max(exact["ground_truth"]["farthest_cm"].values()) > 450.0  # it did go to its fence
    assert "No robot crossed the fence" in report
