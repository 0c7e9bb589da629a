"""The field plan's floor against the simulator's: how far the tags lie from the nest, how many lie
beyond the robots' 5 m fence, and how many the beacon's clearance moves.

    .venv/bin/python bench/field_floor.py [--seeds 10] [--moved-seeds 500]

For each standard distribution and seeds 1…N: the mean distance of a tag from the nest and the
tags beyond the fence, in `harvester field plan`'s plan (the simulator's arena), in the
simulator's own layout of the same seed (sim.worlds.make_layout) and in the older plan within
470 cm (`--radius-cm 470 --clear-cm 30`); then, over seeds 1…M, how many tags the clearance
moved a plan (mean, and the share of plans where it moved any). Prints a markdown table.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from host.plan.layout import FENCE_CM, PLAN_RADIUS_CM, make_plan  # noqa: E402
from sim.worlds import BUILTIN, CELL_CM, make_layout  # noqa: E402

DISTRIBUTIONS = ("clustered", "powerlaw", "random")


def layout_distances(name: str, seed: int) -> np.ndarray:
    d = BUILTIN[name]
    nx, ny = d.nest
    xs, ys = np.nonzero(make_layout(d, seed))
    return np.hypot(xs - nx, ys - ny) * CELL_CM


def plan_distances(plan) -> np.ndarray:
    return np.array([t.distance_cm for t in plan.tags])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--moved-seeds", type=int, default=500)
    args = ap.parse_args()
    seeds = range(1, args.seeds + 1)
    print(f"| seeds 1–{args.seeds} | mean distance: plan | simulator | plan within 470 cm (before) | "
          f"beyond the fence: plan | simulator | tags moved by the clearance (seeds 1–{args.moved_seeds}) |")
    print("|---|---|---|---|---|---|---|")
    for name in DISTRIBUTIONS:
        plans = [make_plan(name, s) for s in seeds]
        sims = [layout_distances(name, s) for s in seeds]
        old = [make_plan(name, s, radius_cm=PLAN_RADIUS_CM, clear_cm=30.0) for s in seeds]
        moved = np.array([make_plan(name, s).moved for s in range(1, args.moved_seeds + 1)])
        beyond_plan = np.mean([p.beyond(FENCE_CM) for p in plans])
        beyond_sim = np.mean([(d > FENCE_CM).sum() for d in sims])
        print(f"| {name} | {np.mean([plan_distances(p).mean() for p in plans]):.0f} cm | "
              f"{np.mean([d.mean() for d in sims]):.0f} cm | {np.mean([plan_distances(p).mean() for p in old]):.0f} cm | "
              f"{beyond_plan:.1f} ({beyond_plan / 256:.0%}) | {beyond_sim:.1f} ({beyond_sim / 256:.0%}) | "
              f"mean {moved.mean():.1f}, any in {(moved > 0).mean():.0%} of plans |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
