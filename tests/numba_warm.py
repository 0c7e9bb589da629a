"""Compiles the simulator's kernel once into numba's on-disk cache before the tests start
(tools/test.sh runs it): `python tests/numba_warm.py`.

The kernel is compiled with cache=True, but in a fresh clone the cache is empty, and every process
that needs the kernel before the first one has saved it compiles it again (about 25 s of CPU each):
both xdist workers, and the `harvester` commands, batch workers and trial subprocesses the tests
start meanwhile. Compiled here first, they all load it (about 1 s). When the cache is already warm
this only loads it. The calls are the two every simulation goes through: a batch of hours
(sim.engine.evaluate_strategy → kernel.run_batch) and one traced hour (sim.engine.trace_hour →
kernel.simulate).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def warm() -> float:
    """Compiles (or loads) the kernel's entry points; returns the seconds it took."""
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    import numpy as np

    from sim.engine import WorldConfig, evaluate_strategy, trace_hour

    t0 = time.monotonic()
    vector = np.array([0.1, 0.02, 0.5, 0.2, 5.0, 3.0, 0.02])  # any strategy: the types are what count
    world = WorldConfig()
    evaluate_strategy(vector, world, 1, 1)
    trace_hour(vector, world, 1, world.robots * world.ticks * 2 + 16)
    return time.monotonic() - t0


if __name__ == "__main__":
    print(f"numba kernel ready in {warm():.1f} s", flush=True)
