"""The kernel's dispersal counters (how far from the nest searches begin and finds are made) and
the error model's named indices: they change no hour, and they count what the trace shows."""

import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from sim import dispersal, kernel, rng
from sim.engine import KEY_BEHAVIOUR, KEY_LAYOUT, Switches, WorldConfig, evaluate_strategy, seeds
from sim.errormodel import IANT, NONE, get_error_model
from sim.worlds import BUILTIN, make_layout

from simhelpers import STRATEGY


# kernel.simulate called here as the engine never calls it (no fence, no field effects): numba
# compiles that signature (about 8 s of CPU) in the first process to call it, so the tests that do
# share one xdist worker (in a fresh clone both workers would compile it).
KERNEL_DIRECT = pytest.mark.xdist_group("kernel-simulate-direct")


def traced_hour(vector, world: WorldConfig, seed: int):
    """One hour with room for the dispersal counters, and its full trace."""
    d = world.distribution
    grid = make_layout(d, seeds(seed, KEY_LAYOUT, 0))
    stats = np.zeros(kernel.N_STATS_DISPERSAL, dtype=np.int64)
    trace = np.zeros((world.robots * world.ticks * 2 + 16, kernel.TRACE_COLUMNS), dtype=np.int64)
    nx, ny = d.nest
    _, n = kernel.simulate(np.asarray(vector, dtype=np.float64), grid, nx, ny, world.robots, world.ticks,
                           world.error.as_array(), world.switches.as_array(),
                           rng.seed_words(seeds(seed, KEY_BEHAVIOUR, 0)), stats, trace)
    return stats, trace[:n]


def summed_distance(rows, nest) -> int:
    return sum(int(round(math.hypot(x - nest[0], y - nest[1]) * kernel.DISTANCE_SCALE)) for x, y in rows[:, 2:4])


WORLDS = [WorldConfig(), WorldConfig(BUILTIN["powerlaw"], robots=3, error=NONE),
          WorldConfig(BUILTIN["random"], switches=Switches.information_off()),
          WorldConfig(BUILTIN["clustered"], error=get_error_model("paper"), switches=Switches(turn="wrap")),
          WorldConfig(BUILTIN["large"], robots=24, ticks=1200)]


@pytest.mark.parametrize("world", WORLDS, ids=lambda w: f"{w.distribution.name}-{w.robots}-{w.error.name}")
def test_counting_dispersal_changes_no_hour(world):
    counts, stats = evaluate_strategy(STRATEGY, world, 12, 7)
    with ThreadPoolExecutor(2) as ex:
        for executor in (None, ex):
            c, s = dispersal.evaluate_strategy(STRATEGY, world, 12, 7, executor)
            assert s.shape == (12, kernel.N_STATS_DISPERSAL)
            assert np.array_equal(c, counts) and np.array_equal(s[:, :kernel.N_STATS], stats)
    assert (s[:, kernel.ST_SEARCH_STARTS] > 0).all()


@KERNEL_DIRECT
@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("world", WORLDS[:3], ids=lambda w: f"{w.distribution.name}-{w.switches.information}")
def test_counters_are_the_trace_s_search_starts_and_finds(world, seed):
    stats, trace = traced_hour(STRATEGY, world, seed)
    nest = world.distribution.nest
    starts = trace[trace[:, 4] == kernel.TR_SEARCH_START]
    finds = trace[trace[:, 4] == kernel.TR_FIND]
    assert stats[kernel.ST_SEARCH_STARTS] == len(starts) > 0
    assert stats[kernel.ST_FINDS] == len(finds) > 0
    assert stats[kernel.ST_SEARCH_DISTANCE] == summed_distance(starts, nest)
    assert stats[kernel.ST_FIND_DISTANCE] == summed_distance(finds, nest)


@KERNEL_DIRECT
def test_p_s_sets_how_far_from_the_nest_searches_begin():
    world = WorldConfig(BUILTIN["random"], switches=Switches.information_off())
    at_once = STRATEGY.copy()
    at_once[0] = 1.0  # p_s = 1: every uninformed search begins at the nest
    stats, _ = traced_hour(at_once, world, 4)
    assert stats[kernel.ST_SEARCH_STARTS] > 0 and stats[kernel.ST_SEARCH_DISTANCE] == 0
    to_edge = STRATEGY.copy()
    to_edge[0] = 0.0  # p_s = 0: every search begins at the edge, at least 62 cells out
    stats, _ = traced_hour(to_edge, world, 4)
    mean = stats[kernel.ST_SEARCH_DISTANCE] / kernel.DISTANCE_SCALE / stats[kernel.ST_SEARCH_STARTS]
    assert 62 <= mean <= 62 * math.sqrt(2) + 1


def test_record_fields_are_the_counters_in_cells():
    row = np.zeros(kernel.N_STATS_DISPERSAL, dtype=np.int64)
    row[kernel.ST_SEARCH_STARTS], row[kernel.ST_SEARCH_DISTANCE], row[kernel.ST_FIND_DISTANCE] = 4, 123456, 7
    assert dispersal.record_fields(row) == {"search_starts": 4, "search_distance_sum": 123.456,
                                            "find_distance_sum": 0.007}
    assert tuple(dispersal.record_fields(row)) == kernel.DISPERSAL_NAMES


@pytest.mark.parametrize("model", [IANT, get_error_model("paper"), NONE], ids=lambda m: m.name)
def test_error_model_indices_name_the_model_s_numbers(model):
    err = model.as_array()
    assert len(err) == kernel.N_ERR
    named = {kernel.ERR_LOC_SLOPE_X: model.localisation_x[0], kernel.ERR_LOC_OFFSET_X: model.localisation_x[1],
             kernel.ERR_LOC_SLOPE_Y: model.localisation_y[0], kernel.ERR_LOC_OFFSET_Y: model.localisation_y[1],
             kernel.ERR_TRAVEL_SLOPE_X: model.travel_x[0], kernel.ERR_TRAVEL_OFFSET_X: model.travel_x[1],
             kernel.ERR_TRAVEL_SLOPE_Y: model.travel_y[0], kernel.ERR_TRAVEL_OFFSET_Y: model.travel_y[1],
             kernel.ERR_RESOURCE_DETECTION: model.resource_detection,
             kernel.ERR_NEIGHBOUR_DETECTION: model.neighbour_detection}
    assert sorted(named) == list(range(kernel.N_ERR))
    assert all(err[i] == v for i, v in named.items())
