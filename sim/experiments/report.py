"""An experiment's report folder: experiment.json, report.md, the figures, the records.

    DIR/experiment.json   the study, preset, settings and every session that worked on it
    DIR/report.md         settings, tables, figures, what was run and how long it took
    DIR/*.png             the figures, redrawn from DIR/records/ by `harvester plot DIR`
    DIR/records/          the flat records (see records.py)
    DIR/units/            one folder per evolution or evaluation (see units.py)
"""

from __future__ import annotations

import os
import platform
from pathlib import Path

from harvester_common.errors import UserError
from harvester_common.storage import write_text_atomic

from .. import __version__
from . import error_tolerance, flexibility, records, scalability
# experiment.json, read before anything heavy is imported (folder.py), as report.X for its readers
from .folder import FORMAT, STUDY_NAMES, new_experiment, read_experiment, settings_of, write_experiment  # noqa: F401
from .settings import PRESET_NOTES, PRESETS, Settings, show
from .tables import markdown
from .units import Evaluation, Evolution, unit_seconds

STUDIES = {m.NAME: m for m in (error_tolerance, flexibility, scalability)}


STATISTICS = ("**Which statistic is which.** Each result comes twice. *The best strategy* (the paper's "
              "statistic, the headline): for each condition, the single best of the {repeats} final strategies "
              "(by its final GA fitness) measured on its {runs} new hours, compared by Student's two-sample "
              "t-test over the hours. *Across the {repeats} evolutions*: every final strategy's hours pooled, "
              "compared by Welch's t-test over the strategies' means (the independent replicates). Where the "
              "paper states a number, a \"paper\" column stands beside the measured one.")
# the settings that set how far the GA and the measurement go; below the paper's: not converged
SCALE = ("population", "generations", "evaluations", "repeats", "runs")


def not_converged(s: Settings) -> list[str]:
    """The GA and measurement settings below the paper's, as "generations 15 < 100"."""
    paper = PRESETS["paper"]
    return [f"{k} {getattr(s, k)} < {getattr(paper, k)}" for k in SCALE if getattr(s, k) < getattr(paper, k)]


def replot(report_dir: Path, out_dir: Path | None = None) -> list[Path]:
    """Redraws every figure of a report folder from its records; returns the files written."""
    report_dir = Path(report_dir)
    data = read_experiment(report_dir)
    recs = records.load(report_dir)
    out = Path(out_dir) if out_dir is not None else report_dir
    if out.exists() and not out.is_dir():
        raise UserError(f"{out} exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    return [path for path, _ in STUDIES[data["study"]].draw(recs, settings_of(data, report_dir), out)]


def _hours(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.1f} s"
    if seconds < 7200:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.2f} h"


def write_report(root: Path, data: dict, plan: list, recs: records.Records) -> Path:
    root = Path(root)
    study = STUDIES[data["study"]]
    s = settings_of(data, root)
    figures = study.draw(recs, s, root)
    evolutions = [u for u in plan if isinstance(u, Evolution)]
    evaluations = [u for u in plan if isinstance(u, Evaluation)]
    ga_hours = s.population * s.generations * s.evaluations
    eval_hours = sum(u.runs for u in evaluations)
    # the units' own clocks; a packed folder (no units/) keeps them in experiment.json
    compute = unit_seconds(root, plan) if (root / "units").is_dir() else data.get("unit_seconds")
    paper = PRESETS["paper"].to_json()
    # from the Settings, so a setting added later (e.g. turn) shows its default for older runs
    used = {k: v for k, v in s.to_json().items() if k in study.USES}
    changed = {k: v for k, v in used.items() if paper.get(k) != v}

    lines = [f"# {study.TITLE}", ""]
    smaller = not_converged(s)
    if smaller:
        lines += [f"> **Not converged: GA smaller than the paper's** ({'; '.join(smaller)}). These numbers "
                  "show the pipeline working, not the reproduction; run `--preset paper` for that.", ""]
    lines += [study.describe(s), "", STATISTICS.format(repeats=s.repeats, runs=s.runs), "", "## What was run", ""]
    lines.append(f"- preset `{data['preset']}`" + (
        f"; differences from the paper's settings: {'; '.join(f'{k} = {show(v)}' for k, v in changed.items())}"
        if changed else " (the paper's settings)")
        + (f"; given on the command line: {'; '.join(f'{k} = {show(v)}' for k, v in data['overrides'].items())}"
           if data.get("overrides") else ""))
    if data["preset"] in PRESET_NOTES:
        lines.append(f"- what preset `{data['preset']}` gives up: {PRESET_NOTES[data['preset']]}")
    lines.append(f"- {len(evolutions)} evolutions of {s.population} swarms × {s.generations} generations × "
                 f"{s.evaluations} hours ({ga_hours:,} simulated hours each) and {len(evaluations)} "
                 f"measurements of a final strategy ({eval_hours:,} simulated hours in all)")
    if compute is None:
        lines.append("- compute time recorded by the units: not in this folder (its units/ are left out and "
                     "experiment.json does not keep their times)")
    else:
        per_evo = compute["evolution"] / len(evolutions) if evolutions else 0.0
        lines.append(f"- compute time recorded by the units: evolutions {_hours(compute['evolution'])} "
                     f"(mean {_hours(per_evo)} each), measurements {_hours(compute['evaluation'])}")
    sessions = data.get("sessions", [])
    total_wall = sum(x["seconds"] for x in sessions)
    lines.append(f"- wall time of the command: {_hours(total_wall)} in {len(sessions)} session(s), on "
                 f"{platform.node() or 'this machine'} ({os.cpu_count()} cores; wall time grows with the machine's load, "
                 f"so times are an upper bound)")
    lines += ["", markdown(["session started (UTC)", "wall time", "CPU time of the process", "units run",
                            "units already done", "executor"],
                           [[x["started"], _hours(x["seconds"]),
                             _hours(x["cpu_seconds"]) if x.get("cpu_seconds") is not None else "n/a",
                             x["units_run"], x["units_skipped"], x["executor"]] for x in sessions]), ""]
    lines.append("CPU time counts this process's threads only (with Dask the work runs in the workers).")
    lines.append("")
    lines += ["## Settings", "", markdown(["setting", "value"],
                                          [[f"`{k}`", show(v)] for k, v in used.items()]), ""]
    lines.append(f"harvester {data.get('harvester_version', __version__)}; every unit's seed is spawned from "
                 f"the root seed {s.seed} by the unit's name (study, condition, repeat).")
    lines.append("")
    for title, body in study.sections(recs, s):
        lines += [f"## {title}", "", body, ""]
    lines += ["## Figures", ""]
    for path, caption in figures:
        lines += [f"![{caption}]({Path(path).name})", "", f"*{caption}* — `{Path(path).name}`", ""]
    lines += ["## Records", "",
              f"- `records/evaluations.jsonl`: {len(recs.evaluations)} measured hours, one line each "
              "(the strategy's `evolved_*` conditions and `repeat`, the world it ran in, `collected`, "
              "`per_robot` and the simulator's counters)",
              f"- `records/generations.jsonl`: {len(recs.generations)} lines, best and mean fitness of every "
              "evolution's generations",
              f"- `records/strategies.jsonl`: {len(recs.strategies)} evolved strategies (the 7 parameters, "
              "fitness, hash, seed)",
              "- `units/`: every evolution's folder (config, checkpoint, generations.csv, strategy.json, "
              "cpfa_params.h) and every measurement's records",
              "", f"Redraw the figures with `harvester plot {root}`.", ""]
    path = root / "report.md"
    write_text_atomic(path, "\n".join(lines))
    return path
