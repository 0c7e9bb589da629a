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
import json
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
    if "--batch" in sys.argv[1:]:
        return batch_main(sys.argv[1:])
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


def batch_main(argv: list[str]) -> int:
    """A batch of trials on N workers against the same trials one after another.

        .venv/bin/python bench/field_trial.py --batch [--trials 10] [--robots 6] [--minutes 60] [--workers 2]
                                              [--repeats 3] [--distribution clustered] [--out runs/bench-batch]

    Each repeat runs the batch (seeds 1…TRIALS, `harvester trial --virtual --seeds` through
    host.field.batch.run_batch) twice, each time in a fresh folder: on one worker (one trial after
    another, each in its own process, as `harvester trial` run once per seed) and on --workers
    workers (sim.executors' local executor); the order alternates between repeats. Prints each
    wall time with the load average, checks that both give every trial the same claims, and the
    median ratio batch / serial (the target: 0.6 or less on 2 cores).
    """
    import shutil

    from host.field.batch import TrialSpec, run_batch
    from sim.executors import open_executor

    ap = argparse.ArgumentParser(prog="field_trial.py --batch", description=batch_main.__doc__.split("\n\n")[0])
    ap.add_argument("--batch", action="store_true")
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--robots", type=int, default=6)
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--distribution", default="clustered")
    ap.add_argument("--out", type=Path, default=Path("runs/bench-batch"))
    args = ap.parse_args(argv)
    specs = [TrialSpec(seed=s, robots=args.robots, minutes=args.minutes, distribution=args.distribution)
             for s in range(1, args.trials + 1)]
    times: dict[int, list[float]] = {1: [], args.workers: []}
    ratios = []
    reference = None  # every trial's claims, from the first batch: every other must give the same
    for k in range(args.repeats):
        walls = {}
        for workers in ((1, args.workers) if k % 2 == 0 else (args.workers, 1)):
            out = args.out / f"{k}-workers-{workers}"
            if out.exists():
                shutil.rmtree(out)
            load0 = os.getloadavg()[0]
            t0 = time.monotonic()
            with open_executor(workers) as executor:
                rows = run_batch(specs, out, executor)
            walls[workers] = time.monotonic() - t0
            bad = [r["trial"] for r in rows if r["status"] != "ok"]
            if bad:
                print(f"trials not ok: {', '.join(bad)} (see {out})", file=sys.stderr)
                return 1
            got = {r["seed"]: json.loads((out / r["trial"] / "trial.json").read_text())["claims"] for r in rows}
            if reference is None:
                reference = got
            elif got != reference:
                print(f"repeat {k}, {workers} workers: other claims than before on the same seeds", file=sys.stderr)
                return 1
            times[workers].append(walls[workers])
            print(f"repeat {k}: {args.trials} trials × {args.robots} robots × {args.minutes:g} min on {workers} "
                  f"worker(s): {walls[workers]:.1f} s (load average {load0:.1f}→{os.getloadavg()[0]:.1f})", flush=True)
        ratios.append(walls[args.workers] / walls[1])
    serial, batch = statistics.median(times[1]), statistics.median(times[args.workers])
    print(f"\nmedian of {args.repeats}: one after another {serial:.1f} s, on {args.workers} workers {batch:.1f} s; "
          f"ratio {batch / serial:.2f} (median of the repeats' ratios {statistics.median(ratios):.2f}); "
          f"the same claims in every trial: yes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
