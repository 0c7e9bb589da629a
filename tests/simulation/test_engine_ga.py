"""The batch engine's determinism contract, the GA's operators, checkpoints and Dask."""

import json
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from harvester_common import params
from harvester_common.errors import UserError
from sim import engine, evolution, ga
from sim.engine import LocalExecutor, WorldConfig
from sim.worlds import BUILTIN


def small_batch(n=24, seed=5):
    cfg = ga.GAConfig(population=n // 4, evaluations=4, seed=seed)
    return engine.generation_batch(ga.initial_state(cfg).population, cfg.seed, 0, cfg.evaluations)


def test_counts_do_not_depend_on_workers_or_chunking():
    world = WorldConfig(distribution=BUILTIN["powerlaw"])
    batch = small_batch()
    serial, _ = engine.evaluate(world, batch, None)
    for workers in (1, 2, 3):
        for chunks in (1, 5, 24):
            with LocalExecutor(workers) as ex:
                got, _ = engine.evaluate(world, batch, ex, chunks=chunks)
            assert np.array_equal(got, serial), (workers, chunks)
    # a job's count is the same alone as in any batch
    alone, _ = engine.evaluate(world, batch.chunk(7, 8), None)
    assert alone[0] == serial[7]


def test_evaluate_strategy_reproducible_and_seeded():
    v = np.array([0.1, 0.02, 0.5, 0.2, 5.0, 3.0, 0.02])
    a, _ = engine.evaluate_strategy(v, WorldConfig(), 6, seed=3)
    b, _ = engine.evaluate_strategy(v, WorldConfig(), 6, seed=3)
    c, _ = engine.evaluate_strategy(v, WorldConfig(), 6, seed=4)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


# --- GA operators -------------------------------------------------------------------

def test_initial_population_follows_the_registry():
    cfg = ga.GAConfig(population=4000, seed=2)
    pop = ga.initial_state(cfg).population
    assert pop.shape == (4000, 7)
    assert np.all(pop >= 0) and np.all(pop[:, :2] <= 1)
    names = params.NAMES
    # uniform(0, 4π) mean 2π; exponential rate 5 mean 0.2; rate 10 mean 0.1 (±4 standard errors)
    for name, mean, sd in [("uninformed_search_variation", 2 * np.pi, 4 * np.pi / np.sqrt(12)),
                           ("rate_informed_search_decay", 0.2, 0.2), ("rate_site_fidelity", 10, 20 / np.sqrt(12)),
                           ("rate_pheromone_decay", 0.1, 0.1)]:
        col = pop[:, names.index(name)]
        assert abs(col.mean() - mean) < 4 * sd / np.sqrt(4000), name


def test_tournament_picks_the_fitter_of_two():
    g = np.random.default_rng(0)
    fitness = np.arange(10.0)
    wins = np.array([ga.tournament(g, fitness, 2) for _ in range(20000)])
    # P(win = k) = ((k+1)² − k²)/100 for the max of two uniform draws with replacement
    expected = np.array([(2 * k + 1) / 100 for k in range(10)])
    observed = np.bincount(wins, minlength=10) / 20000
    assert np.all(np.abs(observed - expected) < 4 * np.sqrt(expected * (1 - expected) / 20000))


def test_uniform_crossover_takes_each_gene_from_either_parent():
    g = np.random.default_rng(1)
    a, b = np.zeros(7), np.ones(7)
    kids = np.array([ga.uniform_crossover(g, a, b) for _ in range(4000)])
    assert set(np.unique(kids)) == {0.0, 1.0}
    share = kids.mean(axis=0)
    assert np.all(np.abs(share - 0.5) < 4 * np.sqrt(0.25 / 4000))


def test_mutation_rate_and_size():
    g = np.random.default_rng(2)
    base = np.full(7, 5.0)
    kids = np.array([ga.mutate(g, base, 0.1, 0.05) for _ in range(5000)])
    changed = kids != 5.0
    assert abs(changed.mean() - 0.1) < 4 * np.sqrt(0.09 / 35000)
    deltas = (kids - 5.0)[changed]
    assert abs(deltas.std() - 0.05) < 0.005


def test_breed_keeps_the_elite_and_the_bounds():
    cfg = ga.GAConfig(population=30, seed=3, mutation_rate=1.0, mutation_sd=2.0)
    g = np.random.default_rng(3)
    pop = ga.initial_state(cfg).population
    pop[:, :2] = 0.999
    fitness = np.arange(30.0)
    fitness[4] = np.nan  # a failed evaluation never becomes the elite
    nxt = ga.breed(cfg, g, pop, fitness)
    assert np.array_equal(nxt[0], pop[29])
    assert np.all(nxt >= 0) and np.all(nxt[:, :2] <= 1)
    uncapped = ga.breed(ga.GAConfig(population=30, seed=3, mutation_rate=1.0, mutation_sd=2.0,
                                    cap_probabilities=False), np.random.default_rng(3), pop, fitness)
    assert uncapped[:, :2].max() > 1


def test_ga_settings_are_checked():
    with pytest.raises(UserError, match="mutation_rate"):
        ga.GAConfig(mutation_rate=1.5)
    with pytest.raises(UserError, match="elitism"):
        ga.GAConfig(population=5, elitism=5)


def test_shared_layouts_give_every_swarm_the_same_worlds():
    cfg = ga.GAConfig(population=3, evaluations=2, seed=1)
    b = engine.generation_batch(ga.initial_state(cfg).population, cfg.seed, 0, cfg.evaluations)
    assert np.array_equal(b.layout_states[0], b.layout_states[2])  # swarm 0 and 1, layout 0
    assert not np.array_equal(b.layout_states[0], b.layout_states[1])
    assert not np.array_equal(b.behaviour_states[0], b.behaviour_states[2])
    cfg2 = ga.GAConfig(population=3, evaluations=2, seed=1, shared_layouts=False)
    b2 = engine.generation_batch(ga.initial_state(cfg2).population, cfg2.seed, 0, cfg2.evaluations,
                                 cfg2.shared_layouts)
    assert not np.array_equal(b2.layout_states[0], b2.layout_states[2])


# --- ask and tell ----------------------------------------------------------------------

def test_ask_and_tell_breed_from_the_fitness_told():
    cfg = ga.GAConfig(population=6, generations=3, evaluations=1, seed=4)
    optimiser = ga.GeneticAlgorithm(cfg)
    first = optimiser.ask()
    assert first.shape == (6, 7) and optimiser.generation == 0
    first[:] = -1.0  # ask gives a copy: the caller cannot change the GA's state through it
    assert np.all(optimiser.state.population >= 0)
    fitness = np.array([3.0, np.nan, 9.0, 1.0, 2.0, 0.0])
    optimiser.tell(fitness)
    assert optimiser.generation == 1 and not optimiser.stop()
    vector, best = optimiser.best()
    assert best == 9.0 and np.array_equal(vector, optimiser.state.last_population[2])
    assert np.array_equal(optimiser.ask()[0], vector)  # elitism 1: the best goes on unaltered
    assert optimiser.state.history[-1][1:] == [9.0, pytest.approx(15.0 / 5)]  # NaN left out of the mean


def test_tell_refuses_a_fitness_of_the_wrong_length_or_kind():
    optimiser = ga.GeneticAlgorithm(ga.GAConfig(population=4, generations=2, seed=1))
    optimiser.ask()
    for bad in ([1.0, 2.0, 3.0], np.zeros(5), np.zeros((4, 1)), ["a", "b", "c", "d"], 7.0):
        with pytest.raises(ValueError, match="one number per swarm|numbers"):
            optimiser.tell(bad)
    assert optimiser.generation == 0  # nothing was recorded
    optimiser.tell(np.arange(4.0))
    assert optimiser.generation == 1


def test_tell_can_only_be_called_once_per_iteration_after_ask():
    optimiser = ga.GeneticAlgorithm(ga.GAConfig(population=4, generations=2, seed=1))
    with pytest.raises(ga.AskTellError, match="once per iteration"):
        optimiser.tell(np.zeros(4))
    optimiser.ask()
    optimiser.tell(np.zeros(4))
    with pytest.raises(ga.AskTellError, match="once per iteration"):
        optimiser.tell(np.zeros(4))
    assert len(optimiser.state.history) == 1
    optimiser.ask()
    optimiser.tell(np.ones(4))
    assert optimiser.stop()
    with pytest.raises(ga.AskTellError, match="finished"):
        optimiser.ask()


def test_a_ga_continued_from_its_state_equals_an_uninterrupted_one():
    cfg = ga.GAConfig(population=8, generations=4, seed=9)

    def fitness(population):  # any deterministic function of the population will do
        return population @ np.arange(1.0, 8.0)

    whole = ga.GeneticAlgorithm(cfg)
    while not whole.stop():
        whole.tell(fitness(whole.ask()))
    cut = ga.GeneticAlgorithm(cfg)
    for _ in range(2):
        cut.tell(fitness(cut.ask()))
    resumed = ga.GeneticAlgorithm(cfg, ga.GAState.from_json(json.loads(json.dumps(cut.state.to_json()))))
    while not resumed.stop():
        resumed.tell(fitness(resumed.ask()))
    assert resumed.state.to_json() == whole.state.to_json()


def test_the_ga_knows_nothing_of_the_engine():
    code = "import sys, sim.ga; print(' '.join(m for m in sys.modules if m.startswith('sim.')))"
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                            timeout=120).stdout.split()
    assert "sim.ga" in loaded and not {"sim.engine", "sim.kernel", "sim.worlds"} & set(loaded)


# --- runs, checkpoints, resume --------------------------------------------------------

SMALL = ga.GAConfig(population=12, generations=5, evaluations=2, seed=7)
WORLD = WorldConfig(distribution=BUILTIN["powerlaw"])


def read_run(out: Path):
    return ((out / "generations.csv").read_text(), json.loads((out / "strategy.json").read_text()),
            (out / "cpfa_params.h").read_text())


def test_evolution_improves_and_writes_its_files(tmp_path):
    with LocalExecutor(2) as ex:
        s = evolution.run(SMALL, WORLD, tmp_path / "run", ex, show_progress=False)
    gens, strategy, header = read_run(tmp_path / "run")
    rows = [line.split(",") for line in gens.strip().splitlines()[1:]]
    assert len(rows) == 5
    best = [float(r[1]) for r in rows]
    mean = [float(r[2]) for r in rows]
    assert all(b >= m for b, m in zip(best, mean))
    assert mean[-1] > mean[0]
    assert strategy["hash"] == s.hash and strategy["fitness"] == best[-1]
    assert strategy["conditions"]["distribution"] == "powerlaw"
    assert f'#define CPFA_PARAMS_HASH "{s.header_hash}"' in header


def test_resume_equals_an_uninterrupted_run(tmp_path):
    with LocalExecutor(2) as ex:
        evolution.run(SMALL, WORLD, tmp_path / "whole", ex, show_progress=False)
        assert evolution.run(SMALL, WORLD, tmp_path / "cut", ex, stop_after=2, show_progress=False) is None
        ck = json.loads((tmp_path / "cut" / "checkpoint.json").read_text())
        assert ck["state"]["generation"] == 2
        evolution.run(None, None, tmp_path / "cut", ex, resume=True, show_progress=False)
    assert read_run(tmp_path / "whole") == read_run(tmp_path / "cut")


def test_worker_count_does_not_change_a_run(tmp_path):
    with ThreadPoolExecutor(1) as one:
        evolution.run(SMALL, WORLD, tmp_path / "a", one, show_progress=False)
    with LocalExecutor(2) as two:
        evolution.run(SMALL, WORLD, tmp_path / "b", two, show_progress=False)
    assert read_run(tmp_path / "a") == read_run(tmp_path / "b")


def test_non_empty_out_is_refused(tmp_path):
    out = tmp_path / "x"
    out.mkdir()
    (out / "keep.txt").write_text("data")
    with pytest.raises(UserError, match="not empty"):
        evolution.run(SMALL, WORLD, out, None, show_progress=False)
    with pytest.raises(UserError, match="nothing to resume"):
        evolution.run(SMALL, WORLD, out, None, resume=True, show_progress=False)
    assert (out / "keep.txt").read_text() == "data"


@pytest.mark.slow
def test_dask_local_cluster_equals_local(tmp_path):
    distributed = pytest.importorskip("distributed")
    from sim.executors import DaskExecutor

    cfg = ga.GAConfig(population=8, generations=3, evaluations=2, seed=11)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None, host="127.0.0.1") as cluster, \
            distributed.Client(cluster) as client:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        evolution.run(cfg, WORLD, tmp_path / "dask", DaskExecutor(client), show_progress=False)
        # the work really ran on the cluster's worker processes
        assert client.run_on_scheduler(lambda dask_scheduler: len(dask_scheduler.workers)) == 2
    with LocalExecutor(2) as ex:
        evolution.run(cfg, WORLD, tmp_path / "local", ex, show_progress=False)
    assert read_run(tmp_path / "dask") == read_run(tmp_path / "local")


def test_resume_after_a_kill_between_checkpoint_and_generations_csv(tmp_path):
    """The last checkpoint is on disk but generations.csv still lacks its generation."""
    with LocalExecutor(2) as ex:
        evolution.run(SMALL, WORLD, tmp_path / "whole", ex, show_progress=False)
        evolution.run(SMALL, WORLD, tmp_path / "cut", ex, show_progress=False)
        cut = tmp_path / "cut"
        lines = (cut / "generations.csv").read_text().splitlines()
        (cut / "generations.csv").write_text("\n".join(lines[:-1]) + "\n")  # as if killed there
        (cut / "strategy.json").unlink()
        evolution.run(None, None, cut, ex, resume=True, show_progress=False)
    assert read_run(tmp_path / "whole") == read_run(tmp_path / "cut")
