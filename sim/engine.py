"""The batch evaluation engine: many (strategy, layout seed, behaviour seed) hours at once.

Runs are data: a batch is a WorldConfig plus arrays of jobs; chunks of it are mapped over any
concurrent.futures-style executor (local threads — the compiled kernel releases the GIL — or
Dask's client.get_executor()). Every job carries its own seeds, so a job's count does not
depend on the number of workers nor on how the jobs are chunked.
"""

from __future__ import annotations

import math
import numbers
import os
from concurrent.futures import Executor, ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from typing import Callable

import numpy as np

from harvester_common.errors import UserError

from . import kernel, rng
from .errormodel import IANT, ErrorModel
from .field_effects import FieldEffects
from .rng import KEY_BEHAVIOUR, KEY_EVALUATE, KEY_GA, KEY_LAYOUT, seeds  # noqa: F401 (engine.seeds, engine.KEY_*)
from .worlds import BUILTIN, CELL_CM, Distribution, pile_offsets


@dataclass(frozen=True)
class Switches:
    """The behaviour switches of spec §2 and the alternative readings marked **Decision**."""
    site_fidelity: bool = True
    pheromones: bool = True
    # iAnt-Sim's reading: a robot back without a find also draws site fidelity with c = 0,
    # and a pass blocks pheromone following.
    fidelity_draw_without_find: bool = False
    # a reading: the random-walk turn N(0, σ) clipped to [−π, π] (the spec, iAnt-Sim) or wrapped
    # into [−π, π) (the authors' ARGoS code)
    turn: str = "clip"

    def __post_init__(self):
        if self.turn not in ("clip", "wrap"):
            raise UserError(f"turn must be clip or wrap, got {self.turn!r}")

    @classmethod
    def information_off(cls) -> "Switches":
        return cls(site_fidelity=False, pheromones=False)

    def as_array(self) -> np.ndarray:
        flags = np.zeros(kernel.N_FLAGS, dtype=np.int64)
        flags[kernel.FLAG_SITE_FIDELITY] = self.site_fidelity
        flags[kernel.FLAG_PHEROMONES] = self.pheromones
        flags[kernel.FLAG_FIDELITY_DRAW_WITHOUT_FIND] = self.fidelity_draw_without_find
        flags[kernel.FLAG_WRAP_TURN] = self.turn == "wrap"
        return flags

    @property
    def information(self) -> str:
        if self.site_fidelity and self.pheromones:
            return "on"
        if not self.site_fidelity and not self.pheromones:
            return "off"
        return "site-fidelity" if self.site_fidelity else "pheromones"


@dataclass(frozen=True)
class WorldConfig:
    """Everything an hour needs besides the strategy and the seeds."""
    distribution: Distribution = BUILTIN["clustered"]
    robots: int = 6
    error: ErrorModel = IANT
    switches: Switches = field(default_factory=Switches)
    ticks: int = kernel.TICKS_PER_HOUR
    # A circular fence round the nest, its radius in cm, kept as the field's robots keep their
    # 5 m one (sim.kernel.simulate); None: no fence, the paper's model.
    fence_cm: float | None = None
    # The field's effects (sim.field_effects): none by default, the paper's model.
    field_effects: FieldEffects = field(default_factory=FieldEffects)

    def __post_init__(self):
        if not 1 <= self.robots <= 100_000:
            raise UserError(f"robots must be between 1 and 100000, got {self.robots}")
        if not 1 <= self.ticks <= 10_000_000:
            raise UserError(f"ticks must be between 1 and 10000000, got {self.ticks}")
        if self.fence_cm is not None:
            low = kernel.MIN_FENCE * CELL_CM
            if isinstance(self.fence_cm, bool) or not isinstance(self.fence_cm, numbers.Real) \
                    or not math.isfinite(self.fence_cm) or self.fence_cm < low:
                raise UserError(f"the fence's radius must be a number of cm of at least {low:g} "
                                f"({kernel.MIN_FENCE:g} cells), got {self.fence_cm!r}")
            object.__setattr__(self, "fence_cm", float(self.fence_cm))
        if not isinstance(self.field_effects, FieldEffects):
            raise UserError(f"field_effects must be a FieldEffects, got {type(self.field_effects).__name__}")

    @property
    def fence_cells(self) -> float:
        """The fence's radius in cells, as the kernel takes it (0: no fence)."""
        return 0.0 if self.fence_cm is None else self.fence_cm / CELL_CM

    def describe(self) -> dict:
        return {"distribution": self.distribution.name, "grid": [self.distribution.width, self.distribution.height],
                "piles": [list(p) for p in self.distribution.piles], "robots": self.robots,
                "error": self.error.name, "error_model": self.error.to_json(),
                "switches": asdict(self.switches), "information": self.switches.information,
                "ticks": self.ticks, "fence_cm": self.fence_cm,
                # only when on: a world without them is described as before they existed
                **({"field_effects": self.field_effects.to_json()} if self.field_effects.on else {})}


@dataclass
class Batch:
    """Jobs as arrays: params (n, 7), layout and behaviour states (n, 4) uint64."""
    params: np.ndarray
    layout_states: np.ndarray
    behaviour_states: np.ndarray

    def __len__(self) -> int:
        return self.params.shape[0]

    def chunk(self, start: int, stop: int) -> "Batch":
        return Batch(self.params[start:stop], self.layout_states[start:stop],
                     self.behaviour_states[start:stop])


def make_batch(params: np.ndarray, layout_seeds, behaviour_seeds) -> Batch:
    """params (n, 7); seeds: sequences of n SeedSequences."""
    params = np.ascontiguousarray(params, dtype=np.float64)
    ls = np.array([rng.seed_words(s) for s in layout_seeds], dtype=np.uint64).reshape(-1, 4)
    bs = np.array([rng.seed_words(s) for s in behaviour_seeds], dtype=np.uint64).reshape(-1, 4)
    if not (params.shape[0] == ls.shape[0] == bs.shape[0]):
        raise ValueError("params and seeds must have one row per job")
    return Batch(params, ls, bs)


def generation_batch(population: np.ndarray, root_seed: int, generation: int, evaluations: int,
                     shared_layouts: bool = True) -> Batch:
    """Every swarm of a GA generation on `evaluations` layouts: job (i, j) is row i·E + j.
    shared_layouts: every swarm on the same E layouts of the generation (else a layout per swarm
    and evaluation); the behaviour seeds always differ per swarm and evaluation."""
    P, E, gen = population.shape[0], evaluations, generation
    params = np.repeat(population, E, axis=0)
    if shared_layouts:
        layout = [seeds(root_seed, KEY_LAYOUT, gen, j) for i in range(P) for j in range(E)]
    else:
        layout = [seeds(root_seed, KEY_LAYOUT, gen, j, i) for i in range(P) for j in range(E)]
    behaviour = [seeds(root_seed, KEY_BEHAVIOUR, gen, i, j) for i in range(P) for j in range(E)]
    return make_batch(params, layout, behaviour)


def run_chunk(config: WorldConfig, batch: Batch, n_stats: int = kernel.N_STATS) -> tuple[np.ndarray, np.ndarray]:
    """Runs a chunk in this process: (counts, stats (n, n_stats)). Module-level so executors can
    ship it; n_stats = kernel.N_STATS_DISPERSAL also keeps the dispersal counters."""
    d = config.distribution
    sizes = d.pile_sizes()
    off_x, off_y = pile_offsets(int(sizes.max()))
    nest_x, nest_y = d.nest
    n = len(batch)
    counts = np.zeros(n, dtype=np.int64)
    stats = np.zeros((n, n_stats), dtype=np.int64)
    kernel.run_batch(batch.params, batch.layout_states, batch.behaviour_states, d.width, d.height,
                     nest_x, nest_y, sizes, off_x, off_y, config.robots, config.ticks,
                     config.error.as_array(), config.switches.as_array(), counts, stats, config.fence_cells,
                     config.field_effects.as_array())
    if (counts < 0).any():
        raise UserError(f"{d.name}: a layout could not be placed without overlapping piles")
    return counts, stats


def default_workers() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


class LocalExecutor(ThreadPoolExecutor):
    """Threads on this machine: the kernel releases the GIL, so they run truly in parallel."""

    def __init__(self, workers: int | None = None):
        self.workers = workers or default_workers()
        super().__init__(max_workers=self.workers)


def evaluate(config: WorldConfig, batch: Batch, executor: Executor | None = None,
             chunks: int | None = None, progress: Callable[[int], None] | None = None
             ) -> tuple[np.ndarray, np.ndarray]:
    """Counts (n,) and stats (n, N_STATS) of every job, in job order.

    With no executor the jobs run here, in this thread. progress(k) is called as k more jobs
    finish.
    """
    n = len(batch)
    if executor is None:
        counts, stats = run_chunk(config, batch)
        if progress:
            progress(n)
        return counts, stats
    if chunks is None:
        workers = getattr(executor, "workers", None) or default_workers()
        chunks = max(1, min(n, 4 * workers))
    bounds = np.linspace(0, n, chunks + 1).astype(int)
    futures = [(a, b, executor.submit(run_chunk, config, batch.chunk(a, b)))
               for a, b in zip(bounds[:-1], bounds[1:]) if b > a]
    counts = np.zeros(n, dtype=np.int64)
    stats = np.zeros((n, kernel.N_STATS), dtype=np.int64)
    for a, b, fut in futures:
        c, s = fut.result()
        counts[a:b] = c
        stats[a:b] = s
        if progress:
            progress(b - a)
    return counts, stats


def trace_hour(vector, world: WorldConfig, seed: int, trace_rows: int, grid=None):
    """One hour run here with its trace (up to trace_rows rows), for pictures and tests:
    (delivered, stats, trace rows, initial grid, final grid). The layout comes from
    `seed` unless a grid is given."""
    from .worlds import make_layout

    d = world.distribution
    grid0 = make_layout(d, seeds(seed, KEY_LAYOUT, 0)) if grid is None else grid
    final = grid0.copy()
    stats = np.zeros(kernel.N_STATS, dtype=np.int64)
    trace = np.zeros((trace_rows, kernel.TRACE_COLUMNS), dtype=np.int64)
    nx, ny = d.nest
    delivered, rows = kernel.simulate(np.asarray(vector, dtype=np.float64), final, nx, ny, world.robots,
                                      world.ticks, world.error.as_array(), world.switches.as_array(),
                                      rng.seed_words(seeds(seed, KEY_BEHAVIOUR, 0)), stats, trace,
                                      world.fence_cells, world.field_effects.as_array())
    return delivered, stats, trace[:rows], grid0, final


def evaluate_strategy(vector: np.ndarray, config: WorldConfig, runs: int, seed: int,
                      executor: Executor | None = None, progress=None) -> tuple[np.ndarray, np.ndarray]:
    """`runs` hours of one strategy, each on a fresh layout: (counts, stats)."""
    layout = [seeds(seed, KEY_EVALUATE, KEY_LAYOUT, i) for i in range(runs)]
    behaviour = [seeds(seed, KEY_EVALUATE, KEY_BEHAVIOUR, i) for i in range(runs)]
    batch = make_batch(np.tile(np.asarray(vector, dtype=np.float64), (runs, 1)), layout, behaviour)
    return evaluate(config, batch, executor, progress=progress)
