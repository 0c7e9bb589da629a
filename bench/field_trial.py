"""Virtual field trials at full length: wall time, CPU, memory, and collection against the
simulator's prediction.

    .venv/bin/python bench/field_trial.py [--robots 6] [--minutes 60] [--distributions clustered,powerlaw,random]
                                          [--seeds 1] [--out runs/bench-field] [--firmware standin|emulated]

For each distribution and seed: one `harvester trial --virtual` (stand-in firmware, --speed
max) in this process; prints the wall time, the simulated-to-wall ratio, the process CPU time,
the peak resident memory (ru_maxrss, the whole process: apps, stand-ins, nest server, renderer)
and per robot, tags collected against the prediction (ratio), the plan's tags beyond the fence,
and the crossings of the fence with the farthest true distance. The load average is printed
beside, since the machine may be shared. A markdown table is printed at the end.
"""
from __future__ import annotations

import argparse
import logging
import os
import resource
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from host.field.plan import make_plan  # noqa: E402
from host.field.trial import Trial, TrialOptions  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", type=int, default=6)
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--distributions", default="clustered,powerlaw,random")
    ap.add_argument("--seeds", default="1")
    ap.add_argument("--out", type=Path, default=Path("runs/bench-field"))
    ap.add_argument("--firmware", choices=("standin", "emulated"), default="standin")
    ap.add_argument("--prediction-model", default="auto", help="the prediction's model (harvester trial --prediction-model)")
    args = ap.parse_args()
    logging.basicConfig(level=logging.CRITICAL)
    rows = []
    for dist in args.distributions.split(","):
        for seed in (int(s) for s in args.seeds.split(",")):
            out = args.out / f"{dist}-{args.robots}-{seed}"
            if out.exists():
                import shutil

                shutil.rmtree(out)
            load0 = os.getloadavg()[0]
            cpu0 = time.process_time()
            trial = Trial(TrialOptions(robots=args.robots, plan=make_plan(dist, seed), seed=seed, minutes=args.minutes,
                                       out=out, progress=sys.stderr.isatty(), firmware=args.firmware,
                                       prediction_model=args.prediction_model))
            rec = trial.run()
            cpu = time.process_time() - cpu0
            rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
            row = {"firmware": args.firmware, "distribution": dist, "seed": seed, "robots": args.robots, "minutes": args.minutes,
                   "wall_s": trial.wall_seconds, "x_real_time": args.minutes * 60.0 / trial.wall_seconds,
                   "cpu_s": cpu, "peak_rss_mb": rss_mb, "rss_per_robot_mb": rss_mb / args.robots,
                   "collected": rec["collected"], "predicted": rec["sim_prediction"]["mean"],
                   "sd": rec["sim_prediction"]["sd"], "ratio": rec["ratio"], "model": rec["sim_prediction"]["model"],
                   "on_plan": rec["sim_prediction_on_plan"]["mean"], "ratio_on_plan": rec["ratio_on_plan"],
                   "beyond_fence": rec["tags_beyond_fence"],
                   "crossings": rec["ground_truth"]["fence_crossing_count"],
                   "farthest_cm": max(rec["ground_truth"]["farthest_cm"].values()),
                   "load": f"{load0:.1f}→{os.getloadavg()[0]:.1f}"}
            rows.append(row)
            print(" ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()), flush=True)
    print()
    print("| firmware | distribution | seed | robots | minutes | wall (s) | × real time | CPU (s) | peak RSS (MB) | collected | "
          "model | predicted (± sd) | ratio | predicted on the plan | ratio on the plan | tags beyond the fence | "
          "crossings of the fence | farthest true (cm) | load average |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['firmware']} | {r['distribution']} | {r['seed']} | {r['robots']} | {r['minutes']:g} | {r['wall_s']:.0f} | "
              f"{r['x_real_time']:.0f} | {r['cpu_s']:.0f} | {r['peak_rss_mb']:.0f} | {r['collected']} | "
              f"{r['model']} | {r['predicted']:.1f} ± {r['sd']:.1f} | {r['ratio']:.2f} | {r['on_plan']:.1f} | {r['ratio_on_plan']:.2f} | "
              f"{r['beyond_fence']} | {r['crossings']} | {r['farthest_cm']:.0f} | {r['load']} |")
    if len(rows) > 1:
        print(f"\nmedian wall {statistics.median(r['wall_s'] for r in rows):.0f} s, "
              f"median ratio {statistics.median(r['ratio'] for r in rows):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
