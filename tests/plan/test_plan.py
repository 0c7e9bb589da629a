"""The field plan: the simulator's own layout on the simulator's arena (the same generator and
seed give the same cells; a clearance round the beacon), the older floor within the fence, the
count beyond the fence, the files an operator lays the tags from, and a plan file read as
untrusted input."""

from __future__ import annotations

import collections
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from harvester_common.errors import UserError
from sim.worlds import get_distribution

from host.plan.folder import write_plan
from host.plan.layout import (CLEAR_CM, FENCE_CM, FLOOR_HALF_CM, PLAN_RADIUS_CM, Plan, PlanTag, load_plan, make_plan,
                              plan_piles)


@pytest.mark.parametrize("name", ["clustered", "powerlaw", "random"])
@pytest.mark.parametrize("seed", [1, 2, 7])
def test_a_plan_has_the_distributions_exact_counts_within_the_fence(name, seed):
    plan = make_plan(name, seed, radius_cm=PLAN_RADIUS_CM)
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


@pytest.mark.slow
def test_files_round_trip_and_the_tag_sheet_holds_exactly_the_plans_tags(tmp_path):
    from host.robot.tags import make_detector
    from host.robot.tagsheet import page_array, render_pages

    plan = make_plan("random", 4)
    files = write_plan(plan, tmp_path)
    assert {f.name for f in files} == {"plan.csv", "plan.json", "plan.pdf", "tags.pdf"}
    assert (tmp_path / "plan.pdf").read_bytes().startswith(b"%PDF") and (tmp_path / "tags.pdf").stat().st_size > 10_000
    loaded = load_plan(tmp_path / "plan.csv")
    assert loaded.tags == plan.tags
    pages = render_pages([t.tag_id for t in plan.tags])
    found = {tag.payload for tag in make_detector("zxing").detect(page_array(pages[0]))}
    assert found and found <= {t.tag for t in plan.tags}


def test_a_large_distribution_does_not_fit_the_fence():
    with pytest.raises(UserError, match="do not fit"):
        make_plan("large", 1, radius_cm=PLAN_RADIUS_CM)


@pytest.mark.parametrize("text, message", [
    ("tag,x_cm,y_cm\nT001,0,100\nT001,8,8\n", "duplicate tag id T001"),
    ("tag,x_cm,y_cm\nX001,0,100\n", "unknown tag id"),
    ("tag,x_cm,y_cm\nT01,0,100\n", "unknown tag id"),
    ("tag,x_cm,y_cm\nT001,0,600\n", "off the floor"),
    ("tag,x_cm,y_cm\nT001,-500.5,0\n", "off the floor"),
    ("tag,x_cm,y_cm\nT001,nan,0\n", "off the floor"),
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
    assert all(abs(t.x_cm) <= FLOOR_HALF_CM and abs(t.y_cm) <= FLOOR_HALF_CM for t in plan.tags)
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


# ----------------------------------------------------------------------------- the simulator's arena

def _cells(plan) -> set[tuple[int, int]]:
    return {(round(t.x_cm / 8), round(t.y_cm / 8)) for t in plan.tags}


def _layout_cells(name, seed) -> set[tuple[int, int]]:
    """The simulator's own layout of this seed (what `evaluate` and the GA place), beacon-centred."""
    from sim.worlds import make_layout

    d = get_distribution(name)
    nx, ny = d.nest
    return {(int(i) - nx, int(j) - ny) for i, j in np.argwhere(make_layout(d, seed))}


@pytest.mark.parametrize("name", ["clustered", "powerlaw", "random"])
def test_the_default_plan_lies_on_the_simulators_own_cells(name):
    """Same generator, same seed: every tag on a cell of the simulator's layout, except the tags
    of piles slid out of the beacon's clearance (Plan.moved of them); where none was moved, the
    same cells, so the same distances from the nest."""
    unmoved = 0
    for seed in range(1, 21):
        plan = make_plan(name, seed)
        sim = _layout_cells(name, seed)
        assert len(plan) == 256 and plan.moved is not None
        piles = [_cells(Plan(p)) for p in plan_piles(plan)]
        kept = [p for p in piles if p <= sim]  # a pile slid out cannot lie on the layout's cells
        assert sum(map(len, piles)) - sum(map(len, kept)) == plan.moved, seed
        assert len(sim - set().union(*kept)) == plan.moved  # …and it came from the layout's other cells
        if plan.moved == 0:
            unmoved += 1
            assert _cells(plan) == sim
            mine = sorted(t.distance_cm for t in plan.tags)
            theirs = sorted(8.0 * math.hypot(i, j) for i, j in sim)
            assert mine == pytest.approx(theirs, abs=1e-9)
        assert all(t.distance_cm >= CLEAR_CM for t in plan.tags)
        assert max(abs(t.x_cm) for t in plan.tags) <= FLOOR_HALF_CM
    assert unmoved >= 1  # the comparison of whole layouts was made


def test_the_clearance_is_the_beacon_and_the_robots_start_ring():
    from host.field.trial import START_RING_CM
    from host.field.world import BODY_RADIUS_CM

    assert CLEAR_CM == START_RING_CM + BODY_RADIUS_CM
    assert PLAN_RADIUS_CM == pytest.approx(470.0)


@pytest.mark.parametrize("name, seed", [("clustered", 2), ("clustered", 10), ("powerlaw", 2), ("powerlaw", 10),
                                        ("random", 5)])
def test_a_pile_in_the_clearance_slides_out_whole_and_touches_nothing(name, seed):
    """Seeds whose simulator layout has a pile within 62 cm of the beacon: the pile keeps its shape,
    moved straight away from the beacon, and piles still never touch."""
    plan = make_plan(name, seed)
    assert plan.moved > 0
    sim = _layout_cells(name, seed)
    moved = [p for p in plan_piles(plan) if not _cells(Plan(p)) <= sim]
    assert sum(len(p) for p in moved) == plan.moved
    from sim.worlds import pile_offsets

    for pile in moved:
        assert min(t.distance_cm for t in pile) >= CLEAR_CM
        # still the simulator's compact round pile of its size (its offsets from a centre)
        ox, oy = pile_offsets(len(pile))
        shape = np.stack([ox, oy], axis=1)
        cells = np.array(sorted(_cells(Plan(pile))))
        assert {tuple(c) for c in cells - cells.min(axis=0)} == {tuple(c) for c in shape - shape.min(axis=0)}
    big = [_cells(Plan(p)) for p in plan_piles(plan) if len(p) > 1]
    for a in range(len(big)):
        ring = {(i + di, j + dj) for i, j in big[a] for di in (-1, 0, 1) for dj in (-1, 0, 1)}
        assert not any(ring & big[b] for b in range(a + 1, len(big)))
    singles = [_cells(Plan(p)) for p in plan_piles(plan) if len(p) == 1]
    assert len(set().union(*big, *singles)) == 256  # one tag a cell


def test_the_count_beyond_the_fence():
    tags = [PlanTag(f"T{i:03d}", x, y) for i, (x, y) in
            enumerate([(0, 499.9), (300, 400), (300.1, 400), (-496, -496), (0, 62), (-400, 320)])]
    assert Plan(tags).beyond() == 3  # 500 is on the fence, not beyond it
    assert Plan(tags).beyond(300.0) == 5
    for name in ("clustered", "powerlaw", "random"):
        for seed in (1, 4):
            plan = make_plan(name, seed)
            assert plan.beyond() == sum(math.hypot(t.x_cm, t.y_cm) > FENCE_CM for t in plan.tags)
            if plan.moved == 0:  # the simulator's layout of the same seed: the same count
                assert plan.beyond() == sum(8.0 * math.hypot(i, j) > FENCE_CM for i, j in _layout_cells(name, seed))
    assert make_plan("random", 1).beyond() > 40 and make_plan("random", 1, radius_cm=PLAN_RADIUS_CM).beyond() == 0


def test_a_plan_beyond_the_fence_is_read_back_and_a_grid_larger_than_the_floor_is_refused(tmp_path):
    plan = make_plan("random", 3)
    write_plan(plan, tmp_path, pdfs=False)
    back = load_plan(tmp_path / "plan.csv")
    assert back.tags == plan.tags and back.beyond() == plan.beyond() > 0
    big = tmp_path / "big.toml"
    big.write_text('name = "big"\ngrid = [200, 200]\npiles = [[1, 100]]\n')
    with pytest.raises(UserError, match="larger than the 10 m floor"):
        make_plan(str(big), 1)
    assert len(make_plan(str(big), 1, radius_cm=PLAN_RADIUS_CM)) == 100
    with pytest.raises(UserError, match="larger than the 10 m floor"):
        make_plan("large", 1)


@pytest.mark.slow
def test_field_plan_prints_the_floor_and_the_count_beyond_the_fence(tmp_path, capsys):
    from sim.cli import main

    assert main(["field", "plan", "--distribution", "random", "--seed", "1", "-o", str(tmp_path / "a")]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    plan = make_plan("random", 1)
    assert "on the simulator's arena, none within 62 cm of the beacon" in first
    assert f"({plan.moved} slid out of it" in first and f"; {plan.beyond()} beyond the robots' 500 cm fence" in first
    assert load_plan(tmp_path / "a" / "plan.csv").tags == plan.tags
    assert main(["field", "plan", "--distribution", "random", "--seed", "1", "--radius-cm", "470", "--clear-cm", "30",
                 "-o", str(tmp_path / "b")]) == 0
    assert "within 470 cm of the beacon; 0 beyond" in capsys.readouterr().out
    assert main(["field", "plan", "--clear-cm", "0", "-o", str(tmp_path / "c")]) == 2


def test_a_pile_with_no_room_on_its_line_is_placed_afresh(tmp_path):
    """On a 15 × 15-cell floor every axis line from the beacon ends within its 62 cm: a tag there
    cannot slide out and is placed again by the simulator's generator, clear of the beacon."""
    small = tmp_path / "corner.toml"
    small.write_text('name = "corner"\ngrid = [15, 15]\npiles = [[1, 4]]\n')
    moved = 0
    for seed in range(1, 8):
        plan = make_plan(str(small), seed)
        assert len(plan) == 4 and len(_cells(plan)) == 4
        assert all(t.distance_cm >= CLEAR_CM - 0.1 for t in plan.tags)
        moved += plan.moved
    assert moved >= 7
