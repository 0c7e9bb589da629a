"""Error tolerance (spec §5): per distribution, strategies evolved without error (E1) and with the
iAnt error (E2), all measured in a world with error; tolerance = (E2 − E1)/E1."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from ..decisions import poisson_cdf
from ..pictures import save_figure
from ..worlds import get_distribution
from . import figures, tables
from .records import Records
from .settings import COMMON, Settings
from .stats import fmt, fmt_p, fmt_percent, summary, t_test, tolerance
from .units import Evaluation, Evolution

NAME = "error-tolerance"
USES = COMMON + ("robots", "distributions")
TITLE = "Error tolerance"
ERRORS = ("none", "iant")  # evolved without error (E1), with the iAnt error (E2)
MEASURED_WITH = "iant"
LABEL = {"none": "evolved without error", "iant": "evolved with error"}


def describe(s: Settings) -> str:
    return (f"For each of {', '.join(distribution_names(s))}: {s.repeats} evolutions for {s.robots} robots "
            f"without error and {s.repeats} with the iAnt error; the best final strategy of each "
            f"measured on {s.runs} new layouts in a world with the iAnt error.")


def distribution_names(s: Settings) -> list[str]:
    return [get_distribution(d).name for d in s.distributions]


def plan(s: Settings) -> list:
    units = []
    for d in s.distributions:
        name = get_distribution(d).name
        for err in ERRORS:
            for r in range(s.repeats):
                labels = {"distribution": name, "error": err, "robots": s.robots, "information": "on",
                          "repeat": r}
                evo = Evolution(NAME, f"evolve/{name}/error-{err}/r{r:02d}", labels, s.world(d, s.robots, err))
                units.append(evo)
                units.append(Evaluation(NAME, f"evaluate/{name}/error-{err}/r{r:02d}",
                                        {f"evolved_{k}": v for k, v in labels.items() if k != "repeat"}
                                        | {"repeat": r}, evo.key, s.world(d, s.robots, MEASURED_WITH), s.runs))
    return units


def tolerance_rows(recs: Records, names: list[str]) -> list[dict]:
    """Per distribution: E1, E2 (means over every measured hour), tolerance, and Welch t-tests
    over the strategies' means (the independent replicates) and over all hours."""
    out = []
    for d in names:
        ev = [r for r in recs.evaluations if r["evolved_distribution"] == d]
        e1_runs = [r["collected"] for r in ev if r["evolved_error"] == "none"]
        e2_runs = [r["collected"] for r in ev if r["evolved_error"] == "iant"]
        e1_means = tables.strategy_means(ev, evolved_error="none")
        e2_means = tables.strategy_means(ev, evolved_error="iant")
        e1, e2 = summary(e1_runs), summary(e2_runs)
        out.append({"distribution": d, "E1": e1, "E2": e2, "tolerance": tolerance(e2.mean, e1.mean),
                    "test_strategies": t_test(e2_means, e1_means),
                    "test_hours": t_test(e2_runs, e1_runs),
                    "sd_strategies": (summary(e1_means).sd, summary(e2_means).sd)})
    return out


def sections(recs: Records, s: Settings) -> list[tuple[str, str]]:
    names = distribution_names(s)
    rows = tolerance_rows(recs, names)
    eff = []
    for row in rows:
        for err, key, sd_s in (("none", "E1", row["sd_strategies"][0]), ("iant", "E2", row["sd_strategies"][1])):
            e = row[key]
            eff.append([row["distribution"], LABEL[err], e.n // max(1, s.runs), e.n, fmt(e.mean), fmt(e.sd),
                        fmt(sd_s)])
    t_eff = tables.markdown(["distribution", "strategy", "strategies", "hours", "mean collected",
                             "sd (hours)", "sd (strategy means)"], eff)
    tol = []
    for row in rows:
        ts, th = row["test_strategies"], row["test_hours"]
        tol.append([row["distribution"], fmt(row["E1"].mean), fmt(row["E2"].mean), fmt_percent(row["tolerance"]),
                    fmt(ts.t, 2), fmt(ts.df, 1), fmt_p(ts.p), fmt(th.t, 2), fmt_p(th.p)])
    t_tol = tables.markdown(["distribution", "E1 (evolved without error)", "E2 (evolved with error)",
                             "tolerance (E2 − E1)/E1", "t (strategies)", "df", "p (strategies)",
                             "t (hours)", "p (hours)"], tol)
    note = (f"E1 and E2 are resources collected per hour by {s.robots} robots in a world with the iAnt "
            f"error, averaged over every measured hour. The t-tests are Welch's two-sample tests of "
            f"E2 against E1, two-sided: over the strategies' means (n = {s.repeats} + {s.repeats}, the "
            f"independent evolutions) and over all hours (n = {s.repeats * s.runs} + {s.repeats * s.runs}; "
            f"it ignores that hours of one strategy are not independent replicates of evolution).")
    groups = [(f"{d}, {'no error' if e == 'none' else 'error'}", {"distribution": d, "error": e})
              for d in names for e in ERRORS]
    t_par = tables.parameter_table(recs.strategies, groups)
    return [("Efficiency in a world with error", t_eff), ("Error tolerance", t_tol + "\n\n" + note),
            ("Evolved parameters (mean ± sd over repeats)", t_par)]


def draw(recs: Records, s: Settings, out: Path) -> list[tuple[Path, str]]:
    names = distribution_names(s)
    out = Path(out)
    made = []
    panels = [(d, [(LABEL[e], {"distribution": d, "error": e}) for e in ERRORS]) for d in names]
    made.append((figures.fitness_panels(recs.generations, panels, out / "fitness_curves.png",
                                        "Fitness per generation, averaged over repeats"),
                 "Best (solid) and mean (dashed) fitness per generation, averaged over repeats"))

    rows = tolerance_rows(recs, names)
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    figures.grouped_bars(ax, names, [(LABEL["none"], [r["E1"].mean for r in rows], [r["E1"].sd for r in rows]),
                                     (LABEL["iant"], [r["E2"].mean for r in rows], [r["E2"].sd for r in rows])],
                         "resources collected per hour")
    ax.set_title(f"Efficiency in a world with error ({s.robots} robots), ± one sd")
    ax.legend(fontsize=8)
    save_figure(fig, out / "efficiency.png")
    made.append((out / "efficiency.png", "Efficiency (mean ± one sd over all measured hours)"))

    categories = [(d, {"distribution": d}) for d in names]
    series = [(LABEL[e], {"error": e}) for e in ERRORS]
    made.append((figures.parameter_bars(recs.strategies, categories, series, out / "parameters.png",
                                        "Evolved parameters, mean ± sd over repeats"),
                 "Evolved parameters (mean ± one sd over repeats)"))
    made.append((pheromone_figure(recs, names, out / "pheromones.png"),
                 "Pois(c, λ_lp), the probability of laying a pheromone, against c, and λ_pd"))
    return made


def pheromone_figure(recs: Records, names: list[str], path: Path) -> Path:
    cs = np.arange(1, 10)  # c = 1 + the neighbours detected (0–8)
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.2))
    for k, d in enumerate(names):
        colour = figures.COLOURS[k % len(figures.COLOURS)]
        for e, style in (("none", "--"), ("iant", "-")):
            lams = [r["rate_laying_pheromone"] for r in recs.strategies
                    if r["distribution"] == d and r["error"] == e]
            if not lams:
                continue
            # the mean over repeats of each strategy's curve (not the curve of the mean rate)
            curves = np.array([[poisson_cdf(float(c), float(lam)) for c in cs] for lam in lams])
            ax.plot(cs, curves.mean(axis=0), style, marker="o", ms=3, color=colour,
                    label=f"{d}, {'no error' if e == 'none' else 'error'}")
    ax.set_xlabel("c: resources sensed at the find (1 + neighbours detected)")
    ax.set_ylabel("Pois(c, λ_lp): probability of laying a pheromone")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    series = []
    for e in ERRORS:
        means, sds = [], []
        for d in names:
            s = summary([r["rate_pheromone_decay"] for r in recs.strategies
                         if r["distribution"] == d and r["error"] == e])
            means.append(s.mean)
            sds.append(s.sd)
        series.append((LABEL[e], means, sds))
    figures.grouped_bars(bx, names, series, "λ_pd (per tick)")
    bx.set_title("rate of pheromone decay, mean ± sd")
    bx.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)
    return path
