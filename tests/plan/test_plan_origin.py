"""plan.json: a plan carries what it was made from, `trial --plan` reads it back, a mismatched
--distribution is refused, a plan.csv without it (or edited since) is a custom plan with a note;
plan.json is untrusted input."""

from __future__ import annotations

import json

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from harvester_common.errors import UserError
from host.plan.folder import write_plan
from host.plan.layout import make_plan
from host.plan.origin import read_plan_json, resolve_plan, sim_distribution
from sim.cli import main
from sim.worlds import BUILTIN


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    out = tmp_path_factory.mktemp("plan")
    plan = make_plan("powerlaw", 3)
    write_plan(plan, out, pdfs=False)
    return plan, out / "plan.csv"


def test_the_plan_comes_back_with_its_distribution_seed_and_piles(planned):
    made, csv_path = planned
    plan, dist, notes = resolve_plan(csv_path)
    assert notes == [] and dist is BUILTIN["powerlaw"]
    assert plan.tags == made.tags and plan.distribution == "powerlaw" and plan.seed == 3
    assert plan.piles == made.piles and plan.clear_cm == 62.0 and plan.moved == made.moved
    assert plan.source == made.source and plan.source["builtin"] is True
    again, dist, notes = resolve_plan(csv_path, "powerlaw")  # the plan's own distribution, named: fine
    assert dist is BUILTIN["powerlaw"] and notes == []


def test_a_mismatched_distribution_is_refused_in_one_line_naming_both(planned, tmp_path, capsys):
    _, csv_path = planned
    with pytest.raises(UserError, match="--distribution clustered is not this plan's: .* made from powerlaw"):
        resolve_plan(csv_path, "clustered")
    assert main(["trial", "--virtual", "--plan", str(csv_path), "--distribution", "random",
                 "--out", str(tmp_path / "t")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--distribution random" in err and "powerlaw" in err
    assert not (tmp_path / "t").exists()


def test_a_plan_csv_without_plan_json_is_custom_with_a_note(planned, tmp_path):
    made, csv_path = planned
    bare = tmp_path / "plan.csv"
    bare.write_text(csv_path.read_text())
    plan, dist, notes = resolve_plan(bare)
    assert dist is None and plan.distribution == "custom" and plan.source is None and plan.tags == made.tags
    assert len(notes) == 1 and "no plan.json beside" in notes[0] and "custom plan" in notes[0]
    plan, dist, notes = resolve_plan(bare, "powerlaw")  # --distribution names it
    assert dist is BUILTIN["powerlaw"] and plan.distribution == "powerlaw" and "(--distribution)" in notes[0]


def test_a_plan_csv_edited_after_its_plan_json_is_custom_with_a_note(planned, tmp_path):
    _, csv_path = planned
    lines = csv_path.read_text().splitlines()
    (tmp_path / "plan.json").write_text(csv_path.with_name("plan.json").read_text())
    for text in ("\n".join(lines[:-1]) + "\n",  # a tag taken out (one that fell off, say)
                 csv_path.read_text().replace("T001,", "T999,", 1)):  # a tag renamed
        (tmp_path / "plan.csv").write_text(text)
        plan, dist, notes = resolve_plan(tmp_path / "plan.csv")
        assert dist is None and plan.distribution == "custom" and plan.piles is None
        assert len(notes) == 1 and "edited since it was made?" in notes[0] and "custom plan" in notes[0]


def test_a_distribution_file_is_recorded_by_its_hash_and_needs_no_file_afterwards(tmp_path):
    import hashlib

    d = tmp_path / "two.toml"
    d.write_text('name = "two"\ngrid = [125, 125]\npiles = [[16, 2], [1, 20]]\n')
    write_plan(make_plan(str(d), 5), tmp_path / "p", pdfs=False)
    origin = json.loads((tmp_path / "p" / "plan.json").read_text())["distribution"]
    assert origin["builtin"] is False and origin["file"] == str(d)
    assert origin["sha256"] == hashlib.sha256(d.read_bytes()).hexdigest()
    plan, dist, _ = resolve_plan(tmp_path / "p" / "plan.csv", str(d))
    assert (dist.name, dist.width, dist.piles) == ("two", 125, ((16, 2), (1, 20)))
    d.unlink()  # the definition travels in plan.json
    plan, dist, notes = resolve_plan(tmp_path / "p" / "plan.csv")
    assert dist.resources == 52 == len(plan) and notes == [] and plan.distribution == "two"


def test_a_built_in_name_that_does_not_match_its_definition_is_refused(planned, tmp_path):
    _, csv_path = planned
    data = json.loads(csv_path.with_name("plan.json").read_text())
    data["distribution"]["piles"] = [[1, 256]]
    with pytest.raises(UserError, match="not the built-in one"):
        sim_distribution(data["distribution"])


FIELDS = ["format", "distribution", "seed", "floor", "piles", "plan_csv_sha256"]
junk = st.recursive(st.none() | st.booleans() | st.integers(-2**70, 2**70) | st.floats() | st.text(max_size=20),
                    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner,
                                                                                  max_size=4), max_leaves=12)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(field=st.sampled_from(FIELDS + ["distribution.grid", "distribution.piles", "distribution.name",
                                       "distribution.builtin", "floor.clear_cm", "floor.moved"]), value=junk)
def test_any_plan_json_is_read_or_refused_in_one_line(planned, tmp_path_factory, field, value):
    _, csv_path = planned
    data = json.loads(csv_path.with_name("plan.json").read_text())
    *parents, key = field.split(".")
    target = data
    for p in parents:
        target = target[p]
    target[key] = value
    path = tmp_path_factory.mktemp("j") / "plan.json"
    path.write_text(json.dumps(data))
    try:
        origin = read_plan_json(path, 256)
        if origin is not None:
            sim_distribution(origin["distribution"], str(path))
    except UserError as exc:
        assert "\n" not in str(exc) and str(path) in str(exc)


@settings(max_examples=100, deadline=None)
@given(st.binary(max_size=300))
def test_plan_json_bytes_never_crash(tmp_path_factory, raw):
    path = tmp_path_factory.mktemp("b") / "plan.json"
    path.write_bytes(raw)
    with pytest.raises(UserError):
        read_plan_json(path, 256)
