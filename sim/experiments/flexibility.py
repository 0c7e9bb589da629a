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
from .stats import fmt_mean_sd, fmt_p, fmt_percent, ratio, summary, t_test
from .units import Evaluation, Evolution

NAME = "flexibility"
USES = COMMON + ("robots", "distributions")
TITLE = "Flexibility"
ERROR = "iant"


def names_of(s: Settings) -> list[str]:
    return [get_distribution(d).name for d in s.distributions]


def describe(s: Settings) -> str:
    names = names_of(s)
    return (f"For each of {', '.join(names)}: {s.repeats} evolutions for {s.robots} robots with the iAnt "
            f"error; the best final strategy of each measured on {s.runs} new layouts of every one of "
            f"the {len(names)} distributions, with error.")


def plan(s: Settings) -> list:
    units = []
    for d in s.distributions:
        name = get_distribution(d).name
        for r in range(s.repeats):
            labels = {"distribution": name, "error": ERROR, "robots": s.robots, "information": "on", "repeat": r}
            evo = Evolution(NAME, f"evolve/{name}/r{r:02d}", labels, s.world(d, s.robots, ERROR))
            units.append(evo)
            for d2 in s.distributions:
                on = get_distribution(d2).name
                units.append(Evaluation(NAME, f"evaluate/{name}/r{r:02d}/on-{on}",
                                        {f"evolved_{k}": v for k, v in labels.items() if k != "repeat"}
                                        | {"repeat": r}, evo.key, s.world(d2, s.robots, ERROR), s.runs))
    return units


def matrix(recs: Records, names: list[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """means[i, j], sds[i, j]: collected on distribution i by strategies evolved for j;
    flexibility[i, j] = means[i, j] / means[i, i]."""
    n = len(names)
    means = np.full((n, n), np.nan)
    sds = np.full((n, n), np.nan)
    for i, on in enumerate(names):
        for j, evolved in enumerate(names):
            s = tables.group_summary(recs.evaluations, distribution=on, evolved_distribution=evolved)
            means[i, j], sds[i, j] = s.mean, s.sd
    flex = np.array([[ratio(means[i, j], means[i, i]) for j in range(n)] for i in range(n)])
    return means, sds, flex


def sections(recs: Records, s: Settings) -> list[tuple[str, str]]:
    names = names_of(s)
    means, sds, flex = matrix(recs, names)
    header = ["measured on ↓ / evolved for →", *names]
    t_flex = tables.markdown(header, [[on, *[fmt_percent(flex[i, j]) for j in range(len(names))]]
                                      for i, on in enumerate(names)])
    t_eff = tables.markdown(header, [[on, *[fmt_mean_sd(tables.group_summary(
        recs.evaluations, distribution=on, evolved_distribution=ev)) for ev in names]]
        for on in names])
    tests = []
    for on in names:
        own = tables.strategy_means(recs.evaluations, distribution=on, evolved_distribution=on)
        for ev in names:
            if ev == on:
                continue
            other = tables.strategy_means(recs.evaluations, distribution=on, evolved_distribution=ev)
            t = t_test(other, own)
            tests.append([on, ev, fmt_percent(ratio(summary(other).mean, summary(own).mean)),
                          f"{t.t:.2f}" if t.n_a > 1 and t.n_b > 1 else "n/a", fmt_p(t.p)])
    t_tests = tables.markdown(["measured on", "evolved for", "E2/E1", "Welch t (strategies)", "p"], tests)
    note = (f"E1: resources collected per hour on the row's distribution by the strategies evolved for it; "
            f"E2: by the strategies evolved for the column's distribution; both with the iAnt error and "
            f"{s.robots} robots, over {s.repeats} strategies × {s.runs} hours. The tests compare the "
            f"{s.repeats} strategy means of E2 and E1 (Welch, two-sided).")
    groups = [(d, {"distribution": d}) for d in names]
    return [("Flexibility E2/E1", t_flex + "\n\n" + note),
            ("Efficiency (resources per hour, mean ± sd over all hours)", t_eff),
            ("Is E2 different from E1?", t_tests),
            ("Evolved parameters (mean ± sd over repeats)", tables.parameter_table(recs.strategies, groups))]


def draw(recs: Records, s: Settings, out: Path) -> list[tuple[Path, str]]:
    names = names_of(s)
    out = Path(out)
    _, _, flex = matrix(recs, names)
    fig, ax = plt.subplots(figsize=(5.6, 4.6))
    im = ax.imshow(100 * flex, cmap="viridis", vmin=min(50.0, float(np.nanmin(100 * flex))),
                   vmax=max(100.0, float(np.nanmax(100 * flex))))
    ax.set_xticks(range(len(names)))
    ax.set_xticklabels(names)
    ax.set_yticks(range(len(names)))
    ax.set_yticklabels(names)
    ax.set_xlabel("evolved for")
    ax.set_ylabel("measured on")
    lo, hi = im.get_clim()
    for i in range(len(names)):
        for j in range(len(names)):
            light = np.isfinite(flex[i, j]) and 100 * flex[i, j] > (lo + hi) / 2  # viridis is light there
            ax.text(j, i, fmt_percent(flex[i, j]), ha="center", va="center", fontsize=11,
                    color="black" if light else "white")
    fig.colorbar(im, ax=ax, label="E2/E1 (%)")
    ax.set_title("Flexibility: efficiency relative to the own strategy")
    save_figure(fig, out / "flexibility.png")
    made = [(out / "flexibility.png", "Flexibility E2/E1 as a heat map")]
    panels = [(d, [("evolved with error", {"distribution": d})]) for d in names]
    made.append((figures.fitness_panels(recs.generations, panels, out / "fitness_curves.png",
                                        "Fitness per generation, averaged over repeats"),
                 "Best (solid) and mean (dashed) fitness per generation, averaged over repeats"))
    return made
