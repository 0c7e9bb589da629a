"""What each named reading does to a fixed strategy: collection per hour with the turn clipped
(the default) or wrapped, and with the `iant`, `paper` or no error, with 95 % confidence intervals.

    .venv/bin/python bench/readings.py [--hours 400] [--workers 1] [--strategy firmware/default_strategy.json]

Each reading runs on the same `--hours` layouts and behaviour seeds as the default (clip, iant),
so the difference is paired: its mean and 95 % CI (Student's t over the paired hours) say how much
the reading changes the collection. The strategies: the committed default strategy (evolved for
clustered with the iAnt error), a wide-search one (ω = 4π, where 80 % of clipped turns are exact
reversals) and any `--strategy` file; on each standard distribution, 6 robots.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
from scipy import stats

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sim.engine import LocalExecutor, Switches, WorldConfig, evaluate_strategy  # noqa: E402
from sim.errormodel import get_error_model  # noqa: E402
from sim.strategy import load_strategy  # noqa: E402
from sim.worlds import BUILTIN  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
READINGS = (("clip", "iant"), ("wrap", "iant"), ("clip", "paper"), ("wrap", "paper"), ("clip", "none"),
            ("wrap", "none"))


def ci(x: np.ndarray) -> tuple[float, float, float]:
    m = float(x.mean())
    half = float(stats.t.ppf(0.975, x.size - 1)) * float(x.std(ddof=1)) / math.sqrt(x.size)
    return m, m - half, m + half


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=int, default=400)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--strategy", type=Path, action="append", default=[])
    args = ap.parse_args(argv)
    default = load_strategy(ROOT / "firmware" / "default_strategy.json").vector
    wide = default.copy()
    wide[2] = 4 * math.pi
    strategies = [("default strategy (firmware/default_strategy.json)", default), ("the same with ω = 4π", wide)]
    strategies += [(str(p), load_strategy(p).vector) for p in args.strategy]
    print(f"{args.hours} paired hours per cell, 6 robots, seed {args.seed}; mean collected per hour [95 % CI]; "
          "Δ: the paired difference from clip + iant [95 % CI]\n")
    with LocalExecutor(args.workers) as ex:
        for name, vector in strategies:
            print(f"**{name}**\n")
            print("| distribution | turn | error | collected per hour | Δ from clip + iant | Δ (%) |")
            print("|---|---|---|---|---|---|")
            for d in ("clustered", "powerlaw", "random"):
                base = None
                for turn, err in READINGS:
                    world = WorldConfig(BUILTIN[d], 6, get_error_model(err), Switches(turn=turn))
                    counts, _ = evaluate_strategy(vector, world, args.hours, args.seed, ex)
                    counts = counts.astype(np.float64)
                    if base is None:
                        base = counts
                    m, lo, hi = ci(counts)
                    if turn == "clip" and err == "iant":
                        delta = "–"
                        pct = "–"
                    else:
                        dm, dlo, dhi = ci(counts - base)
                        delta = f"{dm:+.1f} [{dlo:+.1f}, {dhi:+.1f}]"
                        pct = f"{100 * dm / base.mean():+.1f}%"
                    print(f"| {d} | {turn} | {err} | {m:.1f} [{lo:.1f}, {hi:.1f}] | {delta} | {pct} |")
            print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
