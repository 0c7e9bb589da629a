"""`harvester experiment field-tolerance`: the paper's physical result (its Fig. 6b) in the virtual field.

Per distribution, the best strategy evolved without error and the best evolved with the iAnt
error (the error-tolerance study's "best": the highest final GA fitness of the condition's
evolutions) are taken from an error-tolerance experiment's records, by default the committed
results/paper-error-tolerance. Each runs on N virtual field trials of 6 `iant-2015` robots for
60 minutes, the paper's physical experiment (spec §7). Both strategies run on the same N seeds,
so each pair of trials shares its floor and its robots' own draws. The trials are one batch of
host.field.batch on the project's executor, so the experiment resumes where it was stopped. The
report (host.field.tolerance_report) sets the tolerance (E2 − E1)/E1 and its tests beside the
paper's physical 14 % (clustered), 6.5 % (power law) and "not significant" (random).

    OUT/field-tolerance.json   the settings, the strategies taken (their source, unit, fitness,
                               hash and simulated hours) and every session that worked on it
    OUT/strategies/D-without-error.json, D-with-error.json   the strategies the trials run
    OUT/trials/                the batch: a folder per trial, batch.json, trials.csv
    OUT/records/trials.csv     one row per trial, all the report is made from (--render)
    OUT/report.md, OUT/tolerance.png

The description is field-tolerance.json, not experiment.json: the simulator's studies read that
name, and this study is not one of theirs.

Only the standard library and harvester_common are imported here at the top: the parser is built
from this module (`harvester --help` stays light).
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import io
import json
import os
import resource
import sys
import time
from dataclasses import asdict, dataclass, fields, replace
from datetime import datetime, timezone
from pathlib import Path

from harvester_common.bounds import MAX_SEED, MAX_TRIALS
from harvester_common.errors import UserError
from harvester_common.params import PARAMETERS, as_vector
from harvester_common.storage import write_json_atomic, write_text_atomic
from sim import __version__
from sim.experiments.commands import _describe_executor  # the simulator's studies' own words
from sim.experiments.commands import study_parsers
from sim.strategy import Strategy

from .batch import TrialSpec, check_specs, run_batch, summary

NAME = "field-tolerance"
FORMAT = 1
DESCRIPTION = "field-tolerance.json"
TRIALS_DIR = "trials"
RECORDS = Path("records") / "trials.csv"
DEFAULT_SOURCE = Path(__file__).resolve().parents[2] / "results" / "paper-error-tolerance"
PAPER_TRIALS = 5  # the paper runs the best strategy of each condition 5 times (spec §7)
# The two strategies of a distribution: (folder word, words in the report); E1 first.
ROLES = (("without-error", "evolved without error"), ("with-error", "evolved with error"))
PAPER_DISTRIBUTIONS = ("clustered", "powerlaw", "random")
RECORD_COLUMNS = ("distribution", "role", "evolved_error", "strategy", "seed", "trial", "robots", "minutes",
                  "collected", "per_hour", "prediction_mean", "prediction_sd", "prediction_runs", "lost", "status",
                  "wall_s", "trial_wall_s", "resumed", "error")


@dataclass(frozen=True)
class Settings:
    """What decides the experiment's result; every field is an option of the command."""
    trials: int = 5  # per distribution and strategy (the paper's count; then 10)
    minutes: float = 60.0
    robots: int = 6
    distributions: tuple[str, ...] = PAPER_DISTRIBUTIONS
    seed: int = 1  # the first trial's seed: the trials run on seed … seed + trials − 1
    robot_profile: str = "iant-2015"
    prediction_runs: int = 100  # the simulator's hours behind each trial's prediction

    @property
    def seeds(self) -> list[int]:
        return list(range(self.seed, self.seed + self.trials))

    def to_json(self) -> dict:
        d = asdict(self)
        d["distributions"] = list(self.distributions)
        return d

    @classmethod
    def from_json(cls, d: dict) -> "Settings":
        known = {f.name for f in fields(cls)}
        d = {k: v for k, v in d.items() if k in known}
        if "distributions" in d:
            d["distributions"] = tuple(d["distributions"])
        return cls(**d)


# command-line option (its dest) → Settings field; all default to None: "not given"
OPTIONS = ("trials", "minutes", "robots", "distributions", "seed", "robot_profile", "prediction_runs")


def given_settings(args) -> dict:
    given = {k: getattr(args, k) for k in OPTIONS if getattr(args, k, None) is not None}
    profile = given.get("robot_profile")
    if profile is not None and (profile.endswith(".toml") or "/" in profile):  # a file, wherever it is resumed from
        given["robot_profile"] = str(Path(profile).expanduser().resolve())
    return given


def check_settings(s: Settings) -> None:
    """Every setting in its range, with one line for the first problem, before anything is written:
    a probe trial of these settings is checked as the batch will check each trial."""
    if not 1 <= s.trials <= MAX_TRIALS:
        raise UserError(f"--trials must be 1…{MAX_TRIALS}, got {s.trials}")
    if not s.distributions:
        raise UserError("--distributions: name at least one")
    if len(set(s.distributions)) != len(s.distributions):
        raise UserError(f"--distributions {','.join(s.distributions)}: a distribution is named twice")
    for d in s.distributions:
        if d not in PAPER_DISTRIBUTIONS:
            raise UserError(f"--distributions: {d!r} is not one of the paper's ({', '.join(PAPER_DISTRIBUTIONS)})")
    total = 2 * s.trials * len(s.distributions)
    if total > MAX_TRIALS:
        raise UserError(f"{total} trials (2 strategies × {len(s.distributions)} distributions × {s.trials}): a batch "
                        f"takes at most {MAX_TRIALS}")
    if not 0 <= s.seed <= MAX_SEED - s.trials + 1:
        raise UserError(f"--seed {s.seed} with --trials {s.trials}: the last seed passes {MAX_SEED}")
    check_specs([TrialSpec(seed=s.seed, robots=s.robots, minutes=s.minutes, distribution=s.distributions[0],
                           robot_profile=s.robot_profile, prediction_runs=s.prediction_runs)])


# ----------------------------------------------------------------------------- the strategies

def strategy_file(distribution: str, role: str) -> Path:
    return Path("strategies") / f"{distribution}-{role}.json"


def best_strategies(source: Path, distributions) -> list[dict]:
    """Per distribution, the best final strategy evolved without error and the best evolved with
    error in the error-tolerance experiment `source` (its records alone, so a packed folder
    without units/ will do): the highest final GA fitness of the condition, ties to the lowest
    repeat (sim.experiments.tables.best_repeat, the study's own choice). Each entry carries the
    strategy file's content ("strategy") and the hours the source measured it with error."""
    # heavy: matplotlib and numba, the simulator's study of error tolerance
    from sim.experiments import records, report, tables
    from sim.experiments.error_tolerance import distribution_names, errors

    source = Path(source)
    try:
        data = report.read_experiment(source)
    except UserError as exc:
        raise UserError(f"--source: {exc}") from None
    if data["study"] != "error-tolerance":
        raise UserError(f"--source {source}: holds a {data['study']} experiment, not error-tolerance")
    s = report.settings_of(data, source)
    recs = records.load(source)
    available = distribution_names(s)
    out = []
    for d in distributions:
        if d not in available:
            raise UserError(f"--source {source}: has no strategies evolved for {d} (it has {', '.join(available)})")
        for (role, words), err in zip(ROLES, errors(s)):
            repeat = tables.best_repeat(recs.strategies, distribution=d, error=err)
            if repeat is None:
                raise UserError(f"--source {source}: its records hold no strategy of {d} {words}")
            row = next(r for r in recs.strategies
                       if r.get("distribution") == d and r.get("error") == err and r.get("repeat") == repeat)
            try:
                vector = as_vector({p.name: row[p.name] for p in PARAMETERS})
            except (KeyError, ValueError) as exc:
                raise UserError(f"--source {source}: the strategy of {row.get('unit')} is damaged ({exc})") from None
            conditions = {"distribution": d, "robots": row.get("robots", s.robots), "error": err,
                          "information": row.get("information", "on"), "evaluations_per_generation": s.evaluations,
                          "population": s.population, "generations": s.generations, "ticks": s.ticks}
            strategy = Strategy(vector, conditions, float(row["fitness"]), row.get("seed"),
                                data.get("harvester_version", "?"))
            if row.get("hash") is not None and strategy.hash != row["hash"]:
                raise UserError(f"--source {source}: the strategy of {row['unit']} has the hash {strategy.hash}, "
                                f"its record says {row['hash']} (damaged records)")
            hours = tables.best_hours(recs, distribution=d, error=err)
            out.append({"distribution": d, "role": role, "evolved_error": err, "unit": row["unit"],
                        "repeat": repeat, "fitness": float(row["fitness"]), "hash": strategy.hash,
                        "file": str(strategy_file(d, role)),
                        "simulated": {"error": s.error_name, "robots": s.robots, "hours": hours},
                        "strategy": {**strategy.to_json(),
                                     "source": {"experiment": str(source), "unit": row["unit"], "repeat": repeat,
                                                "chosen": "the highest final GA fitness of its condition"}}})
    return out


# ----------------------------------------------------------------------------- the trials

def trial_name(distribution: str, role: str, seed: int) -> str:
    return f"{distribution}-{role}-seed-{seed}"


def specs_of(out: Path, s: Settings) -> list:
    """Every trial, a pair at a time (seed by seed, each distribution, both strategies): an
    experiment stopped early holds whole pairs of its first seeds."""
    return [TrialSpec(seed=seed, robots=s.robots, minutes=s.minutes, distribution=d,
                      strategy=str(Path(out) / strategy_file(d, role)), robot_profile=s.robot_profile,
                      prediction_runs=s.prediction_runs, name=trial_name(d, role, seed))
            for seed in s.seeds for d in s.distributions for role, _ in ROLES]


def record_rows(data: dict, rows: list[dict]) -> list[dict]:
    """The batch's rows as the experiment's records: which distribution and strategy each is,
    and what it collected per hour."""
    s = Settings.from_json(data["settings"])
    taken = {(t["distribution"], t["role"]): t for t in data["strategies"]}
    names = {trial_name(d, role, seed): (d, role, seed)
             for seed in s.seeds for d in s.distributions for role, _ in ROLES}
    out = []
    for r in rows:
        d, role, seed = names[r["trial"]]
        per_hour = None if r["collected"] is None else round(r["collected"] * 60.0 / s.minutes, 6)
        out.append({"distribution": d, "role": role, "evolved_error": taken[(d, role)]["evolved_error"],
                    "strategy": r["strategy"], "seed": seed, "trial": r["trial"], "robots": r["robots"],
                    "minutes": r["minutes"], "collected": r["collected"], "per_hour": per_hour,
                    "prediction_mean": r["prediction_mean"], "prediction_sd": r["prediction_sd"],
                    "prediction_runs": r["prediction_runs"], "lost": r["lost"], "status": r["status"],
                    "wall_s": r["wall_s"], "trial_wall_s": r["trial_wall_s"], "resumed": r["resumed"],
                    "error": r["error"]})
    return out


def write_records(out: Path, rows: list[dict]) -> Path:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=RECORD_COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows({k: ("" if r.get(k) is None else r[k]) for k in RECORD_COLUMNS} for r in rows)
    path = Path(out) / RECORDS
    write_text_atomic(path, buf.getvalue())
    return path


def read_records(out: Path) -> list[dict]:
    """records/trials.csv, typed: what --render and the report read."""
    path = Path(out) / RECORDS
    ints = ("seed", "robots", "collected", "prediction_runs", "lost")
    floats = ("minutes", "per_hour", "prediction_mean", "prediction_sd", "wall_s", "trial_wall_s")
    try:
        with path.open(newline="") as f:
            reader = csv.DictReader(f)
            if reader.fieldnames is None or not set(RECORD_COLUMNS) <= set(reader.fieldnames):
                raise UserError(f"{path}: damaged (not the columns {', '.join(RECORD_COLUMNS)})")
            rows = []
            for raw in reader:
                r: dict = dict(raw)
                for k in ints:
                    r[k] = None if r[k] == "" else int(r[k])
                for k in floats:
                    r[k] = None if r[k] == "" else float(r[k])
                r["resumed"] = r["resumed"] == "True"
                r["error"] = r["error"] or None
                rows.append(r)
    except FileNotFoundError:
        raise UserError(f"{path}: missing (has the experiment run? run it again with --resume)") from None
    except (OSError, UnicodeDecodeError, ValueError, csv.Error) as exc:
        raise UserError(f"{path}: damaged ({exc})") from None
    return rows


# ----------------------------------------------------------------------------- the folder

def read_description(out: Path) -> dict:
    path = Path(out) / DESCRIPTION
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise UserError(f"{out}: not a field-tolerance experiment's folder (no {DESCRIPTION})") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UserError(f"{path}: damaged ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT or data.get("study") != NAME:
        raise UserError(f"{path}: not a {NAME} description of format {FORMAT}")
    try:
        Settings.from_json(data["settings"])
        for t in data["strategies"]:
            t["distribution"], t["role"], t["hash"]
    except (KeyError, TypeError) as exc:
        raise UserError(f"{path}: damaged ({exc!r})") from None
    return data


def write_description(out: Path, data: dict) -> None:
    write_json_atomic(Path(out) / DESCRIPTION, data)


def _show(value) -> str:
    return ",".join(map(str, value)) if isinstance(value, (list, tuple)) else f"{value:g}" \
        if isinstance(value, float) else str(value)


def _resumed_settings(data: dict, given: dict, source: Path | None) -> Settings:
    """The saved settings, which a resumed experiment keeps: a setting given that differs is
    refused, except --trials, which may grow (the first trials' seeds stay those of before)."""
    saved = Settings.from_json(data["settings"])
    for key, value in given.items():
        have = getattr(saved, key)
        if key == "trials":
            if value < have:
                raise UserError(f"--trials {value} is fewer than the experiment's {have}: a resumed experiment "
                                "keeps its trials (--render rewrites its report)")
            continue
        if have != value:
            raise UserError(f"--{key.replace('_', '-')} {_show(value)} differs from the experiment's {_show(have)}: "
                            "a resumed experiment keeps its own settings (only --trials may grow)")
    if source is not None:  # the same strategies, wherever the source now lies
        fresh = {(t["distribution"], t["role"]): t["hash"] for t in best_strategies(source, saved.distributions)}
        for t in data["strategies"]:
            if fresh.get((t["distribution"], t["role"])) != t["hash"]:
                words = dict(ROLES)[t["role"]]
                raise UserError(f"--source {source}: its best strategy of {t['distribution']} {words} is "
                                f"{fresh.get((t['distribution'], t['role']))}, the experiment's {t['hash']}: a "
                                "resumed experiment keeps its own strategies")
    return replace(saved, trials=given.get("trials", saved.trials))


def _children_cpu() -> float:
    """CPU seconds of the finished child processes (the trials' own processes, each waited for)."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _load() -> float | None:
    try:
        return round(os.getloadavg()[0], 2)
    except OSError:
        return None


def _provenance(source: Path) -> dict:
    """Where the strategies came from: the source's path and the SHA-256 of its strategies' record."""
    where = Path(source).resolve()
    try:  # a folder of this checkout by its path in the repository, the same on every machine
        where = where.relative_to(DEFAULT_SOURCE.parents[1])
    except ValueError:
        pass
    for name in ("strategies.jsonl", "strategies.jsonl.gz"):
        path = Path(source) / "records" / name
        if path.is_file():
            return {"path": str(where), "records": name, "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}
    return {"path": str(where)}


def run_field_tolerance(out: Path, given: dict | None = None, source: Path | None = None, resume: bool = False,
                        executor=None, executor_label: str = "in-process", log=print) -> Path | None:
    """Takes the strategies (a new experiment), runs every trial not finished yet, writes the
    records and the report. Returns report.md, or None when a trial failed (its row says why;
    --resume runs it again)."""
    from sim.progress import bar  # heavy: tqdm, for the bar

    out = Path(out)
    given = dict(given or {})
    if out.exists() and not out.is_dir():
        raise UserError(f"{out} exists and is not a folder")
    if resume:
        data = read_description(out)
        s = _resumed_settings(data, given, source)
        check_settings(s)
        data["settings"] = s.to_json()
    else:
        if out.exists() and any(out.iterdir()):
            raise UserError(f"{out} is not empty: use --resume to continue its experiment, or another --out")
        s = Settings.from_json({**Settings().to_json(), **given})
        check_settings(s)
        src = Path(source) if source is not None else DEFAULT_SOURCE
        taken = best_strategies(src, s.distributions)
        data = {"format": FORMAT, "study": NAME, "settings": s.to_json(), "given": {
                    k: list(v) if isinstance(v, tuple) else v for k, v in given.items()},
                "source": _provenance(src),
                "strategies": [{k: v for k, v in t.items() if k != "strategy"} for t in taken],
                "harvester_version": _version(), "sessions": []}
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UserError(f"--out {out}: cannot make the folder ({exc.strerror or exc})") from None
        for t in taken:
            write_json_atomic(out / t["file"], t["strategy"])
        write_description(out, data)  # last: its presence makes the folder an experiment's
    specs = specs_of(out, s)
    check_specs(specs)
    started_at = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M:%S")
    t0, cpu0, children0, load0 = time.perf_counter(), time.process_time(), _children_cpu(), _load()
    rows: list[dict] = []
    ran: list[dict] = []  # the trials this session ran, as each ends (an interrupted batch returns no rows)
    try:
        plural = "s" if len(s.distributions) != 1 else ""
        log(f"{NAME}: {len(specs)} trials ({len(s.distributions)} distribution{plural} × 2 strategies × {s.trials} "
            f"seeds, {s.robots} {s.robot_profile} robots, {s.minutes:g} min) in {out / TRIALS_DIR}, on {executor_label}")
        with bar(len(specs), "field trials", unit="trial") as progress:
            rows = run_batch(specs, out / TRIALS_DIR, executor, progress=progress.update, on_row=ran.append)
    finally:
        data["sessions"].append({
            "started": started_at, "seconds": round(time.perf_counter() - t0, 2),
            "cpu_seconds": round(time.process_time() - cpu0, 2),
            "cpu_seconds_trials": round(_children_cpu() - children0, 2),
            "trials_run": len(ran), "trials_skipped": sum(r["resumed"] for r in rows) if rows else None,
            "trials": len(specs), "executor": executor_label, "load_average": [load0, _load()],
            "command": " ".join(sys.argv[1:]) or None})
        write_description(out, data)
    write_records(out, record_rows(data, rows))
    log(summary(rows))
    if any(r["status"] == "failed" for r in rows):
        return None
    return _write_report(out, data, read_records(out))


def _write_report(out: Path, data: dict, rows: list[dict]) -> Path:
    # host.field.tolerance_report reads this module's settings (PAPER_TRIALS, ROLES, Settings), so it
    # is imported here, when the report is written, and not at the top, where each would import the other
    from .tolerance_report import write_report

    return write_report(out, data, rows)


def render_field_tolerance(out: Path, given: dict | None = None, source: Path | None = None) -> Path:
    """Rewrites report.md and the figure from field-tolerance.json and records/trials.csv alone."""
    if given or source is not None:
        raise UserError("--render takes no setting: it renders the experiment's own")
    out = Path(out)
    data = read_description(out)
    return _write_report(out, data, read_records(out))


def _version() -> str:
    return __version__


# ----------------------------------------------------------------------------- the command

def _name_list(text: str) -> tuple[str, ...]:
    values = tuple(x.strip() for x in text.split(",") if x.strip())
    if not values:
        raise argparse.ArgumentTypeError("expected at least one name")
    return values


def register(sub) -> None:
    """Adds `field-tolerance` to the `experiment` command (sim.experiments.commands)."""
    studies = study_parsers(sub)
    if studies is None:
        return
    text = ("the paper's physical result (Fig. 6b) in the virtual field: the best strategies evolved with and "
            "without error run on virtual iAnts")
    p = studies.add_parser(NAME, help=text, description=(
        "Per distribution, the best strategy evolved without error and the best evolved with the iAnt error "
        "(highest final GA fitness) from an error-tolerance experiment's records, each run on --trials virtual "
        "field trials of --robots iant-2015 robots for --minutes, the same seeds (floors and robots) for both; "
        "report.md gives the tolerance (E2 − E1)/E1 with Student's and the paired t-test beside the paper's "
        "physical 14 % (clustered), 6.5 % (power law) and not significant (random). Resumable: --resume "
        "continues it in --out."))
    p.add_argument("--out", type=Path, required=True, help="the report folder")
    p.add_argument("--source", type=Path, default=None, metavar="DIR",
                   help="the error-tolerance experiment whose best strategies are run (its records/; default "
                        "results/paper-error-tolerance)")
    p.add_argument("--resume", action="store_true",
                   help="continue the experiment in --out, skipping finished trials (keeps its settings; --trials "
                        "may grow, adding seeds)")
    p.add_argument("--render", action="store_true",
                   help="rewrite report.md and the figure of the experiment in --out from its records "
                        "(field-tolerance.json, records/trials.csv), running nothing")
    g = p.add_argument_group("the trials")
    g.add_argument("--trials", type=int, help=f"trials per distribution and strategy (default {PAPER_TRIALS}, the "
                                              "paper's count)")
    g.add_argument("--minutes", type=float, help="simulated minutes per trial (default 60, as the paper's)")
    g.add_argument("--robots", type=int, help="robots per trial (default 6, as the paper's)")
    g.add_argument("--distributions", type=_name_list,
                   help="comma-separated, of clustered, powerlaw, random (default all three)")
    g.add_argument("--seed", type=int, help="the first trial's seed: the trials of every distribution and both "
                                            "strategies run on the seeds SEED … SEED + trials − 1 (default 1)")
    g.add_argument("--robot-profile", metavar="NAME|FILE.toml",
                   help="the virtual robots' physical error (default iant-2015)")
    g.add_argument("--prediction-runs", type=int,
                   help="simulated hours behind each trial's prediction (default 100)")
    x = p.add_mutually_exclusive_group()
    x.add_argument("--workers", type=int, default=None, help="trials at once on this machine, each in its own "
                                                             "process (default: all cores)")
    x.add_argument("--dask-scheduler", metavar="ADDR",
                   help="run the trials on a running Dask cluster, tcp://HOST:PORT (--out a folder every worker "
                        "sees at the same path)")
    x.add_argument("--dask-local", type=int, metavar="K", help="start a local Dask cluster of K workers")
    p.set_defaults(func=cmd_field_tolerance)


def cmd_field_tolerance(args) -> int:
    from sim.executors import open_executor  # heavy: numba, the executors load the simulator

    given = given_settings(args)
    if args.render:
        if args.resume:
            raise UserError("--render and --resume exclude each other: --render runs nothing")
        path = render_field_tolerance(args.out, given, args.source)
        print(f"wrote {path} (the figure beside it) from its records")
        return 0
    if not args.resume:  # every setting and the source checked before a cluster is started
        s = Settings.from_json({**Settings().to_json(), **given})
        check_settings(s)
        best_strategies(args.source or DEFAULT_SOURCE, s.distributions)
    with open_executor(args.workers, args.dask_scheduler, args.dask_local) as executor:
        path = run_field_tolerance(args.out, given, args.source, args.resume, executor,
                                   _describe_executor(executor, args))
    if path is None:
        print(f"some trials failed (records: {args.out / RECORDS}); run the same command with --resume to run them "
              "again", file=sys.stderr)
        return 1
    print(f"wrote {path} (the figure and records/ beside it)")
    return 0
