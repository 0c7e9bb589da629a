"""Every setting a study reads, and the two presets.

`paper` is spec §4–5: 100 swarms × 100 generations × 8 hours, 10 evolutions per condition, the
best final strategy of each measured on 100 new layouts. `quick` changes only the scale of the
GA and of the evaluation (and, for scalability, the list of large-arena swarm sizes); the
worlds, the error model and the CPFA are the paper's.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

from harvester_common.errors import UserError
from harvester_common.units import TICKS_PER_HOUR

from ..ga import GAConfig

LARGE_SIZES = (1, 3, 6, 12, 24, 48, 96, 192, 384, 768)


@dataclass(frozen=True)
class Settings:
    population: int = 100
    generations: int = 100
    evaluations: int = 8  # hours per swarm per generation
    repeats: int = 10  # independent evolutions per condition
    runs: int = 100  # hours on new layouts measuring each final strategy
    ticks: int = TICKS_PER_HOUR
    seed: int = 1  # root of every unit's seeds
    robots: int = 6  # swarm size of error tolerance and flexibility
    distributions: tuple[str, ...] = ("clustered", "powerlaw", "random")
    standard_sizes: tuple[int, ...] = (1, 3, 6)  # scalability in the standard arena (power law)
    large_sizes: tuple[int, ...] = LARGE_SIZES  # scalability in the large arena
    reference_size: int = 6  # the large-arena strategy evaluated on every size
    parts: tuple[str, ...] = ("standard", "large")  # which scalability parts to run
    neighbour_detection: float | None = None  # None: the error model's own (paper 0.43)
    # the readings (spec §3, §2.3): the error model of the worlds with error (iant, paper or a
    # file) and how a random-walk turn N(0, σ) is kept within [−π, π] (clip or wrap)
    error: str = "iant"
    turn: str = "clip"
    # GA operators (spec §4); the defaults are the paper's
    tournament_size: int = 2
    crossover_rate: float = 1.0
    mutation_rate: float = 0.1
    mutation_sd: float = 0.05
    elitism: int = 1
    cap_probabilities: bool = True
    shared_layouts: bool = True

    def __post_init__(self):
        for name in ("population", "generations", "evaluations", "repeats", "runs", "ticks", "robots",
                     "reference_size"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise UserError(f"setting {name} must be a positive integer, got {v!r}")
        for name in ("standard_sizes", "large_sizes"):
            sizes = getattr(self, name)
            if not sizes or any(isinstance(s, bool) or not isinstance(s, int) or s < 1 for s in sizes):
                raise UserError(f"setting {name} must be a list of positive integers, got {sizes!r}")
            if len(set(sizes)) != len(sizes):
                raise UserError(f"setting {name} lists a swarm size twice: {sizes!r}")
        if not self.distributions or len(set(self.distributions)) != len(self.distributions):
            raise UserError(f"setting distributions must be a list of distinct names, got {self.distributions!r}")
        unknown = set(self.parts) - {"standard", "large"}
        if not self.parts or unknown:
            raise UserError(f"setting parts must be standard, large or both, got {self.parts!r}")
        if self.error == "none":
            raise UserError("setting error names the model of the worlds with error: iant, paper or a file, not none")
        self.error_name  # an unknown model or a bad file is refused here
        if self.turn not in ("clip", "wrap"):
            raise UserError(f"setting turn must be clip or wrap, got {self.turn!r}")
        if self.seed < 0:
            raise UserError(f"setting seed must be ≥ 0, got {self.seed}")
        self.ga(0)  # the GA's own range checks

    def ga(self, seed: int) -> GAConfig:
        return GAConfig(population=self.population, generations=self.generations,
                        evaluations=self.evaluations, seed=seed, tournament_size=self.tournament_size,
                        crossover_rate=self.crossover_rate, mutation_rate=self.mutation_rate,
                        mutation_sd=self.mutation_sd, elitism=self.elitism,
                        cap_probabilities=self.cap_probabilities, shared_layouts=self.shared_layouts)

    @property
    def error_name(self) -> str:
        """The name the records give the error of the worlds with error (iant, paper, a file's)."""
        from ..errormodel import get_error_model

        return get_error_model(self.error).name

    def world(self, distribution: str, robots: int, error: str, information: str = "on"):
        """The world of one condition; error is "none" or "error" (the setting `error`); the
        neighbour-detection override applies to a model with error only, so `none` stays error-free."""
        from ..engine import Switches, WorldConfig
        from ..errormodel import get_error_model
        from ..worlds import get_distribution

        nd = None if error == "none" else self.neighbour_detection
        error = "none" if error == "none" else self.error
        switches = Switches() if information == "on" else Switches.information_off()
        if self.turn != "clip":
            switches = replace(switches, turn=self.turn)
        return WorldConfig(get_distribution(distribution), robots, get_error_model(error, nd), switches,
                           self.ticks)

    def to_json(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_json(cls, data: dict) -> "Settings":
        names = {f.name for f in fields(cls)}
        unknown = set(data) - names
        if unknown:
            raise UserError(f"experiment settings: unknown field(s) {', '.join(sorted(unknown))}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})


# The settings every study reads; each study adds its own (its USES).
COMMON = ("population", "generations", "evaluations", "repeats", "runs", "ticks", "seed",
          "error", "turn", "neighbour_detection", "tournament_size", "crossover_rate", "mutation_rate", "mutation_sd",
          "elitism", "cap_probabilities", "shared_layouts")


def show(value) -> str:
    if isinstance(value, (list, tuple)):
        return ", ".join(map(str, value))
    return "the error model's own" if value is None else str(value)


PRESETS: dict[str, Settings] = {
    "paper": Settings(),
    # A few minutes for each study on a 2-core machine: 20 swarms × 15 generations × 4 hours,
    # 3 evolutions per condition, 30 hours per final strategy; large-arena sizes 1, 6 and 24.
    "quick": Settings(population=20, generations=15, evaluations=4, repeats=3, runs=30,
                      large_sizes=(1, 6, 24)),
    # The large arena at every size of the paper (1…768) in about 75 minutes of half a core: an
    # hour of 768 robots costs about 0.07–0.1 s of a core, one robot about 1 ms, so one evolution
    # of 768 robots with the paper's GA (100 × 100 × 8 hours) would take about 2 hours of a core.
    # 20 swarms × 22 generations (the paper's fitness levels off after about 20) × 4 hours,
    # 3 evolutions per condition; each final strategy measured on the paper's 100 hours, so the
    # best-strategy t-test keeps its df = 198.
    "large-reduced": Settings(population=20, generations=22, evaluations=4, repeats=3, runs=100,
                              parts=("large",)),
}

# What a reduced preset gives up, for its report (the settings it changes are listed beside it).
PRESET_NOTES = {
    "quick": "a few minutes per study: the GA and the measurement far below the paper's, large-arena sizes "
             "1, 6 and 24 only",
    "large-reduced": "the large arena at every size of the paper (1…768) within about 75 minutes of half a "
                     "core: the GA reduced to 20 swarms × 22 generations × 4 hours (the paper's 100 × 100 × 8, "
                     "a 45th of its simulated hours) and 3 evolutions per condition (the paper's 10); each final "
                     "strategy measured on the paper's 100 hours",
}

# What `quick` changes, for the README and the report.
QUICK_CHANGES = {k: v for k, v in PRESETS["quick"].to_json().items() if PRESETS["paper"].to_json()[k] != v}


def with_overrides(base: Settings, overrides: dict) -> Settings:
    return replace(base, **overrides) if overrides else base
