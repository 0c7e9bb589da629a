"""The ablation of the field's congestion: with --robots-pass-through the robots' rangers see the
beacon but not one another, so robots never meet; the trial records it, predicts without
congestion, and a batch keeps it in its identity (and a batch from before the setting keeps its own)."""

from __future__ import annotations

import json

import pytest

from host.field.batch import TrialSpec, identity
from host.field.world import Field
from host.robot.virtual_firmware import Body
from sim.cli import main


def _two_robots(pass_through: bool) -> tuple[Field, Body]:
    field = Field({}, pass_through=pass_through)
    me = Body(x=300.0, y=0.0, heading=90.0)  # facing east, away from the beacon
    other = Body(x=340.0, y=0.0, heading=0.0)  # 40 cm straight ahead
    field.bodies.extend([me, other])
    return field, me


def test_a_robot_ahead_is_seen_unless_robots_pass_through():
    field, me = _two_robots(False)
    seen = field.ranger(me, 10.0)
    assert seen < 40.0  # the other chassis, its near side
    field, me = _two_robots(True)
    assert field.ranger(me, 10.0) == 300.0  # nothing: the beacon is behind, the robot is not seen
    # the beacon is still seen by a robot that passes through the others
    me.heading = 270.0
    assert field.ranger(me, 10.0) < 300.0


def test_the_setting_is_in_a_batchs_identity_only_when_on():
    off = identity(TrialSpec(seed=1, robots=2, minutes=1.0, distribution="clustered"))
    on = identity(TrialSpec(seed=1, robots=2, minutes=1.0, distribution="clustered", robots_pass_through=True))
    assert "robots_pass_through" not in off  # a batch from before the setting resumes as it was
    assert on["robots_pass_through"] is True and {k: v for k, v in on.items() if k != "robots_pass_through"} == off


@pytest.mark.slow
def test_a_pass_through_trial_records_it_and_predicts_without_congestion(tmp_path):
    out = tmp_path / "t"
    assert main(["trial", "--virtual", "--robots", "2", "--minutes", "0.5", "--prediction-runs", "3",
                 "--robots-pass-through", "--out", str(out)]) == 0
    rec = json.loads((out / "trial.json").read_text())
    assert rec["robots_pass_through"] is True
    pred = rec["sim_prediction_on_plan"]
    assert pred["model"] == "field reading iant-2015 without congestion"
    assert pred["field_effects"] == "motion+localisation+footprint+search"
    assert "field effects motion+localisation+footprint+search" in (out / "report.md").read_text()
