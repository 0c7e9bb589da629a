"""The field's effects as world settings (sim.field_effects, off by default): each changes what it
claims to change and nothing else, with all of them off the simulator is the paper's model draw for
draw, and every setting is recorded wherever a world's conditions are and kept by a resumed run."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from harvester_common.errors import UserError
from harvester_common.trace import TR_DEPART, TR_FIND, TR_NEST, TR_SEARCH_START, TR_STEP
from sim import field_effects as fe
from sim import kernel, rng
from sim.engine import Switches, WorldConfig, evaluate_strategy
from sim.errormodel import NONE
from sim.strategy import load_strategy
from sim.worlds import BUILTIN

from simhelpers import STRATEGY, run_hour
from in_process import harvester_here
from test_cli import harvester

ROOT = Path(__file__).resolve().parents[2]
DEFAULT = load_strategy(ROOT / "firmware" / "default_strategy.json").vector
VALUES = fe.load_preset().values
# A random walk that turns nowhere (ω = 0, information off) and gives up soon (p_r 0.05): its steps
# cost exactly the base step, and its searches begin near the nest (p_s 0.5), far from the edge.
STRAIGHT = np.array([0.5, 0.05, 0.0, 0.0, 0.0, 0.0, 0.0])
OFF = Switches.information_off()


def world(effects="none", **kw) -> WorldConfig:
    return WorldConfig(**{"distribution": BUILTIN["clustered"], **kw}, field_effects=fe.make_field_effects(effects))


def _rows(trace, robot, kinds):
    return trace[(trace[:, 1] == robot) & np.isin(trace[:, 4], kinds)]


# -- off: the paper's model, draw for draw -------------------------------------------------------

@pytest.mark.parametrize("w", [
    WorldConfig(),
    WorldConfig(BUILTIN["powerlaw"], robots=3, error=NONE, fence_cm=400.0),
    WorldConfig(BUILTIN["random"], switches=OFF),
    WorldConfig(BUILTIN["large"], robots=24, ticks=1200),
])
@pytest.mark.slow
# kernel.simulate without fx, a signature the engine never uses: compiled once, on one worker
# (about 9 s of CPU in a fresh clone; test_dispersal's direct calls share the worker)
@pytest.mark.xdist_group("kernel-simulate-direct")
def test_with_every_effect_off_the_kernel_is_the_one_without_them(w):
    """The kernel given an all-zero fx array and the kernel given none: every count, statistic and
    traced event the same."""
    a, sa = evaluate_strategy(STRATEGY, w, 12, 3)
    assert not w.field_effects.on and not w.field_effects.as_array().any()
    d = w.distribution
    from sim.worlds import make_layout

    for seed in (1, 2):
        grid = make_layout(d, seed)
        outs = []
        for fx in (None, np.zeros(fe.N_FX)):
            g = grid.copy()
            stats = np.zeros(kernel.N_STATS, dtype=np.int64)
            trace = np.zeros((w.robots * w.ticks + 16, kernel.TRACE_COLUMNS), dtype=np.int64)
            nx, ny = d.nest
            args = (DEFAULT, g, nx, ny, w.robots, w.ticks, w.error.as_array(), w.switches.as_array(),
                    rng.seed_words(rng.seeds(seed, 2, 0)), stats, trace, w.fence_cells)
            delivered, n = kernel.simulate(*args) if fx is None else kernel.simulate(*args, fx)
            outs.append((delivered, stats.copy(), trace[:n].copy()))
        assert outs[0][0] == outs[1][0] and (outs[0][1] == outs[1][1]).all() and np.array_equal(outs[0][2], outs[1][2])
    assert (a >= 0).all() and sa.shape == (12, kernel.N_STATS)


# The commit before the field's effects: with them off this tree must give its files byte for byte.
# When a later change alters the paper's model on purpose, this anchor moves with it.
BASE = "2329b82"


def _base_tree() -> Path | None:
    """The base commit's sources, extracted once into build/ (kept between runs, so numba's cache
    of the base kernel in its __pycache__ is too: compiling it takes most of this test's time).
    Extracted under a lock into a folder renamed into place, so two workers never see half a tree."""
    from filelock import FileLock

    base = ROOT / "build" / "base-trees" / BASE
    base.parent.mkdir(parents=True, exist_ok=True)
    with FileLock(str(base) + ".lock"):
        if base.is_dir():
            return base
        try:
            archive = subprocess.run(["git", "-C", str(ROOT), "archive", BASE, "sim", "harvester_common", "host",
                                      "firmware"], capture_output=True, check=True).stdout
        except (OSError, subprocess.CalledProcessError):
            return None
        partial = base.with_name(BASE + ".partial")
        shutil.rmtree(partial, ignore_errors=True)
        partial.mkdir()
        subprocess.run(["tar", "-x", "-C", str(partial)], input=archive, check=True)
        partial.rename(base)
    return base


def _run(tree: Path, *args, cwd: Path):
    """`harvester ARGS` of that tree: the base commit's in an interpreter of its own (its own
    modules), this tree's in this process (tests/in_process.py: the same main and output)."""
    if tree == ROOT:
        return harvester_here(*args, check=True, cwd=cwd).stdout
    env = {**__import__("os").environ, "CI": "true", "PYTHONPATH": str(tree)}
    proc = subprocess.run([sys.executable, "-m", "sim.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=900)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


@pytest.mark.slow
def test_with_the_effects_off_a_small_evolve_and_evaluate_are_byte_for_byte_the_base_commits(tmp_path):
    """An evolution's folder (config, generations, strategy, header, and the checkpoint but for its
    wall times) and evaluate's printed line and per-run statistics and conditions (its CSV less the
    columns added since: field_ and error_file/error_sha256, empty for a built-in error model), this
    tree against the commit before the field's effects."""
    base = _base_tree()
    if base is None:
        pytest.skip(f"git archive {BASE} unavailable (a shallow clone)")
    strategy = ROOT / "firmware" / "default_strategy.json"
    outs = {}
    for name, tree in (("base", base), ("this", ROOT)):
        run = tmp_path / f"run-{name}"
        _run(tree, "evolve", "--robots", "3", "--population", "6", "--generations", "2", "--evaluations", "2",
             "--seed", "4", "--workers", "1", "--out", run, cwd=tmp_path)
        line = _run(tree, "evaluate", strategy, "--runs", "20", "--seed", "3", "--workers", "1",
                    "--csv", tmp_path / f"{name}.csv", cwd=tmp_path)
        files = {p.name: p.read_bytes() for p in sorted(run.iterdir()) if p.name != "checkpoint.json"}
        checkpoint = json.loads((run / "checkpoint.json").read_text())
        del checkpoint["state"]["seconds"]
        files["checkpoint.json (but its wall times)"] = json.dumps(checkpoint, sort_keys=True).encode()
        with open(tmp_path / f"{name}.csv") as f:
            rows = [{k: v for k, v in r.items() if not k.startswith("field_")} for r in csv.DictReader(f)]
        if name == "this":  # the built-in iant model names no file
            assert all(r.pop("error_file") == "" and r.pop("error_sha256") == "" for r in rows)
        outs[name] = (files, line, rows)
    assert outs["this"][0].keys() == outs["base"][0].keys() and len(outs["this"][0]) >= 5
    for key in outs["base"][0]:
        assert outs["this"][0][key] == outs["base"][0][key], key
    assert outs["this"][1] == outs["base"][1] and outs["this"][2] == outs["base"][2]


# -- congestion ----------------------------------------------------------------------------------

def test_congestion_leaves_one_robot_exactly_as_it_was():
    """One robot meets nobody and draws nothing: every count, statistic and event of its hours is
    the hour without congestion."""
    for dist in ("clustered", "random"):
        plain, sp = evaluate_strategy(DEFAULT, world("none", distribution=BUILTIN[dist], robots=1), 30, 2)
        crowd, sc = evaluate_strategy(DEFAULT, world("congestion", distribution=BUILTIN[dist], robots=1), 30, 2)
        assert (plain == crowd).all() and (sp == sc).all()
    _, _, ta, _ = run_hour(DEFAULT, world("none", robots=1), 3, trace=True)
    _, _, tb, _ = run_hour(DEFAULT, world("congestion", robots=1), 3, trace=True)
    assert np.array_equal(ta, tb)


def test_congestion_lowers_collection_on_a_crowded_nest():
    """24 robots (every trip through the nest's zone with many others) collect less with congestion,
    paired over the same 30 layouts and seeds, by more than three standard errors of the mean paired
    difference; and their hours take longer trips (fewer trips an hour)."""
    runs = 30
    plain, sp = evaluate_strategy(DEFAULT, world("none", robots=24), runs, 5)
    crowd, sc = evaluate_strategy(DEFAULT, world("congestion", robots=24), runs, 5)
    diff = plain.astype(float) - crowd
    assert diff.mean() > 3 * diff.std(ddof=1) / math.sqrt(runs), (diff.mean(), diff.std(ddof=1))
    trips = sp[:, kernel.ST_TRIPS].astype(float) - sc[:, kernel.ST_TRIPS]
    assert trips.mean() > 3 * trips.std(ddof=1) / math.sqrt(runs)


def test_congestion_costs_more_the_more_robots_share_the_nest():
    """The loss per robot grows with the swarm: 3 robots lose a smaller share than 24."""
    def share(n):
        plain, _ = evaluate_strategy(DEFAULT, world("none", robots=n), 30, 6)
        crowd, _ = evaluate_strategy(DEFAULT, world("congestion", robots=n), 30, 6)
        return 1.0 - crowd.sum() / plain.sum()
    assert share(24) > share(3)


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 80.0), st.integers(0, 2**32))
def test_the_poisson_draw_is_a_count_of_the_right_mean(mu, seed):
    state = rng.seed_words(np.random.SeedSequence(seed))
    k = kernel.poisson(state, mu)
    assert k >= 0 and (mu > 0 or k == 0)


def test_the_poisson_draws_average_their_mean():
    state = rng.seed_words(np.random.SeedSequence(9))
    for mu in (0.05, 1.7, 45.0):
        draws = np.array([kernel.poisson(state, mu) for _ in range(4000)], dtype=float)
        assert abs(draws.mean() - mu) < 4 * math.sqrt(mu / draws.size), (mu, draws.mean())


# -- motion --------------------------------------------------------------------------------------

def test_motion_makes_a_search_step_cost_the_fields_step():
    """A walk that never turns: the grid's step costs 2 ticks; with motion, the field's base step
    (a fraction of a tick carried from step to step, so the mean is the measured value)."""
    for effects, expected, tol in (("none", 2.0, 0.0), ("motion", VALUES.step_base_ticks, 0.03)):
        gaps = []
        for seed in (1, 2, 3):
            _, _, tr, _ = run_hour(STRAIGHT, world(effects, robots=1, switches=OFF), seed, trace=True)
            rows = tr[tr[:, 1] == 0]
            for a, b in zip(rows[:-1], rows[1:]):
                if a[4] == TR_STEP and b[4] == TR_STEP:
                    gaps.append(b[0] - a[0])
        gaps = np.array(gaps, dtype=float)
        assert gaps.size > 1000 and abs(gaps.mean() - expected) <= tol, (effects, gaps.mean(), gaps.size)


def test_motion_travels_at_the_fields_speed_on_the_straight_line():
    """Every leg out of the nest: its end lies the field's speed × its ticks (less the turn to its
    heading) from the nest, within a cell's rounding and a tick's carry."""
    v = VALUES.travel_cells_per_tick
    legs = 0
    for seed in (1, 2):
        _, _, tr, _ = run_hour(DEFAULT, world("motion", robots=3), seed, trace=True)
        for r in range(3):
            rows = _rows(tr, r, [TR_DEPART, TR_SEARCH_START])
            for a, b in zip(rows[:-1], rows[1:]):
                if a[4] == TR_DEPART and b[4] == TR_SEARCH_START:
                    d = math.hypot(b[2] - 62, b[3] - 62)
                    assert abs(d - v * (b[0] - a[0] - VALUES.depart_turn_ticks)) <= 1.0 + v, (a, b)
                    legs += 1
    assert legs > 100


def test_motion_gives_the_survey_the_fields_time():
    """From a find to the nest: the field's survey, then the straight way home at the field's speed."""
    v = VALUES.travel_cells_per_tick
    finds = 0
    for seed in (1, 2):
        _, _, tr, _ = run_hour(DEFAULT, world("motion", robots=3), seed, trace=True)
        for r in range(3):
            rows = _rows(tr, r, [TR_FIND, TR_NEST])
            for a, b in zip(rows[:-1], rows[1:]):
                if a[4] == TR_FIND and b[4] == TR_NEST:
                    home = math.hypot(a[2] - 62, a[3] - 62) / v
                    assert abs((b[0] - a[0]) - (VALUES.survey_ticks + home)) <= 1.0, (a, b)
                    finds += 1
    assert finds > 50


# -- localisation --------------------------------------------------------------------------------

def test_localisation_adds_the_fix_and_the_nest_and_stops_short_of_the_beacon():
    """From a find to the nest (the grid's 9-tick survey, the grid's Chebyshev way home): the fix
    where it stands, the way home less the field's stop short of the beacon, the fix at the nest
    and the beacon's share of avoidances."""
    finds = 0
    for seed in (1, 2):
        _, _, tr, _ = run_hour(DEFAULT, world("localisation", robots=3), seed, trace=True)
        for r in range(3):
            rows = _rows(tr, r, [TR_FIND, TR_NEST])
            for a, b in zip(rows[:-1], rows[1:]):
                if a[4] == TR_FIND and b[4] == TR_NEST:
                    way = max(0.0, max(abs(a[2] - 62), abs(a[3] - 62)) - VALUES.nest_stop_cells)
                    expected = kernel.SURVEY_TICKS + way + VALUES.fix_ticks + VALUES.nest_ticks + VALUES.beacon_avoid_ticks
                    assert abs((b[0] - a[0]) - expected) <= 1.0, (a, b, expected)
                    finds += 1
    assert finds > 50


# -- footprint -----------------------------------------------------------------------------------

def _fx():
    return fe.make_field_effects("footprint").as_array()


def test_the_footprint_is_a_ring_behind_the_find():
    """For a robot heading east the ring's cells lie behind the find (west of it) on the whole,
    mirrored north and south; heading west, the other way; their chances add up to about the
    ring's area less the found cell (less where the ring's edge falls between the cells' centres,
    as it does for the field's tags on their 8 cm cells)."""
    east = fe.footprint_cells(VALUES, 0)
    west = fe.footprint_cells(VALUES, fe.FOOT_DIRS // 2)
    assert np.average([dx for dx, _, _ in east], weights=[w for *_, w in east]) < -0.5
    assert np.average([dx for dx, _, _ in west], weights=[w for *_, w in west]) > 0.5
    assert sorted((dx, -dy, round(w, 6)) for dx, dy, w in east) == sorted((dx, dy, round(w, 6)) for dx, dy, w in east)
    area = math.pi * (VALUES.ring_outer_cells ** 2 - VALUES.ring_inner_cells ** 2)
    totals = [sum(w for *_, w in fe.footprint_cells(VALUES, d)) for d in range(fe.FOOT_DIRS)]
    assert all(area - 3.0 <= t <= area + 0.5 for t in totals), (totals, area)
    assert area - 1.5 <= np.mean(totals) <= area, (np.mean(totals), area)


def _footprint_by_definition(v, direction):
    """footprint_cells as its docstring defines it: every cell counted centre by centre."""
    centres, reach = fe.footprint_centres(v, direction)
    out = []
    for dx in range(-reach, reach + 1):
        for dy in range(-reach, reach + 1):
            if dx or dy:
                w = sum(v.ring_inner_cells <= math.hypot(dx - cx, dy - cy) <= v.ring_outer_cells
                        for cx, cy in centres) / len(centres)
                if w >= fe.FOOT_LEAST:
                    out.append((-round(w, 9), dx, dy))
    return tuple((dx, dy, -w) for w, dx, dy in sorted(out))


@settings(max_examples=40, deadline=None)
@given(scale=st.tuples(*[st.floats(0.2, 2.5)] * 5), direction=st.integers(0, 31))
def test_the_footprints_cells_are_its_definitions_for_any_values(scale, direction):
    """The ring's cells, found by bounding the centres, are those counted centre by centre, for the
    field's values scaled anyhow (rings thin and wide, cameras near and far) and any heading."""
    names = ("camera_ahead_cells", "camera_ahead_sd_cells", "camera_side_sd_cells", "ring_inner_cells",
             "ring_outer_cells")
    kw = {n: getattr(VALUES, n) * k for n, k in zip(names, scale)}
    kw["ring_inner_cells"], kw["ring_outer_cells"] = sorted((kw["ring_inner_cells"], kw["ring_outer_cells"]))
    try:
        v = dataclasses.replace(VALUES, **kw)
    except (ValueError, UserError):
        return  # values the field's file would refuse
    assert fe.footprint_cells.__wrapped__(v, direction) == _footprint_by_definition(v, direction)


def test_the_fields_own_footprints_are_their_definitions():
    for direction in range(fe.FOOT_DIRS):
        assert fe.footprint_cells(VALUES, direction) == _footprint_by_definition(VALUES, direction)


def test_the_footprints_survey_counts_the_ring_and_the_grids_the_neighbours():
    """A robot that found a resource stepping east: resources only ahead of the find (the three
    cells east of it) are three neighbours to the grid's survey and seldom in the field's ring;
    resources in the ring behind it (its likelier cells) are, but for the two beside the find,
    no neighbours to the grid. Means over 3000 surveys, detection 1, within four standard errors
    of the ring's chances."""
    fx = _fx()
    cells = fe.footprint_cells(VALUES, 0)
    x = y = 20
    ahead = np.zeros((41, 41), dtype=np.uint8)
    for dy in (-1, 0, 1):
        ahead[x + 1, y + dy] = 1
    behind = np.zeros((41, 41), dtype=np.uint8)
    for dx, dy, w in cells:
        if w > 0.5:
            behind[x + dx, y + dy] = 1
    state = rng.seed_words(np.random.SeedSequence(4))
    for grid, grid_count in ((ahead, 4), (behind, 1 + sum(1 for dx, dy, w in cells if w > 0.5 and max(abs(dx), abs(dy)) == 1))):
        assert kernel.survey(grid, x, y, 1.0, state) == grid_count
        expected = 1 + sum(w for dx, dy, w in cells if grid[x + dx, y + dy])
        draws = np.array([kernel.survey_ring(grid, x, y, fx, 0.0, 1.0, state) for _ in range(3000)], dtype=float)
        assert abs(draws.mean() - expected) < 4 * draws.std(ddof=1) / math.sqrt(draws.size) + 1e-9
    assert sum(w for dx, dy, w in cells if ahead[x + dx, y + dy]) < 0.5 * 3


def test_the_footprint_changes_what_a_find_senses():
    """With the footprint, the finds' c differ, and so do the pheromones laid by it."""
    a, sa = evaluate_strategy(DEFAULT, world("none"), 30, 4)
    b, sb = evaluate_strategy(DEFAULT, world("footprint"), 30, 4)
    assert (sa[:, kernel.ST_PHEROMONES_LAID] != sb[:, kernel.ST_PHEROMONES_LAID]).any()
    assert (sa[:, kernel.ST_SEARCH_STEPS] > 0).all() and (sb[:, kernel.ST_SEARCH_STEPS] > 0).all()


def _search_world(reads, calibrated=0.5, error=None, robots=1, dist="random", cell=0.0):
    from dataclasses import replace as _replace

    v = _replace(VALUES, search_reads_per_visit=reads, search_calibrated_detection=calibrated,
                 search_cell_reads_per_visit=cell)
    kw = {} if error is None else {"error": error}
    return WorldConfig(BUILTIN[dist], robots=robots, **kw,
                       field_effects=fe.FieldEffects(("search",), "test", v))


def test_search_reads_change_the_finds_per_resource_visit_as_measured():
    """With the search effect the grid's finds per resource visit follow the field's measured reads
    (w = reads · p / calibrated): at the calibration's own p, reads below one visit's worth give
    that rate on the cell; above it, the cells beside the step give finds with no visit of their
    own, so finds outgrow visits. Off (or unmeasured), the hour is the paper's, draw for draw."""
    from sim.errormodel import IANT

    runs = 40
    p = IANT.resource_detection
    rates = {}
    for reads in (0.3, 0.9):
        _, s = evaluate_strategy(DEFAULT, _search_world(reads, calibrated=p), runs, 3)
        finds, visits = s[:, kernel.ST_FINDS].sum(), s[:, kernel.ST_RESOURCE_VISITS].sum()
        rates[reads] = finds / visits
        se = math.sqrt(reads * (1 - reads) / visits)
        assert abs(finds / visits - reads) < 4 * se, (reads, finds, visits)
    _, wide = evaluate_strategy(DEFAULT, _search_world(2.0, calibrated=p), runs, 3)
    assert wide[:, kernel.ST_FINDS].sum() > 1.2 * wide[:, kernel.ST_RESOURCE_VISITS].sum()
    plain, sp = evaluate_strategy(DEFAULT, WorldConfig(BUILTIN["random"], robots=1), runs, 3)
    unmeasured, su = evaluate_strategy(DEFAULT, _search_world(0.0, calibrated=0.0), runs, 3)
    assert (plain == unmeasured).all() and (sp == su).all()
    assert rates[0.9] > rates[0.3]


def test_search_reads_scale_with_the_models_detection_and_leave_a_perfect_reader_perfect_on_its_cell():
    """The measured reads are relative to the calibration's detection: a model that detects
    better reads more (no error: the cell always, and the window's cells beside it)."""
    runs = 30
    _, calibrated = evaluate_strategy(DEFAULT, _search_world(0.8, calibrated=0.5, error=NONE), runs, 4)
    finds, visits = calibrated[:, kernel.ST_FINDS].sum(), calibrated[:, kernel.ST_RESOURCE_VISITS].sum()
    assert finds > visits  # w = 0.8 / 0.5 = 1.6: every visit and 0.3 of each cell beside
    _, plain = evaluate_strategy(DEFAULT, WorldConfig(BUILTIN["random"], robots=1, error=NONE), runs, 4)
    assert plain[:, kernel.ST_FINDS].sum() == plain[:, kernel.ST_RESOURCE_VISITS].sum()


def test_search_reads_beyond_the_cells_own_rate_come_from_the_cells_beside_the_step():
    """Measured apart, the cell's own rate is what a visit reads; the rest of the reads come from
    the cells beside the step, which no visit counts: finds outgrow the visits' own rate, and a cell
    rate equal to every read is the effect with every read on the cell, draw for draw."""
    from sim.errormodel import IANT

    runs = 40
    p = IANT.resource_detection
    _, same = evaluate_strategy(DEFAULT, _search_world(0.6, calibrated=p, cell=0.6), runs, 6)
    _, pooled = evaluate_strategy(DEFAULT, _search_world(0.6, calibrated=p), runs, 6)
    assert (same == pooled).all()
    _, split = evaluate_strategy(DEFAULT, _search_world(1.4, calibrated=p, cell=0.45), runs, 6)
    finds, visits = split[:, kernel.ST_FINDS].sum(), split[:, kernel.ST_RESOURCE_VISITS].sum()
    assert finds > 0.45 * visits + 4 * math.sqrt(visits * 0.45 * 0.55), (finds, visits)
    with pytest.raises(UserError, match="share"):
        fe.FieldValues(**{**{f.name: getattr(VALUES, f.name) for f in fe.fields(VALUES)},
                          "search_reads_per_visit": 0.5, "search_cell_reads_per_visit": 0.9})


def test_a_record_from_before_the_search_effect_reads_back_as_its_four_effects():
    """A config written when "all" was four effects (its values have no search group) keeps them;
    a record of today's five round-trips."""
    today = fe.make_field_effects("all")
    old = today.to_json()
    old["values"] = {k: v for k, v in old["values"].items() if k != "search"}
    back = fe.FieldEffects.from_json(old)
    assert back.effects == fe.EFFECTS_BEFORE_SEARCH and "search" not in back.text
    assert fe.FieldEffects.from_json(today.to_json()) == today


# -- values, presets, parsing --------------------------------------------------------------------

def test_the_preset_holds_values_measured_in_the_field_with_their_provenance():
    data = json.loads((fe.PRESETS_DIR / fe.DEFAULT_PRESET / fe.MEASURED_FILE).read_text())
    assert data["measured"]["command"].startswith("bench/field_effects.py")
    assert data["measured"]["profile"] == fe.DEFAULT_PRESET
    assert fe.FieldValues.from_json(data["values"], "measured.json") == VALUES
    # the field's own geometry, and a step that costs less than the grid's 2 ticks when straight
    assert VALUES.ring_inner_cells < VALUES.camera_ahead_cells < VALUES.ring_outer_cells
    assert 0 < VALUES.step_base_ticks < 2.0 and VALUES.travel_cells_per_tick > 0.5


@pytest.mark.parametrize("text,effects", [("none", ()), ("all", fe.EFFECTS), ("motion,congestion", ("congestion", "motion")),
                                          ("footprint+localisation", ("localisation", "footprint"))])
def test_effects_parse_in_any_order_to_one_name(text, effects):
    assert fe.parse_effects(text) == effects
    assert fe.parse_effects(fe.effects_text(effects)) == effects


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=40))
def test_any_text_is_effects_or_a_one_line_error(text):
    try:
        effects = fe.parse_effects(text)
    except UserError as exc:
        assert "\n" not in str(exc)
        return
    assert set(effects) <= set(fe.EFFECTS)


_json = st.recursive(st.none() | st.booleans() | st.floats(allow_nan=True) | st.integers() | st.text(max_size=8),
                     lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=24), c, max_size=6),
                     max_leaves=20)


@settings(max_examples=200, deadline=None)
@given(_json, st.dictionaries(st.sampled_from([f.name for f in fe.fields(fe.FieldValues)]),
                              st.floats(-10, 100) | st.just(math.nan) | st.text(max_size=4), max_size=17))
def test_a_measured_file_of_any_content_is_values_or_a_one_line_error(tmp_path_factory, junk, partial):
    folder = tmp_path_factory.mktemp("preset")
    good = json.loads((fe.PRESETS_DIR / fe.DEFAULT_PRESET / fe.MEASURED_FILE).read_text())["values"]
    for data in (junk, {"values": junk}, {"values": {**{k: v for g in good.values() for k, v in g.items()}, **partial}}):
        path = folder / "measured.json"
        path.write_text(json.dumps(data))
        try:
            preset = fe.load_preset(str(path))
        except UserError as exc:
            assert "\n" not in str(exc)
            continue
        assert isinstance(preset.values, fe.FieldValues)


@pytest.mark.slow
def test_a_bad_preset_or_effect_is_a_one_line_error(tmp_path):
    for args in (["--field-effects", "collisions"], ["--field-effects", "all", "--field-preset", "nowhere"],
                 ["--field-reading", "ideal"], ["--field-reading", "iant-2015", "--error", "iant"],
                 ["--field-reading", "iant-2015", "--field-effects", "motion"]):
        proc = harvester_here("evaluate", "firmware/default_strategy.json", "--runs", "2", *args)
        assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "field" in proc.stderr, (args, proc.stderr)


# -- recorded, and kept by a resumed run ---------------------------------------------------------

def test_the_effects_are_recorded_in_the_worlds_description_and_read_back():
    from sim.evolution import world_from_json

    w = world("congestion+footprint", robots=3)
    d = json.loads(json.dumps(w.describe()))
    assert d["field_effects"]["effects"] == "congestion+footprint" and d["field_effects"]["preset"] == fe.DEFAULT_PRESET
    assert world_from_json(d) == w
    assert "field_effects" not in WorldConfig().describe()  # off: described as before the setting existed
    assert world_from_json(WorldConfig().describe()).field_effects == fe.FieldEffects()


@pytest.mark.slow
def test_evaluate_and_compare_take_the_effects_and_record_them(tmp_path):
    strategy = "firmware/default_strategy.json"
    out = harvester("evaluate", strategy, "--runs", "5", "--seed", "2", "--field-effects", "motion,congestion",
                    "--csv", tmp_path / "e.csv").stdout
    assert "field effects congestion+motion" in out
    rows = list(csv.DictReader((tmp_path / "e.csv").open()))
    assert {r["field_effects"] for r in rows} == {"congestion+motion"} and {r["field_reading"] for r in rows} == {""}
    mine, _ = evaluate_strategy(DEFAULT, world("congestion+motion"), 5, 2)
    assert [int(r["collected"]) for r in rows] == mine.tolist()
    out = harvester("compare", strategy, "random-walk", "--runs", "4", "--seed", "2", "--field-reading", "iant-2015",
                    "-o", tmp_path / "c.png", "--csv", tmp_path / "c.csv").stdout
    assert "field reading iant-2015" in out.splitlines()[0]
    rows = list(csv.DictReader((tmp_path / "c.csv").open()))
    assert {(r["field_effects"], r["field_reading"]) for r in rows} == {("all", "iant-2015")}
    reading, model = fe.field_reading("iant-2015")
    assert {r["error"] for r in rows} == {model.name}


@pytest.mark.slow
def test_an_evolution_records_its_effects_and_a_resume_keeps_them(tmp_path):
    out = tmp_path / "run"
    harvester("evolve", "--robots", "2", "--population", "4", "--generations", "1", "--evaluations", "1",
              "--field-effects", "motion", "--workers", "1", "--out", out)
    config = json.loads((out / "config.json").read_text())["world"]["field_effects"]
    assert config["effects"] == "motion" and config["values"]["motion"]["step_base_ticks"] == VALUES.step_base_ticks
    strategy = json.loads((out / "strategy.json").read_text())["conditions"]
    assert strategy["field_effects"] == "motion" and strategy["field_preset"] == fe.DEFAULT_PRESET
    assert (out / "generations.csv").read_text().splitlines()[0].endswith(",field_effects")
    for args, word in ((["--field-effects", "congestion"], "--field-effects congestion"),
                       (["--field-effects", "none"], "--field-effects none"),
                       (["--field-reading", "iant-2015"], "--field-reading iant-2015")):
        proc = harvester_here("evolve", "--resume", *args, "--out", out)
        assert proc.returncode == 2 and word in proc.stderr and "the run's" in proc.stderr, proc.stderr
    # the same setting, spelled another way, is no contradiction
    harvester("evolve", "--resume", "--field-effects", "motion", "--generations", "1", "--out", out)
    # and evaluate takes the strategy's own effects unless told otherwise
    line = harvester("evaluate", out / "strategy.json", "--runs", "3").stdout
    assert "field effects motion" in line


def test_a_run_without_effects_refuses_them_on_resume(tmp_path):
    out = tmp_path / "run"
    harvester("evolve", "--robots", "2", "--population", "4", "--generations", "1", "--evaluations", "1",
              "--workers", "1", "--out", out)
    assert "field_effects" not in json.loads((out / "config.json").read_text())["world"]
    proc = harvester_here("evolve", "--resume", "--field-effects", "all", "--out", out)
    assert proc.returncode == 2 and "differs from the run's 'none'" in proc.stderr


@pytest.mark.slow
def test_a_sweep_over_the_effects_records_them_and_refuses_another_plan_on_resume(tmp_path):
    out = tmp_path / "sw"
    harvester("sweep", "firmware/default_strategy.json", "--set", "field_effects=none,congestion+motion,all",
              "--runs", "3", "--workers", "1", "--out", out)
    rows = list(csv.DictReader((out / "runs.csv").open()))
    assert [r["field_effects"] for r in rows[::3]] == ["none", "congestion+motion", "all"]
    plan = json.loads((out / "plan.json").read_text())
    assert [p["field_effects"] for p in plan["points"]] == ["none", "congestion+motion", "all"]
    assert plan["fixed"]["field_reading"] == "none"
    proc = harvester_here("sweep", "firmware/default_strategy.json", "--set", "field_effects=none,motion",
                          "--runs", "3", "--out", out, "--resume")
    assert proc.returncode == 2 and "another plan" in proc.stderr
    # the same plan resumes to the same table
    harvester("sweep", "firmware/default_strategy.json", "--set", "field_effects=none,motion+congestion,all",
              "--runs", "3", "--out", out, "--resume")
    assert list(csv.DictReader((out / "runs.csv").open())) == rows


@pytest.mark.slow
def test_a_sweep_plan_from_before_the_effects_resumes(tmp_path):
    """A plan.json written before the settings existed lacks them: it resumes as none."""
    out = tmp_path / "sw"
    args = ("sweep", "firmware/default_strategy.json", "--set", "robots=1,2", "--runs", "2", "--workers", "1", "--out", out)
    harvester(*args)
    plan = json.loads((out / "plan.json").read_text())
    for key in ("field_effects", "field_reading"):
        del plan["fixed"][key]
    (out / "plan.json").write_text(json.dumps(plan))
    harvester(*args, "--resume")


def test_a_field_reading_is_every_effect_with_the_fitted_error_model():
    from sim.api import world as api_world

    w = api_world("powerlaw", robots=3, field_reading="iant-2015")
    effects, model = fe.field_reading("iant-2015")
    assert w.field_effects.effects == fe.EFFECTS and w.field_effects.reading == "iant-2015" and w.error == model
    assert model.name != "iant" and w.describe()["field_effects"]["reading"] == "iant-2015"
    with pytest.raises(UserError, match="field reading"):
        fe.field_reading("ideal")


def test_the_trials_prediction_names_its_model_and_carries_intervals():
    from host.field.report import auto_model, predict
    from host.plan.layout import make_plan

    plan = make_plan("powerlaw", 2)
    paper = predict(DEFAULT, "powerlaw", plan, 3, 10.0, 2, 12, on_plan=True, model="paper")
    field = predict(DEFAULT, "powerlaw", plan, 3, 10.0, 2, 12, on_plan=True, model="iant-2015")
    assert paper["model"] == "paper" and paper["error"] == "iant" and paper["field_effects"] == "none"
    assert field["model"] == "field reading iant-2015" and field["field_effects"] == "all"
    for p in (paper, field):
        assert p["layouts"] == "the plan's own layout"
        assert p["ci95"][0] <= p["mean"] <= p["ci95"][1] and p["range95"][0] <= p["mean"] <= p["range95"][1]
        assert p["range95"][1] - p["range95"][0] >= p["ci95"][1] - p["ci95"][0]
    assert auto_model("iant-2015") == "iant-2015" and auto_model("ideal") == "paper"
