"""`harvester experiment error-tolerance|flexibility|scalability --out DIR [...]`."""

from __future__ import annotations

import argparse
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

from harvester_common.errors import UserError
from harvester_common.units import TICK_S, TICKS_PER_HOUR

from .folder import read_experiment, start, write_experiment
from .settings import PRESETS, QUICK_CHANGES

# command-line option → Settings field (all default to None: "not given")
OPTIONS = {"population": int, "generations": int, "evaluations": int, "repeats": int, "runs": int,
           "ticks": int, "seed": int, "robots": int, "reference_size": int, "neighbour_detection": float,
           "tournament_size": int, "crossover_rate": float, "mutation_rate": float, "mutation_sd": float,
           "elitism": int, "error": str, "turn": str}


def _int_list(text: str) -> tuple[int, ...]:
    try:
        values = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated whole numbers, got {text!r}") from None
    if not values or any(v < 1 for v in values):
        raise argparse.ArgumentTypeError(f"expected positive whole numbers, got {text!r}")
    return values


def _name_list(text: str) -> tuple[str, ...]:
    values = tuple(x.strip() for x in text.split(",") if x.strip())
    if not values:
        raise argparse.ArgumentTypeError("expected at least one name")
    return values


def _common(p: argparse.ArgumentParser, study: str) -> None:
    p.add_argument("--out", type=Path, required=True, help="the report folder")
    p.add_argument("--preset", choices=sorted(PRESETS), default=None,
                   help="paper (default): the spec's settings; quick: "
                        + ", ".join(f"{k} {','.join(map(str, v)) if isinstance(v, list) else v}"
                                    for k, v in QUICK_CHANGES.items()
                                    if study == "scalability" or k != "large_sizes")
                        + "; large-reduced: the large-arena scalability at every size of the paper with a smaller GA "
                          "(population 20, generations 22, evaluations 4, repeats 3)")
    p.add_argument("--resume", action="store_true",
                   help="continue the experiment in --out, skipping finished units (keeps its settings)")
    p.add_argument("--render", action="store_true",
                   help="rewrite report.md and the figures of the finished experiment in --out from its records "
                        "(records/*.jsonl or .jsonl.gz, so also a packed folder without units/), running nothing")
    g = p.add_argument_group("GA and measurement (override the preset)")
    g.add_argument("--repeats", type=int, help="independent evolutions per condition (paper 10)")
    g.add_argument("--population", type=int, help="swarms per generation (paper 100)")
    g.add_argument("--generations", type=int, help="generations (paper 100)")
    g.add_argument("--evaluations", type=int, help="hours per swarm per generation (paper 8)")
    g.add_argument("--runs", type=int, help="hours on new layouts measuring each final strategy (paper 100)")
    g.add_argument("--ticks", type=int, help=f"ticks of {TICK_S:g} s per hour-long run (default {TICKS_PER_HOUR})")
    g.add_argument("--seed", type=int, help="the root seed of every unit (default 1)")
    g.add_argument("--tournament-size", type=int, help="default 2")
    g.add_argument("--crossover-rate", type=float, help="default 1.0")
    g.add_argument("--mutation-rate", type=float, help="per gene, default 0.1")
    g.add_argument("--mutation-sd", type=float, help="default 0.05")
    g.add_argument("--elitism", type=int, help="default 1")
    g.add_argument("--no-probability-cap", action="store_true", default=None,
                   help="iAnt-Sim's reading: do not cap p_s and p_r at 1")
    g.add_argument("--layouts", choices=["shared", "per-swarm"], default=None,
                   help="shared (default): every swarm of a generation on the same layouts")
    g.add_argument("--neighbour-detection", type=float,
                   help="the iAnt error's neighbour detection (paper 0.43; iAnt-Sim uses 0.55)")
    g.add_argument("--error", metavar="MODEL",
                   help="the error of the worlds with error: iant (default, iAnt-Sim's per-axis "
                        "constants), paper (the paper's printed regressions) or a .toml/.json file")
    g.add_argument("--turn", choices=["clip", "wrap"], default=None,
                   help="the random-walk turn N(0, σ): clipped to [−π, π] (default) or wrapped "
                        "(the authors' ARGoS code)")
    w = p.add_argument_group("the worlds")
    if study in ("error-tolerance", "flexibility"):
        w.add_argument("--robots", type=int, help="swarm size (default 6)")
        w.add_argument("--distributions", type=_name_list,
                       help="comma-separated: built-in names or .toml/.json files (default clustered,powerlaw,random)")
    else:
        w.add_argument("--standard-sizes", type=_int_list,
                       help="(a) swarm sizes in the standard arena (default 1,3,6)")
        w.add_argument("--sizes", type=_int_list, dest="large_sizes",
                       help="(b) swarm sizes in the large arena (default 1,3,6,12,24,48,96,192,384,768)")
        w.add_argument("--reference-size", type=int,
                       help="(b) the size whose strategy is measured on every size (default 6)")
        w.add_argument("--part", choices=["standard", "large", "both"], default=None,
                       help="run (a) the standard arena, (b) the large arena, or both (default)")
    x = p.add_mutually_exclusive_group()
    x.add_argument("--workers", type=int, default=None, help="local worker threads (default: all cores)")
    x.add_argument("--dask-scheduler", metavar="ADDR", help="use a running Dask cluster, tcp://HOST:PORT")
    x.add_argument("--dask-local", type=int, metavar="K", help="start a local Dask cluster of K workers")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("experiment", help="run one of the paper's studies and write its report",
                       description="The three studies of Hecker & Moses (2015), each a list of resumable "
                                   "evolutions and measurements, with a report (report.md, figures, "
                                   "raw records) in --out. The host part adds field-tolerance: the paper's "
                                   "physical result (Fig. 6b) in the virtual field.")
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])
    studies = p.add_subparsers(dest="study", metavar="STUDY")
    helps = {"error-tolerance": "strategies evolved with and without the iAnt error, measured with error",
             "flexibility": "strategies evolved on each distribution measured on every distribution",
             "scalability": "efficiency per robot against swarm size, standard and large arena"}
    for name, text in helps.items():
        q = studies.add_parser(name, help=text, description=text + ".")
        _common(q, name)
        q.set_defaults(func=cmd_experiment)


def study_parsers(sub: argparse._SubParsersAction) -> argparse._SubParsersAction | None:
    """The `experiment` command's own subparsers, for a part outside the simulator to add a study
    of its own there (the host's field-tolerance: sim never imports host, so host adds itself);
    None when `experiment` is not registered."""
    p = sub.choices.get("experiment")
    if p is None:
        return None
    return next((a for a in p._actions if isinstance(a, argparse._SubParsersAction)), None)


def overrides_from_args(args) -> dict:
    out = {k: getattr(args, k) for k in OPTIONS if getattr(args, k, None) is not None}
    for name in ("distributions", "standard_sizes", "large_sizes"):
        if getattr(args, name, None) is not None:
            out[name] = getattr(args, name)
    if getattr(args, "part", None):
        out["parts"] = ("standard", "large") if args.part == "both" else (args.part,)
    if args.no_probability_cap:
        out["cap_probabilities"] = False
    if args.layouts:
        out["shared_layouts"] = args.layouts == "shared"
    return out


def _describe_executor(executor, args) -> str:
    workers = getattr(executor, "workers", None)
    if args.dask_scheduler:
        return f"Dask cluster at {args.dask_scheduler} ({workers} threads)"
    if args.dask_local:
        return f"local Dask cluster of {args.dask_local} workers"
    return f"{workers} local thread{'s' if workers != 1 else ''}"


def render_experiment(study: str, out: Path, preset: str | None = None, overrides: dict | None = None) -> Path:
    """Rewrites report.md and the figures of a finished experiment from its records alone (they
    may be gzip-packed, the units/ left out): nothing runs and no session is added."""
    out = Path(out)
    if preset is not None or overrides:
        raise UserError("--render takes no preset or setting: it renders the experiment's own")
    data = read_experiment(out)
    if data["study"] != study:
        raise UserError(f"{out} holds a {data['study']} experiment, not {study}")
    from . import records, report  # heavy: scipy, matplotlib (the studies), once the command line is accepted

    plan = report.STUDIES[study].plan(report.settings_of(data, out))
    return report.write_report(out, data, plan, records.load(out))


def run_experiment(study: str, out: Path, preset: str | None = None, overrides: dict | None = None,
                   resume: bool = False, executor=None, executor_label: str = "in-process",
                   stop_after: int | None = None, log=print) -> Path | None:
    """Plans, runs (skipping finished units), gathers the records and writes the report.
    Returns report.md, or None when stopped early by stop_after (used to test resuming)."""
    data, s = start(study, out, preset, dict(overrides or {}), resume)  # the refusals, before the imports
    from . import inputs, records, report  # heavy: scipy, matplotlib, numba (the studies and the engine)
    from .units import RunSummary, check_plan, run_units, unit_seconds

    out = Path(out)
    module = report.STUDIES[study]
    plan = module.plan(s)  # refuses bad conditions before anything is written
    check_plan(plan)
    out.mkdir(parents=True, exist_ok=True)
    if not resume:  # the experiment's own copies of its custom files, from now on
        s = inputs.adopt(out, s, data)
        plan = module.plan(s)
    write_experiment(out, data)
    started_at = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M:%S")
    started, cpu = time.perf_counter(), time.process_time()
    summary = RunSummary()
    try:
        run_units(out, plan, s, executor, stop_after=stop_after, log=log, summary=summary)
    finally:
        data["sessions"].append({
            "started": started_at, "seconds": round(time.perf_counter() - started, 2),
            "cpu_seconds": round(time.process_time() - cpu, 2),  # all threads of this process
            "units_run": len(summary.ran), "units_skipped": len(summary.skipped),
            "executor": executor_label, "command": " ".join(sys.argv[1:]) or None})
        write_experiment(out, data)
    if len(summary.ran) + len(summary.skipped) < len(plan):
        return None
    recs = records.gather(out, plan)
    data["unit_seconds"] = unit_seconds(out, plan)  # so a packed copy (no units/) still reports them
    write_experiment(out, data)
    return report.write_report(out, data, plan, recs)


def cmd_experiment(args) -> int:
    overrides = overrides_from_args(args)
    if args.render:
        if args.resume:
            raise UserError("--render and --resume exclude each other: --render runs nothing")
        path = render_experiment(args.study, args.out, args.preset, overrides)
        print(f"wrote {path} (figures beside it) from its records")
        return 0
    start(args.study, args.out, args.preset, overrides, args.resume)  # refused before the executor starts
    from ..executors import open_executor  # heavy: numba (the engine)

    with open_executor(args.workers, args.dask_scheduler, args.dask_local) as executor:
        path = run_experiment(args.study, args.out, args.preset, overrides, args.resume, executor,
                              _describe_executor(executor, args))
    print(f"wrote {path} (figures and records/ beside it)")
    return 0
