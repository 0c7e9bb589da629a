"""A calibration of 6 virtual robots: how long it takes to gather the paper's 120 observations per
kind of positional error (target: under 10 minutes of wall time).

    .venv/bin/python bench/calibration.py [--robots 6] [--minutes 30] [--repeats 3] [--out runs/bench-calibration]

Each repeat is one `harvester trial --virtual --calibration` (stand-in firmware, --speed max, a
powerlaw plan, seed = the repeat's number) in this process; it prints the wall time, the process
CPU time, the observations of each kind, and whether localisation and travel reached 120. The
median wall time over the repeats is the figure to compare with the target; the load average is
printed beside it, since the machine may be shared.
"""
from __future__ import annotations

import argparse
import logging
import os
import shutil
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from host.field.plan import PLAN_RADIUS_CM, make_plan  # noqa: E402
from host.field.trial import Trial, TrialOptions  # noqa: E402

TARGET_OBSERVATIONS = 120  # per kind of positional error, as the paper's 20 trials × 6 robots
TARGET_WALL_S = 600.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", type=int, default=6)
    ap.add_argument("--minutes", type=float, default=30.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", type=Path, default=Path("runs/bench-calibration"))
    args = ap.parse_args()
    logging.basicConfig(level=logging.CRITICAL)
    rows = []
    for seed in range(1, args.repeats + 1):
        out = args.out / f"calibration-{args.robots}-{seed}"
        shutil.rmtree(out, ignore_errors=True)
        load0 = os.getloadavg()[0]
        cpu0 = time.process_time()
        wall0 = time.monotonic()
        trial = Trial(TrialOptions(robots=args.robots, plan=make_plan("powerlaw", seed, radius_cm=PLAN_RADIUS_CM), seed=seed,
                                   minutes=args.minutes, out=out, progress=sys.stderr.isatty(), prediction_runs=1,
                                   calibration=True))
        rec = trial.run()
        wall = time.monotonic() - wall0  # the whole calibration: the trial, its report and its CSVs
        obs = rec["calibration"]["observations"]
        row = {"seed": seed, "wall_s": wall, "cpu_s": time.process_time() - cpu0, "rounds": rec["calibration"]["rounds"],
               **obs, "load": (load0 + os.getloadavg()[0]) / 2}
        row["enough"] = min(obs["localisation"], obs["travel"]) >= TARGET_OBSERVATIONS
        rows.append(row)
        print(f"seed {seed}: {wall:.0f} s wall, {row['cpu_s']:.0f} s CPU, {row['rounds']} rounds; "
              + ", ".join(f"{k} {v}" for k, v in obs.items())
              + f"; ≥{TARGET_OBSERVATIONS} positional: {row['enough']}; load average {row['load']:.1f}", flush=True)
    median = statistics.median(r["wall_s"] for r in rows)
    print()
    print("| seed | wall (s) | CPU (s) | rounds | localisation | travel | resource detection | neighbour detection "
          "| ≥ 120 positional | load average |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['seed']} | {r['wall_s']:.0f} | {r['cpu_s']:.0f} | {r['rounds']} | {r['localisation']} | "
              f"{r['travel']} | {r['resource_detection']} | {r['neighbour_detection']} | "
              f"{'yes' if r['enough'] else 'no'} | {r['load']:.1f} |")
    print(f"\nmedian wall time over {len(rows)} calibration(s) of {args.robots} robots × {args.minutes:g} simulated "
          f"minutes: {median:.0f} s (target < {TARGET_WALL_S:.0f} s: {'met' if median < TARGET_WALL_S else 'NOT met'})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
