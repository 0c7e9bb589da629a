"""Simulator speed: robot-ticks per second per core, GA generation time, the whole paper GA,
and one hour of 768 robots in the large arena (time and peak memory).

    .venv/bin/python bench/sim_speed.py            # everything but the whole GA (~1 min)
    .venv/bin/python bench/sim_speed.py --full-ga  # also the paper's 100 × 100 × 8 GA
    .venv/bin/python bench/sim_speed.py --against REF  # this tree's kernel against git REF's (~3 min)

Times are medians of repeated runs measured in this one process; compare ratios, not absolute
numbers, across machines.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sim import engine, evolution, ga  # noqa: E402
from sim.engine import LocalExecutor, WorldConfig  # noqa: E402
from sim.strategy import load_strategy  # noqa: E402
from sim.worlds import BUILTIN  # noqa: E402

REFERENCE = load_strategy(ROOT / "firmware" / "default_strategy.json").vector


def median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def hours(vector, world: WorldConfig, n: int, seed: int = 1) -> engine.Batch:
    return engine.make_batch(np.tile(vector, (n, 1)),
                             [engine.seeds(seed, 1, i) for i in range(n)],
                             [engine.seeds(seed, 2, i) for i in range(n)])


def robot_ticks_per_second(world: WorldConfig, n: int, repeats: int = 5) -> float:
    batch = hours(REFERENCE, world, n)
    engine.run_chunk(world, batch.chunk(0, 1))  # compile / load the cache
    t = median_time(lambda: engine.run_chunk(world, batch), repeats)
    return n * world.robots * world.ticks / t


def generation_time(population: np.ndarray, workers: int, repeats: int = 5) -> float:
    batch = engine.generation_batch(population, 1, 0, 8)
    world = WorldConfig()
    with LocalExecutor(workers) as ex:
        engine.evaluate(world, batch.chunk(0, 2), ex)
        return median_time(lambda: engine.evaluate(world, batch, ex), repeats)


LARGE_HOUR = """
import resource, sys, time, numpy as np
sys.path.insert(0, {root!r})
from sim import engine
from sim.engine import WorldConfig
from sim.strategy import load_strategy
from sim.worlds import BUILTIN
v = load_strategy({root!r} + "/firmware/default_strategy.json").vector
w = WorldConfig(BUILTIN["large"], robots=768)
b = engine.make_batch(v[None, :], [engine.seeds(1, 1, 0)], [engine.seeds(1, 2, 0)])
engine.run_chunk(w, b)
ts = []
for i in range(5):
    b = engine.make_batch(v[None, :], [engine.seeds(1, 1, i)], [engine.seeds(1, 2, i)])
    t = time.perf_counter(); c, s = engine.run_chunk(w, b); ts.append(time.perf_counter() - t)
print(sorted(ts)[2], int(c[0]), resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
"""


def large_hour() -> tuple[float, int, float]:
    out = subprocess.run([sys.executable, "-c", LARGE_HOUR.format(root=str(ROOT))], capture_output=True,
                         text=True, check=True).stdout.split()
    return float(out[0]), int(out[1]), float(out[2])


# One measurement of a tree's kernel, run in its own process (two trees' `sim` cannot share one):
# the median CPU time of the same hours (CPU, not wall time: on a shared machine the wall time
# swings with the others' load), and a digest of every count and statistic they produced.
KERNEL_TIMING = """
import hashlib, statistics, sys, time, numpy as np
sys.path.insert(0, {root!r})
from sim import engine
from sim.engine import WorldConfig
from sim.strategy import load_strategy
from sim.worlds import BUILTIN
v = load_strategy({root!r} + "/firmware/default_strategy.json").vector
for name, robots, n in (("clustered", 6, 100), ("large", 768, 2)):
    w = WorldConfig(BUILTIN[name], robots=robots)
    b = engine.make_batch(np.tile(v, (n, 1)), [engine.seeds(1, 1, i) for i in range(n)],
                          [engine.seeds(1, 2, i) for i in range(n)])
    engine.run_chunk(w, b.chunk(0, 1))
    ts = []
    for _ in range(5):
        t = time.process_time(); c, s = engine.run_chunk(w, b); ts.append(time.process_time() - t)
    digest = hashlib.sha256(c.tobytes() + s.tobytes()).hexdigest()[:16]
    print(name, statistics.median(ts), digest)
"""


# The field's effects (sim.field_effects), this tree only: the same 100 six-robot hours with each
# effect on and with all of them, timed in the same process as the hours without (CPU time).
EFFECTS_TIMING = """
import statistics, sys, time, numpy as np
sys.path.insert(0, {root!r})
from sim import engine
from sim.engine import WorldConfig
from sim.field_effects import EFFECTS, make_field_effects
from sim.strategy import load_strategy
from sim.worlds import BUILTIN
v = load_strategy({root!r} + "/firmware/default_strategy.json").vector
b = engine.make_batch(np.tile(v, (100, 1)), [engine.seeds(1, 1, i) for i in range(100)],
                      [engine.seeds(1, 2, i) for i in range(100)])
for name in ("none", *EFFECTS, "all"):
    w = WorldConfig(BUILTIN["clustered"], robots=6, field_effects=make_field_effects(name))
    engine.run_chunk(w, b.chunk(0, 1))
    ts = []
    for _ in range(5):
        t = time.process_time(); c, s = engine.run_chunk(w, b); ts.append(time.process_time() - t)
    print(name, statistics.median(ts), c.mean())
"""


def effects_cost(rounds: int) -> dict:
    """CPU time of 100 six-robot clustered hours with each field effect on, and with all, against none."""
    times: dict = {}
    collected: dict = {}
    for _ in range(rounds):
        out = subprocess.run([sys.executable, "-c", EFFECTS_TIMING.format(root=str(ROOT))], capture_output=True,
                             text=True, check=True).stdout.split("\n")
        for line in filter(None, out):
            name, t, mean = line.split()
            times.setdefault(name, []).append(float(t))
            collected[name] = float(mean)
    return {name: (statistics.median(ts), collected[name]) for name, ts in times.items()}


def kernel_against(ref: str, rounds: int) -> None:
    """This tree's kernel against git REF's: the same hours timed in alternating processes (so a
    change in the machine's load hits both), medians over rounds, the ratio, and whether every
    count and statistic is identical; then, where this tree has the field's effects, their cost."""
    with tempfile.TemporaryDirectory() as tmp:
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", ref, "sim", "firmware/default_strategy.json"],
                                 capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
        times: dict = {}
        digests: dict = {}
        for _ in range(rounds):
            for label, root in (("this tree", str(ROOT)), (ref, tmp)):
                out = subprocess.run([sys.executable, "-c", KERNEL_TIMING.format(root=root)], capture_output=True,
                                     text=True, check=True).stdout.split("\n")
                for line in filter(None, out):
                    world, t, digest = line.split()
                    times.setdefault((world, label), []).append(float(t))
                    digests.setdefault((world, label), set()).add(digest)
    print(f"| world | this tree (median CPU s) | {ref} (median CPU s) | ratio | identical counts and statistics |")
    print("|---|---|---|---|---|")
    for world in ("clustered", "large"):
        a, b = statistics.median(times[(world, "this tree")]), statistics.median(times[(world, ref)])
        same = digests[(world, "this tree")] == digests[(world, ref)] and len(digests[(world, ref)]) == 1
        what = "100 hours, 6 robots, clustered" if world == "clustered" else "2 hours, 768 robots, large arena"
        print(f"| {what} | {a:.4f} | {b:.4f} | {a / b:.3f} | {'yes' if same else 'NO'} |")
    if (ROOT / "sim" / "field_effects.py").is_file():
        cost = effects_cost(rounds)
        base = cost["none"][0]
        print("\n| field effects (100 hours, 6 robots, clustered) | median CPU s | against none | mean collected |")
        print("|---|---|---|---|")
        for name, (t, mean) in cost.items():
            print(f"| {name} | {t:.4f} | {t / base:.2f} | {mean:.1f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--full-ga", action="store_true", help="also time the paper's whole GA")
    ap.add_argument("--against", metavar="REF", help="only compare this tree's kernel with git REF's")
    ap.add_argument("--rounds", type=int, default=5, help="alternating processes per tree for --against")
    args = ap.parse_args()
    if args.against:
        kernel_against(args.against, args.rounds)
        return
    rows = []
    std = WorldConfig()
    rows.append(("robot-ticks/s, one core, 6 robots, standard arena (evolved strategy)",
                 f"{robot_ticks_per_second(std, 100) / 1e6:.1f} M"))
    rows.append(("robot-ticks/s, one core, 6 robots, large arena (grid 112× larger)",
                 f"{robot_ticks_per_second(WorldConfig(BUILTIN['large'], robots=6), 20) / 1e6:.1f} M"))
    rows.append(("robot-ticks/s, one core, 768 robots, large arena",
                 f"{robot_ticks_per_second(WorldConfig(BUILTIN['large'], robots=768), 3, 3) / 1e6:.1f} M"))
    random_pop = ga.initial_state(ga.GAConfig(population=100, seed=1)).population
    evolved_pop = np.tile(REFERENCE, (100, 1))
    for workers in (1, 2):
        rows.append((f"GA generation (100 × 8 hours), random initial population, {workers} worker(s)",
                     f"{generation_time(random_pop, workers):.3f} s"))
        rows.append((f"GA generation (100 × 8 hours), evolved population, {workers} worker(s)",
                     f"{generation_time(evolved_pop, workers):.3f} s"))
    t, collected, rss = large_hour()
    rows.append(("768 robots, large arena (28,672 resources), one hour, one core", f"{t:.3f} s ({collected} collected)"))
    rows.append(("  peak memory of that process (Python + numba + the hour)", f"{rss:.0f} MB"))
    if args.full_ga:
        with tempfile.TemporaryDirectory() as tmp, LocalExecutor(2) as ex:
            t0 = time.perf_counter()
            s = evolution.run(ga.GAConfig(seed=1), std, Path(tmp) / "ga", ex, show_progress=False)
            rows.append(("paper GA: 100 swarms × 100 generations × 8 hours, 2 workers",
                         f"{time.perf_counter() - t0:.1f} s (best fitness {s.fitness:.0f})"))
    width = max(len(r[0]) for r in rows)
    print("| measurement | value |\n|---|---|")
    for name, value in rows:
        print(f"| {name.ljust(width)} | {value} |")


if __name__ == "__main__":
    main()
