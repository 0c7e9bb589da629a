"""The paper's loop on the virtual iAnt, end to end: calibrate the virtual robots, fit their error
model, evolve a strategy for the fitted model with the simulator's field effects on, and compare it,
in the simulator and in paired virtual field trials, with the `iant` strategy (the committed
firmware/default_strategy.json) and with a strategy the same GA evolved without error.

    .venv/bin/python tools/calibration_loop.py [--work runs/calibration-loop] [--out results/calibration]
        [--workers N] [--readme]

Every step is a documented `harvester` command (printed as it runs; the CLI's main, run in this
process), except the field trials,
which run as one batch on the project's executor (host.field.batch.run_batch: what `harvester
trial --virtual --seeds …` runs, here with the three strategies in one batch so that every
worker stays busy). A step whose output exists is not run again, so an interrupted loop goes on
where it stopped (an interrupted evolution with `evolve --resume`, the batch by its own resume);
a step whose existing output was made with other settings is refused in one line. The small
outputs (the fitted model and its figure, the observations, the strategies, their headers, the
simulator's per-hour tables, the trial table, loop.json, the summary and its figure) go to
--out; the trial folders (databases) and the evolutions stay in --work. --readme writes the
README's loop block from --out's loop.json (with no run: `--readme --report-only`).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run as a file: this checkout's packages
    sys.path.insert(0, str(ROOT))

from harvester_common.errors import UserError
from sim.field_effects import make_field_effects

IANT_STRATEGY = ROOT / "firmware" / "default_strategy.json"
# The three strategies, in the order of every table: the loop's own, then the two it is compared with.
NAMES = ("fitted", "no-error", "iant")
WORDS = {"fitted": "evolved for the fitted model, field effects on",
         "no-error": "evolved without error, field effects off",
         "iant": "`iant` (firmware/default_strategy.json)"}
PAIRS = (("fitted", "iant"), ("fitted", "no-error"))
LAYING_C = (1, 2, 3, 4)  # c = 1 + the neighbours detected; the paper's Fig. 7 reads c ≤ 4
GENES = ("probability_switch_to_search", "probability_return_to_nest", "uninformed_search_variation",
         "rate_informed_search_decay", "rate_site_fidelity", "rate_laying_pheromone", "rate_pheromone_decay")
GENE_SYMBOLS = ("p_s", "p_r", "ω", "λ_id", "λ_sf", "λ_lp", "λ_pd")
README_NAME = "loop"  # the README's <!-- loop:begin --> … <!-- loop:end --> block


def rel(p) -> str:
    """A path as the README gives it (relative to the checkout) when it lies inside it."""
    return str(p).replace(str(ROOT) + "/", "")


def run(argv: list, log: list[str], done: bool = False) -> str:
    """Runs a step, or (done) only records it: its output exists from an earlier run."""
    argv = [rel(a) for a in argv]  # paths as the README gives them (cwd: ROOT)
    line = "harvester " + " ".join(argv)
    log.append(line)
    if done:
        print(line + "  (done before)", flush=True)
        return ""
    print(line, flush=True)
    t = time.monotonic()
    code, stdout, stderr = harvester(argv)
    if code != 0:
        sys.stderr.write(stderr)
        raise UserError(f"step failed (exit {code}): {line}")
    print(f"  ({time.monotonic() - t:.0f} s)", flush=True)
    return stdout


def harvester(argv: list[str]) -> tuple[int, str, str]:
    """`harvester ARGV` from the checkout, in this process: the CLI's own main (sim.cli.main, what
    `python -m sim.cli` runs) through sim.in_process.run_here, what it prints captured; (status,
    out, err). In this process rather than a new interpreter for each step, which would import
    numpy, numba, scipy and matplotlib again (a second or two a step). An unexpected error is a
    failed step with its traceback, as the step's own process would end."""
    import traceback

    from sim import cli
    from sim.in_process import run_here

    def main(args):
        try:
            return cli.main(args)
        except Exception:  # noqa: BLE001 - reported as the step's failure, with its traceback
            traceback.print_exc()
            return 1

    proc = run_here(main, [str(a) for a in argv], ROOT, argv0=cli.__file__)
    return proc.returncode, proc.stdout, proc.stderr


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise UserError(f"{path}: cannot read ({exc}); remove its folder to run that step again") from None


def _refuse(folder: Path, what: str) -> None:
    raise UserError(f"{rel(folder)}: made with {what}; remove it (or give another --work) to run that step again")


# ----------------------------------------------------------------------------- the steps

def calibrate(a, work: Path, out: Path, log: list[str]) -> Path:
    """The calibration trial of the virtual robots and `errormodel fit`: the fitted model's path."""
    cal = work / "calibration-trial"
    done = (cal / "calibration" / "travel.csv").exists() and (cal / "trial.json").exists()
    if done:
        rec = _read_json(cal / "trial.json")
        got = (rec.get("robots"), rec.get("minutes"), rec.get("seed"), (rec.get("robot_profile") or {}).get("name"))
        want = (a.calibration_robots, float(a.calibration_minutes), 1, a.profile)
        if got != want:
            _refuse(cal, f"robots, minutes, seed, profile {got}, not {want}")
    else:
        shutil.rmtree(cal, ignore_errors=True)
    run(["trial", "--virtual", "--calibration", "--robots", a.calibration_robots,
         "--calibration-rounds", a.calibration_rounds, "--minutes", f"{a.calibration_minutes:g}",
         "--distribution", "powerlaw", "--seed", 1, "--robot-profile", a.profile, "--prediction-runs", 1,
         "--out", cal], log, done)
    model = out / "robot.toml"
    run(["errormodel", "fit", cal, "-o", model], log)
    obs = out / "observations"
    obs.mkdir(exist_ok=True)
    for f in sorted((cal / "calibration").glob("*.csv")):
        shutil.copy(f, obs / f.name)
    return model


def _check_evolution(evo: Path, a, error_sha: str | None, error_name: str | None, effects: str | None) -> None:
    """An evolution in --work (finished or not) was started with the settings asked for (its error
    model too, unless error_name is None: not known before the fit)."""
    cfg = _read_json(evo / "config.json")
    ga, world = cfg.get("ga") or {}, cfg.get("world") or {}
    fe = world.get("field_effects") or {}
    got = {"population": ga.get("population"), "generations": ga.get("generations"),
           "evaluations": ga.get("evaluations"), "seed": ga.get("seed"), "robots": world.get("robots"),
           "distribution": world.get("distribution"),
           "error": (world.get("error_model") or {}).get("sha256") or world.get("error"),
           "field effects": fe.get("effects"), "field preset": fe.get("preset")}
    want = {"population": a.population, "generations": a.generations, "evaluations": a.evaluations,
            "seed": a.seed, "robots": a.robots, "distribution": a.distribution, "error": error_sha or error_name,
            "field effects": effects, "field preset": a.field_preset if effects else None}
    if error_name is None:
        del want["error"]
    for key, value in want.items():
        if got[key] != value:
            _refuse(evo, f"{key} {got[key]}, not {value}")


def _effects(field: list) -> str | None:
    """The field effects an evolution's options ask for, as its config.json records them."""
    effects = field[field.index("--field-effects") + 1] if "--field-effects" in field else None
    return None if effects == "none" else effects  # config.json records no field effects as none


def check_evolutions(a, work: Path, fields: dict[str, list]) -> None:
    """Before any step runs (the calibration's fit alone takes seconds): an evolution already in
    --work made with other settings is refused, as evolve() would refuse it after the fit. The
    fitted model's hash waits for the fit."""
    for name, field in fields.items():
        evo = work / f"evolve-{name}"
        if (evo / "config.json").exists():
            _check_evolution(evo, a, None, None if name == "fitted" else "none", _effects(field))


def evolve(a, name: str, error: Path | str, field: list, work: Path, log: list[str]) -> Path:
    """One evolution (the same GA and seed for every one); its strategy.json."""
    import hashlib

    evo = work / f"evolve-{name}"
    sha = hashlib.sha256(Path(error).read_bytes()).hexdigest() if isinstance(error, Path) else None
    effects = _effects(field)
    workers = ["--workers", a.workers] if a.workers else []
    argv = ["evolve", "--distribution", a.distribution, "--robots", a.robots, "--error", error, *field,
            "--population", a.population, "--generations", a.generations, "--evaluations", a.evaluations,
            "--seed", a.seed, "--out", evo, *workers]
    if (evo / "config.json").exists():
        _check_evolution(evo, a, sha, str(error), effects)
        if (evo / "strategy.json").exists():
            run(argv, log, done=True)
        else:  # interrupted: the run goes on from its checkpoint with its own settings (checked above)
            log.append("harvester " + " ".join(rel(x) for x in argv))
            run(["evolve", "--resume", "--out", evo, *workers], [])
    else:
        shutil.rmtree(evo, ignore_errors=True)
        run(argv, log)
    return evo / "strategy.json"


def simulate(a, paths: dict[str, Path], error, field: list, csv_path: Path, png: Path, log: list[str]) -> str:
    """The simulator's view: every strategy on the same --sim-runs hours (compare, fitted first)."""
    workers = ["--workers", a.workers] if a.workers else []
    text = run(["compare", *(paths[n] for n in NAMES), "--distribution", a.distribution, "--robots", a.robots,
                "--error", error, *field, "--runs", a.sim_runs, "--seed", a.seed, "--csv", csv_path, "-o", png,
                *workers], log)
    return "\n".join(rel(line) for line in text.splitlines() if not line.startswith("wrote"))


def field_trials(a, paths: dict[str, Path], work: Path, out: Path, log: list[str]) -> list[dict]:
    """The paired virtual field trials, one batch: every strategy on the plans and seeds 1…--trials."""
    from host.field.batch import TrialSpec, run_batch, summary
    from sim.executors import open_executor
    from sim.progress import bar

    folder = work / "trials"
    seeds = list(range(1, a.trials + 1))
    specs = [TrialSpec(seed=s, robots=a.robots, minutes=float(a.trial_minutes), distribution=a.distribution,
                       strategy=str(paths[n]), robot_profile=a.profile, firmware="standin", speed=None,
                       prediction_runs=1, name=f"{n}-{s}") for n in NAMES for s in seeds]
    log.append(f"# the field trials: one batch of {len(specs)} (host.field.batch.run_batch, {rel(folder)}/NAME-SEED), "
               "the same trials as, for each strategy S,")
    for n in NAMES:
        log.append(f"harvester trial --virtual --robots {a.robots} --distribution {a.distribution} "
                   f"--seeds 1:{a.trials} --minutes {a.trial_minutes:g} --strategy {rel(paths[n])} --robot-profile "
                   f"{a.profile} --firmware standin --speed max --prediction-runs 1"
                   + (f" --workers {a.workers}" if a.workers else "") + f" --out {rel(work)}/trials-{n}")
    print(f"field trials: {len(specs)} in {rel(folder)} ({a.workers or 'all'} workers)", flush=True)
    t = time.monotonic()
    with open_executor(a.workers) as executor, bar(len(specs), "trials", unit="trial") as progress:
        rows = run_batch(specs, folder, executor, progress=progress.update)
    print(f"  {summary(rows)} ({time.monotonic() - t:.0f} s)", flush=True)
    failed = [r["trial"] for r in rows if r["status"] == "failed"]
    if failed:
        raise UserError(f"{len(failed)} field trial(s) failed ({', '.join(failed[:5])}): see "
                        f"{rel(folder)}/.partial/NAME/console.log; run the loop again to retry them")
    shutil.copy(folder / "trials.csv", out / "trials-batch.csv")
    table = []
    for s in seeds:
        row: dict = {"seed": s}
        for n in NAMES:
            r = next(r for r in rows if r["trial"] == f"{n}-{s}")
            rec = _read_json(folder / r["trial"] / "trial.json")
            row[n] = rec["collected"]
            row[f"{n}_pheromones_laid"] = rec.get("pheromones_laid")
            row[f"{n}_complete"] = bool(rec.get("complete", True))
        table.append(row)
    return table


# ----------------------------------------------------------------------------- the numbers

def paired(b, a) -> dict:
    """b − a pair by pair: sim.compare's paired difference (mean, 95 % CI, paired t) and the wins."""
    import numpy as np

    from sim.compare import paired_difference

    b, a = np.asarray(b, float), np.asarray(a, float)
    d = paired_difference(b, a)
    return {"n": d.n, "mean": d.mean, "low": d.low, "high": d.high, "t": d.t, "df": d.df, "p": d.p,
            "wins": int((b > a).sum()), "ties": int((b == a).sum()), "losses": int((b < a).sum())}


def mean_sd(x) -> dict:
    import numpy as np

    from sim.compare import mean_ci

    x = np.asarray(x, float)
    m, sd, lo, hi = mean_ci(x)
    return {"mean": m, "sd": sd, "low": lo, "high": hi}


def read_simulated(path: Path) -> dict[str, dict[str, list[float]]]:
    """compare's --csv, per strategy in the order given (fitted, no-error, iant): per-hour columns."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    order: list[str] = []
    for r in rows:
        if r["strategy"] not in order:
            order.append(r["strategy"])
    if len(order) != len(NAMES):
        raise UserError(f"{path}: {len(order)} strategies, not {len(NAMES)}")
    out = {}
    for name, label in zip(NAMES, order):
        mine = sorted((r for r in rows if r["strategy"] == label), key=lambda r: int(r["run"]))
        out[name] = {k: [float(r[k]) for r in mine] for k in ("collected", "pheromones_laid")}
    return out


def same_model(a: Path, b: Path) -> bool:
    """Two error-model files give the same simulator model (their fields above [fit])."""
    from sim.errormodel import get_error_model

    x, y = get_error_model(str(a)), get_error_model(str(b))
    return x.as_array().tolist() == y.as_array().tolist()


def analyse(a, rows: list[dict], strategies: dict, simulated: dict, model: Path, reading_model: Path,
            texts: dict) -> dict:
    """Everything the summary and the README say, as numbers (written as loop.json)."""
    from sim.experiments.pheromone_findings import laying_probability

    field = {n: [r[n] for r in rows] for n in NAMES}
    laid = {n: [r[f"{n}_pheromones_laid"] for r in rows] for n in NAMES}
    data = {
        "conditions": {"profile": a.profile, "robots": a.robots, "distribution": a.distribution,
                       "trials": a.trials, "trial_minutes": a.trial_minutes, "sim_runs": a.sim_runs,
                       "seed": a.seed, "calibration_robots": a.calibration_robots,
                       "calibration_minutes": a.calibration_minutes, "calibration_rounds": a.calibration_rounds,
                       "field_preset": a.field_preset, "model": rel(model),
                       "ga": {"population": a.population, "generations": a.generations,
                              "evaluations": a.evaluations, "seed": a.seed},
                       "fitted_is_field_reading_model": same_model(model, reading_model) if reading_model.is_file()
                       else None,
                       "incomplete_trials": [f"{n}-{r['seed']}" for r in rows for n in NAMES
                                             if not r[f"{n}_complete"]],
                       # what "every field effect" was for this run: the code's effects and its commit
                       "field_effects": list(make_field_effects("all", a.field_preset).effects),
                       "commit": code_commit()},
        "strategies": {}, "field": {}, "simulated": {},
    }
    for n in NAMES:
        s = strategies[n]
        lam = s["parameters"]["rate_laying_pheromone"]
        total_laid = sum(x for x in laid[n] if x is not None)
        data["strategies"][n] = {
            "hash": s["hash"], "parameters": s["parameters"], "conditions": s.get("conditions", {}),
            "laying_chance": {str(c): laying_probability(lam, c) for c in LAYING_C},
            "field": mean_sd(field[n]),
            "field_laid_per_tag": total_laid / sum(field[n]) if sum(field[n]) else None,
            "simulated": {w: mean_sd(simulated[w][n]["collected"]) for w in simulated},
            "simulated_laid_per_tag": {w: (sum(simulated[w][n]["pheromones_laid"]) / sum(simulated[w][n]["collected"])
                                           if sum(simulated[w][n]["collected"]) else None) for w in simulated},
        }
    for x, y in PAIRS:
        key = f"{x} - {y}"
        data["field"][key] = paired(field[x], field[y])
        data["simulated"][key] = {w: paired(simulated[w][x]["collected"], simulated[w][y]["collected"])
                                  for w in simulated}
    data["texts"] = texts
    return data


# ----------------------------------------------------------------------------- the words

def num(x, digits: int = 1, sign: bool = False) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n/a"
    if isinstance(x, float) and math.isinf(x):
        return "+∞" if x > 0 else "−∞"
    return f"{x:+.{digits}f}" if sign else f"{x:.{digits}f}"


def pval(p) -> str:
    if p is None or math.isnan(p):
        return "n/a"
    return f"{p:.2g}" if p >= 0.001 else f"{p:.1e}"


def difference_words(d: dict, unit: str = "tags") -> str:
    return (f"{num(d['mean'], sign=True)} {unit}, 95 % CI [{num(d['low'], sign=True)}, {num(d['high'], sign=True)}], "
            f"paired t({d['df']}) = {num(d['t'], 2)}, p = {pval(d['p'])}")


def verdict(d: dict) -> str:
    if d["p"] is None or math.isnan(d["p"]) or d["p"] >= 0.05:
        return "no significant difference"
    return "more" if d["mean"] > 0 else "fewer"


def _world_names(data: dict) -> dict[str, str]:
    c = data["conditions"]
    return {"fitted": f"the fitted model, every field effect ({c['field_preset']})", "iant": "`iant`, no field effect"}


def options_words(data: dict) -> str:
    c = data["conditions"]
    same = c["fitted_is_field_reading_model"]
    tail = ("" if same is None else
            f" The fitted model is {'the same model as' if same else 'not the same model as'} the field reading's "
            f"(`results/field-effects/{c['profile']}/{c['profile']}-fitted.toml`, fitted from the profile's own "
            f"calibration), so {'this world is' if same else 'this world differs from'} `--field-reading {c['profile']}`.")
    return (f"The fitted strategy was evolved, and the simulator's first view runs, with `--error "
            f"{c['model']} --field-effects all --field-preset {c['field_preset']}`: this "
            f"calibration's fitted model as the error, every field effect with the values of "
            f"`results/field-effects/{c['field_preset']}/measured.json` (`--field-reading` takes its profile's own "
            f"fitted model and cannot be given with `--error`).{tail}" + effects_words(c))


def effects_words(c: dict) -> str:
    """Which effects "every field effect" named when the loop ran (the preset is measured again at times)."""
    if not c.get("field_effects"):
        return ""
    return (f" Every field effect was, for this run, {', '.join(c['field_effects'])}"
            + (f" (the code at commit {c['commit']})" if c.get("commit") else "") + ".")


def code_commit() -> str | None:
    res = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=False)
    return res.stdout.strip() or None


def laying_words(data: dict) -> str:
    s = data["strategies"]
    parts = []
    for n in NAMES:
        ch = s[n]["laying_chance"]
        parts.append(f"{n} (λ_lp {s[n]['parameters']['rate_laying_pheromone']:.3g}): "
                     + ", ".join(f"{ch[str(c)]:.2f} at c = {c}" for c in LAYING_C))
    return ("A robot lays a pheromone after a find of density c (1 + the neighbours it detected) when "
            "Pois(c, λ_lp) > U(0, 1), Pois the lower-tail Poisson CDF (spec §2.6, `harvester_common.rules."
            "lays_pheromone`); Pois(c, λ) falls as λ grows, so a smaller λ_lp lays more pheromones. The chance, "
            "from that rule: " + "; ".join(parts) + ".")


def summary_md(data: dict) -> str:
    c, s = data["conditions"], data["strategies"]
    n = c["trials"]
    sim_words = _world_names(data)
    lines = ["# The loop on the virtual iAnt", "",
             f"{n} paired virtual field trials ({c['distribution']}, {c['robots']} `{c['profile']}` robots, "
             f"{c['trial_minutes']:g} simulated minutes"
             + (", the hour the strategies were evolved for" if c["trial_minutes"] == 60
                else "; the strategies were evolved for an hour") + "; "
             f"stand-in firmware, `--speed max`; plan and seed 1…{n}, the same for every strategy).", "",
             options_words(data), "",
             "| strategy | hash | field: mean collected (sd) | simulator, " + sim_words["fitted"]
             + ": mean [95 % CI] | simulator, " + sim_words["iant"] + ": mean [95 % CI] |",
             "|---|---|---|---|---|"]
    for name in NAMES:
        x = s[name]
        lines.append(f"| {WORDS[name]} | {x['hash']} | {num(x['field']['mean'])} ({num(x['field']['sd'])}) | "
                     + " | ".join(f"{num(x['simulated'][w]['mean'])} [{num(x['simulated'][w]['low'])}, "
                                  f"{num(x['simulated'][w]['high'])}]" for w in ("fitted", "iant")) + " |")
    lines += ["", "Paired differences (strategy − strategy, pair by pair; Student's t on the pairs):", "",
              "| pair | field (" + f"{n} trials) | wins / ties / losses | simulator, " + sim_words["fitted"]
              + f" ({c['sim_runs']} hours) | simulator, " + sim_words["iant"] + " |", "|---|---|---|---|---|"]
    for x, y in PAIRS:
        key = f"{x} - {y}"
        f, sm = data["field"][key], data["simulated"][key]
        lines.append(f"| {x} − {y} | {difference_words(f)} | {f['wins']} / {f['ties']} / {f['losses']} | "
                     f"{difference_words(sm['fitted'])} | {difference_words(sm['iant'])} |")
    lines += ["", laying_words(data), "",
              "Pheromones laid per tag collected: "
              + "; ".join(f"{name} {num(s[name]['field_laid_per_tag'], 2)} in the field, "
                          f"{num(s[name]['simulated_laid_per_tag']['fitted'], 2)} in the simulator "
                          f"(fitted model, field effects)" for name in NAMES) + ".", "",
              "| strategy | " + " | ".join(GENE_SYMBOLS) + " |", "|---|" + "---|" * len(GENES)]
    for name in NAMES:
        p = s[name]["parameters"]
        lines.append(f"| {name} | " + " | ".join(f"{p[g]:.3g}" for g in GENES) + " |")
    ga = c["ga"]
    iant_c = s["iant"]["conditions"]
    same_ga = (iant_c.get("population"), iant_c.get("generations"), iant_c.get("evaluations_per_generation")) == \
        (ga["population"], ga["generations"], ga["evaluations"])
    lines += ["",
              f"GA: population {ga['population']}, {ga['generations']} generations, {ga['evaluations']} evaluations, "
              f"seed {ga['seed']} for both evolutions here "
              + ("(the paper's GA)" if (ga["population"], ga["generations"], ga["evaluations"]) == (100, 100, 8)
                 else "(reduced from the paper's 100 × 100 × 8)")
              + f"; the `iant` strategy is the committed one (population {iant_c.get('population')}, "
              f"{iant_c.get('generations')} generations, {iant_c.get('evaluations_per_generation')} evaluations, "
              f"seed 1, error `iant`)" + ("." if same_ga else ": another GA size than the two evolved here."),
              "", (f"Calibration: {c['calibration_robots']} robots, at most {c['calibration_rounds']} rounds each, "
                   f"{c['calibration_minutes']:g} simulated minutes, powerlaw plan, seed 1 (`robot.toml`, "
                   "`robot.png`, `observations/`).")]
    if c["incomplete_trials"]:
        lines += ["", "Incomplete trials (records that never reached the nest; their counts are the nest's): "
                  + ", ".join(c["incomplete_trials"]) + "."]
    lines += ["", "The simulator's output:", "", "```", "under " + sim_words["fitted"] + ":",
              data["texts"]["fitted"], "", "under " + sim_words["iant"] + ":", data["texts"]["iant"], "```", "",
              ("Files: `trials.csv` (collected and pheromones laid per trial), `trials-batch.csv` (the batch's "
               "table), `simulated-fitted.csv` and `simulated-iant.csv` (compare's per-hour tables), `loop.json` "
               "(every number here), `loop.png`."), "", "Commands:", "", "```sh", *data["log"], "```", ""]
    return "\n".join(lines)


def readme_block(data: dict) -> str:
    c, s = data["conditions"], data["strategies"]
    n = c["trials"]
    sim_words = _world_names(data)
    lines = [f"Measured on `{c['profile']}` robots: {n} paired virtual trials of {c['trial_minutes']:g} simulated "
             f"minutes ({c['distribution']}, {c['robots']} robots, stand-in firmware, `--speed max`), the simulator's "
             f"{c['sim_runs']} paired hours; GA {c['ga']['population']} × {c['ga']['generations']} × "
             f"{c['ga']['evaluations']}, seed {c['ga']['seed']}. " + options_words(data), "",
             "| strategy (hash) | " + " | ".join(GENE_SYMBOLS) + " | Pois(1, λ_lp) | Pois(4, λ_lp) | simulator, "
             + sim_words["fitted"] + " | simulator, " + sim_words["iant"] + f" | virtual field, {c['trial_minutes']:g} "
             "min |", "|---|" + "---|" * (len(GENES) + 5)]
    for name in NAMES:
        x = s[name]
        p = x["parameters"]
        lines.append(f"| {WORDS[name]} ({x['hash']}) | " + " | ".join(f"{p[g]:.3g}" for g in GENES)
                     + f" | {x['laying_chance']['1']:.2f} | {x['laying_chance']['4']:.2f} | "
                     + " | ".join(f"{num(x['simulated'][w]['mean'])} [{num(x['simulated'][w]['low'])}, "
                                  f"{num(x['simulated'][w]['high'])}]" for w in ("fitted", "iant"))
                     + f" | {num(x['field']['mean'])} ± {num(x['field']['sd'])} |")
    lines += ["", "(simulator: mean tags an hour with its 95 % CI; virtual field: mean ± sd over the trials.)", ""]
    for x, y in PAIRS:
        key = f"{x} - {y}"
        f, sm = data["field"][key], data["simulated"][key]
        lines.append(f"- **{x} − {y}**, in the virtual field: {difference_words(f)} (won {f['wins']} of {f['n']} "
                     f"pairs; {verdict(f)}). In the simulator, {sim_words['fitted']}: {difference_words(sm['fitted'])}; "
                     f"under {sim_words['iant']}: {difference_words(sm['iant'])}.")
    lines += ["", laying_words(data), "",
              ("Reproduce: `.venv/bin/python tools/calibration_loop.py --readme` (`results/calibration/summary.md` "
               "lists every command it ran).")]
    return "\n".join(lines)


def write_readme(block: str, readme: Path) -> None:
    from harvester_common.storage import replace_marked_block

    replace_marked_block(readme, README_NAME, block)


def figure(data: dict, rows: list[dict], path: Path) -> None:
    import matplotlib  # heavy: only when the loop writes its figure
    import numpy as np

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = data["conditions"]
    seeds = np.array([r["seed"] for r in rows])
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    for name, marker in zip(NAMES, "os^"):
        ax[0].plot(seeds, [r[name] for r in rows], marker + "-", label=WORDS[name].replace("`", ""))
    ax[0].set_xlabel("plan and seed")
    ax[0].set_ylabel(f"tags collected in {c['trial_minutes']:g} min")
    ax[0].legend(fontsize=7)
    width = 0.38
    for k, ((x, y), colour) in enumerate(zip(PAIRS, ("tab:blue", "tab:orange"))):
        d = np.array([r[x] - r[y] for r in rows], float)
        st = data["field"][f"{x} - {y}"]
        pos = seeds + (k - 0.5) * width
        ax[1].bar(pos, d, width, color=colour, alpha=0.7,
                  label=f"{x} − {y}: {num(st['mean'], sign=True)} [{num(st['low'], sign=True)}, "
                        f"{num(st['high'], sign=True)}]")
        ax[1].axhline(st["mean"], color=colour, lw=1)
        if all(math.isfinite(v) for v in (st["low"], st["high"])):
            ax[1].axhspan(st["low"], st["high"], color=colour, alpha=0.12)
    ax[1].axhline(0, color="k", lw=0.8)
    for axis in ax:
        axis.set_xticks(seeds)
    ax[1].set_xlabel("plan and seed")
    ax[1].set_ylabel("paired difference (tags)")
    ax[1].legend(fontsize=7)
    fig.suptitle(f"virtual {c['robots']}-robot trials ({c['profile']}): the strategy evolved for the fitted model "
                 "with field effects against `iant` and against the one evolved without error", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def write_trials(rows: list[dict], path: Path) -> None:
    from harvester_common.storage import write_text_atomic

    cols = ["seed", *NAMES, *(f"{n}_pheromones_laid" for n in NAMES)]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n", extrasaction="ignore")
    w.writeheader()
    w.writerows(rows)
    write_text_atomic(path, buf.getvalue())


# ----------------------------------------------------------------------------- main

def parse(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=ROOT / "runs" / "calibration-loop",
                    help="the evolutions and the trials' folders (default runs/calibration-loop)")
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "calibration",
                    help="the small outputs (default results/calibration)")
    ap.add_argument("--profile", default="iant-2015", help="the virtual robots' profile (default iant-2015)")
    ap.add_argument("--field-preset", default="iant-2015",
                    help="the field effects' measured values (default iant-2015)")
    ap.add_argument("--robots", type=int, default=6, help="robots in the GA, the simulator and the trials (default 6)")
    ap.add_argument("--calibration-robots", type=int, default=6)
    ap.add_argument("--calibration-rounds", type=int, default=20)
    ap.add_argument("--calibration-minutes", type=float, default=60.0)
    ap.add_argument("--trials", type=int, default=10, help="paired trials per strategy (plans and seeds 1…N)")
    ap.add_argument("--trial-minutes", type=float, default=60.0,
                    help="simulated minutes a trial (default 60: the hour the strategies were evolved for)")
    ap.add_argument("--sim-runs", type=int, default=100, help="the simulator's paired hours (default 100)")
    ap.add_argument("--population", type=int, default=100)
    ap.add_argument("--generations", type=int, default=100)
    ap.add_argument("--evaluations", type=int, default=8)
    ap.add_argument("--seed", type=int, default=1, help="the GA's and the simulator's seed (default 1)")
    ap.add_argument("--distribution", default="clustered")
    ap.add_argument("--iant-strategy", type=Path, default=IANT_STRATEGY,
                    help="the `iant` strategy (default firmware/default_strategy.json)")
    ap.add_argument("--workers", type=int, default=None,
                    help="workers of the evolutions, the simulator and the trials' batch (default: all cores)")
    ap.add_argument("--readme", action="store_true", help="write README.md's loop block from --out/loop.json")
    ap.add_argument("--report-only", action="store_true",
                    help="run nothing: rewrite summary.md, loop.png (and with --readme the README) from loop.json")
    a = ap.parse_args(argv)
    from harvester_common.bounds import MAX_SEED

    for name, lo, hi in (("robots", 1, 64), ("calibration_robots", 1, 64), ("calibration_rounds", 1, 1000),
                         ("trials", 2, 1000), ("sim_runs", 2, 100_000), ("population", 2, 10_000),
                         ("generations", 1, 10_000), ("evaluations", 1, 1000), ("seed", 0, MAX_SEED),
                         ("workers", 1, 1024)):
        v = getattr(a, name)
        if v is not None and not lo <= v <= hi:
            ap.error(f"--{name.replace('_', '-')} must be {lo}…{hi}, got {v}")
    for name in ("calibration_minutes", "trial_minutes"):
        v = getattr(a, name)
        if not (math.isfinite(v) and 0 < v <= 24 * 60):
            ap.error(f"--{name.replace('_', '-')} must be more than 0 and at most 1440, got {v}")
    return a


def loop(a) -> dict:
    from harvester_common.storage import write_json_atomic

    work, out = a.work.resolve(), a.out.resolve()
    work.mkdir(parents=True, exist_ok=True)
    out.mkdir(parents=True, exist_ok=True)
    log: list[str] = []
    if not a.iant_strategy.is_file():
        raise UserError(f"--iant-strategy {a.iant_strategy}: no such file")

    field = ["--field-effects", "all", "--field-preset", a.field_preset]
    check_evolutions(a, work, {"fitted": field, "no-error": ["--field-effects", "none"]})

    # 1. calibrate the virtual robots and fit their model
    model = calibrate(a, work, out, log)

    # 2. evolve for the fitted model with the field effects on, and without error with them off
    evolved = {"fitted": evolve(a, "fitted", model, field, work, log),
               "no-error": evolve(a, "no-error", "none", ["--field-effects", "none"], work, log)}
    paths = {}
    for name in NAMES:
        src = evolved.get(name, a.iant_strategy.resolve())
        paths[name] = out / f"strategy-{name}.json"
        if src.resolve() != paths[name].resolve():
            shutil.copy(src, paths[name])
        run(["header", paths[name], "-o", out / f"cpfa_params-{name}.h"], log)
    strategies = {n: _read_json(paths[n]) for n in NAMES}

    # 3. the simulator's view: every strategy on the same hours, under the fitted model with the
    # field effects and under iant without them
    texts, simulated = {}, {}
    for world, error, fx in (("fitted", model, field), ("iant", "iant", ["--field-effects", "none"])):
        csv_path = out / f"simulated-{world}.csv"
        texts[world] = simulate(a, paths, error, fx, csv_path, work / f"compare-{world}.png", log)
        simulated[world] = read_simulated(csv_path)

    # 4. the paired field trials, one batch
    rows = field_trials(a, paths, work, out, log)
    write_trials(rows, out / "trials.csv")

    data = analyse(a, rows, strategies, simulated, model,
                   ROOT / "results" / "field-effects" / a.profile / f"{a.profile}-fitted.toml", texts)
    data["log"] = log
    write_json_atomic(out / "loop.json", data)
    return data


def report(data: dict, out: Path, readme: bool) -> None:
    from harvester_common.storage import write_text_atomic

    rows = []
    with open(out / "trials.csv", newline="") as f:
        for r in csv.DictReader(f):
            rows.append({"seed": int(r["seed"]), **{n: int(r[n]) for n in NAMES}})
    write_text_atomic(out / "summary.md", summary_md(data))
    figure(data, rows, out / "loop.png")
    if readme:
        write_readme(readme_block(data), ROOT / "README.md")
        print("wrote README.md's loop block", flush=True)
    print((out / "summary.md").read_text())


def main(argv=None) -> int:
    a = parse(argv)
    try:
        if a.report_only:
            path = a.out / "loop.json"
            if not path.is_file():
                raise UserError(f"{path}: no loop.json; run the loop first")
            data = _read_json(path)
        else:
            data = loop(a)
        report(data, a.out.resolve(), a.readme)
    except UserError as exc:
        print(f"calibration_loop: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
