"""Error tolerance (spec §5): per distribution, strategies evolved without error (E1) and with the
iAnt error (E2), all measured in a world with error; tolerance = (E2 − E1)/E1."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib.pyplot as plt

from ..pictures import save_figure
from ..worlds import get_distribution
from . import figures, pheromone_findings, tables
from .records import Records
from .settings import COMMON, Settings
from . import paper
from .stats import ci95, fmt, fmt_mean_sd, fmt_p, fmt_percent, fmt_t, summary, t_test, tolerance
from .units import Evaluation, Evolution

NAME = "error-tolerance"
USES = COMMON + ("robots", "distributions")
TITLE = "Error tolerance"
NO_ERROR = "none"  # evolved without error (E1); E2 is evolved with the error of the setting `error`


def errors(s: Settings) -> tuple[str, str]:
    """The two error labels of the records: without (E1) and with error (E2), e.g. none, iant."""
    return NO_ERROR, s.error_name


def label(e: str) -> str:
    return "evolved without error" if e == NO_ERROR else "evolved with error"


def describe(s: Settings) -> str:
    return (f"For each of {', '.join(distribution_names(s))}: {s.repeats} evolutions for {s.robots} robots "
            f"without error and {s.repeats} with the `{s.error_name}` error; the best final strategy of "
            f"each evolution measured on {s.runs} new layouts in a world with the `{s.error_name}` error.")


def distribution_names(s: Settings) -> list[str]:
    return [get_distribution(d).name for d in s.distributions]


def plan(s: Settings) -> list:
    units = []
    for d in s.distributions:
        name = get_distribution(d).name
        for err in errors(s):
            for r in range(s.repeats):
                labels = {"distribution": name, "error": err, "robots": s.robots, "information": "on",
                          "repeat": r}
                world = "none" if err == NO_ERROR else "error"
                evo = Evolution(NAME, f"evolve/{name}/error-{err}/r{r:02d}", labels, s.world(d, s.robots, world))
                units.append(evo)
                units.append(Evaluation(NAME, f"evaluate/{name}/error-{err}/r{r:02d}",
                                        {f"evolved_{k}": v for k, v in labels.items() if k != "repeat"}
                                        | {"repeat": r}, evo.key, s.world(d, s.robots, "error"), s.runs))
    return units


def tolerance_rows(recs: Records, names: list[str], with_error: str = "iant") -> list[dict]:
    """Per distribution, across the evolutions: E1, E2 (means over every measured hour of every
    strategy), tolerance, and Welch t-tests over the strategies' means (the independent
    replicates) and over all hours."""
    out = []
    for d in names:
        ev = [r for r in recs.evaluations if r["evolved_distribution"] == d]
        e1_runs = [r["collected"] for r in ev if r["evolved_error"] == NO_ERROR]
        e2_runs = [r["collected"] for r in ev if r["evolved_error"] == with_error]
        e1_means = tables.strategy_means(ev, evolved_error=NO_ERROR)
        e2_means = tables.strategy_means(ev, evolved_error=with_error)
        e1, e2 = summary(e1_runs), summary(e2_runs)
        out.append({"distribution": d, "E1": e1, "E2": e2, "tolerance": tolerance(e2.mean, e1.mean),
                    "test_strategies": t_test(e2_means, e1_means),
                    "test_hours": t_test(e2_runs, e1_runs),
                    "sd_strategies": (summary(e1_means).sd, summary(e2_means).sd)})
    return out


def best_rows(recs: Records, names: list[str], with_error: str = "iant") -> list[dict]:
    """Per distribution, the paper's statistic: E1 and E2 are the hours of the single best
    strategy of each condition (by its final GA fitness); Student's two-sample t-test over the
    hours (df = 2·runs − 2, 198 for the paper's 100 + 100)."""
    out = []
    for d in names:
        e1 = tables.best_hours(recs, distribution=d, error=NO_ERROR)
        e2 = tables.best_hours(recs, distribution=d, error=with_error)
        s1, s2 = summary(e1), summary(e2)
        out.append({"distribution": d, "E1": s1, "E2": s2, "ci1": ci95(e1, 0.0), "ci2": ci95(e2, 0.0),
                    "repeats": (tables.best_repeat(recs.strategies, distribution=d, error=NO_ERROR),
                                tables.best_repeat(recs.strategies, distribution=d, error=with_error)),
                    "tolerance": tolerance(s2.mean, s1.mean), "test": t_test(e2, e1, welch=False)})
    return out


def _ci(ci: tuple[float, float]) -> str:
    return f"[{fmt(ci[0])}, {fmt(ci[1])}]"


def fitness_fall(recs: Records, d: str, with_error: str) -> float:
    """(F_none − F_error)/F_none of the mean fitness in the last generation, averaged over repeats."""
    finals = {}
    for e in (NO_ERROR, with_error):
        rows = [r for r in recs.generations if r["distribution"] == d and r["error"] == e]
        if not rows:
            return math.nan
        last = max(r["generation"] for r in rows)
        finals[e] = summary([r["mean"] for r in rows if r["generation"] == last]).mean
    return (finals[NO_ERROR] - finals[with_error]) / finals[NO_ERROR] if finals[NO_ERROR] else math.nan


def stable_generation(recs: Records, where: dict, within: float = 0.05, window: int = 10) -> int | None:
    """The first generation g from which the best fitness (averaged over repeats) has settled: the
    mean over generations g … g + window − 1 is within `within` of the mean over the last `window`
    generations (a window, since each generation is measured on fresh layouts and so is noisy).
    None without records."""
    g, best = figures.mean_curve(recs.generations, where, "best")
    if g.size == 0:
        return None
    w = max(1, min(window, g.size // 3))
    final = float(best[-w:].mean())
    for k in range(g.size - w + 1):
        if abs(float(best[k:k + w].mean()) - final) <= within * abs(final):
            return int(g[k])
    return int(g[-w])


def communication(recs: Records, d: str, e: str) -> dict:
    """Per strategy (one value per evolution), means over its hours of: pheromone waypoints laid
    per find, and the shares of trips that follow a pheromone or return by site fidelity."""
    by_unit: dict[str, list[dict]] = {}
    for r in recs.evaluations:
        if r["evolved_distribution"] == d and r["evolved_error"] == e:
            by_unit.setdefault(r["unit"], []).append(r)
    out = {"laid_per_find": [], "pheromone_share": [], "fidelity_share": []}
    for rows in by_unit.values():
        finds, trips = sum(r["finds"] for r in rows), sum(r["trips"] for r in rows)
        if finds:  # a strategy that found nothing laid nothing per find: it has no value
            out["laid_per_find"].append(sum(r["pheromones_laid"] for r in rows) / finds)
        out["pheromone_share"].append(sum(r["pheromone_trips"] for r in rows) / trips if trips else math.nan)
        out["fidelity_share"].append(sum(r["site_fidelity_trips"] for r in rows) / trips if trips else math.nan)
    return out


def claims(recs: Records, s: Settings, names: list[str]) -> str:
    """The abstract's claims that this study tests, each with its statistic and verdict."""
    err = s.error_name
    groups = [(d, e) for d in names for e in errors(s)]
    com = {g: communication(recs, *g) for g in groups}
    rows = []
    for d, e in groups:
        c = com[(d, e)]
        rows.append([d, label(e), *(fmt_mean_sd(summary(c[k]), 3) for k in
                                     ("laid_per_find", "pheromone_share", "fidelity_share"))])
    t_com = tables.markdown(["distribution", "strategy", "pheromones laid per find", "share of trips following "
                             "a pheromone", "share of trips by site fidelity"], rows)
    lines = [t_com, "", f"Mean ± sd over the {s.repeats} strategies of each condition (each strategy's value "
             f"over its {s.runs} hours), all measured in a world with the `{err}` error.", ""]
    verdicts = []
    fig7 = pheromone_findings.verdicts(recs.strategies, names, err, s.seed)
    if fig7:
        (text_a, ok_a), (text_b, ok_b) = fig7["a"], fig7["b"]
        ok = None if ok_a is None or ok_b is None else ok_a and ok_b
        verdicts += [
            ["1. increased communication when sensed information is reliable and resources are highly clustered",
             "Fig. 7 (clustered resources), which the paper's text reads as: sensor error selects pheromones "
             "\"laid under more conditions and that last longer\"",
             "Fig. 7a and 7b, the next two rows: holds when both hold", paper.verdict(ok)],
            [f"1, Fig. 7a: evolved with error, more likely to lay a pheromone at c ≤ {pheromone_findings.LOW_C}",
             "Fig. 7a: Pois(c, λ_lp) against c", text_a, paper.verdict(ok_a)],
            ["1, Fig. 7b: evolved with error, pheromones decay about 3.3 times slower", "Fig. 7b: λ_pd",
             text_b, paper.verdict(ok_b)]]
    if "powerlaw" in names and "clustered" in names:
        parts, ok = [], True
        for e in errors(s):
            pl, cl = com[("powerlaw", e)], com[("clustered", e)]
            sf, ph = summary(pl["fidelity_share"]).mean, summary(pl["pheromone_share"]).mean
            t = t_test(pl["pheromone_share"], cl["pheromone_share"])
            ok = ok and sf > ph and t.t < 0 and t.p < 0.05
            parts.append(f"{label(e)}: power law site fidelity {fmt(sf, 3)} vs pheromone {fmt(ph, 3)}; pheromone "
                         f"share power law vs clustered {fmt(ph, 3)} vs {fmt(summary(cl['pheromone_share']).mean, 3)} "
                         f"({fmt_t(t)})")
        verdicts.append(["2. less communication and more individual memory when cluster sizes vary (power law)",
                         "no figure in the paper's text (spec §8 restates none); this report's proxy: the shares "
                         "of trips by site fidelity and by pheromone (the simulator's counters, table above)",
                         "; ".join(parts), paper.verdict(ok)])
    best = best_rows(recs, names, err)
    tol = [f"{r['distribution']} {fmt_percent(r['tolerance'])} ({fmt_t(r['test'])})" for r in best]
    by = {r["distribution"]: r for r in best}
    sig = {d for d, r in by.items() if r["test"].p < 0.05 and r["test"].t > 0}
    ok = None
    if "clustered" in by:
        ok = ("clustered" in sig and ("powerlaw" not in by or by["powerlaw"]["tolerance"] > 0)
              and "random" not in sig)
    verdicts.append(["3. greater dispersal with increasing swarm size",
                     "the scalability study (its report: Spearman's ρ of p_s and of the distances of searches and "
                     "finds from the nest against swarm size)", "not in this study", paper.verdict(None)])
    verdicts.append(["error-tolerant strategies evolve: tolerance > 0 on clustered (p < 0.05) and on power law "
                     "(the paper's own p = 0.07), not significant on random",
                     "Fig. 6a (simulation, t(198)); Fig. 6b, the physical iAnts, is not simulated here",
                     "the best strategies: " + "; ".join(tol), paper.verdict(ok)])
    lines.append(tables.markdown(["claim", "stands for it", "statistic (measured)", "verdict"], verdicts))
    lines += ["", f"A claim holds when every comparison named goes the claimed way with p < 0.05: Fig. 7a by "
              f"Welch's t over the strategies at each c ≤ {pheromone_findings.LOW_C}, Fig. 7b by the Mann–Whitney "
              "test of λ_pd (both in the Fig. 7 section above), claim 2 by Welch over the strategies, tolerance by "
              "Student over the best strategies' hours (where power law need only be positive, since the paper's "
              "own test there gives p = 0.07)."]
    if fig7 and ("clustered", err) in com:
        share = {e: summary(com[("clustered", e)]["pheromone_share"]).mean for e in errors(s)}
        laid = {e: summary(com[("clustered", e)]["laid_per_find"]).mean for e in errors(s)}
        lines += ["", "**Claim 1 and Fig. 7.** Read word for word, \"when sensed information is reliable\" would have "
                  "the strategies evolved without error communicate more. Fig. 7, the evidence the paper gives on "
                  "communication under sensing error, runs the other way: the error-adapted strategies lay "
                  "pheromones under more conditions and keep them longer, which the paper reads as compensation (a "
                  "few detected neighbours, at 43 % neighbour detection, imply more resources actually present; "
                  "robots with error need longer to use a waypoint). The verdict above is on Fig. 7's two findings, "
                  "the paper's own statistics. The simulator's counters go Fig. 7's way too: on clustered resources "
                  f"the share of trips following a pheromone is {fmt(share[NO_ERROR], 3)} evolved without error "
                  f"and {fmt(share[err], 3)} with, and pheromones laid per find {fmt(laid[NO_ERROR], 3)} and "
                  f"{fmt(laid[err], 3)} (table above). The \"highly clustered\" half has no figure in the paper's text "
                  "as restated; the Fig. 7 section shows the laying probability and λ_pd of every distribution."]
    return "\n".join(lines)


def paper_checks(recs: Records, s: Settings, names: list[str]) -> str:
    """The paper's other numbers of this study beside the measured ones."""
    err = s.error_name
    rows = []
    for d in names:
        fall = fitness_fall(recs, d, err)
        ref = paper.get("fitness_fall", d)
        rows.append([f"fall in mean fitness due to error, last generation, {d}", fmt_percent(fall),
                     paper.percent(ref), paper.difference(fall, ref)])
    for d in names:
        for e in errors(s):
            gen = stable_generation(recs, {"distribution": d, "error": e})
            rows.append([f"generation from which the best fitness (10-generation mean) is within 5 % of its final value, {d}, "
                         f"{label(e)}", "n/a" if gen is None else str(gen),
                         f"about {paper.get('stabilises').get('value', '–')}", "–"])
    best = {r["distribution"]: r for r in best_rows(recs, names, err)}
    order_none = sorted(names, key=lambda d: -final_best(recs, d, NO_ERROR, s))
    order_err = sorted(names, key=lambda d: -best[d]["E2"].mean if math.isfinite(best[d]["E2"].mean) else 0)
    o = paper.get("ordering")
    rows.append(["order of efficiency without error (final best GA fitness per hour, evolved and evaluated "
                 "without error)", " > ".join(f"{d} {fmt(final_best(recs, d, NO_ERROR, s))}" for d in order_none),
                 o.get("without_error", "–"), "–"])
    rows.append(["order of efficiency with error (the best strategy evolved with error, measured with error)",
                 " > ".join(f"{d} {fmt(best[d]['E2'].mean)}" for d in order_err), o.get("with_error", "–"), "–"])
    for d in ("clustered", "powerlaw"):
        ref = paper.get("physical_error_tolerance", d)
        if d in best:
            rows.append([f"error tolerance on physical iAnts, {d} (the paper's robots; measured: this "
                         f"simulation's best-strategy tolerance)",
                         fmt_percent(best[d]["tolerance"]), paper.percent(ref), "–"])
    entries = [paper.get("fitness_fall", d) for d in names] + [paper.get("stabilises"), o]
    return (tables.markdown(["quantity", "measured", "paper", "difference"], rows) + "\n\n"
            + "Fitness falls are of the mean fitness of the population, averaged over repeats; differences in "
              "percentage points. " + paper.sources(entries))


def final_best(recs: Records, d: str, e: str, s: Settings) -> float:
    """The best fitness of the last generation per hour of evaluation, averaged over repeats."""
    g, best = figures.mean_curve(recs.generations, {"distribution": d, "error": e}, "best")
    return float(best[-1]) / s.evaluations if g.size else math.nan


def sections(recs: Records, s: Settings) -> list[tuple[str, str]]:
    names = distribution_names(s)
    err = s.error_name
    best = best_rows(recs, names, err)
    head = []
    for row in best:
        ref = paper.get("error_tolerance", row["distribution"])
        head.append([row["distribution"], f"r{row['repeats'][0]:02d}" if row["repeats"][0] is not None else "n/a",
                     f"{fmt(row['E1'].mean)} {_ci(row['ci1'])}",
                     f"r{row['repeats'][1]:02d}" if row["repeats"][1] is not None else "n/a",
                     f"{fmt(row['E2'].mean)} {_ci(row['ci2'])}", fmt_percent(row["tolerance"]),
                     paper.percent(ref), paper.difference(row["tolerance"], ref), fmt_t(row["test"]),
                     paper.test_text(ref)])
    t_head = tables.markdown(["distribution", "best without error", "E1 [95 % CI]", "best with error",
                              "E2 [95 % CI]", "tolerance (measured)", "tolerance (paper)", "difference",
                              "Student t-test (measured)", "t-test (paper)"], head)
    note_head = (f"**The paper's statistic.** For each condition the single best of the {s.repeats} final "
                 f"strategies (highest final GA fitness; `rNN` names its evolution) measured on its {s.runs} "
                 f"hours: E1 evolved without error, E2 with the `{err}` error, both resources collected per hour "
                 f"by {s.robots} robots in a world with the `{err}` error. Student's two-sample t-test of E2 against "
                 f"E1 over the hours (equal variances, two-sided, df = {2 * s.runs - 2}), as the paper's t(198). "
                 f"The difference is measured − paper in percentage points. "
                 + paper.sources([paper.get("error_tolerance", d) for d in names]))
    rows = tolerance_rows(recs, names, err)
    eff = []
    for row in rows:
        for e, key, sd_s in ((NO_ERROR, "E1", row["sd_strategies"][0]), (err, "E2", row["sd_strategies"][1])):
            x = row[key]
            eff.append([row["distribution"], label(e), x.n // max(1, s.runs), x.n, fmt(x.mean), fmt(x.sd),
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
    note = (f"**Across the {s.repeats} evolutions** (not the paper's statistic): E1 and E2 are resources "
            f"collected per hour by {s.robots} robots in a world with the `{err}` error, averaged over every "
            f"measured hour of all {s.repeats} strategies of a condition. The t-tests are Welch's two-sample "
            f"tests of E2 against E1, two-sided: over the strategies' means (n = {s.repeats} + {s.repeats}, the "
            f"independent evolutions) and over all hours (n = {s.repeats * s.runs} + {s.repeats * s.runs}; "
            f"it ignores that hours of one strategy are not independent replicates of evolution).")
    groups = [(f"{d}, {'no error' if e == NO_ERROR else 'error'}", {"distribution": d, "error": e})
              for d in names for e in errors(s)]
    t_par = tables.parameter_table(recs.strategies, groups)
    return [("Error tolerance: the best strategy of each condition (the paper's statistic)", t_head + "\n\n" + note_head),
            ("Error tolerance across the evolutions", t_tol + "\n\n" + note),
            ("Efficiency in a world with error, across the evolutions", t_eff),
            ("The paper's other numbers", paper_checks(recs, s, names)),
            (pheromone_findings.TITLE, pheromone_findings.section(recs.strategies, names, err, s.seed, s.repeats)),
            ("The abstract's claims", claims(recs, s, names)),
            ("Evolved parameters (mean ± sd over repeats)", t_par)]


def draw(recs: Records, s: Settings, out: Path) -> list[tuple[Path, str]]:
    names = distribution_names(s)
    err = s.error_name
    out = Path(out)
    made = []
    panels = [(d, [(label(e), {"distribution": d, "error": e}) for e in errors(s)]) for d in names]
    made.append((figures.fitness_panels(recs.generations, panels, out / "fitness_curves.png",
                                        "Fitness per generation, averaged over repeats", s.evaluations),
                 "Best (solid) and mean (dashed) fitness per generation, averaged over repeats"))

    rows = best_rows(recs, names, err)
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    figures.ci_bars(ax, names, [(label(NO_ERROR), [r["E1"].mean for r in rows], [r["ci1"] for r in rows]),
                                (label(err), [r["E2"].mean for r in rows], [r["ci2"] for r in rows])],
                    "resources collected per hour")
    ax.set_title(f"Efficiency of the best strategies, world with error ({s.robots} robots)", fontsize=10)
    ax.legend(fontsize=8)
    save_figure(fig, out / "efficiency.png")
    made.append((out / "efficiency.png", f"Efficiency of each condition's best strategy (mean and 95 % confidence "
                                         f"interval of the mean over its {s.runs} hours)"))

    categories = [(d, {"distribution": d}) for d in names]
    series = [(label(e), {"error": e}) for e in errors(s)]
    made.append((figures.parameter_bars(recs.strategies, categories, series, out / "parameters.png",
                                        "Evolved parameters: mean over repeats, 95 % CI of the mean (clipped at 0)"),
                 "Evolved parameters (mean over repeats and the 95 % confidence interval of the mean, clipped "
                 "at 0 where a parameter cannot be negative)"))
    made.append((pheromone_findings.figure(recs.strategies, names, out / "pheromones.png", err, s.seed),
                 "The paper's Fig. 7 on these strategies: Pois(c, λ_lp), the probability of laying a pheromone, "
                 "against c (each strategy and the mean with its 95 % CI), and each strategy's λ_pd, evolved "
                 "without and with error"))
    return made
