"""The field-tolerance experiment's report: report.md and tolerance.png, from field-tolerance.json
and records/trials.csv alone (host.field.tolerance writes them), so --render redraws a packed
folder without its trials/.

Per distribution, E1 is what the best strategy evolved without error collects per hour in the
virtual field, E2 the best evolved with error, each over the trials of the same seeds. The
tolerance is (E2 − E1)/E1 (spec §5, Eq. 6). Student's two-sample t-test is the paper's test. The
paired t-test fits here because both strategies ran on every seed's floor and robots. The
tolerance's interval is Fieller's for the ratio of the paired means (exact for normal pairs,
where a bootstrap of 5 pairs is not).
"""

from __future__ import annotations

import math
import os
import platform
import statistics
from pathlib import Path

import numpy as np

from harvester_common.storage import write_text_atomic

from .tolerance import PAPER_TRIALS, ROLES, Settings

FIGURE = "tolerance.png"
ALPHA = 0.05
ROLE_WORDS = dict(ROLES)


def _pct(x: float) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{100 * x:+.1f}%"


def _num(x: float, digits: int = 1) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def _signed(x: float, digits: int = 1) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:+.{digits}f}"


def _ci(ci, digits: int = 1, signed: bool = False) -> str:
    lo, hi = ci
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return ""
    f = (lambda v: f"{v:+.{digits}f}") if signed else (lambda v: f"{v:.{digits}f}")
    return f" [{f(lo)}, {f(hi)}]"


def _hours(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.1f} s"
    if seconds < 7200:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.2f} h"


def paired_seeds(rows: list[dict], s: Settings, d: str, first: int | None = None) -> list[int]:
    """The seeds among the experiment's first `first` (all, if None) on which both strategies of
    distribution d finished a trial, in seed order."""
    have = {(r["role"], r["seed"]) for r in rows
            if r["distribution"] == d and r["status"] != "failed" and r["per_hour"] is not None}
    seeds = s.seeds if first is None else s.seeds[:first]
    return [seed for seed in seeds if all((role, seed) in have for role, _ in ROLES)]


def analyse(rows: list[dict], s: Settings, d: str, first: int | None = None) -> dict:
    """E1, E2, the tolerance and its tests for distribution d over its paired trials."""
    # heavy: scipy, the simulator's studies' statistics
    from sim.experiments import paper
    from sim.experiments.stats import ci95, fieller_paired, paired_t_test, summary, t_test, tolerance

    seeds = paired_seeds(rows, s, d, first)
    by = {(r["role"], r["seed"]): r for r in rows if r["distribution"] == d}
    scale = 60.0 / s.minutes

    def values(role: str, key: str) -> list[float]:
        out = []
        for seed in seeds:
            v = by[(role, seed)][key]
            out.append(math.nan if v is None else float(v) * (scale if key == "prediction_mean" else 1.0))
        return out

    (r1, _), (r2, _) = ROLES
    e1, e2 = values(r1, "per_hour"), values(r2, "per_hour")
    p1, p2 = values(r1, "prediction_mean"), values(r2, "prediction_mean")
    s1, s2 = summary(e1), summary(e2)
    diff = list(np.subtract(e2, e1))
    student = t_test(e2, e1, welch=False)
    paired = paired_t_test(e2, e1)
    tol = tolerance(s2.mean, s1.mean)
    _, lo, hi = fieller_paired(e2, e1)  # the ratio E2/E1's interval; the tolerance is the ratio − 1
    lo, hi = lo - 1.0, hi - 1.0
    ref = paper.get("physical_error_tolerance", d)
    if not math.isfinite(student.p):
        ok = None
    elif "value" in ref:  # the paper measured a positive tolerance: E2 above E1, significantly
        ok = tol > 0 and student.p < ALPHA
    elif ref:  # "not significant"
        ok = student.p >= ALPHA
    else:
        ok = None
    inside = None
    if "value" in ref and math.isfinite(lo) and math.isfinite(hi):
        inside = lo <= ref["value"] <= hi
    pm1 = summary([v for v in p1 if math.isfinite(v)]).mean
    pm2 = summary([v for v in p2 if math.isfinite(v)]).mean
    return {"distribution": d, "seeds": seeds, "n": len(seeds), "E1": e1, "E2": e2, "s1": s1, "s2": s2,
            "ci1": ci95(e1, 0.0), "ci2": ci95(e2, 0.0), "diff": summary(diff), "ci_diff": ci95(diff),
            "tolerance": tol, "ci_tolerance": (lo, hi), "student": student, "paired": paired, "paper": ref,
            "paper_inside": inside, "holds": ok, "prediction": (pm1, pm2), "prediction_tolerance": tolerance(pm2, pm1)}


def _strategy(data: dict, d: str, role: str) -> dict:
    return next(t for t in data["strategies"] if t["distribution"] == d and t["role"] == role)


def tolerance_table(results: list[dict]) -> str:
    # heavy: scipy (the studies' statistics and tables)
    from sim.experiments import paper
    from sim.experiments.stats import fmt_t
    from sim.experiments.tables import markdown

    rows = []
    for a in results:
        inside = {None: "–", True: "yes", False: "no"}[a["paper_inside"]]
        rows.append([a["distribution"], a["n"], f"{_num(a['s1'].mean)}{_ci(a['ci1'])}",
                     f"{_num(a['s2'].mean)}{_ci(a['ci2'])}", f"{_pct(a['tolerance'])}"
                     + (f" [{_pct(a['ci_tolerance'][0])}, {_pct(a['ci_tolerance'][1])}]"
                        if math.isfinite(a["ci_tolerance"][0]) else " [unbounded]" if a["n"] >= 2 else ""),
                     paper.percent(a["paper"]) if a["paper"] else "–", inside, fmt_t(a["student"]),
                     f"{fmt_t(a['paired'])}; E2 − E1 {_signed(a['diff'].mean) if a['n'] else 'n/a'}"
                     f"{_ci(a['ci_diff'], 1, signed=True)}", paper.verdict(a["holds"])])
    return markdown(["distribution", "pairs of trials", "E1: evolved without error, per hour [95 % CI]",
                     "E2: evolved with error, per hour [95 % CI]", "tolerance (E2 − E1)/E1 [95 % CI]",
                     "tolerance (paper, physical iAnts)", "paper's value in the interval",
                     "Student's t-test (the paper's)", "paired t-test; E2 − E1 per hour [95 % CI]", "the paper's result"],
                    rows)


def _rule() -> str:
    return (f"A result **holds** when the field shows what the paper's robots did: for clustered and power law "
            f"(the paper: 14 % and 6.5 %) a positive tolerance with Student's p < {ALPHA:g}; for random (the paper: "
            f"no significant difference) Student's p ≥ {ALPHA:g}. \"not tested\": fewer than 2 pairs of trials.")


def sections(data: dict, rows: list[dict]) -> list[tuple[str, str]]:
    """(title, body) of every table section of the report, in order."""
    # heavy: scipy (the studies' statistics and tables)
    from sim.experiments import paper
    from sim.experiments.stats import ci95, fmt_t, summary, t_test, tolerance
    from sim.experiments.tables import markdown

    s = Settings.from_json(data["settings"])
    results = [analyse(rows, s, d) for d in s.distributions]
    out = []
    # the strategies
    srows = []
    for d in s.distributions:
        for role, words in ROLES:
            t = _strategy(data, d, role)
            hours = t["simulated"]["hours"]
            m = summary(hours)
            srows.append([d, words, f"`{t['unit']}`", t["fitness"], f"`{t['hash']}`", f"`{t['file']}`",
                          f"{_num(m.mean)}{_ci(ci95(hours, 0.0))} ({m.n} h)" if m.n else "n/a"])
    src = data.get("source", {})
    out.append(("The strategies", markdown(
        ["distribution", "strategy", "evolution (source)", "final GA fitness", "hash", "file",
         "simulated with error, per hour [95 % CI] (the source's measurement)"], srows)
        + f"\n\nEach is the highest final GA fitness of its condition's evolutions in `{src.get('path', '?')}` "
          f"(its `records/{src.get('records', 'strategies.jsonl')}`"
        + (f", SHA-256 `{src['sha256'][:16]}…`" if src.get("sha256") else "")
        + "), the choice of the error-tolerance study's own report (\"the best strategy\"); the last column is its "
          "hours there, measured by the simulator on new layouts in a world with the `"
        + (data["strategies"][0]["simulated"]["error"] if data["strategies"] else "iant") + "` error."))
    # the headline
    body = tolerance_table(results)
    body += ("\n\n" + f"E1 and E2: tags collected per hour (collected × 60 / {s.minutes:g} min) by {s.robots} "
             f"`{s.robot_profile}` robots in the virtual field, mean over the trials with its 95 % confidence interval "
             "(Student's t, cut at 0). The tolerance's interval is Fieller's for the ratio of the paired means (the "
             "ratios R for which the paired t-test of E2 − R·E1 does not reject at 5 %), less 1; \"unbounded\" when "
             "E1 is not significantly above 0. Student's two-sample t-test (equal variances, two-sided, "
             "df = 2n − 2) is the test the paper uses; the paired t-test (df = n − 1) uses that both strategies ran on "
             "each seed's floor and robots. " + _rule() + " "
             + paper.sources([paper.get("physical_error_tolerance", d) for d in s.distributions]))
    out.append(("Error tolerance in the virtual field (the paper's Fig. 6b)", body))
    if s.trials > PAPER_TRIALS:
        first = [analyse(rows, s, d, PAPER_TRIALS) for d in s.distributions]
        out.append((f"The paper's count: the first {PAPER_TRIALS} trials of each",
                    tolerance_table(first) + f"\n\nThe same over the seeds {s.seed} … {s.seed + PAPER_TRIALS - 1} "
                                             f"only: the paper ran each strategy {PAPER_TRIALS} times (spec §7)."))
    # beside the simulation
    brows = []
    for a in results:
        d = a["distribution"]
        h1 = _strategy(data, d, ROLES[0][0])["simulated"]["hours"]
        h2 = _strategy(data, d, ROLES[1][0])["simulated"]["hours"]
        m1, m2 = summary(h1).mean, summary(h2).mean
        sim = paper.get("error_tolerance", d)
        brows.append([d, f"{_num(m1)} → {_num(m2)}: {_pct(tolerance(m2, m1))}; {fmt_t(t_test(h2, h1, welch=False))}",
                      f"{_num(a['prediction'][0])} → {_num(a['prediction'][1])}: {_pct(a['prediction_tolerance'])}",
                      f"{_num(a['s1'].mean)} → {_num(a['s2'].mean)}: {_pct(a['tolerance'])}; {fmt_t(a['student'])}",
                      f"{paper.percent(sim)} ({paper.test_text(sim)})" if sim else "–",
                      paper.percent(a["paper"]) if a["paper"] else "–"])
    out.append(("Beside the simulation", markdown(
        ["distribution", "simulator, the source's hours (E1 → E2 per hour: tolerance; Student)",
         "simulator, the trials' predictions (mean over the trials)", "virtual field (this experiment)",
         "paper, simulation (Fig. 6a)", "paper, physical iAnts (Fig. 6b)"], brows)
        + "\n\nThe source's hours: the strategies' measurement in the error-tolerance experiment (new layouts, the "
          "grid's error model). The trials' predictions: each trial's `sim_prediction` (`trial.json`: the simulator's "
          "`evaluate` of the same strategy and robot count in the trial's prediction model — for robots of a profile "
          "with a field reading, such as `iant-2015`, that reading: every field effect with the error model fitted "
          "from the profile's calibration (`sim_prediction.model` in `trial.json`) — and the robots' 5 m fence, on "
          "fresh layouts of the distribution, over the trial's minutes, scaled to an hour), averaged over the trials. "
          + paper.sources([paper.get("error_tolerance", d) for d in s.distributions]
                          + [paper.get("physical_error_tolerance", d) for d in s.distributions])))
    # every trial
    by = {(r["distribution"], r["role"], r["seed"]): r for r in rows}
    trows = []
    for d in s.distributions:
        for seed in s.seeds:
            a = by.get((d, ROLES[0][0], seed))
            b = by.get((d, ROLES[1][0], seed))

            def cell(r, key="per_hour"):
                if r is None:
                    return "not run"
                if r["status"] == "failed":
                    return "failed"
                v = r[key]
                return _num(v * (60.0 / s.minutes) if key == "prediction_mean" and v is not None else v)

            dif = (_signed(b["per_hour"] - a["per_hour"]) if a and b and a["per_hour"] is not None
                   and b["per_hour"] is not None else "–")
            status = ", ".join(sorted({r["status"] for r in (a, b) if r is not None})) or "not run"
            trows.append([d, seed, cell(a), cell(b), dif, cell(a, "prediction_mean"), cell(b, "prediction_mean"),
                          status])
    out.append(("Every trial", markdown(
        ["distribution", "seed (floor and robots)", "E1 per hour", "E2 per hour", "E2 − E1",
         "prediction, E1", "prediction, E2", "status"], trows)
        + "\n\nStatus `ok`: every record reached the nest; `incomplete`: some never did (`trial.json`: lost), so the "
          "count may be short; `failed`: the trial did not finish (run the command again with `--resume`)."))
    return out


def describe(data: dict) -> str:
    s = Settings.from_json(data["settings"])
    err = next((t["evolved_error"] for t in data["strategies"] if t["role"] == ROLES[1][0]), "iant")
    return (f"For each of {', '.join(s.distributions)}: the best strategy evolved without error (E1) and the best "
            f"evolved with the `{err}` error (E2) "
            f"of an error-tolerance experiment, each run on {s.trials} virtual field trials of {s.robots} "
            f"`{s.robot_profile}` robots for {s.minutes:g} minutes (the stand-in firmware, the unmodified robot app, "
            f"one nest server), on the seeds {s.seed} … {s.seed + s.trials - 1}: both strategies on each seed's floor "
            "and robots. The paper ran its best strategies 5 times each on 6 physical iAnts for an hour (spec §7).")


def draw(data: dict, rows: list[dict], out: Path) -> list[tuple[Path, str]]:
    """tolerance.png: per distribution, every trial's collection per hour (a line joins the two
    trials of a seed) and each strategy's mean with its 95 % confidence interval."""
    # heavy: matplotlib and the simulator's figures (numba, scipy), when the figure is drawn
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sim.experiments.figures import COLOURS
    from sim.experiments.stats import fmt_p
    from sim.pictures import save_figure

    s = Settings.from_json(data["settings"])
    n = len(s.distributions)
    fig, axes = plt.subplots(1, n, figsize=(3.6 * n + 0.6, 4.2), squeeze=False)
    for ax, d in zip(axes.flat, s.distributions):
        a = analyse(rows, s, d)
        jitter = np.linspace(-0.06, 0.06, a["n"]) if a["n"] > 1 else np.zeros(a["n"])  # a seed's pair: one offset
        for x, e in ((0, a["E1"]), (1, a["E2"])):
            ax.scatter(x + jitter, e, s=18, color=COLOURS[x], alpha=0.8, zorder=3)
        for j, y1, y2 in zip(jitter, a["E1"], a["E2"]):
            ax.plot([j, 1 + j], [y1, y2], color="0.6", lw=0.8, zorder=2)
        for x, (m, ci) in enumerate(((a["s1"].mean, a["ci1"]), (a["s2"].mean, a["ci2"]))):
            if math.isfinite(m):
                lo, hi = ci if all(map(math.isfinite, ci)) else (m, m)
                ax.errorbar([x + 0.22], [m], yerr=[[m - lo], [hi - m]], fmt="D", color="k", capsize=4, zorder=4)
        ax.set_xticks([0, 1])
        ax.set_xticklabels(["evolved\nwithout error", "evolved\nwith error"])
        ax.set_xlim(-0.45, 1.5)
        ax.set_ylim(bottom=0)
        ax.set_ylabel(f"tags collected per hour ({s.robots} robots)")
        p = a["student"].p
        ax.set_title(f"{d}: {_pct(a['tolerance'])} (n = {a['n']}, p = {fmt_p(p)})", fontsize=10)
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle("Error tolerance in the virtual field: each trial (a line joins a seed's pair), mean and 95 % CI",
                 fontsize=10)
    fig.tight_layout()
    path = Path(out) / FIGURE
    save_figure(fig, path)
    return [(path, "Each trial's tags per hour, the two trials of a seed joined, and each strategy's mean with "
                   "its 95 % confidence interval (Student's t); the title gives the tolerance and Student's p")]


def write_report(out: Path, data: dict, rows: list[dict]) -> Path:
    # heavy: scipy (the studies' statistics and tables)
    from sim.experiments.tables import markdown

    out = Path(out)
    s = Settings.from_json(data["settings"])
    figures = draw(data, rows, out)
    lines = ["# Error tolerance in the virtual field (the paper's Fig. 6b)", ""]
    if s.trials < PAPER_TRIALS or s.minutes < 60 or s.robots != 6:
        lines += [f"> **Smaller than the paper's trials** ({s.trials} trials, {s.robots} robots, {s.minutes:g} min; "
                  f"the paper: {PAPER_TRIALS} trials of 6 robots for 60 min). These numbers show the pipeline "
                  "working, not the result.", ""]
    lines += [describe(data), "", "## What was run", ""]
    sessions = data.get("sessions", [])
    done = [r for r in rows if r["status"] != "failed"]
    wall = [r["wall_s"] for r in done if r["wall_s"] is not None]
    lines.append(f"- {len(rows)} trials ({len(done)} finished): {len(s.distributions)} "
                 f"distribution{'s' if len(s.distributions) != 1 else ''} × 2 strategies "
                 f"× {s.trials} seeds, each {s.minutes:g} simulated minutes of {s.robots} robots, each in a process "
                 "of its own (host.field.batch)")
    if wall:
        lines.append(f"- each trial's process: median {_hours(statistics.median(wall))} of wall time "
                     f"({_hours(min(wall))} … {_hours(max(wall))}), {_hours(sum(wall))} in all")
    total = sum(x["seconds"] for x in sessions)
    lines.append(f"- wall time of the command: {_hours(total)} in {len(sessions)} session(s), on "
                 f"{platform.node() or 'this machine'} ({os.cpu_count()} cores; wall time grows with the machine's "
                 "load, so times are an upper bound)")

    def load(x):
        la = x.get("load_average") or [None, None]
        return " → ".join("?" if v is None else f"{v:g}" for v in la)

    lines += ["", markdown(["session started (UTC)", "wall time", "CPU time of the command's process",
                            "CPU time of the trials' processes", "trials run", "trials already done", "executor",
                            "load average (1 min) at start → end"],
                           [[x["started"], _hours(x["seconds"]), _hours(x["cpu_seconds"]),
                             _hours(x["cpu_seconds_trials"]), x["trials_run"],
                             "?" if x.get("trials_skipped") is None else x["trials_skipped"], x["executor"], load(x)]
                            for x in sessions]), "",
              "The trials' CPU time is that of the trial processes this command waited for (with Dask it is spent "
              "in the workers, and counted there).", ""]
    lines += ["## Settings", "", markdown(["setting", "value"], [
        [f"`{k}`", ", ".join(v) if isinstance(v, list) else v] for k, v in s.to_json().items()]
        + [["`firmware`", "standin"], ["`speed`", "max (the result does not depend on it)"]]), ""]
    lines.append(f"harvester {data.get('harvester_version', '?')}; a trial's result depends on its seed alone "
                 "(the floor, every robot's draws), never on the executor or the machine's load.")
    lines.append("")
    for title, body in sections(data, rows):
        lines += [f"## {title}", "", body, ""]
    lines += ["## Figures", ""]
    for path, caption in figures:
        lines += [f"![{caption}]({Path(path).name})", "", f"*{caption}* — `{Path(path).name}`", ""]
    lines += ["## Records", "",
              "- `field-tolerance.json`: the settings, the strategies taken and every session",
              "- `strategies/`: the strategy files the trials ran",
              f"- `records/trials.csv`: {len(rows)} trials, one row each (distribution, strategy, seed, collected and "
              "per hour, the simulator's prediction, lost records, status, wall time): all the tables and the figure "
              "are made from it",
              "- `trials/`: every trial's folder (`trial.json`, `report.md`, `nest.db`, …) and the batch's "
              "`trials.csv` (not kept in a packed copy)",
              "", f"Rewrite this report with `harvester experiment field-tolerance --out {out} --render`.", ""]
    path = out / "report.md"
    write_text_atomic(path, "\n".join(lines))
    return path
