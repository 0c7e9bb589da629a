from __future__ import annotations

import numpy as np


from sim import kernel, rng
from sim.engine import KEY_BEHAVIOUR, KEY_LAYOUT, Switches, WorldConfig, seeds
from sim.errormodel import IANT, NONE
from sim.worlds import BUILTIN, make_layout

# A plausible evolved-looking strategy (registry order: p_s, p_r, ω, λ_id, λ_sf, λ_lp, λ_pd).
STRATEGY = np.array([0.1, 0.02, 0.5, 0.2, 5.0, 3.0, 0.02])


def run_hour(vector=STRATEGY, world: WorldConfig | None = None, seed: int = 1, trace: bool = False,
             grid=None):
    """One traced hour; returns (delivered, stats, trace rows, initial grid)."""
    world = world or WorldConfig()
    d = world.distribution
    grid0 = make_layout(d, seeds(seed, KEY_LAYOUT, 0)) if grid is None else grid
    g = grid0.copy()
    stats = np.zeros(kernel.N_STATS, dtype=np.int64)
    cap = world.robots * world.ticks * 2 + 16 if trace else 0
    tr = np.zeros((cap, kernel.TRACE_COLUMNS), dtype=np.int64)
    nx, ny = d.nest
    delivered, rows = kernel.simulate(np.asarray(vector, dtype=np.float64), g, nx, ny, world.robots,
                                      world.ticks, world.error.as_array(), world.switches.as_array(),
                                      rng.seed_words(seeds(seed, KEY_BEHAVIOUR, 0)), stats, tr)
    return delivered, stats, tr[:rows], grid0


