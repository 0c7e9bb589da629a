"""The simulated CPFA's behaviour, and the error model's statistics, on fixed seeds."""

import math

import numpy as np
import pytest

from sim import kernel, rng
from sim.engine import Switches, WorldConfig
from sim.errormodel import IANT, NONE
from sim.worlds import BUILTIN

from simhelpers import STRATEGY, run_hour


def rows(trace, kind, robot=None):
    sel = trace[:, 4] == kind
    if robot is not None:
        sel &= trace[:, 1] == robot
    return trace[sel]


def test_seed_gives_the_same_hour():
    a = run_hour(seed=5, trace=True)
    b = run_hour(seed=5, trace=True)
    c = run_hour(seed=6, trace=True)
    assert a[0] == b[0] and np.array_equal(a[1], b[1]) and np.array_equal(a[2], b[2])
    assert not np.array_equal(a[2], c[2])


def test_deliveries_match_finds_and_resources_are_conserved():
    delivered, stats, trace, grid0 = run_hour(seed=2, trace=True)
    finds = rows(trace, kernel.TR_FIND)
    assert stats[kernel.ST_FINDS] == len(finds) >= delivered > 0
    # a find is on a cell that held a resource, and each resource is found at most once
    cells = {(int(x), int(y)) for x, y in finds[:, 2:4]}
    assert len(cells) == len(finds)
    assert all(grid0[x, y] for x, y in cells)
    # at most one undelivered find per robot when the hour ends
    assert stats[kernel.ST_FINDS] - delivered <= 6


def test_search_steps_take_at_least_two_ticks():
    _, _, trace, _ = run_hour(seed=3, trace=True)
    for r in range(6):
        robot = trace[trace[:, 1] == r]
        for prev, cur in zip(robot[:-1], robot[1:]):
            if cur[4] == kernel.TR_STEP and prev[4] in (kernel.TR_STEP, kernel.TR_SEARCH_START):
                gap = cur[0] - prev[0]
                # a step's tick count is paid after it: consecutive step rows are ≥ 2 ticks apart
                if prev[4] == kernel.TR_STEP:
                    assert gap >= 2
                # and each move is to one of the 8 neighbours
                if prev[4] == kernel.TR_STEP:
                    assert max(abs(cur[2] - prev[2]), abs(cur[3] - prev[3])) == 1


def test_find_is_followed_by_nine_tick_survey():
    _, _, trace, _ = run_hour(seed=4, trace=True)
    for r in range(6):
        robot = trace[trace[:, 1] == r]
        for i in np.nonzero(robot[:, 4] == kernel.TR_FIND)[0]:
            if i + 1 < len(robot):
                nxt = robot[i + 1]
                assert nxt[4] == kernel.TR_NEST
                dist = max(abs(robot[i, 2] - 62), abs(robot[i, 3] - 62))
                assert nxt[0] - robot[i, 0] == kernel.SURVEY_TICKS + dist


def test_p_r_zero_never_gives_up():
    v = STRATEGY.copy()
    v[1] = 0.0
    delivered, stats, trace, _ = run_hour(v, seed=7, trace=True)
    assert stats[kernel.ST_GIVE_UPS] == 0
    # every return to the nest brings a resource
    assert len(rows(trace, kernel.TR_NEST)) == delivered


def test_p_r_one_gives_up_before_every_step():
    v = STRATEGY.copy()
    v[1] = 1.0
    _, stats, _, _ = run_hour(v, seed=7)
    assert stats[kernel.ST_SEARCH_STEPS] == 0 and stats[kernel.ST_GIVE_UPS] > 0


def test_p_s_one_searches_at_once():
    v = STRATEGY.copy()
    v[0] = 1.0
    _, _, trace, _ = run_hour(v, world=WorldConfig(switches=Switches.information_off()), seed=8, trace=True)
    starts = rows(trace, kernel.TR_SEARCH_START)
    departs = rows(trace, kernel.TR_DEPART)
    assert len(starts) == len(departs)
    # every uninformed search starts at the nest, the tick the robot leaves it
    assert np.all(starts[:, 2] == 62) and np.all(starts[:, 3] == 62)
    assert np.array_equal(starts[:, 0], departs[:, 0])


def test_p_s_zero_travels_to_the_edge():
    v = STRATEGY.copy()
    v[0] = 0.0
    world = WorldConfig(switches=Switches.information_off())
    _, _, trace, _ = run_hour(v, world=world, seed=9, trace=True)
    starts = rows(trace, kernel.TR_SEARCH_START)
    on_edge = (starts[:, 2] == 0) | (starts[:, 2] == 124) | (starts[:, 3] == 0) | (starts[:, 3] == 124)
    assert on_edge.all()


def test_information_off_never_uses_memory_or_pheromones():
    world = WorldConfig(switches=Switches.information_off())
    _, stats, _, _ = run_hour(seed=10, world=world)
    assert stats[kernel.ST_SITE_FIDELITY_TRIPS] == 0
    assert stats[kernel.ST_PHEROMONE_TRIPS] == 0
    assert stats[kernel.ST_PHEROMONES_LAID] == 0
    # and the information parameters have no effect at all
    other = STRATEGY.copy()
    other[3:] = [3.0, 0.0, 19.0, 0.9]
    a = run_hour(STRATEGY, world=world, seed=10, trace=True)
    b = run_hour(other, world=world, seed=10, trace=True)
    assert a[0] == b[0] and np.array_equal(a[2], b[2])


def test_information_on_uses_both():
    _, stats, _, _ = run_hour(seed=10)
    assert stats[kernel.ST_SITE_FIDELITY_TRIPS] > 0
    assert stats[kernel.ST_PHEROMONE_TRIPS] > 0
    assert stats[kernel.ST_PHEROMONES_LAID] > 0


def test_switches_separately():
    _, s_sf, _, _ = run_hour(seed=12, world=WorldConfig(switches=Switches(site_fidelity=False)))
    assert s_sf[kernel.ST_SITE_FIDELITY_TRIPS] == 0 and s_sf[kernel.ST_PHEROMONE_TRIPS] > 0
    _, s_ph, _, _ = run_hour(seed=12, world=WorldConfig(switches=Switches(pheromones=False)))
    assert s_ph[kernel.ST_PHEROMONE_TRIPS] == 0 and s_ph[kernel.ST_PHEROMONES_LAID] == 0
    assert s_ph[kernel.ST_SITE_FIDELITY_TRIPS] > 0


def test_fast_decaying_pheromones_are_rarely_followed():
    slow, fast = STRATEGY.copy(), STRATEGY.copy()
    slow[6], fast[6] = 1e-4, 5.0  # lifetimes: 69,000 ticks and 1.4 ticks
    _, s_slow, _, _ = run_hour(slow, seed=13)
    _, s_fast, _, _ = run_hour(fast, seed=13)
    # a 1.4-tick waypoint can only be taken by a robot at the nest within a tick of its laying
    # (often the robot that laid it, when site fidelity fails)
    assert s_slow[kernel.ST_PHEROMONE_TRIPS] > 4 * max(1, s_fast[kernel.ST_PHEROMONE_TRIPS])


def test_prune_pheromones_removes_the_expired_prefix():
    laid = np.array([0, 10, 20, 30, 40], dtype=np.int64)
    life = -math.log(0.001) / 0.1  # 69.08 ticks
    assert kernel.prune_pheromones(laid, 0, 5, 60, life) == 0
    assert kernel.prune_pheromones(laid, 0, 5, 80, life) == 2  # laid at 0 and 10: older than 69.08
    assert kernel.prune_pheromones(laid, 2, 5, 200, life) == 5


def test_more_robots_collect_more():
    one = np.mean([run_hour(seed=s, world=WorldConfig(robots=1))[0] for s in range(6)])
    six = np.mean([run_hour(seed=s, world=WorldConfig(robots=6))[0] for s in range(6)])
    assert six > 2.5 * one


def test_no_error_beats_iant_error_on_average():
    perfect = [run_hour(seed=s, world=WorldConfig(error=NONE))[0] for s in range(20)]
    noisy = [run_hour(seed=s, world=WorldConfig(error=IANT))[0] for s in range(20)]
    diff = np.mean(perfect) - np.mean(noisy)
    se = math.sqrt(np.var(perfect, ddof=1) / 20 + np.var(noisy, ddof=1) / 20)
    assert diff > 2 * se


# --- the error model's statistics -------------------------------------------------------

def test_resource_detection_rate():
    _, stats, _, _ = run_hour(seed=14, world=WorldConfig(distribution=BUILTIN["clustered"]))
    total = 0
    visits = 0
    for s in range(8):
        _, st, _, _ = run_hour(seed=s, world=WorldConfig())
        total += st[kernel.ST_FINDS]
        visits += st[kernel.ST_RESOURCE_VISITS]
    p = total / visits
    se = math.sqrt(0.55 * 0.45 / visits)
    assert abs(p - 0.55) < 4 * se, (p, visits)


@pytest.mark.parametrize("p", [0.43, 0.55, 1.0])
def test_neighbour_detection_rate(p):
    grid = np.ones((5, 5), dtype=np.uint8)
    state = rng.seed_words(np.random.SeedSequence(3))
    n = 20000
    counts = np.array([kernel.survey(grid, 2, 2, p, state) - 1 for _ in range(n)])
    rate = counts.mean() / 8
    se = math.sqrt(p * (1 - p) / (8 * n))
    assert abs(rate - p) <= max(4 * se, 1e-12)
    # at the grid's corner only 3 neighbours exist
    assert max(kernel.survey(grid, 0, 0, 1.0, state) for _ in range(10)) == 4


@pytest.mark.parametrize("d", [20.0, 40.0, 60.0])
def test_localisation_spread_grows_with_distance(d):
    ax, bx, ay, by = IANT.localisation_x + IANT.localisation_y
    state = rng.seed_words(np.random.SeedSequence(int(d)))
    n = 6000
    pts = np.array([kernel.perturb(500, 500, d, ax, bx, ay, by, 1000, 1000, state) for _ in range(n)])
    for axis, (slope, offset) in enumerate([(ax, bx), (ay, by)]):
        sigma = max(0.0, slope * d + offset)
        sd = pts[:, axis].std(ddof=1)
        # rounding to cells adds variance 1/12; the sample sd's standard error is ≈ σ/√(2n)
        expected = math.sqrt(sigma ** 2 + 1 / 12)
        assert abs(sd - expected) < 5 * expected / math.sqrt(2 * n) + 0.02, (axis, sd, expected)
        assert abs(pts[:, axis].mean() - 500) < 5 * expected / math.sqrt(n) + 0.02


def test_localisation_error_is_zero_near_the_nest():
    ax, bx, ay, by = IANT.localisation_x + IANT.localisation_y
    state = rng.seed_words(np.random.SeedSequence(1))
    d = 5.0  # 0.164·5 − 1.91 < 0: the σ is floored at 0
    assert {kernel.perturb(50, 50, d, ax, bx, ay, by, 100, 100, state) for _ in range(100)} == {(50, 50)}


def test_travel_error_model_values_follow_spec():
    assert IANT.travel_x == (0.045, 9.32 / 8) and IANT.travel_y == (0.173, -13.9 / 8)
    assert IANT.resource_detection == 0.55 and IANT.neighbour_detection == 0.43
    assert NONE.resource_detection == 1.0 and NONE.as_array()[:8].sum() == 0


def test_perfect_world_detects_everything():
    world = WorldConfig(error=NONE)
    _, st, _, _ = run_hour(seed=15, world=world)
    assert st[kernel.ST_FINDS] == st[kernel.ST_RESOURCE_VISITS]


def test_stat_names_follow_the_counter_indices():
    for i, name in enumerate(kernel.STAT_NAMES):
        assert getattr(kernel, "ST_" + name.upper()) == i
    assert len(kernel.STAT_NAMES) == kernel.N_STATS
