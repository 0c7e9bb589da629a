"""What the paper-scale experiments cost: seconds per simulated hour and per evolution.

    .venv/bin/python bench/experiments_cost.py [--workers 2] [--repeats 3] [--hours 16]

For every world the studies use (6 robots on each standard distribution; power law with 1, 3
and 6 robots; the large arena with every swarm size, information on and off) it times batches of
hours on local worker threads, half of them random initial swarms and half an evolved-looking
strategy (a GA starts random and converges). It reports the median wall and CPU time per hour
over `--repeats` batches, then the estimates of the `paper` preset of each study (evolutions ×
100 × 100 × 8 hours + measurements × 100 hours), both from the wall time as measured and from
the CPU time divided by the workers (what the machine gives when it is not shared). With
`--evolution` it also times one whole paper-scale evolution (6 robots, power law, with error).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from harvester_common.params import sample_population  # noqa: E402
from sim import engine, ga  # noqa: E402
from sim.engine import LocalExecutor, seeds  # noqa: E402
from sim.experiments.settings import PRESETS  # noqa: E402

# registry order: p_s, p_r, ω, λ_id, λ_sf, λ_lp, λ_pd
EVOLVED = np.array([0.1, 0.02, 0.5, 0.2, 5.0, 3.0, 0.02])


def time_hours(world, params: np.ndarray, executor, repeats: int) -> tuple[float, float]:
    """Median wall and CPU seconds (all threads) per hour of the batch `params` (a row an hour)."""
    n = params.shape[0]
    wall, cpu = [], []
    for k in range(repeats):
        batch = engine.make_batch(params, [seeds(100 + k, 1, i) for i in range(n)],
                                  [seeds(100 + k, 2, i) for i in range(n)])
        t, c = time.perf_counter(), time.process_time()
        engine.evaluate(world, batch, executor)
        wall.append((time.perf_counter() - t) / n)
        cpu.append((time.process_time() - c) / n)
    return statistics.median(wall), statistics.median(cpu)


def mixed_population(hours: int) -> np.ndarray:
    """Half random initial swarms, half an evolved-looking strategy: what a GA evaluates over a
    run (it starts random and converges)."""
    g = np.random.Generator(np.random.PCG64(seeds(7, 0)))
    pop = np.clip(sample_population(g, hours), 0, [1, 1, np.inf, np.inf, np.inf, np.inf, np.inf])
    pop[1::2] = EVOLVED
    return pop


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=None, help="local threads (default: all cores)")
    ap.add_argument("--repeats", type=int, default=3, help="batches per measurement (median)")
    ap.add_argument("--hours", type=int, default=800,
                    help="hours per batch for the small swarms (default 800, a paper generation); "
                         "fewer for the large swarms, at least 4")
    ap.add_argument("--sizes", default=None, help="large-arena sizes (default the paper's list)")
    ap.add_argument("--evolution", action="store_true", help="also time one paper-scale evolution")
    args = ap.parse_args()
    paper = PRESETS["paper"]
    sizes = tuple(int(x) for x in args.sizes.split(",")) if args.sizes else paper.large_sizes
    pop = mixed_population(args.hours)
    wall: dict[tuple, float] = {}
    cpu: dict[tuple, float] = {}
    with LocalExecutor(args.workers) as ex:
        engine.evaluate_strategy(EVOLVED, paper.world("powerlaw", 1, "iant"), 2, 1)  # compile first
        workers = ex.workers
        print(f"{workers} worker threads; median of {args.repeats} batches (half random swarms, half an "
              f"evolved strategy)\n")
        print("| world | robots | information | hours a batch | wall s/hour | CPU s/hour |")
        print("|---|---|---|---|---|---|")
        worlds = [(d, 6, "on") for d in paper.distributions] + [("powerlaw", n, "on") for n in (1, 3)]
        worlds += [("large", n, info) for info in ("on", "off") for n in sizes]
        for d, n, info in worlds:
            world = paper.world(d, n, "iant", info)
            hours = args.hours if d != "large" else max(4, min(args.hours, 2 * (800 // n)) // 2 * 2)
            wall[(d, n, info)], cpu[(d, n, info)] = time_hours(world, pop[:hours], ex, args.repeats)
            print(f"| {d} | {n} | {info} | {hours} | {wall[(d, n, info)]:.5f} | {cpu[(d, n, info)]:.5f} |",
                  flush=True)

        ga_hours = paper.population * paper.generations * paper.evaluations
        runs, reps = paper.runs, paper.repeats

        def estimate(cost: dict) -> dict:
            std6 = statistics.mean(cost[(d, 6, "on")] for d in paper.distributions)
            return {
                "error-tolerance": reps * sum(cost[(d, 6, "on")] * 2 * (ga_hours + runs) for d in paper.distributions),
                "flexibility": reps * sum(cost[(d, 6, "on")] * ga_hours + 3 * std6 * runs for d in paper.distributions),
                "scalability (a) standard": reps * sum(cost[("powerlaw", n, "on")] * (ga_hours + runs)
                                                       for n in (1, 3, 6)),
                "scalability (b) large": reps * (sum(cost[("large", n, i)] * (ga_hours + runs)
                                                     for n in sizes for i in ("on", "off"))
                                                 + sum(cost[("large", n, "on")] * runs for n in sizes if n != 6)),
            }

        by_wall = estimate(wall)
        by_cpu = {k: v / workers for k, v in estimate(cpu).items()}
        print(f"\nEstimated time of the paper preset (an evolution = {ga_hours:,} hours): from the wall time "
              f"measured now, and from CPU time / {workers} (the machine to itself):\n")
        print("| study | wall time as measured | CPU time / workers |")
        print("|---|---|---|")
        for k in by_wall:
            print(f"| {k} | {by_wall[k] / 3600:.2f} h | {by_cpu[k] / 3600:.2f} h |")
        print("\nOne large-arena evolution, information on (CPU time / workers): "
              + ", ".join(f"{n}: {cpu[('large', n, 'on')] * ga_hours / workers / 60:.1f} min" for n in sizes))
        if args.evolution:
            import tempfile

            from sim import evolution

            cfg = ga.GAConfig(seed=11)
            with tempfile.TemporaryDirectory() as tmp:
                t, c = time.perf_counter(), time.process_time()
                evolution.run(cfg, paper.world("powerlaw", 6, "iant"), Path(tmp) / "run", ex, show_progress=False)
                print(f"\nOne paper-scale evolution (power law, 6 robots, iant): {time.perf_counter() - t:.1f} s "
                      f"wall, {time.process_time() - c:.1f} s CPU")
    return 0


if __name__ == "__main__":
    sys.exit(main())
