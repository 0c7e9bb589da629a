"""The GA of spec §4 as an ask-and-tell optimiser over an explicit state, checkpointed every
generation.

`GeneticAlgorithm.ask()` returns the population to evaluate and `tell(fitness)` takes one fitness
per swarm, then breeds the next population (pycma's OOOptimizer interface). The GA knows nothing
of how fitness is computed: sim.evolution drives it with the engine. The state (population to
evaluate, the last evaluated population and its fitness, the GA's RNG state, the generation and
the history) is a plain dataclass; saving it after every generation and loading it again
continues a run to exactly the result an uninterrupted run gives, because the GA's own stream
is in the state and the evaluator derives every evaluation's seeds from the root seed and the
generation, never from the GA's stream.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from harvester_common.errors import UserError
from harvester_common.params import BY_NAME, LOWER, NAMES, parameter_hash, sample_population
from harvester_common.storage import write_json_atomic

CHECKPOINT_FORMAT = 1


@dataclass(frozen=True)
class GAConfig:
    population: int = 100
    generations: int = 100  # evaluated generations, the initial one included
    evaluations: int = 8  # layouts per swarm per generation; fitness is their total (the evaluator's)
    seed: int = 8
    tournament_size: int = 2  # deterministic tournament with replacement
    crossover_rate: float = 1.0  # probability that a child is a uniform crossover of its parents
    mutation_rate: float = 0.1  # per gene
    mutation_sd: float = 0.05  # N(0, sd) added to a mutated gene
    elitism: int = 1  # best swarms copied unaltered
    cap_probabilities: bool = True  # Decision: p_s and p_r capped at 1 (iAnt-Sim has no cap)
    shared_layouts: bool = True  # Decision: one set of layouts per generation for every swarm (the evaluator's)

    def __post_init__(self):
        checks = [("population", self.population >= 2), ("generations", self.generations >= 1),
                  ("evaluations", self.evaluations >= 1), ("tournament_size", self.tournament_size >= 1),
                  ("crossover_rate", 0.0 <= self.crossover_rate <= 1.0),
                  ("mutation_rate", 0.0 <= self.mutation_rate <= 1.0),
                  ("mutation_sd", self.mutation_sd >= 0.0 and math.isfinite(self.mutation_sd)),
                  ("elitism", 0 <= self.elitism < self.population), ("seed", self.seed >= 0)]
        for name, ok in checks:
            if not ok:
                raise UserError(f"GA setting {name} = {getattr(self, name)!r} is out of range")


@dataclass
class GAState:
    generation: int  # the generation `population` is for (0 = initial)
    population: np.ndarray  # (P, 7): to be evaluated next
    rng_state: dict
    last_population: np.ndarray | None = None  # the last evaluated generation
    last_fitness: np.ndarray | None = None
    history: list = field(default_factory=list)  # [generation, best, mean] per evaluated generation
    seconds: list = field(default_factory=list)  # wall time per generation (not part of the result)
    best_hashes: list = field(default_factory=list)  # parameter hash of each generation's best

    def to_json(self) -> dict:
        return {"format": CHECKPOINT_FORMAT, "generation": self.generation,
                "population": self.population.tolist(), "rng_state": self.rng_state,
                "last_population": None if self.last_population is None else self.last_population.tolist(),
                "last_fitness": None if self.last_fitness is None else self.last_fitness.tolist(),
                "history": self.history, "seconds": self.seconds, "best_hashes": self.best_hashes}

    @classmethod
    def from_json(cls, data: dict) -> "GAState":
        if data.get("format") != CHECKPOINT_FORMAT:
            raise UserError(f"checkpoint format {data.get('format')!r} is not {CHECKPOINT_FORMAT}")
        lp = data.get("last_population")
        lf = data.get("last_fitness")
        return cls(int(data["generation"]), np.array(data["population"], dtype=np.float64),
                   data["rng_state"], None if lp is None else np.array(lp, dtype=np.float64),
                   None if lf is None else np.array(lf, dtype=np.float64),
                   [list(h) for h in data["history"]], list(data.get("seconds", [])),
                   list(data.get("best_hashes", [])))


def upper_bounds(cfg: GAConfig) -> np.ndarray:
    upper = np.full(len(NAMES), np.inf)
    if cfg.cap_probabilities:
        for name in ("probability_switch_to_search", "probability_return_to_nest"):
            upper[NAMES.index(name)] = BY_NAME[name].upper
    return upper


def _rng(state: dict) -> np.random.Generator:
    g = np.random.Generator(np.random.PCG64())
    g.bit_generator.state = state
    return g


def initial_state(cfg: GAConfig) -> GAState:
    from .rng import KEY_GA, seeds  # heavy (numba): imported when the GA runs, not with the experiment's parser

    g = np.random.Generator(np.random.PCG64(seeds(cfg.seed, KEY_GA)))
    pop = np.clip(sample_population(g, cfg.population), LOWER, upper_bounds(cfg))
    return GAState(0, pop, g.bit_generator.state)


def _ranked(fitness: np.ndarray) -> np.ndarray:
    """Fitness with NaN as −∞: a failed evaluation can never be chosen or kept as best."""
    return np.where(np.isfinite(fitness), fitness, -np.inf)


def tournament(g: np.random.Generator, fitness: np.ndarray, size: int) -> int:
    """The fittest of `size` individuals drawn with replacement (the first drawn wins ties)."""
    picks = g.integers(0, fitness.shape[0], size)
    return int(picks[np.argmax(fitness[picks])])


def uniform_crossover(g: np.random.Generator, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.where(g.random(a.shape[0]) < 0.5, a, b)


def mutate(g: np.random.Generator, child: np.ndarray, rate: float, sd: float) -> np.ndarray:
    hit = g.random(child.shape[0]) < rate
    return child + hit * g.normal(0.0, sd, child.shape[0])


def breed(cfg: GAConfig, g: np.random.Generator, pop: np.ndarray, fitness: np.ndarray) -> np.ndarray:
    """The next population: the elite unaltered, then children of tournament winners."""
    ranked = _ranked(fitness)
    elite = np.argsort(-ranked, kind="stable")[:cfg.elitism]
    nxt = np.empty_like(pop)
    nxt[:cfg.elitism] = pop[elite]
    upper = upper_bounds(cfg)
    for c in range(cfg.elitism, cfg.population):
        a = pop[tournament(g, ranked, cfg.tournament_size)]
        b = pop[tournament(g, ranked, cfg.tournament_size)]
        child = uniform_crossover(g, a, b) if g.random() < cfg.crossover_rate else a.copy()
        child = mutate(g, child, cfg.mutation_rate, cfg.mutation_sd)
        nxt[c] = np.clip(child, LOWER, upper)
    return nxt


def _record_and_breed(cfg: GAConfig, state: GAState, fitness: np.ndarray, seconds: float = 0.0) -> GAState:
    """Records a generation's fitness and breeds the next population (unless it was the last)."""
    ranked = _ranked(fitness)
    finite = fitness[np.isfinite(fitness)]
    state.history.append([state.generation, float(ranked.max()),
                          float(finite.mean()) if finite.size else float("nan")])
    state.seconds.append(round(seconds, 4))
    state.best_hashes.append(parameter_hash(state.population[int(np.argmax(ranked))]))
    state.last_population = state.population
    state.last_fitness = np.asarray(fitness, dtype=np.float64)
    if state.generation + 1 < cfg.generations:
        g = _rng(state.rng_state)
        state.population = breed(cfg, g, state.last_population, state.last_fitness)
        state.rng_state = g.bit_generator.state
    state.generation += 1
    return state


def done(cfg: GAConfig, state: GAState) -> bool:
    return state.generation >= cfg.generations


class AskTellError(RuntimeError):
    """ask and tell called out of turn: a mistake in the code driving the GA, not in user input."""


class GeneticAlgorithm:
    """The GA as an ask-and-tell optimiser: ask() gives the population, tell() takes its fitness.

    Args:
        cfg: the GA's settings (its `evaluations` and `shared_layouts` are the evaluator's and
            are not read here).
        state: a state to continue (from a checkpoint); None starts at generation 0 from the
            root seed `cfg.seed`.

    Every iteration is one ask() and then one tell(); a second tell() in one iteration, a tell()
    before ask(), or an ask() after the last generation raises AskTellError. A fitness that is
    not one number per swarm raises ValueError; NaN (or ±∞) marks a failed evaluation, which can
    never become the best.
    """

    def __init__(self, cfg: GAConfig, state: GAState | None = None):
        self.cfg = cfg
        self.state = initial_state(cfg) if state is None else state
        self._asked = False

    @property
    def generation(self) -> int:
        """The generation that ask() gives (0 = the initial one)."""
        return self.state.generation

    def stop(self) -> bool:
        """True once every generation has been told its fitness."""
        return done(self.cfg, self.state)

    def ask(self) -> np.ndarray:
        """The (population, 7) parameter vectors to evaluate, in registry order (a copy)."""
        if self.stop():
            raise AskTellError(f"the GA has finished its {self.cfg.generations} generations: nothing to ask")
        self._asked = True
        return self.state.population.copy()

    def tell(self, fitness, seconds: float = 0.0) -> None:
        """Takes the fitness of every swarm ask() gave, in its order, and breeds the next
        population. seconds: the generation's wall time, kept in the history."""
        if not self._asked:
            raise AskTellError(f"tell can only be called once per iteration, after ask (generation "
                               f"{self.generation} has not been asked for)")
        try:
            values = np.asarray(fitness, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError("fitness must be numbers, one per swarm") from None
        if values.shape != (self.cfg.population,):
            raise ValueError(f"fitness must hold one number per swarm: {self.cfg.population} expected, "
                             f"got an array of shape {values.shape}")
        self._asked = False
        self.state = _record_and_breed(self.cfg, self.state, values, seconds)

    def best(self) -> tuple[np.ndarray, float]:
        """The best swarm of the last generation told and its fitness."""
        if self.state.last_fitness is None:
            raise AskTellError("no generation has been told its fitness yet")
        return best(self.state)


def best(state: GAState) -> tuple[np.ndarray, float]:
    """The best swarm of the last evaluated generation and its fitness."""
    i = int(np.argmax(_ranked(state.last_fitness)))
    return state.last_population[i].copy(), float(state.last_fitness[i])


def config_from_json(data: dict) -> GAConfig:
    names = {f.name for f in fields(GAConfig)}
    return GAConfig(**{k: v for k, v in data.items() if k in names})


def save_checkpoint(path: Path, cfg: GAConfig, world: dict, state: GAState) -> None:
    write_json_atomic(path, {"ga": asdict(cfg), "world": world, "state": state.to_json()})


def load_checkpoint(path: Path) -> tuple[GAConfig, dict, GAState]:
    try:
        data = json.loads(Path(path).read_text())
        return config_from_json(data["ga"]), data["world"], GAState.from_json(data["state"])
    except FileNotFoundError:
        raise UserError(f"{path}: no checkpoint to resume from") from None
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise UserError(f"{path}: damaged checkpoint ({exc})") from None
