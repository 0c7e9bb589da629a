"""Virtual field trials at full length: wall time, CPU, memory, and collection against the
simulator's prediction; and what the trial's speed-ups change (nothing but the time).

    .venv/bin/python bench/field_trial.py [--robots 6] [--minutes 60] [--distributions clustered,powerlaw,random]
                                          [--seeds 1] [--repeat 1] [--out runs/bench-field]
                                          [--firmware standin|emulated] [--durability power-loss|crash|both]
                                          [--compare-skip] [--compare-hop] [--before CHECKOUT]

Each trial is one `harvester trial --virtual` (--speed max, on disk under --out) in a process of its
own, so its CPU time (user + system, every thread: apps, stand-ins, nest server, renderer) and peak
memory are its own. For each distribution and seed it prints the trial's wall time (the robots'
hour, without the prediction and the report) and the whole command's, the simulated-to-wall ratio,
the CPU time, the peak resident memory, tags collected against the prediction, the plan's tags
beyond the fence, the crossings of the fence with the farthest true distance, the down cameras'
frames (bare: no tag in the footprint; decoded of those; false reads), and the load average at the
start and the end, since the machine may be shared.

Variants, run in turn for each repeat (so a load that comes and goes is shared between them):
- the trial as `harvester trial --virtual` runs it (power-loss durability: every commit fsynced);
- with --durability crash (or both): the outboxes and the nest commit without fsync;
- with --compare-skip: once per seed with --decode-every-frame (every bare frame decoded);
- with --compare-hop: once per seed with --robots-over-tcp (the robots' requests through the nest's
  loopback socket, not handed to its app in process);
- with --before CHECKOUT: the same trial run by another checkout's code (e.g. a git worktree of an
  earlier commit: `git worktree add /tmp/before COMMIT`), for a before/after ratio measured under the
  same load.
Every variant of a seed must give the same claims and poses (a digest of the nest's claims and
poses tables); the bench says whether they do. Medians over --repeat runs, then markdown tables.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def child(spec: dict) -> None:
    """One trial, in this process, by the code at spec["code"]; prints one JSON line."""
    sys.path.insert(0, spec["code"])
    import logging

    from host.field.trial import Trial, TrialOptions
    from host.plan.layout import make_plan

    logging.basicConfig(level=logging.CRITICAL)
    out = Path(spec["out"])
    if out.exists():
        shutil.rmtree(out)
    extra = spec.get("options", {})  # only what differs from the defaults: an older checkout may not know it
    wall0 = time.monotonic()
    trial = Trial(TrialOptions(robots=spec["robots"], plan=make_plan(spec["distribution"], spec["seed"]),
                               seed=spec["seed"], minutes=spec["minutes"], out=out, progress=False,
                               firmware=spec["firmware"], **extra))
    rec = trial.run()
    total = time.monotonic() - wall0
    print(json.dumps({"wall_s": trial.wall_seconds, "total_s": total, "collected": rec["collected"],
                      "predicted": rec["sim_prediction"]["mean"], "sd": rec["sim_prediction"]["sd"],
                      "ratio": rec["ratio"], "on_plan": rec["sim_prediction_on_plan"]["mean"],
                      "ratio_on_plan": rec["ratio_on_plan"], "beyond_fence": rec["tags_beyond_fence"],
                      "crossings": rec["ground_truth"]["fence_crossing_count"],
                      "farthest_cm": max(rec["ground_truth"]["farthest_cm"].values()),
                      "down_camera": {k: v for k, v in rec.get("down_camera", {}).items() if k != "per_robot"},
                      "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}), flush=True)


CLAIM_COLUMNS = ("tag", "robot", "tick", "x", "y")
POSE_COLUMNS = ("robot", "seq", "t", "tick", "x", "y", "heading_deg", "state")


def digest(db_path: Path) -> dict:
    """The trial's claims (in the order stored) and poses (each robot's in its order), counted and
    digested: read here, by this checkout's reader of the nest's records, whichever code ran the trial."""
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    from host.nest import records

    conn = records.open_readonly(db_path, finished=True)
    try:
        with records.snapshot(conn, db_path):
            rid = records.run(conn).id
            claims = [[r[c] for c in CLAIM_COLUMNS] for r in records.claims(conn, rid, order="stored")]
            poses = [[r[c] for c in POSE_COLUMNS] for r in records.poses(conn, rid, order="robot")]
    finally:
        conn.close()
    # ticks to 1e-4: before the trial's speed-ups (2329b82) the nest stored them as float32-rounded
    # doubles (6.900000095367432, now 6.9); the same tick either way
    for rows, col in ((claims, CLAIM_COLUMNS.index("tick")), (poses, POSE_COLUMNS.index("tick"))):
        for r in rows:
            r[col] = round(r[col], 4)
    return {"claims": len(claims), "poses": len(poses),
            "digest": hashlib.sha256(json.dumps([claims, poses]).encode()).hexdigest()[:12]}


def run_one(spec: dict) -> dict:
    """A trial in a child process: its record, with its CPU time and the load average around it."""
    load0 = os.getloadavg()[0]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.run([sys.executable, __file__, "--child", json.dumps(spec)], capture_output=True, text=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        sys.stderr.write(proc.stderr[-3000:])
        raise SystemExit(f"the trial failed: {spec}")
    row = json.loads(proc.stdout.strip().splitlines()[-1])
    row.update(digest(Path(spec["out"]) / "nest.db"))
    row["user_s"] = after.ru_utime - before.ru_utime
    row["sys_s"] = after.ru_stime - before.ru_stime
    row["cpu_s"] = row["user_s"] + row["sys_s"]
    row["load"] = (load0, os.getloadavg()[0])
    return row


def main() -> int:
    if "--batch" in sys.argv[1:]:
        return batch_main(sys.argv[1:])
    if len(sys.argv) == 3 and sys.argv[1] == "--child":
        child(json.loads(sys.argv[2]))
        return 0
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", type=int, default=6)
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--distributions", default="clustered,powerlaw,random")
    ap.add_argument("--seeds", default="1")
    ap.add_argument("--repeat", type=int, default=1, help="runs of each variant (medians)")
    ap.add_argument("--out", type=Path, default=Path("runs/bench-field"))
    ap.add_argument("--firmware", choices=("standin", "emulated"), default="standin")
    ap.add_argument("--prediction-model", default="auto", help="the prediction's model (harvester trial --prediction-model)")
    ap.add_argument("--durability", choices=("power-loss", "crash", "both"), default="power-loss")
    ap.add_argument("--compare-skip", action="store_true", help="also once per seed with --decode-every-frame")
    ap.add_argument("--compare-hop", action="store_true",
                    help="also once per seed with --robots-over-tcp (the robots reach the nest through its socket)")
    ap.add_argument("--before", type=Path, help="a checkout of earlier code to run the same trials with")
    args = ap.parse_args()
    if not 1 <= args.repeat <= 100:
        raise SystemExit("--repeat must be 1…100")
    variants = []  # (name, code, options, runs)
    model = {} if args.prediction_model == "auto" else {"prediction_model": args.prediction_model}
    if args.before is not None:
        variants.append(("before", str(args.before.resolve()), {}, args.repeat))
    if args.durability in ("power-loss", "both"):
        variants.append(("after", str(ROOT), {**model}, args.repeat))
    if args.durability in ("crash", "both"):
        variants.append(("after, crash", str(ROOT), {**model, "durability": "crash"}, args.repeat))
    if args.compare_skip:
        variants.append(("after, every frame", str(ROOT), {**model, "decode_every_frame": True}, 1))
    if args.compare_hop:
        variants.append(("after, over tcp", str(ROOT), {**model, "robots_over_tcp": True}, 1))
    results: dict[tuple, list[dict]] = {}
    for dist in args.distributions.split(","):
        for seed in (int(s) for s in args.seeds.split(",")):
            for rep in range(args.repeat):
                for name, code, options, runs in variants:
                    if rep >= runs:
                        continue
                    spec = {"code": code, "options": options, "robots": args.robots, "minutes": args.minutes,
                            "distribution": dist, "seed": seed, "firmware": args.firmware,
                            "out": str((args.out / f"{dist}-{args.robots}-{seed}-{name.replace(', ', '-')}").resolve())}
                    row = run_one(spec)
                    results.setdefault((dist, seed, name), []).append(row)
                    print(f"{dist} seed {seed} {name} #{rep + 1}: trial {row['wall_s']:.1f} s "
                          f"(×{args.minutes * 60 / row['wall_s']:.1f}), whole {row['total_s']:.1f} s, "
                          f"CPU {row['cpu_s']:.1f} s (user {row['user_s']:.1f}, sys {row['sys_s']:.1f}), "
                          f"collected {row['collected']}, digest {row['digest']}, "
                          f"load {row['load'][0]:.1f}→{row['load'][1]:.1f}", flush=True)
    report(args, variants, results)
    return 0


def _median(rows, key):
    return statistics.median(r[key] for r in rows)


def report(args, variants, results) -> None:
    print("\n| distribution | seed | variant | runs | trial wall (s, median) | × real time | whole command (s) | "
          "CPU user+sys (s, median) | peak RSS (MB) | collected | claims, poses | the same as the first variant | "
          "down camera: frames, bare, decoded of those, false reads | load average |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for (dist, seed, name), rows in results.items():
        first = results[(dist, seed, variants[0][0])][0]
        wall = _median(rows, "wall_s")
        cam = rows[0]["down_camera"]
        cam_text = (f"{cam['frames']}, {cam['bare']}, {cam['bare_decoded']}, {cam['false_reads']}" if cam else "—")
        loads = [x for r in rows for x in r["load"]]
        same = all(r["digest"] == first["digest"] and r["collected"] == first["collected"] for r in rows)
        print(f"| {dist} | {seed} | {name} | {len(rows)} | {wall:.0f} | {args.minutes * 60 / wall:.0f} | "
              f"{_median(rows, 'total_s'):.0f} | {_median(rows, 'cpu_s'):.0f} | {_median(rows, 'peak_rss_mb'):.0f} | "
              f"{rows[0]['collected']} | {rows[0]['claims']}, {rows[0]['poses']} | {'yes' if same else 'NO'} | "
              f"{cam_text} | {min(loads):.1f}–{max(loads):.1f} |")
    base = variants[0][0]
    if len(variants) > 1:
        print(f"\nratios to {base!r} (medians, the same seeds):")
        for (dist, seed, name), rows in results.items():
            if name == base:
                continue
            ref = results[(dist, seed, base)]
            print(f"  {dist} seed {seed} {name}: trial wall ×{_median(rows, 'wall_s') / _median(ref, 'wall_s'):.2f}, "
                  f"whole ×{_median(rows, 'total_s') / _median(ref, 'total_s'):.2f}, "
                  f"CPU ×{_median(rows, 'cpu_s') / _median(ref, 'cpu_s'):.2f}")
    print("\n| distribution | wall (s) | × real time | process CPU (s) | peak RSS (MB, whole process) | collected | "
          "simulator (± sd, 100 fresh layouts, fence 500 cm) | ratio | simulator on the plan's layout | ratio on the "
          "plan | the plan's tags beyond the fence | crossings of the fence | farthest true distance (cm) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    main_variant = "after" if any(v[0] == "after" for v in variants) else variants[0][0]
    for (dist, seed, name), rows in results.items():
        if name != main_variant:
            continue
        r = rows[0]
        wall = _median(rows, "wall_s")
        print(f"| {dist} | {wall:.0f} | {args.minutes * 60 / wall:.0f} | {_median(rows, 'cpu_s'):.0f} | "
              f"{r['peak_rss_mb']:.0f} ({r['peak_rss_mb'] / args.robots:.0f} a robot) | {r['collected']} | "
              f"{r['predicted']:.1f} ± {r['sd']:.1f} | {r['ratio']:.2f} | {r['on_plan']:.1f} | {r['ratio_on_plan']:.2f} | "
              f"{r['beyond_fence']} | {r['crossings']} | {r['farthest_cm']:.0f} |")


def batch_main(argv: list[str]) -> int:
    """A batch of trials on N workers against the same trials one after another.

        .venv/bin/python bench/field_trial.py --batch [--trials 10] [--robots 6] [--minutes 60] [--workers 2]
                                              [--repeats 3] [--distribution clustered] [--durability crash|power-loss]
                                              [--out runs/bench-batch]

    Each repeat runs the batch (seeds 1…TRIALS, `harvester trial --virtual --seeds` through
    host.field.batch.run_batch) twice, each time in a fresh folder: on one worker (one trial after
    another, each in its own process, as `harvester trial` run once per seed) and on --workers
    workers (sim.executors' local executor); the order alternates between repeats. Prints each
    wall time with the load average, checks that both give every trial the same claims, and the
    median ratio batch / serial (the target: 0.6 or less on 2 cores). --durability is the trials'
    (default crash, a batch's own default: `harvester trial --virtual --seeds`).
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
    ap.add_argument("--durability", choices=("power-loss", "crash"), default=TrialSpec.durability)
    ap.add_argument("--out", type=Path, default=Path("runs/bench-batch"))
    args = ap.parse_args(argv)
    specs = [TrialSpec(seed=s, robots=args.robots, minutes=args.minutes, distribution=args.distribution,
                       durability=args.durability) for s in range(1, args.trials + 1)]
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
