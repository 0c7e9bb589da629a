"""The paper's loop on the virtual iAnt, end to end: calibrate, fit, evolve for the fit and for
`iant`, write the headers, run both strategies in virtual 6-robot trials on the same plans and
seeds, and report the paired difference with its 95 % interval.

    .venv/bin/python tools/calibration_loop.py [--work runs/calibration-loop] [--out results/calibration]

Every step is a documented `harvester` command (printed as it runs); a step whose output exists
is not run again, so an interrupted loop goes on where it stopped. The measured outputs that are
small (the fitted model, its figure, the observations, the strategies, the headers, the trial
table, the summary) go to --out; the trial folders (databases) stay in --work.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HARVESTER = [sys.executable, "-m", "sim.cli"]


def _line(argv: list[str]) -> str:
    return "harvester " + " ".join(str(a).replace(str(ROOT) + "/", "") for a in argv)


def run(argv: list[str], log: list[str], done: bool = False) -> str:
    """Runs a step, or (done) only records it: its output exists from an earlier run."""
    argv = [str(a).replace(str(ROOT) + "/", "") for a in argv]  # paths as the README gives them (cwd: ROOT)
    line = _line(argv)
    log.append(line)
    if done:
        print(line + "  (done before)", flush=True)
        return ""
    print(line, flush=True)
    t = time.monotonic()
    done = subprocess.run(HARVESTER + argv, check=True, cwd=ROOT, stdout=subprocess.PIPE, text=True)
    print(f"  ({time.monotonic() - t:.0f} s)", flush=True)
    return done.stdout


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=ROOT / "runs" / "calibration-loop")
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "calibration")
    ap.add_argument("--calibration-minutes", type=float, default=60.0)
    ap.add_argument("--trials", type=int, default=10, help="paired trials (plans and seeds)")
    ap.add_argument("--trial-minutes", type=float, default=30.0)
    ap.add_argument("--population", type=int, default=60)
    ap.add_argument("--generations", type=int, default=30)
    ap.add_argument("--evaluations", type=int, default=8)
    ap.add_argument("--distribution", default="clustered")
    a = ap.parse_args()
    work, out = a.work, a.out
    work.mkdir(parents=True, exist_ok=True)
    out.mkdir(parents=True, exist_ok=True)
    log: list[str] = []

    # 1. calibrate the virtual iAnt (default noise) and fit its model
    cal = work / "calibration-trial"
    done = (cal / "calibration" / "travel.csv").exists()
    if not done:
        shutil.rmtree(cal, ignore_errors=True)
    run(["trial", "--virtual", "--calibration", "--robots", "6", "--minutes", f"{a.calibration_minutes:g}",
         "--distribution", "powerlaw", "--seed", "1", "--prediction-runs", "1", "--out", str(cal)], log, done)
    model = out / "robot.toml"
    run(["errormodel", "fit", str(cal), "-o", str(model)], log)
    obs = out / "observations"
    obs.mkdir(exist_ok=True)
    for f in (cal / "calibration").glob("*.csv"):
        shutil.copy(f, obs / f.name)

    # 2. evolve for the fitted model and for iant (the same GA, the same seed), and the headers
    strategies = {}
    for name, error in (("fitted", str(model)), ("iant", "iant")):
        evo = work / f"evolve-{name}"
        done = (evo / "strategy.json").exists()
        if not done:
            shutil.rmtree(evo, ignore_errors=True)
        run(["evolve", "--distribution", a.distribution, "--robots", "6", "--error", error,
             "--population", str(a.population), "--generations", str(a.generations),
             "--evaluations", str(a.evaluations), "--seed", "1", "--out", str(evo)], log, done)
        shutil.copy(evo / "strategy.json", out / f"strategy-{name}.json")
        run(["header", str(evo / "strategy.json"), "-o", str(out / f"cpfa_params-{name}.h")], log)
        strategies[name] = evo / "strategy.json"

    # the simulator's view first: both strategies under both models, on the same 100 hours
    simulated = {}
    for name, error in (("fitted", str(model)), ("iant", "iant")):
        text = run(["compare", str(strategies["fitted"]), str(strategies["iant"]), "--error", error, "--runs", "100",
                    "--seed", "1", "-o", str(work / f"compare-{name}.png")], log)
        simulated[name] = "\n".join(l.replace(str(ROOT) + "/", "") for l in text.splitlines()
                                     if not l.startswith("wrote"))

    # 3. both strategies on the same plans and seeds, in virtual 6-robot trials
    rows = []
    for seed in range(1, a.trials + 1):
        row = {"seed": seed}
        for name, path in strategies.items():
            trial = work / f"trial-{name}-{seed}"
            done = (trial / "trial.json").exists()
            if not done:
                shutil.rmtree(trial, ignore_errors=True)
            run(["trial", "--virtual", "--robots", "6", "--distribution", a.distribution, "--seed", str(seed),
                 "--minutes", f"{a.trial_minutes:g}", "--strategy", str(path), "--prediction-runs", "1",
                 "--out", str(trial)], log, done)
            row[name] = json.loads((trial / "trial.json").read_text())["collected"]
        rows.append(row)
    with open(out / "trials.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["seed", *strategies])
        w.writeheader()
        w.writerows(rows)
    summarise(out, rows, a, log, simulated)
    return 0


def summarise(out: Path, rows: list[dict], a, log: list[str], simulated: dict[str, str]) -> None:
    import numpy as np
    from scipy import stats

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fitted = np.array([r["fitted"] for r in rows], float)
    iant = np.array([r["iant"] for r in rows], float)
    diff = fitted - iant
    n = len(diff)
    t = stats.ttest_rel(fitted, iant)
    half = stats.t.ppf(0.975, n - 1) * diff.std(ddof=1) / math.sqrt(n) if n > 1 else math.nan
    lines = [f"# The loop on the virtual iAnt",
             "",
             f"{n} paired virtual trials ({a.distribution}, 6 robots, {a.trial_minutes:g} simulated minutes, stand-in "
             f"firmware, `--speed max`; plan and seed 1…{n}, the same for both strategies).",
             "",
             "| strategy evolved for | mean collected | sd |",
             "|---|---|---|",
             f"| the fitted model (`robot.toml`) | {fitted.mean():.1f} | {fitted.std(ddof=1):.1f} |",
             f"| `iant` | {iant.mean():.1f} | {iant.std(ddof=1):.1f} |",
             "",
             f"Paired difference fitted − iant: {diff.mean():+.1f} tags, 95 % CI [{diff.mean() - half:+.1f}, "
             f"{diff.mean() + half:+.1f}] (Student's t, {n - 1} df), t = {t.statistic:.2f}, p = {t.pvalue:.3g}.",
             "",
             "In the simulator (100 paired hours each; the first strategy is the one evolved for the fitted model):",
             "", "```", "under the fitted model:", simulated["fitted"], "", "under iant:", simulated["iant"], "```", "",
             f"GA: population {a.population}, {a.generations} generations, {a.evaluations} evaluations, seed 1 "
             + ("(the paper's GA)." if (a.population, a.generations, a.evaluations) == (100, 100, 8)
                else "(reduced from the paper's 100 × 100 × 8)."),
             "",
             "Commands:", "", "```sh", *log, "```", ""]
    (out / "summary.md").write_text("\n".join(lines))
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    seeds = [r["seed"] for r in rows]
    ax[0].plot(seeds, fitted, "o-", label="evolved for the fitted model")
    ax[0].plot(seeds, iant, "s-", label="evolved for iant")
    ax[0].set_xlabel("plan and seed")
    ax[0].set_ylabel(f"tags collected in {a.trial_minutes:g} min")
    ax[0].legend(fontsize=8)
    ax[1].bar(seeds, diff, color=["tab:green" if d >= 0 else "tab:red" for d in diff])
    ax[1].axhline(diff.mean(), color="k", label=f"mean {diff.mean():+.1f}, 95 % CI ± {half:.1f}")
    ax[1].axhspan(diff.mean() - half, diff.mean() + half, color="0.8", alpha=0.6)
    ax[1].set_xlabel("plan and seed")
    ax[1].set_ylabel("fitted − iant")
    ax[1].legend(fontsize=8)
    fig.suptitle("virtual 6-robot trials: the strategy evolved for the fitted model against the one for iant")
    fig.tight_layout()
    fig.savefig(out / "loop.png", dpi=90)
    print((out / "summary.md").read_text())


if __name__ == "__main__":
    raise SystemExit(main())
