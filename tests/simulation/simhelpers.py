from __future__ import annotations

import numpy as np

from sim.engine import WorldConfig, trace_hour

# A plausible evolved-looking strategy (registry order: p_s, p_r, ω, λ_id, λ_sf, λ_lp, λ_pd).
STRATEGY = np.array([0.1, 0.02, 0.5, 0.2, 5.0, 3.0, 0.02])


def run_hour(vector=STRATEGY, world: WorldConfig | None = None, seed: int = 1, trace: bool = False,
             grid=None):
    """One hour, traced on request; returns (delivered, stats, trace rows, initial grid)."""
    world = world or WorldConfig()
    rows = world.robots * world.ticks * 2 + 16 if trace else 0
    delivered, stats, tr, grid0, _ = trace_hour(vector, world, seed, rows, grid)
    return delivered, stats, tr, grid0
