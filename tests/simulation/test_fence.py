"""The simulator's fence (a world setting, off by default): it keeps every robot within it, it
lowers what a swarm collects when resources lie beyond it, and a fence beyond every cell of the
grid changes nothing; the option is recorded wherever a world's conditions are."""

from __future__ import annotations

import csv
import json
import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from harvester_common.errors import UserError
from harvester_common.trace import TR_FIND
from sim import kernel
from sim.baselines import BASELINES
from sim.engine import Switches, WorldConfig, evaluate_strategy
from sim.errormodel import NONE, get_error_model
from sim.strategy import load_strategy
from sim.worlds import BUILTIN, CELL_CM, make_layout

from simhelpers import STRATEGY, run_hour
from in_process import harvester_here
from test_cli import harvester

DEFAULT = load_strategy("firmware/default_strategy.json").vector
ARGOS = BASELINES["argos-example"].strategy().vector
# A strategy that travels far before it searches (p_s small) and walks nearly straight (ω small),
# so that it meets the fence often.
FAR = np.array([0.005, 0.002, 0.1, 0.2, 5.0, 3.0, 0.02])
DIAGONAL_CM = math.hypot(125, 125) * CELL_CM  # farther than any cell of the standard arena


def _distances(rows, nest):
    return np.hypot(rows[:, 2] - nest[0], rows[:, 3] - nest[1])


@pytest.mark.parametrize("vector, world", [
    (DEFAULT, WorldConfig(BUILTIN["clustered"], fence_cm=500.0)),
    (FAR, WorldConfig(BUILTIN["random"], fence_cm=300.0)),
    (ARGOS, WorldConfig(BUILTIN["powerlaw"], robots=12, fence_cm=250.0)),
    (FAR, WorldConfig(BUILTIN["clustered"], error=get_error_model("paper"), switches=Switches(turn="wrap"),
                      fence_cm=400.0)),
])
def test_a_fence_keeps_every_robot_and_every_find_within_it(vector, world):
    """Every traced position (travel's end, each search step, each find) lies within the fence
    plus one step, over three hours each; and robots do reach it (the fence binds)."""
    nest = world.distribution.nest
    step = math.sqrt(2.0)  # a diagonal step, the largest
    reached = 0.0
    for seed in (1, 2, 3):
        _, stats, rows, _ = run_hour(vector, world, seed, trace=True)
        moving = rows[rows[:, 1] >= 0]
        d = _distances(moving, nest)
        assert d.max() <= world.fence_cells + step, (seed, d.max(), world.fence_cells)
        finds = moving[moving[:, 4] == TR_FIND]
        assert (_distances(finds, nest) <= world.fence_cells + step).all()
        reached = max(reached, d.max())
        assert stats[kernel.ST_SEARCH_STEPS] > 100
    assert reached >= world.fence_cells - 2.0  # they went all the way to it


def test_without_the_fence_the_same_swarm_goes_beyond_it():
    """The check above is not vacuous: with no fence the far-travelling swarm goes past 300 cm."""
    world = WorldConfig(BUILTIN["random"])
    _, _, rows, _ = run_hour(FAR, world, 1, trace=True)
    assert _distances(rows[rows[:, 1] >= 0], world.distribution.nest).max() > 300.0 / CELL_CM + 5


def test_resources_beyond_the_fence_are_never_collected():
    """On a layout whose resources all lie beyond the fence (by more than a step), a fenced swarm
    collects none; the same hours without the fence collect some."""
    d = BUILTIN["random"]
    nx, ny = d.nest
    grid = make_layout(d, 5)
    xs, ys = np.nonzero(grid)
    fence_cm = 320.0
    near = np.hypot(xs - nx, ys - ny) <= fence_cm / CELL_CM + 2.0
    grid[xs[near], ys[near]] = 0
    assert grid.sum() > 100
    for seed in (1, 2, 3):
        fenced, *_ = run_hour(DEFAULT, WorldConfig(d, fence_cm=fence_cm), seed, grid=grid.copy())
        free, *_ = run_hour(DEFAULT, WorldConfig(d), seed, grid=grid.copy())
        assert fenced == 0 and free > 0, (seed, fenced, free)


def test_the_fence_lowers_collection_where_resources_lie_beyond_it():
    """Paired over the same 40 layouts and seeds: a 3 m fence (random resources, 71 % of them
    beyond it) collects less than no fence, by more than three standard errors of the mean
    paired difference."""
    d = BUILTIN["random"]
    runs = 40
    free, _ = evaluate_strategy(DEFAULT, WorldConfig(d), runs, 7)
    fenced, _ = evaluate_strategy(DEFAULT, WorldConfig(d, fence_cm=300.0), runs, 7)
    diff = free.astype(float) - fenced
    se = diff.std(ddof=1) / math.sqrt(runs)
    assert diff.mean() > 3 * se, (diff.mean(), se)


@pytest.mark.parametrize("world", [
    WorldConfig(),
    WorldConfig(BUILTIN["powerlaw"], robots=3, error=NONE),
    WorldConfig(BUILTIN["random"], switches=Switches.information_off()),
    WorldConfig(BUILTIN["clustered"], error=get_error_model("paper"), switches=Switches(turn="wrap")),
    WorldConfig(BUILTIN["large"], robots=24, ticks=1200),
])
def test_a_fence_beyond_every_cell_changes_nothing(world):
    """Same seed, a fence at the arena's diagonal or farther: every count and statistic, and every
    traced event, is that of no fence (the fence draws nothing until a robot meets it)."""
    d = world.distribution
    far = math.hypot(d.width, d.height) * CELL_CM
    fenced = replace(world, fence_cm=far)
    a, sa = evaluate_strategy(STRATEGY, world, 12, 3)
    b, sb = evaluate_strategy(STRATEGY, fenced, 12, 3)
    assert (a == b).all() and (sa == sb).all()
    if d.width <= 125:
        _, _, ta, _ = run_hour(DEFAULT, world, 2, trace=True)
        _, _, tb, _ = run_hour(DEFAULT, fenced, 2, trace=True)
        assert np.array_equal(ta, tb)


def test_a_fence_that_binds_changes_the_hour_and_the_same_seed_repeats_it():
    world = WorldConfig(BUILTIN["clustered"], fence_cm=500.0)
    a, sa = evaluate_strategy(DEFAULT, world, 10, 1)
    b, sb = evaluate_strategy(DEFAULT, world, 10, 1)
    c, _ = evaluate_strategy(DEFAULT, WorldConfig(BUILTIN["clustered"]), 10, 1)
    assert (a == b).all() and (sa == sb).all()
    assert not (a == c).all()


@settings(max_examples=300, deadline=None)
@given(st.integers(-700, 700), st.integers(-700, 700), st.floats(1.5, 900.0))
def test_to_fence_stays_within_and_on_the_line_from_the_nest(x, y, fence):
    cx, cy = 62, 62
    px, py = kernel.to_fence(cx + x, cy + y, cx, cy, fence)
    dx, dy = px - cx, py - cy
    if math.hypot(x, y) <= fence:
        assert (px, py) == (cx + x, cy + y)
        return
    assert math.hypot(dx, dy) <= fence
    assert math.hypot(dx, dy) >= fence - math.sqrt(2.0)  # at the fence, not short of it
    assert abs(dx) <= abs(x) and abs(dy) <= abs(y) and dx * x >= 0 and dy * y >= 0  # toward the nest


@pytest.mark.parametrize("value", [0.0, -5.0, 11.9, math.nan, math.inf, "500", True])
def test_a_bad_fence_is_refused(value):
    with pytest.raises(UserError, match="fence"):
        WorldConfig(fence_cm=value)


def test_the_fence_is_recorded_in_the_worlds_description_and_read_back():
    from sim.evolution import world_from_json

    world = WorldConfig(BUILTIN["powerlaw"], robots=3, fence_cm=500)
    assert world.describe()["fence_cm"] == 500.0 and world.fence_cells == 62.5
    assert world_from_json(json.loads(json.dumps(world.describe()))) == world
    old = WorldConfig().describe()
    del old["fence_cm"]  # a config.json from before the setting existed
    assert world_from_json(old).fence_cm is None and WorldConfig().fence_cells == 0.0


@pytest.mark.slow
def test_evaluate_and_compare_take_the_fence_and_record_it(tmp_path):
    strategy = "firmware/default_strategy.json"
    out = harvester("evaluate", strategy, "--runs", "5", "--seed", "2", "--fence-cm", "500",
                    "--csv", tmp_path / "e.csv").stdout
    assert "fence 500 cm" in out
    rows = list(csv.DictReader((tmp_path / "e.csv").open()))
    assert len(rows) == 5 and {r["fence_cm"] for r in rows} == {"500"}
    fenced, _ = evaluate_strategy(DEFAULT, WorldConfig(BUILTIN["clustered"], fence_cm=500.0), 5, 2)
    assert [int(r["collected"]) for r in rows] == fenced.tolist()
    plain = list(csv.DictReader(open(_evaluate_csv(tmp_path, strategy))))
    assert {r["fence_cm"] for r in plain} == {""}
    out = harvester("compare", strategy, "random-walk", "--runs", "4", "--seed", "2", "--fence-cm", "400",
                    "-o", tmp_path / "c.png", "--csv", tmp_path / "c.csv").stdout
    assert "fence 400 cm" in out.splitlines()[0]
    assert {r["fence_cm"] for r in csv.DictReader((tmp_path / "c.csv").open())} == {"400"}


def _evaluate_csv(tmp_path, strategy):
    path = tmp_path / "plain.csv"
    harvester("evaluate", strategy, "--runs", "3", "--seed", "2", "--csv", path)
    return path


@pytest.mark.parametrize("value", ["5", "nan", "-1", "inf"])
def test_a_bad_fence_option_is_a_one_line_error(tmp_path, value):
    proc = harvester_here("evaluate", "firmware/default_strategy.json", "--runs", "2", "--fence-cm", value)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "fence" in proc.stderr


@pytest.mark.slow
def test_an_evolution_records_its_fence_and_a_resume_keeps_it(tmp_path):
    out = tmp_path / "run"
    harvester("evolve", "--robots", "2", "--population", "4", "--generations", "1", "--evaluations", "1",
              "--fence-cm", "450", "--workers", "1", "--out", out)
    assert json.loads((out / "config.json").read_text())["world"]["fence_cm"] == 450.0
    proc = harvester_here("evolve", "--resume", "--fence-cm", "300", "--out", out)
    assert proc.returncode == 2 and "--fence-cm 300.0 differs from the run's 450.0" in proc.stderr
    plain = tmp_path / "plain"
    harvester("evolve", "--robots", "2", "--population", "4", "--generations", "1", "--evaluations", "1",
              "--workers", "1", "--out", plain)
    proc = harvester_here("evolve", "--resume", "--fence-cm", "300", "--out", plain)
    assert proc.returncode == 2 and "differs from the run's 'none'" in proc.stderr
