"""A foraging trial of iant-2015 robots: each robot its own draws (in trial.json), and the recorded
finds' position errors grow with the distance from the beacon, as a fix by the beacon's errors do
(trial.json's claim position errors by distance band, the ground truth against the estimate)."""

from __future__ import annotations

import math

import pytest
from scipy import stats

from host.field.profile import load_profile
from host.field.report import recorded_finds
from host.field.trial import Trial, TrialOptions
from host.plan.layout import make_plan

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def iant_trial(tmp_path_factory):
    out = tmp_path_factory.mktemp("iant-trial")
    rec = Trial(TrialOptions(robots=6, plan=make_plan("powerlaw", 3), seed=3, minutes=25, out=out, progress=False,
                             prediction_runs=5)).run()
    return out, rec


def test_the_default_profile_is_iant_2015_and_every_robot_draws_its_own(iant_trial):
    out, rec = iant_trial
    assert rec["robot_profile"] == load_profile("iant-2015").to_json()
    draws = rec["robot_constants"]
    assert sorted(draws) == [f"r{i}" for i in range(1, 7)]
    assert len({d["wheel_scale"] for d in draws.values()}) == 6 and len({d["drive_bias_deg"] for d in draws.values()}) == 6


def test_find_position_errors_grow_with_the_distance_from_the_beacon(iant_trial):
    out, rec = iant_trial
    bands = rec["ground_truth"]["claim_position_error_by_distance"]
    assert sum(b["n"] for b in bands) == rec["ground_truth"]["claim_position_error_cm"]["n"] == rec["collected"]
    # The same errors by hand, near against far: a one-sided F test on the per-axis variances.
    from host.nest.records import read_run

    plan = {t.tag: t for t in make_plan("powerlaw", 3).tags}
    records = read_run(out / "nest.db", rec["run"])
    near, far = [], []
    for _, tag, x, y in recorded_finds(records):
        t = plan[tag]
        d = math.hypot(t.x_cm, t.y_cm)
        errors = (x * 100.0 - t.x_cm, y * 100.0 - t.y_cm)
        (near if d < 150 else far if d >= 250 else []).extend(errors)
    assert len(near) >= 6 and len(far) >= 6, (len(near), len(far))
    var_near = sum(e * e for e in near) / len(near)
    var_far = sum(e * e for e in far) / len(far)
    p = stats.f.sf(var_far / var_near, len(far), len(near))
    assert var_far > var_near and p < 0.05, (var_near, var_far, p)
    near_band = next(b for b in bands if b["to_cm"] == 100.0 or b["from_cm"] == 100.0)
    assert max(b["sd_per_axis_cm"] for b in bands if b["from_cm"] >= 300.0) > near_band["sd_per_axis_cm"]
