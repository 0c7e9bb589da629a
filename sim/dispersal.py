"""How far from the nest a swarm searches and finds (the abstract's claim 3, "greater dispersal
with increasing swarm size"): a strategy measured like engine.evaluate_strategy — the same jobs,
seeds and chunks, so the same hours — with the kernel's dispersal counters kept as well.

The counters draw no random numbers, so every count and every other statistic is that of
engine.evaluate_strategy; only the stats array is wider (kernel.N_STATS_DISPERSAL).
"""

from __future__ import annotations

from concurrent.futures import Executor

import numpy as np

from . import kernel
from .engine import (KEY_BEHAVIOUR, KEY_EVALUATE, KEY_LAYOUT, Batch, WorldConfig, default_workers,
                     make_batch, seeds)
from .engine import run_chunk as engine_run_chunk


def run_chunk(config: WorldConfig, batch: Batch) -> tuple[np.ndarray, np.ndarray]:
    """engine.run_chunk with room for the dispersal counters: (counts, stats (n, N_STATS_DISPERSAL))."""
    return engine_run_chunk(config, batch, kernel.N_STATS_DISPERSAL)


def evaluate_strategy(vector: np.ndarray, config: WorldConfig, runs: int, seed: int,
                      executor: Executor | None = None, progress=None) -> tuple[np.ndarray, np.ndarray]:
    """engine.evaluate_strategy's hours, with the dispersal counters: (counts, stats)."""
    layout = [seeds(seed, KEY_EVALUATE, KEY_LAYOUT, i) for i in range(runs)]
    behaviour = [seeds(seed, KEY_EVALUATE, KEY_BEHAVIOUR, i) for i in range(runs)]
    batch = make_batch(np.tile(np.asarray(vector, dtype=np.float64), (runs, 1)), layout, behaviour)
    if executor is None:
        counts, stats = run_chunk(config, batch)
        if progress:
            progress(runs)
        return counts, stats
    workers = getattr(executor, "workers", None) or default_workers()
    bounds = np.linspace(0, runs, max(1, min(runs, 4 * workers)) + 1).astype(int)
    futures = [(a, b, executor.submit(run_chunk, config, batch.chunk(a, b)))
               for a, b in zip(bounds[:-1], bounds[1:]) if b > a]
    counts = np.zeros(runs, dtype=np.int64)
    stats = np.zeros((runs, kernel.N_STATS_DISPERSAL), dtype=np.int64)
    for a, b, fut in futures:
        counts[a:b], stats[a:b] = fut.result()
        if progress:
            progress(b - a)
    return counts, stats


def record_fields(row: np.ndarray) -> dict:
    """One hour's dispersal for its record: searches begun, and the summed distances from the
    nest (cells) of the searches' start cells and of the finds (their count is `finds`)."""
    return {"search_starts": int(row[kernel.ST_SEARCH_STARTS]),
            "search_distance_sum": round(int(row[kernel.ST_SEARCH_DISTANCE]) / kernel.DISTANCE_SCALE, 3),
            "find_distance_sum": round(int(row[kernel.ST_FIND_DISTANCE]) / kernel.DISTANCE_SCALE, 3)}
