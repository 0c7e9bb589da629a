"""Flexibility (spec §5): strategies evolved on each distribution measured on every distribution;
on distribution D, flexibility = E2/E1 with E1 the efficiency of the strategies evolved for D and
E2 that of the strategies evolved for another distribution."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from ..pictures import save_figure
from ..worlds import get_distribution
from . import figures, tables
from .records import Records
from .settings import COMMON, Settings
from . import paper
from .stats import fmt, fmt_mean_sd, fmt_p, fmt_percent, fmt_t, ratio, summary, t_test
from .units import Evaluation, Evolution

NAME = "flexibility"
USES = COMMON + ("robots", "distributions")
TITLE = "Flexibility"
ERROR = "error"  # Settings.world: the worlds with the error of the setting `error`


def names_of(s: Settings) -> list[str]:
    return [get_distribution(d).name for d in s.distributions]


def describe(s: Settings) -> str:
    names = names_of(s)
    return (f"For each of {', '.join(names)}: {s.repeats} evolutions for {s.robots} robots with the "
            f"`{s.error_name}` error; the best final strategy of each measured on {s.runs} new layouts of every one of "
            f"the {len(names)} distributions, with error.")


def plan(s: Settings) -> list:
    units = []
    for d in s.distributions:
        name = get_distribution(d).name
        for r in range(s.repeats):
            labels = {"distribution": name, "error": s.error_name, "robots": s.robots, "information": "on", "repeat": r}
            evo = Evolution(NAME, f"evolve/{name}/r{r:02d}", labels, s.world(d, s.robots, ERROR))
            units.append(evo)
            for d2 in s.distributions:
                on = get_distribution(d2).name
                units.append(Evaluation(NAME, f"evaluate/{name}/r{r:02d}/on-{on}",
                                        {f"evolved_{k}": v for k, v in labels.items() if k != "repeat"}
                                        | {"repeat": r}, evo.key, s.world(d2, s.robots, ERROR), s.runs))
    return units


def matrix(recs: Records, names: list[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Across the evolutions: means[i, j], sds[i, j]: collected on distribution i by all strategies
    evolved for j; flexibility[i, j] = means[i, j] / means[i, i]."""
    n = len(names)
    means = np.full((n, n), np.nan)
    sds = np.full((n, n), np.nan)
    for i, on in enumerate(names):
        for j, evolved in enumerate(names):
            s = tables.group_summary(recs.evaluations, distribution=on, evolved_distribution=evolved)
            means[i, j], sds[i, j] = s.mean, s.sd
    flex = np.array([[ratio(means[i, j], means[i, i]) for j in range(n)] for i in range(n)])
    return means, sds, flex


def best_matrix(recs: Records, names: list[str]) -> dict:
    """The paper's statistic: the best strategy evolved for j (by its final GA fitness) measured on
    i, against the best strategy evolved for i; Student's t-test over the hours."""
    n = len(names)
    hours = [[tables.best_hours(recs, measured={"distribution": on}, distribution=ev) for ev in names] for on in names]
    means = np.array([[summary(hours[i][j]).mean for j in range(n)] for i in range(n)])
    flex = np.array([[ratio(means[i, j], means[i, i]) for j in range(n)] for i in range(n)])
    tests = [[t_test(hours[i][j], hours[i][i], welch=False) for j in range(n)] for i in range(n)]
    repeats = [tables.best_repeat(recs.strategies, distribution=ev) for ev in names]
    return {"hours": hours, "means": means, "flex": flex, "tests": tests, "repeats": repeats}


def pooled_tests(recs: Records, names: list[str]) -> list[list]:
    """Welch's t-test over strategy means of E2 (evolved for j) against E1 (for i), on i."""
    out = []
    for on in names:
        own = tables.strategy_means(recs.evaluations, distribution=on, evolved_distribution=on)
        row = []
        for ev in names:
            other = tables.strategy_means(recs.evaluations, distribution=on, evolved_distribution=ev)
            row.append(t_test(other, own))
        out.append(row)
    return out


def stars(p: float) -> str:
    """Significance marks: * p < 0.05, ** p < 0.01, *** p < 0.001."""
    if not np.isfinite(p):
        return ""
    return "***" if p < 1e-3 else "**" if p < 1e-2 else "*" if p < 0.05 else ""


def sections(recs: Records, s: Settings) -> list[tuple[str, str]]:
    names = names_of(s)
    n = len(names)
    header = ["measured on ↓ / evolved for →", *names]
    b = best_matrix(recs, names)
    t_best = tables.markdown(header, [[on, *[fmt_percent(b["flex"][i, j]) + stars(b["tests"][i][j].p)
                                             if i != j else fmt_percent(b["flex"][i, j]) for j in range(n)]]
                                      for i, on in enumerate(names)])
    best_rows = []
    for i, on in enumerate(names):
        for j, ev in enumerate(names):
            if i == j:
                continue
            t = b["tests"][i][j]
            best_rows.append([on, ev, f"r{b['repeats'][j]:02d}", fmt(b["means"][i, j]), fmt(b["means"][i, i]),
                              fmt_percent(b["flex"][i, j]), fmt_t(t)])
    t_best_tests = tables.markdown(["measured on", "evolved for", "best strategy", "E2", "E1", "E2/E1",
                                    "Student t-test over the hours"], best_rows)
    note_best = (f"**The paper's statistic.** On the row's distribution, E1 is the efficiency of the best of the "
                 f"{s.repeats} strategies evolved for it and E2 that of the best strategy evolved for the column's "
                 f"(best: the highest final GA fitness), each measured on {s.runs} hours with the `{s.error_name}` "
                 f"error and {s.robots} robots; Student's two-sample t-test over the hours (df = {2 * s.runs - 2}); "
                 f"marks: * p < 0.05, ** p < 0.01, *** p < 0.001.")
    means, sds, flex = matrix(recs, names)
    pooled = pooled_tests(recs, names)
    t_flex = tables.markdown(header, [[on, *[fmt_percent(flex[i, j]) + (stars(pooled[i][j].p) if i != j else "")
                                             for j in range(n)]] for i, on in enumerate(names)])
    t_eff = tables.markdown(header, [[on, *[fmt_mean_sd(tables.group_summary(
        recs.evaluations, distribution=on, evolved_distribution=ev)) for ev in names]]
        for on in names])
    tests = []
    for i, on in enumerate(names):
        for j, ev in enumerate(names):
            if ev == on:
                continue
            t = pooled[i][j]
            tests.append([on, ev, fmt_percent(flex[i, j]), f"{t.t:.2f}" if t.n_a > 1 and t.n_b > 1 else "n/a", fmt_p(t.p)])
    t_tests = tables.markdown(["measured on", "evolved for", "E2/E1", "Welch t (strategies)", "p"], tests)
    note = (f"**Across the {s.repeats} evolutions** (not the paper's statistic): E1: resources collected per hour "
            f"on the row's distribution by all the strategies evolved for it; E2: by all the strategies evolved "
            f"for the column's distribution; both with the `{s.error_name}` error and {s.robots} robots, over "
            f"{s.repeats} strategies × {s.runs} hours. The tests compare the {s.repeats} strategy means of E2 "
            f"and E1 (Welch, two-sided); marks as above.")
    off = [(b["flex"][i, j], names[i], names[j]) for i in range(n) for j in range(n) if i != j
           and np.isfinite(b["flex"][i, j])]
    ref = paper.get("swapped_loss")
    rows = []
    if off:
        worst = min(off)
        loss = 1 - worst[0]
        rows.append([f"largest loss of a strategy on another distribution (best strategies): on {worst[1]}, "
                     f"evolved for {worst[2]}", fmt_percent(loss), f"up to {paper.percent(ref)}",
                     paper.difference(loss, ref)])
    t_paper = (tables.markdown(["quantity", "measured", "paper", "difference"], rows) + "\n\n"
               + "The paper cites this loss from Letendre & Moses (2013) for their strategies; it is a comparison, "
                 "not a figure this study must match. " + paper.sources([ref]))
    sig = sum(1 for i in range(n) for j in range(n) if i != j and b["tests"][i][j].p < 0.05 and b["tests"][i][j].t < 0)
    claim = tables.markdown(["claim", "statistic (measured)", "verdict"], [[
        "strategies swapped between distributions lose efficiency (the comparison the paper draws with "
        "Letendre & Moses 2013: up to 50 %)",
        f"{sig} of {n * (n - 1)} off-diagonal best strategies significantly below the distribution's own "
        f"(Student, p < 0.05); E2/E1 from {fmt_percent(min(o[0] for o in off)) if off else 'n/a'} to "
        f"{fmt_percent(max(o[0] for o in off)) if off else 'n/a'}",
        paper.verdict(None if not off else sig > 0)]])
    claim += ("\n\nIt holds when at least one swapped best strategy is significantly below the distribution's own. "
              "The abstract's three claims (communication, memory, dispersal) are tested in the error-tolerance "
              "and scalability reports; flexibility tests none of them.")
    groups = [(d, {"distribution": d}) for d in names]
    return [("Flexibility E2/E1: the best strategies (the paper's statistic)",
             t_best + "\n\n" + note_best + "\n\n" + t_best_tests),
            ("Flexibility E2/E1 across the evolutions", t_flex + "\n\n" + note),
            ("Efficiency across the evolutions (resources per hour, mean ± sd over all hours)", t_eff),
            ("Is E2 different from E1? (across the evolutions)", t_tests),
            ("The paper's numbers", t_paper),
            ("The abstract's claims", claim),
            ("Evolved parameters (mean ± sd over repeats)", tables.parameter_table(recs.strategies, groups))]


def _heat(ax, names, flex, tests, title, clim, rows_named=True):
    n = len(names)
    im = ax.imshow(100 * flex, cmap="viridis", vmin=clim[0], vmax=clim[1])
    ax.set_xticks(range(n))
    ax.set_xticklabels(names)
    ax.set_yticks(range(n))
    ax.set_yticklabels(names if rows_named else [])
    ax.set_xlabel("evolved for")
    if rows_named:
        ax.set_ylabel("measured on")
    lo, hi = im.get_clim()
    for i in range(n):
        for j in range(n):
            light = np.isfinite(flex[i, j]) and 100 * flex[i, j] > (lo + hi) / 2  # viridis is light there
            mark = stars(tests[i][j].p) if i != j else ""
            ax.text(j, i, fmt_percent(flex[i, j]) + ("\n" + mark if mark else ""), ha="center", va="center",
                    fontsize=11, color="black" if light else "white")
    ax.set_title(title, fontsize=10)
    return im


def draw(recs: Records, s: Settings, out: Path) -> list[tuple[Path, str]]:
    names = names_of(s)
    out = Path(out)
    b = best_matrix(recs, names)
    _, _, flex = matrix(recs, names)
    both = 100 * np.concatenate([b["flex"].ravel(), flex.ravel()])
    clim = (min(50.0, float(np.nanmin(both))), max(100.0, float(np.nanmax(both))))  # one scale for both
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11.5, 4.8))
    _heat(ax, names, b["flex"], b["tests"], "the best strategies (paper's statistic)\nStudent t over hours", clim)
    im = _heat(bx, names, flex, pooled_tests(recs, names),
               f"across the {s.repeats} evolutions\nWelch t over strategy means", clim, rows_named=False)
    fig.colorbar(im, ax=[ax, bx], label="E2/E1 (%)", shrink=0.85)
    fig.suptitle("Flexibility: efficiency relative to the distribution's own strategy "
                 "(* p < 0.05, ** p < 0.01, *** p < 0.001)", fontsize=10)
    save_figure(fig, out / "flexibility.png")
    made = [(out / "flexibility.png", "Flexibility E2/E1 as heat maps with significance marks: the best strategies "
                                      "(left) and across the evolutions (right)")]
    panels = [(d, [("evolved with error", {"distribution": d})]) for d in names]
    made.append((figures.fitness_panels(recs.generations, panels, out / "fitness_curves.png",
                                        "Fitness per generation, averaged over repeats", s.evaluations),
                 "Best (solid) and mean (dashed) fitness per generation, averaged over repeats"))
    return made
