"""The field plan: the simulator's placement within the fence, the files an operator lays the
tags from, and a plan file read as untrusted input."""

from __future__ import annotations

import collections
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from harvester_common.errors import UserError
from sim.worlds import get_distribution

from host.field.plan import CLEAR_CM, FENCE_CM, PLAN_RADIUS_CM, Plan, load_plan, make_plan, plan_piles, write_plan


@pytest.mark.parametrize("name", ["clustered", "powerlaw", "random"])
@pytest.mark.parametrize("seed", [1, 2, 7])
def test_a_plan_has_the_distributions_exact_counts_within_the_fence(name, seed):
    plan = make_plan(name, seed)
    dist = get_distribution(name)
    assert len(plan) == dist.resources == 256
    sizes = collections.Counter(len(p) for p in plan_piles(plan))
    assert sorted(sizes.items()) == sorted(collections.Counter(dict(dist.piles)).items())
    r = [math.hypot(t.x_cm, t.y_cm) for t in plan.tags]
    assert max(r) <= PLAN_RADIUS_CM + 1e-9 and min(r) >= CLEAR_CM - 1e-9
    cells = {(round(t.x_cm / 8), round(t.y_cm / 8)) for t in plan.tags}
    assert len(cells) == len(plan)  # one tag a cell
    assert all(t.x_cm % 8 == 0 and t.y_cm % 8 == 0 for t in plan.tags)  # on the 8 cm grid, beacon at a cell centre
    assert len({t.tag for t in plan.tags}) == len(plan) and plan.tags[0].tag == "T000"


@pytest.mark.parametrize("seed", [1, 3, 11])
def test_piles_never_touch(seed):
    """Piles of more than one tag keep a free cell from every other pile of more than one (the
    simulator's rule; a single tag needs only a free cell of its own)."""
    piles = [p for p in plan_piles(make_plan("powerlaw", seed)) if len(p) > 1]
    cells = [{(round(t.x_cm / 8), round(t.y_cm / 8)) for t in p} for p in piles]
    for a in range(len(cells)):
        ring = {(i + di, j + dj) for i, j in cells[a] for di in (-1, 0, 1) for dj in (-1, 0, 1)}
        for b in range(a + 1, len(cells)):
            assert not ring & cells[b], f"piles {a} and {b} touch"
    # and each pile is one compact blob
    for c in cells:
        span = max(max(i for i, _ in c) - min(i for i, _ in c), max(j for _, j in c) - min(j for _, j in c)) + 1
        assert span <= math.ceil(2 * math.sqrt(len(c) / math.pi)) + 2


def test_the_same_seed_gives_the_same_plan_and_another_seed_another():
    a, b, c = make_plan("clustered", 5), make_plan("clustered", 5), make_plan("clustered", 6)
    assert a.tags == b.tags and a.tags != c.tags


def test_files_round_trip_and_the_tag_sheet_holds_exactly_the_plans_tags(tmp_path):
    from host.robot.tags import make_detector
    from host.robot.tagsheet import page_array, render_pages

    plan = make_plan("random", 4)
    files = write_plan(plan, tmp_path)
    assert {f.name for f in files} == {"plan.csv", "plan.pdf", "tags.pdf"}
    assert (tmp_path / "plan.pdf").read_bytes().startswith(b"%PDF") and (tmp_path / "tags.pdf").stat().st_size > 10_000
    loaded = load_plan(tmp_path / "plan.csv")
    assert loaded.tags == plan.tags
    pages = render_pages([t.tag_id for t in plan.tags])
    found = {tag.payload for tag in make_detector("zxing").detect(page_array(pages[0]))}
    assert found and found <= {t.tag for t in plan.tags}


def test_a_large_distribution_does_not_fit_the_fence():
    with pytest.raises(UserError, match="do not fit"):
        make_plan("large", 1)


@pytest.mark.parametrize("text, message", [
    ("tag,x_cm,y_cm\nT001,0,100\nT001,8,8\n", "duplicate tag id T001"),
    ("tag,x_cm,y_cm\nX001,0,100\n", "unknown tag id"),
    ("tag,x_cm,y_cm\nT01,0,100\n", "unknown tag id"),
    ("tag,x_cm,y_cm\nT001,0,600\n", "fence"),
    ("tag,x_cm,y_cm\nT001,nan,0\n", "fence"),
    ("tag,x_cm,y_cm\nT001,a,0\n", "numbers"),
    ("tag,x,y\nT001,0,0\n", "first line"),
    ("tag,x_cm,y_cm\n", "no tags"),
    ("tag,x_cm,y_cm\nT001,0\n", "3 fields"),
])
def test_bad_plans_are_refused_with_the_line_named(tmp_path, text, message):
    path = tmp_path / "plan.csv"
    path.write_text(text)
    with pytest.raises(UserError, match=message):
        load_plan(path)


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=300))
def test_any_plan_text_is_read_or_refused_never_crashes(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("plan") / "plan.csv"
    path.write_text("tag,x_cm,y_cm\n" + text, encoding="utf-8", errors="surrogatepass")
    try:
        plan = load_plan(path)
    except UserError:
        return
    assert isinstance(plan, Plan) and len(plan) >= 1
    assert all(math.hypot(t.x_cm, t.y_cm) <= FENCE_CM for t in plan.tags)
    assert len({t.tag for t in plan.tags}) == len(plan)


@pytest.mark.parametrize("rows, message", [
    ("T001,0,100\nT0001,8,8\n", "T0001 is another spelling of T001"),
    ("T0001,0,100\n", "T0001 is another spelling of T001"),
    ("T0000,0,100\n", "another spelling of T000"),
])
def test_a_tag_has_one_spelling(tmp_path, rows, message):
    path = tmp_path / "plan.csv"
    path.write_text("tag,x_cm,y_cm\n" + rows)
    with pytest.raises(UserError, match=message):
        load_plan(path)


def test_every_tag_of_a_made_plan_is_in_its_canonical_spelling():
    from host.robot.tags import parse_qr_payload, qr_payload

    plan = make_plan("powerlaw", 3)
    assert all(t.tag == qr_payload(parse_qr_payload(t.tag)) for t in plan.tags)
    assert len({t.tag for t in plan.tags}) == len({parse_qr_payload(t.tag) for t in plan.tags}) == len(plan)
