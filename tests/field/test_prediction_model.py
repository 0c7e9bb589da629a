"""A trial's prediction names the model it used and carries its intervals: by default the robots'
profile's field reading where one was measured, `paper` otherwise or when asked; an unknown
model is refused before anything runs."""

from __future__ import annotations

import json

from sim.cli import main


def test_a_trial_predicts_with_the_model_it_is_given_and_says_so(tmp_path, capsys):
    out = tmp_path / "t"
    assert main(["trial", "--virtual", "--robots", "1", "--minutes", "0.5", "--prediction-runs", "4",
                 "--prediction-model", "paper", "--out", str(out)]) == 0
    assert "(paper)" in capsys.readouterr().out
    rec = json.loads((out / "trial.json").read_text())
    for key in ("sim_prediction", "sim_prediction_on_plan"):
        p = rec[key]
        assert p["model"] == "paper" and p["error"] == "iant" and p["field_effects"] == "none"
        assert p["ci95"][0] <= p["mean"] <= p["ci95"][1] and p["range95"][0] <= p["mean"] <= p["range95"][1]
    assert "iant error; mean's 95 % CI" in (out / "report.md").read_text()


def test_the_default_model_is_the_profiles_reading_or_paper(tmp_path):
    out = tmp_path / "ideal"
    assert main(["trial", "--virtual", "--robots", "1", "--minutes", "0.5", "--prediction-runs", "2",
                 "--robot-profile", "ideal", "--out", str(out)]) == 0
    assert json.loads((out / "trial.json").read_text())["sim_prediction"]["model"] == "paper"  # none measured
    out = tmp_path / "iant"
    assert main(["trial", "--virtual", "--robots", "1", "--minutes", "0.5", "--prediction-runs", "2",
                 "--out", str(out)]) == 0
    rec = json.loads((out / "trial.json").read_text())
    assert rec["robot_profile"]["name"] == "iant-2015"
    assert rec["sim_prediction_on_plan"]["model"] == "field reading iant-2015"
    assert rec["sim_prediction_on_plan"]["field_effects"] == "all"
    assert "field reading iant-2015: error iant-2015-fitted, every field effect" in (out / "report.md").read_text()


def test_an_unknown_model_is_refused_before_anything_is_written(tmp_path, capsys):
    out = tmp_path / "t"
    assert main(["trial", "--virtual", "--robots", "1", "--minutes", "0.5", "--prediction-model", "ideal",
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "field reading 'ideal'" in err
    assert not out.exists() or not any(out.iterdir())
