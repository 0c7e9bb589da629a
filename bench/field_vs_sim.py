"""The simulator against the virtual field: does the field reading predict what the robots collect?

    .venv/bin/python bench/field_vs_sim.py [--robots 1,3,6] [--distributions clustered,powerlaw,random]
        [--seeds 1:5] [--minutes 60] [--profile iant-2015] [--workers 2] [--ablation-robots 6]
        [--work runs/field-vs-sim] [--out results/field-vs-sim] [--readme] [--render]

Every (robots, distribution, seed) is one virtual field trial (`harvester trial --virtual`: the
profile's robots on the stand-in firmware, the plan made from the distribution and seed, 60
simulated minutes), run as one batch (host.field.batch) on the project's executor, resumable: a
killed run goes on where it stopped. Each trial's prediction is its own: the profile's field
reading (every field effect with its measured values, and the error model fitted from its
calibration) on the plan's own layout, over --prediction-runs simulated hours.

- **Agreement**: per robots and distribution, the field's tags against the prediction, the ratio
  of their means over the seeds with Fieller's 95 % interval for paired means (the field trial
  and its prediction share the plan and seed); the goal is 0.85–1.15.
- **Ablation** (--ablation-robots robots): each field effect off in turn. In the simulator, the
  same plans predicted without that effect (host.field.report.predict, `without`); in the field,
  the trials again with `--robots-pass-through` (the robots' rangers do not see one another, so
  they never meet: the field without its congestion). The field's other effects — the turning and
  step time, the time to localise at the beacon, the camera's and the survey's footprint — are the
  robot's own body and procedure: the field cannot switch them off, so for them only the
  simulator's cost is measured. A cost is the tags an hour the effect takes (collected with it
  off − with every effect on), a mean over the seeds with its 95 % interval.

What collected is a result: nothing here is tuned to it. The field effects' values are inputs,
measured by bench/field_effects.py from the field's ground truth (results/field-effects/).

Outputs in --out: trials.csv (every trial), agreement.csv, ablation.csv, report.md,
agreement.png, run.json (the settings, the code's commit, the load); --readme writes the report's
tables into README.md (between <!-- field-vs-sim:begin/end -->). --render rewrites them from the
committed CSVs alone, running nothing.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from harvester_common.errors import UserError  # noqa: E402
from harvester_common.storage import replace_marked_block, write_json_atomic, write_text_atomic  # noqa: E402

LOW, HIGH = 0.85, 1.15  # the agreement asked of every ratio
EFFECTS = ("congestion", "motion", "localisation", "footprint", "search")
FIELD_SWITCH = {"congestion": "robots pass through one another (--robots-pass-through)"}
NOT_SWITCHABLE = {
    "motion": "the turning and step time are the robot's motors and compass",
    "localisation": "the fix and the return to the beacon are the robot's procedure",
    "footprint": "the camera's window and the survey's ring are the robot's geometry",
    "search": "the looks at a tag it passes and the window beside its path are the robot's camera",
}
TRIAL_FIELDS = ("trial", "robots", "distribution", "seed", "pass_through", "collected", "prediction",
                "prediction_model", "prediction_at_trial", "status", "trial_wall_s")


def trial_name(robots: int, distribution: str, seed: int, pass_through: bool = False) -> str:
    return f"n{robots}-{distribution}-s{seed}" + ("-pass-through" if pass_through else "")


def specs_for(a) -> list:
    from host.field.batch import TrialSpec

    specs = []
    for n in sorted(a.robots, reverse=True):  # the longest trials first: the workers end together
        for d in a.distributions:
            for s in a.seeds:
                specs.append(TrialSpec(seed=s, robots=n, minutes=a.minutes, distribution=d, robot_profile=a.profile,
                                       prediction_runs=a.prediction_runs, name=trial_name(n, d, s)))
    for n in sorted(a.ablation_robots, reverse=True):
        if n < 2:
            continue  # one robot meets nobody: nothing to switch off
        for d in a.distributions:
            for s in a.seeds:
                specs.append(TrialSpec(seed=s, robots=n, minutes=a.minutes, distribution=d, robot_profile=a.profile,
                                       prediction_runs=a.prediction_runs, robots_pass_through=True,
                                       name=trial_name(n, d, s, True)))
    return specs


def run_trials(a, specs) -> list[dict]:
    from host.field.batch import run_batch
    from sim.executors import open_executor
    from sim.progress import bar

    out = a.work / "trials"
    with open_executor(workers=a.workers) as executor, bar(len(specs), "field trials", unit="trial") as pb:
        rows = run_batch(specs, out, executor, progress=pb.update)
    table = []
    for spec, row in zip(specs, rows):
        rec = json.loads((out / spec.folder / "trial.json").read_text()) if row["status"] != "failed" else {}
        pred = rec.get("sim_prediction_on_plan") or {}
        table.append({"trial": spec.folder, "robots": spec.robots, "distribution": spec.distribution, "seed": spec.seed,
                      "pass_through": int(spec.robots_pass_through), "collected": row["collected"],
                      "prediction": pred.get("mean"), "prediction_model": pred.get("model"),
                      "status": row["status"], "trial_wall_s": row["trial_wall_s"]})
    return table


def reading_digest(profile: str) -> str:
    """What a prediction with the profile's field reading depends on (its effects, their values and
    the fitted error model), as 12 hex digits: a cached prediction is kept only under the same."""
    import hashlib

    from sim.field_effects import field_reading

    effects, error = field_reading(profile)
    text = json.dumps({"effects": effects.to_json(), "error": error.as_array().tolist()}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def reading_words(profile: str) -> str:
    from sim.field_effects import field_reading

    effects, error = field_reading(profile)
    return f"effects {', '.join(effects.effects)}; error model {error.name}; digest {reading_digest(profile)}"


def predict_trials(a, trials: list[dict]) -> list[dict]:
    """Each trial's prediction with today's field reading on its own plan (the trial's record holds
    the one made when it ran: `prediction_at_trial`), cached in --work by the reading's digest, so
    a reading measured again predicts every trial again and nothing else is re-run."""
    from host.field.report import predict
    from host.plan.layout import load_plan
    from sim.progress import bar
    from sim.strategy import load_strategy

    cache_path = a.work / "sim-predictions.json"
    cache = json.loads(cache_path.read_text()) if cache_path.exists() else {}
    digest = reading_digest(a.profile)
    vector = load_strategy("default").vector
    todo = [t for t in trials if t["status"] != "failed"]
    with bar(len(todo), "predictions with the field reading", unit="trial") as pb:
        for t in todo:
            key = f"{t['trial']}/{digest}/{a.prediction_runs}"
            if key not in cache:
                plan = load_plan(a.work / "trials" / t["trial"] / "plan.csv")
                without = ("congestion",) if t["pass_through"] else ()  # robots that never meet
                p = predict(vector, t["distribution"], plan, t["robots"], a.minutes, t["seed"], a.prediction_runs,
                            on_plan=True, model=a.profile, without=without)
                cache[key] = {"mean": p["mean"], "model": p["model"]}
                write_json_atomic(cache_path, cache)
            t["prediction_at_trial"] = t["prediction"]
            t["prediction"], t["prediction_model"] = cache[key]["mean"], cache[key]["model"]
            pb.update(1)
    return trials


def sim_ablation(a, trials: list[dict]) -> list[dict]:
    """Each field effect off in turn, predicted on the plans of the ablation's trials (cached in
    --work, so a re-run predicts only what is missing)."""
    from host.field.report import predict
    from host.plan.layout import load_plan
    from sim.progress import bar
    from sim.strategy import load_strategy

    cache_path = a.work / "sim-ablation.json"
    cache = json.loads(cache_path.read_text()) if cache_path.exists() else {}
    vector = load_strategy("default").vector
    digest = reading_digest(a.profile)
    todo = [t for t in trials if not t["pass_through"] and t["robots"] in a.ablation_robots and t["status"] != "failed"]
    rows = []
    with bar(len(todo) * len(EFFECTS), "simulator without each effect", unit="prediction") as pb:
        for t in todo:
            plan = load_plan(a.work / "trials" / t["trial"] / "plan.csv")
            for e in EFFECTS:
                key = f"{t['trial']}/{e}/{a.prediction_runs}/{digest}"
                if key not in cache:
                    p = predict(vector, t["distribution"], plan, t["robots"], a.minutes, t["seed"], a.prediction_runs,
                                on_plan=True, model=a.profile, without=(e,))
                    cache[key] = p["mean"]
                    write_json_atomic(cache_path, cache)
                pb.update(1)
                rows.append({"trial": t["trial"], "robots": t["robots"], "distribution": t["distribution"],
                             "seed": t["seed"], "effect": e, "prediction_all": t["prediction"],
                             "prediction_without": cache[key]})
    return rows


# ----------------------------------------------------------------------------- statistics

def agreement(trials: list[dict], minutes: float) -> list[dict]:
    from sim.experiments.stats import fieller_paired, summary

    per_hour = 60.0 / minutes
    out = []
    cells = sorted({(t["robots"], t["distribution"]) for t in trials if not t["pass_through"]})
    for n, d in cells:
        rows = [t for t in trials if (t["robots"], t["distribution"]) == (n, d) and not t["pass_through"]
                and t["status"] != "failed" and t["collected"] is not None and t["prediction"] is not None]
        f = [float(t["collected"]) * per_hour for t in rows]
        p = [float(t["prediction"]) * per_hour for t in rows]
        ratio, lo, hi = fieller_paired(f, p) if len(rows) >= 2 else (math.nan, math.nan, math.nan)
        out.append({"robots": n, "distribution": d, "seeds": len(rows),
                    "field_mean": summary(f).mean, "field_sd": summary(f).sd,
                    "prediction_mean": summary(p).mean, "prediction_sd": summary(p).sd,
                    "ratio": ratio, "ratio_low": lo, "ratio_high": hi,
                    "within": bool(LOW <= ratio <= HIGH) if math.isfinite(ratio) else None})
    return out


def ablation(trials: list[dict], sim_rows: list[dict], minutes: float) -> list[dict]:
    from sim.experiments.stats import ci95, summary

    per_hour = 60.0 / minutes
    by_name = {t["trial"]: t for t in trials}
    out = []
    cells = sorted({(r["robots"], r["distribution"]) for r in sim_rows})
    for n, d in cells:
        for e in EFFECTS:
            rows = [r for r in sim_rows if (r["robots"], r["distribution"], r["effect"]) == (n, d, e)]
            sim_cost = [(r["prediction_without"] - r["prediction_all"]) * per_hour for r in rows]
            row = {"robots": n, "distribution": d, "effect": e, "seeds": len(rows),
                   "sim_cost": summary(sim_cost).mean, "sim_low": ci95(sim_cost)[0], "sim_high": ci95(sim_cost)[1],
                   "field_cost": None, "field_low": None, "field_high": None, "field_seeds": 0,
                   "field_switch": FIELD_SWITCH.get(e) or f"not switchable: {NOT_SWITCHABLE[e]}"}
            if e in FIELD_SWITCH:
                pairs = []
                for r in rows:
                    on = by_name.get(r["trial"])
                    off = by_name.get(trial_name(n, d, r["seed"], True))
                    if on and off and on["collected"] is not None and off["collected"] is not None \
                            and off["status"] != "failed":
                        pairs.append((float(off["collected"]) - float(on["collected"])) * per_hour)
                if pairs:
                    lo, hi = ci95(pairs)
                    row.update(field_cost=summary(pairs).mean, field_low=lo, field_high=hi, field_seeds=len(pairs))
            out.append(row)
    return out


def missing_effect(cell: dict, abl: list[dict]) -> str:
    """For a ratio outside the goal: what the ablation says of the gap (field − prediction)."""
    if cell["within"] is None:
        return "too few trials"
    if cell["within"]:
        return ""
    gap = cell["field_mean"] - cell["prediction_mean"]
    words = []
    for r in abl:
        if (r["robots"], r["distribution"]) != (cell["robots"], cell["distribution"]) or r["field_cost"] is None:
            continue
        # the field loses field_cost to the effect, the simulator sim_cost: a difference d explains a gap −d
        mismatch = r["field_cost"] - r["sim_cost"]
        if mismatch * gap < 0 and abs(mismatch) >= 0.5 * abs(gap):
            words.append(f"{r['effect']}: the field loses {abs(mismatch):.1f} tags an hour "
                         f"{'more' if mismatch > 0 else 'less'} to it than the simulator")
    if words:
        return "; ".join(words)
    side = "more" if gap > 0 else "fewer"
    lo, hi = cell.get("ratio_low"), cell.get("ratio_high")
    if lo is not None and hi is not None and math.isfinite(lo) and math.isfinite(hi) and lo <= 1.0 <= hi:
        return (f"the field collects {abs(gap):.1f} {side} an hour than predicted, but the interval holds 1: "
                f"the seeds' spread (field sd {cell['field_sd']:.1f}) cannot tell a missing effect from chance")
    return (f"the field collects {abs(gap):.1f} {side} an hour than predicted, which no switchable effect "
            "explains: an effect the simulator lacks or mis-sizes")


# ----------------------------------------------------------------------------- report

def _n(x, digits=2) -> str:
    return "—" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{digits}f}"


def _ci(lo, hi, digits=2) -> str:
    if lo is None or hi is None or not (math.isfinite(lo) and math.isfinite(hi)):
        return "unbounded"
    return f"[{lo:.{digits}f}, {hi:.{digits}f}]"


def tables(agree: list[dict], abl: list[dict], meta: dict) -> str:
    lines = ["| robots | distribution | seeds | field, tags an hour (mean ± sd) | prediction (mean ± sd) | ratio | 95 % interval | within 0.85–1.15 | what the ablation says of a ratio outside |",
             "|---|---|---|---|---|---|---|---|---|"]
    for c in agree:
        within = "—" if c["within"] is None else ("yes" if c["within"] else "no")
        lines.append(f"| {c['robots']} | {c['distribution']} | {c['seeds']} | {c['field_mean']:.1f} ± {c['field_sd']:.1f} "
                     f"| {c['prediction_mean']:.1f} ± {c['prediction_sd']:.1f} | {_n(c['ratio'])} "
                     f"| {_ci(c['ratio_low'], c['ratio_high'])} | {within} | {missing_effect(c, abl)} |")
    within = sum(1 for c in agree if c["within"])
    lines += ["", f"{within} of {len(agree)} ratios lie within 0.85–1.15.", ""]
    if abl:
        lines += ["**Ablation** — what each field effect costs, in tags an hour (collected with it off − with every "
                  "effect on; mean over the seeds, 95 % interval):", "",
                  "| robots | distribution | effect | simulator | 95 % interval | field | 95 % interval | how the field switches it off |",
                  "|---|---|---|---|---|---|---|---|"]
        for r in abl:
            field = _n(r["field_cost"], 1) if r["field_cost"] is not None else "—"
            field_ci = _ci(r["field_low"], r["field_high"], 1) if r["field_cost"] is not None else "—"
            lines.append(f"| {r['robots']} | {r['distribution']} | {r['effect']} | {_n(r['sim_cost'], 1)} "
                         f"| {_ci(r['sim_low'], r['sim_high'], 1)} | {field} | {field_ci} | {r['field_switch']} |")
    return "\n".join(lines)


def draw(agree: list[dict], out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dists = sorted({c["distribution"] for c in agree})
    robots = sorted({c["robots"] for c in agree})
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    ax.axhspan(LOW, HIGH, color="0.9", label="the goal, 0.85–1.15")
    ax.axhline(1.0, color="0.5", lw=0.8)
    width = 0.8 / max(1, len(robots))
    for k, n in enumerate(robots):
        xs, ys, lo, hi = [], [], [], []
        for i, d in enumerate(dists):
            c = next((c for c in agree if (c["robots"], c["distribution"]) == (n, d)), None)
            if c is None or not math.isfinite(c["ratio"]):
                continue
            xs.append(i - 0.4 + width * (k + 0.5))
            ys.append(c["ratio"])
            lo.append(c["ratio"] - c["ratio_low"] if math.isfinite(c["ratio_low"]) else 0.0)
            hi.append(c["ratio_high"] - c["ratio"] if math.isfinite(c["ratio_high"]) else 0.0)
        ax.errorbar(xs, ys, yerr=[lo, hi], fmt="o", capsize=3, label=f"{n} robot{'s' if n > 1 else ''}")
    ax.set_xticks(range(len(dists)), dists)
    ax.set_ylabel("field ÷ prediction (tags)")
    ax.set_title("The virtual field against the simulator's field reading (95 % intervals)")
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    path = out / "agreement.png"
    tmp = path.with_name(".agreement.png.tmp")
    fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)
    os.replace(tmp, path)
    return path


def write_csv(path: Path, rows: list[dict]) -> None:
    import io

    if not rows:
        return
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (round(v, 4) if isinstance(v, float) else v) for k, v in r.items()})
    write_text_atomic(path, buf.getvalue())


def read_csv(path: Path) -> list[dict]:
    def value(k, v):
        if v == "":
            return None
        if k in ("robots", "seed", "seeds", "pass_through", "field_seeds"):
            return int(v)
        if k == "within":
            return v == "True"
        try:
            return float(v)
        except ValueError:
            return v

    with open(path, newline="") as fh:
        return [{k: value(k, v) for k, v in row.items()} for row in csv.DictReader(fh)]


def report(out: Path, trials: list[dict], sim_rows: list[dict], meta: dict, readme: bool) -> None:
    agree = agreement(trials, meta["minutes"])
    abl = ablation(trials, sim_rows, meta["minutes"]) if sim_rows else []
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "trials.csv", trials)
    if sim_rows:
        write_csv(out / "sim-ablation.csv", sim_rows)
    write_csv(out / "agreement.csv", agree)
    write_csv(out / "ablation.csv", abl)
    draw(agree, out)
    body = tables(agree, abl, meta)
    text = (f"# The simulator against the virtual field\n\n"
            f"{meta['about']}\n\n{body}\n\n![agreement](agreement.png)\n\n"
            f"Produced by `{meta['command']}` at commit {meta['commit']} in {_wall(meta['wall_h'])} of wall time "
            f"on {meta['cores']} cores (load average {meta['load']})"
            + (f"; the trials were run at commit {meta['trials_commit']} and are taken as they are"
               if meta.get("trials_commit") not in (None, meta["commit"]) else "") + ".\n")
    write_text_atomic(out / "report.md", text)
    if readme:
        replace_marked_block(ROOT / "README.md", "field-vs-sim", body)
    print(body)


def _wall(hours: float) -> str:
    return f"{hours:.1f} h" if hours >= 1.0 else f"{hours * 60.0:.0f} min"


def about(meta: dict) -> str:
    return (f"{meta['profile']} robots (stand-in firmware, `--speed max`), {meta['minutes']:g} simulated minutes a "
            f"trial, seeds {meta['seeds_text']}; each prediction on the trial's own plan and seed, with the field reading "
            f"{meta['profile']} as measured now ({meta.get('reading', 'every field effect')}), {meta['prediction_runs']} "
            "simulated hours (trials.csv keeps the prediction each trial made when it ran). Tags an hour. "
            "The ratio is the field's mean over the prediction's, with Fieller's interval for paired means.")


def parse_ints(text: str) -> list[int]:
    out = []
    for part in str(text).split(","):
        part = part.strip()
        if ":" in part:
            lo, hi = part.split(":", 1)
            out.extend(range(int(lo), int(hi) + 1))
        elif part:
            out.append(int(part))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", default="1,3,6")
    ap.add_argument("--distributions", default="clustered,powerlaw,random")
    ap.add_argument("--seeds", default="1:5")
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--profile", default="iant-2015")
    ap.add_argument("--prediction-runs", type=int, default=100)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--ablation-robots", default="6", help="robot counts of the ablation (none: no ablation)")
    ap.add_argument("--work", type=Path, default=ROOT / "runs" / "field-vs-sim")
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "field-vs-sim")
    ap.add_argument("--readme", action="store_true", help="write the tables into README.md")
    ap.add_argument("--render", action="store_true", help="the report again from --out's CSVs, running nothing")
    a = ap.parse_args(argv)
    try:
        a.robots = parse_ints(a.robots)
        a.seeds = parse_ints(a.seeds)
        a.ablation_robots = [] if a.ablation_robots == "none" else parse_ints(a.ablation_robots)
    except ValueError:
        print("error: --robots, --seeds and --ablation-robots are integers, ranges A:B, joined by commas", file=sys.stderr)
        return 2
    a.distributions = [d.strip() for d in a.distributions.split(",") if d.strip()]
    try:
        if a.render:
            meta = json.loads((a.out / "run.json").read_text())
            trials = read_csv(a.out / "trials.csv")
            sim_path = a.out / "sim-ablation.csv"
            sim_rows = read_csv(sim_path) if sim_path.exists() else []
            report(a.out, trials, sim_rows, meta, a.readme)
            return 0
        t0 = time.monotonic()
        loads = [os.getloadavg()[0]]
        specs = specs_for(a)
        done = a.work / "trials"
        before = [s.folder for s in specs if (done / s.folder / "trial.json").is_file()]
        previous = json.loads((a.out / "run.json").read_text()) if (a.out / "run.json").is_file() else {}
        trials = predict_trials(a, run_trials(a, specs))
        loads.append(os.getloadavg()[0])
        sim_rows = sim_ablation(a, trials) if a.ablation_robots else []
        loads.append(os.getloadavg()[0])
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                                text=True).stdout.strip() or "unknown"
        meta = {"profile": a.profile, "minutes": a.minutes, "prediction_runs": a.prediction_runs,
                "robots": a.robots, "distributions": a.distributions, "seeds": a.seeds,
                "seeds_text": f"{min(a.seeds)}–{max(a.seeds)}" if a.seeds == list(range(min(a.seeds), max(a.seeds) + 1))
                else ",".join(map(str, a.seeds)),
                "ablation_robots": a.ablation_robots, "commit": commit,
                "reading": reading_words(a.profile),
                # the commit that ran the trials: an earlier call's when every trial was there before
                "trials_commit": (previous.get("trials_commit") or previous.get("commit") or commit)
                if len(before) == len(specs) else commit, "cores": os.cpu_count(),
                "load": f"{min(loads):.1f}–{max(loads):.1f}", "wall_h": (time.monotonic() - t0) / 3600.0,
                "command": "python bench/field_vs_sim.py " + " ".join(sys.argv[1:] if argv is None else argv)}
        meta["about"] = about(meta)
        a.out.mkdir(parents=True, exist_ok=True)
        write_json_atomic(a.out / "run.json", meta)
        report(a.out, trials, sim_rows, meta, a.readme)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except (OSError, json.JSONDecodeError, KeyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
