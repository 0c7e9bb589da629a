"""Scalability (spec §5): efficiency per robot as the swarm grows; scalability = E2/E1 with E1 the
per-robot efficiency of the smallest swarm (1 robot) and E2 that of a larger one.

(a) standard arena, power law, with error: evolved for each of the standard sizes (1, 3, 6),
    each measured on its own size;
(b) large arena, with error: evolved for each swarm size of the list, each measured on its own
    size; the strategy evolved for the reference size (6) measured on every size; and strategies
    evolved and measured with information use off (no site fidelity, no pheromones).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from harvester_common.errors import UserError
from harvester_common.params import PARAMETERS
from harvester_common.units import CELL_M

from ..pictures import save_figure
from . import figures, paper, tables
from .records import Records
from .settings import COMMON, Settings
from .stats import ci95, fmt, fmt_mean_sd, fmt_p, fmt_percent, fmt_t, ratio, spearman, summary, t_test
from .units import Evaluation, Evolution

NAME = "scalability"
USES = COMMON + ("standard_sizes", "large_sizes", "reference_size", "parts")
TITLE = "Scalability"
ERROR = "error"  # Settings.world: the worlds with the error of the setting `error`
STANDARD = "powerlaw"
LARGE = "large"
INFORMATION_FREE = ("probability_switch_to_search", "probability_return_to_nest", "uninformed_search_variation")
CURVES = (("own", "evolved for each size"), ("reference", "evolved for {ref} robots"),
          ("off", "information off, evolved for each size"))


def describe(s: Settings) -> str:
    parts = []
    if "standard" in s.parts:
        parts.append(f"(a) standard arena, power law, `{s.error_name}` error: {s.repeats} evolutions for each of "
                     f"{', '.join(map(str, s.standard_sizes))} robots, each strategy measured on its own "
                     f"size ({s.runs} new layouts)")
    if "large" in s.parts:
        parts.append(f"(b) large arena, `{s.error_name}` error: {s.repeats} evolutions for each of "
                     f"{', '.join(map(str, s.large_sizes))} robots with information use on and as many "
                     f"with it off, each measured on its own size; the {s.reference_size}-robot strategies "
                     f"(information on) also measured on every other size ({s.runs} new layouts each)")
    return "; ".join(parts) + "."


def _evaluation_labels(labels: dict) -> dict:
    return {f"evolved_{k}": v for k, v in labels.items() if k not in ("repeat", "part")} | {
        "repeat": labels["repeat"], "part": labels["part"]}


def plan(s: Settings) -> list:
    units = []
    if "standard" in s.parts:
        for n in s.standard_sizes:
            for r in range(s.repeats):
                labels = {"part": "standard", "distribution": STANDARD, "error": s.error_name, "robots": n,
                          "information": "on", "repeat": r}
                evo = Evolution(NAME, f"standard/evolve/n{n:04d}/r{r:02d}", labels, s.world(STANDARD, n, ERROR))
                units += [evo, Evaluation(NAME, f"standard/evaluate/n{n:04d}/r{r:02d}", _evaluation_labels(labels),
                                          evo.key, s.world(STANDARD, n, ERROR), s.runs)]
    if "large" in s.parts:
        if s.reference_size not in s.large_sizes:
            raise UserError(f"the reference swarm size {s.reference_size} must be one of the large-arena "
                            f"sizes {', '.join(map(str, s.large_sizes))}")
        for info in ("on", "off"):
            for n in s.large_sizes:
                for r in range(s.repeats):
                    labels = {"part": "large", "distribution": LARGE, "error": s.error_name, "robots": n,
                              "information": info, "repeat": r}
                    evo = Evolution(NAME, f"large/evolve/info-{info}/n{n:04d}/r{r:02d}", labels,
                                    s.world(LARGE, n, ERROR, info))
                    units += [evo, Evaluation(NAME, f"large/evaluate/info-{info}/n{n:04d}/r{r:02d}",
                                              _evaluation_labels(labels), evo.key, s.world(LARGE, n, ERROR, info),
                                              s.runs, dispersal=True)]
        ref = s.reference_size
        for n in s.large_sizes:
            if n == ref:  # its own-size measurement already is the reference curve's point
                continue
            for r in range(s.repeats):
                labels = {"part": "large", "distribution": LARGE, "error": s.error_name, "robots": ref,
                          "information": "on", "repeat": r}
                units.append(Evaluation(NAME, f"large/evaluate/reference-n{ref:04d}/on-n{n:04d}/r{r:02d}",
                                        _evaluation_labels(labels), f"large/evolve/info-on/n{ref:04d}/r{r:02d}",
                                        s.world(LARGE, n, ERROR), s.runs, dispersal=True))
    return units


def curve_rows(recs: Records, s: Settings, curve: str) -> list[dict]:
    ev = [r for r in recs.evaluations if r.get("part") == "large"]
    if curve == "own":
        return [r for r in ev if r["evolved_information"] == "on" and r["evolved_robots"] == r["robots"]]
    if curve == "reference":
        return [r for r in ev if r["evolved_information"] == "on" and r["evolved_robots"] == s.reference_size]
    return [r for r in ev if r["evolved_information"] == "off"]


def per_robot_curve(rows: list[dict], sizes) -> list:
    """Per-robot efficiency summary at every size, and E2/E1 against the smallest size."""
    sums = [summary([r["per_robot"] for r in rows if r["robots"] == n]) for n in sizes]
    e1 = sums[0].mean
    return [(n, sm, ratio(sm.mean, e1)) for n, sm in zip(sizes, sums)]


def best_curve(recs: Records, sizes, part: str, information: str = "on", evolved_robots: int | None = None) -> list:
    """The paper's statistic at every size: the hours (per robot) of the best strategy (by final GA
    fitness) evolved for that size (or for evolved_robots), measured on that size; E2/E1 against
    the smallest size and Student's t-test of E2 against E1 over the hours."""
    hours = [tables.best_hours(recs, "per_robot", measured={"robots": n}, part=part, information=information,
                               robots=n if evolved_robots is None else evolved_robots) for n in sizes]
    repeats = [tables.best_repeat(recs.strategies, part=part, information=information,
                                  robots=n if evolved_robots is None else evolved_robots) for n in sizes]
    e1 = hours[0]
    return [{"robots": n, "summary": summary(h), "ci": ci95(h, 0.0), "repeat": r,
             "ratio": ratio(summary(h).mean, summary(e1).mean), "test": t_test(h, e1, welch=False)}
            for n, h, r in zip(sizes, hours, repeats)]


def _best_table(curve: list, ref_label: str, s: Settings) -> str:
    rows = [[c["robots"], f"r{c['repeat']:02d}" if c["repeat"] is not None else "n/a",
             f"{fmt(c['summary'].mean, 2)} [{fmt(c['ci'][0], 2)}, {fmt(c['ci'][1], 2)}]", fmt_percent(c["ratio"]),
             fmt_t(c["test"]) if k else "–"] for k, c in enumerate(curve)]
    return tables.markdown(["robots", "best strategy", "per robot per hour [95 % CI]", f"E2/E1 (vs {ref_label})",
                            "Student t-test against it, over the hours"], rows)


def robots_label(n: int) -> str:
    return f"{n} robot" if n == 1 else f"{n} robots"


def dispersal(recs: Records, part: str) -> list[list]:
    """Claim 3's statistics: Spearman's correlation over the strategies (information on) of the
    evolved p_s and ω with swarm size; lower p_s travels further before searching."""
    rows = [r for r in recs.strategies if r.get("part") == part and r["information"] == "on"]
    out = []
    for name, sym, sign in (("probability_switch_to_search", "p_s", -1), ("uninformed_search_variation", "ω", -1)):
        rho, p = spearman([r["robots"] for r in rows], [r[name] for r in rows])
        out.append([sym, name, rho, p, sign])
    return out


# The dispersal records of the large arena (kernel.DISPERSAL_NAMES): what is summed, what counts it.
DISTANCES = (("search", "search_distance_sum", "search_starts", "searches begin"),
             ("find", "find_distance_sum", "finds", "resources are found"))


def has_distances(recs: Records) -> bool:
    return any("search_distance_sum" in r for r in recs.evaluations if r.get("part") == "large")


def strategy_distances(recs: Records, s: Settings, curve: str, measure: str) -> list[tuple[int, float]]:
    """(swarm size measured on, mean distance from the nest in m) of every measured strategy of a
    curve: its summed distances over all its hours divided by their count (searches or finds)."""
    _, total, count, _ = next(d for d in DISTANCES if d[0] == measure)
    sums: dict[str, list] = {}
    for r in curve_rows(recs, s, curve):
        if total in r:
            acc = sums.setdefault(r["unit"], [r["robots"], 0.0, 0])
            acc[1] += r[total]
            acc[2] += r[count]
    return [(n, CELL_M * t / c if c else np.nan) for n, t, c in sums.values()]


def distance_trend(points: list[tuple[int, float]]) -> tuple[float, float, int]:
    """Spearman's ρ and p of distance against swarm size over the strategies, and their number."""
    pts = [(n, d) for n, d in points if np.isfinite(d)]
    rho, p = spearman([n for n, _ in pts], [d for _, d in pts])
    return rho, p, len(pts)


def _dispersal_table(recs: Records, s: Settings) -> str:
    sizes = sorted(s.large_sizes)
    header, cols = ["robots"], []
    for c, label in CURVES:
        for measure, _, _, what in DISTANCES:
            header.append(f"{label.format(ref=s.reference_size)}: where {what}")
            cols.append(strategy_distances(recs, s, c, measure))
    rows = [[n] + [fmt_mean_sd(summary([d for m, d in col if m == n and np.isfinite(d)]), 1) for col in cols]
            for n in sizes]
    trends = []
    for (c, label) in CURVES:
        for measure, _, _, what in DISTANCES:
            rho, p, k = distance_trend(strategy_distances(recs, s, c, measure))
            trends.append(f"{label.format(ref=s.reference_size)}, where {what}: ρ = {fmt(rho, 2)}, p = {fmt_p(p)} "
                          f"({k} strategies)")
    return (tables.markdown(header, rows)
            + "\n\nMean distance from the nest (m; mean ± sd over the strategies, each strategy's distance the "
              "sum over all its measured hours divided by the number of searches begun or of finds). A search "
              "begins where uninformed travel switches to searching (p_s) or where informed travel arrives. "
              "Spearman's ρ against swarm size over the strategies: " + "; ".join(trends) + ". The "
              f"{s.reference_size}-robot strategy measured on every size shows how far finds move out only "
              "because more robots empty the piles near the nest faster.")


def claims(recs: Records, s: Settings) -> str:
    lines, verdicts = [], []
    for part in s.parts:
        stats = dispersal(recs, part)
        if not stats or not any(np.isfinite(x[2]) for x in stats):
            continue
        rho_ps, p_ps = stats[0][2], stats[0][3]
        text = "; ".join(f"{sym} against swarm size: Spearman ρ = {fmt(rho, 2)}, p = {fmt_p(p)}"
                         for sym, _, rho, p, _ in stats)
        ok = None if not np.isfinite(rho_ps) else bool(rho_ps < 0 and p_ps < 0.05)
        verdicts.append([f"3. greater dispersal with increasing swarm size ({'standard' if part == 'standard' else 'large'} arena)",
                         text, paper.verdict(ok)])
    measured = "large" in s.parts and has_distances(recs)
    if measured:
        for measure, _, _, what in DISTANCES:
            rho, p, k = distance_trend(strategy_distances(recs, s, "own", measure))
            ok = None if not np.isfinite(rho) else bool(rho > 0 and p < 0.05)
            verdicts.append([f"3. greater dispersal with increasing swarm size (large arena): where {what}",
                             f"mean distance from the nest of each strategy evolved for its size, against swarm "
                             f"size: Spearman ρ = {fmt(rho, 2)}, p = {fmt_p(p)} ({k} strategies)", paper.verdict(ok)])
    lines.append(tables.markdown(["claim", "statistic (measured)", "verdict"], verdicts) if verdicts else
                 "No strategies with information on: claim 3 is not tested.")
    lines += ["", "The claim holds on the evolved parameters when p_s falls with swarm size (ρ < 0, p < 0.05, over "
              "every evolution's final strategy): a lower p_s means an uninformed robot travels further from the "
              "nest before it searches. ω is shown beside it (a lower ω is a straighter, more dispersed search). "
              + ("It holds on the direct measure when the mean distance from the nest of the searches begun, and "
                 "of the finds, rises with swarm size (ρ > 0, p < 0.05, over the strategies evolved for each size, "
                 "each measured on its own size; the dispersal table gives the other curves). "
                 if measured else "The mean distance of searches and finds from the nest is measured in the large "
                                  "arena only, and this experiment's records do not hold it. ")
              + "The paper states no number for this claim."]
    return "\n".join(lines)


def sections(recs: Records, s: Settings) -> list[tuple[str, str]]:
    out = []
    if "standard" in s.parts:
        sizes = sorted(s.standard_sizes)
        curve = best_curve(recs, sizes, "standard")
        out.append(("(a) Standard arena: the best strategy of each size (the paper's statistic)",
                    _best_table(curve, robots_label(sizes[0]), s)
                    + f"\n\n**The paper's statistic.** At each size, the best of the {s.repeats} strategies evolved "
                      f"for it (by final GA fitness) measured on {s.runs} hours of its own size, power law with the "
                      f"`{s.error_name}` error; Student's two-sample t-test over the hours (df = {2 * s.runs - 2}) "
                      f"against the best {robots_label(sizes[0])} strategy. The paper states no scalability number "
                      f"in its text, so there is no paper column."))
        rows = [r for r in recs.evaluations if r.get("part") == "standard"]
        table = []
        for n, sm, rel in per_robot_curve(rows, sizes):
            total = summary([r["collected"] for r in rows if r["robots"] == n])
            table.append([n, total.n // max(1, s.runs), fmt_mean_sd(total), fmt_mean_sd(sm, 2), fmt_percent(rel)])
        out.append(("(a) Standard arena, power law, with error, across the evolutions",
                    tables.markdown(["robots", "strategies", "collected per hour", "per robot",
                                     f"E2/E1 (vs {robots_label(sizes[0])})"], table)
                    + f"\n\n**Across the {s.repeats} evolutions** (not the paper's statistic): every strategy "
                      f"measured on its own swarm size, {s.runs} hours each, pooled; sd over all hours."))
        groups = [(robots_label(n), {"part": "standard", "robots": n}) for n in sizes]
        out.append(("(a) Evolved parameters (mean ± sd over repeats)",
                    tables.parameter_table(recs.strategies, groups)))
    if "large" in s.parts:
        sizes = sorted(s.large_sizes)
        for c, label in CURVES:
            curve = best_curve(recs, sizes, "large", "off" if c == "off" else "on",
                               s.reference_size if c == "reference" else None)
            out.append((f"(b) Large arena, {label.format(ref=s.reference_size)}: the best strategy (the paper's statistic)",
                        _best_table(curve, robots_label(sizes[0]), s)))
        curves = {c: per_robot_curve(curve_rows(recs, s, c), sizes) for c, _ in CURVES}
        header = ["robots"]
        for c, label in CURVES:
            label = label.format(ref=s.reference_size)
            header += [f"{label}: per robot", "E2/E1"]
        table = []
        for k, n in enumerate(sizes):
            row = [n]
            for c, _ in CURVES:
                _, sm, rel = curves[c][k]
                row += [fmt_mean_sd(sm, 2), fmt_percent(rel)]
            table.append(row)
        out.append(("(b) Large arena, with error: resources collected per robot per hour, across the evolutions",
                    tables.markdown(header, table)
                    + f"\n\n**Across the {s.repeats} evolutions** (not the paper's statistic): E2/E1 is each "
                      f"column's per-robot efficiency relative to its own value at {robots_label(sizes[0])}; "
                      f"sd over all hours."))
        for info in ("on", "off"):
            groups = [(f"{n}", {"part": "large", "robots": n, "information": info}) for n in sizes]
            note = ("\n\nWith information off only p_s, p_r and ω act; the other four drift freely under "
                    "mutation and mean nothing.") if info == "off" else ""
            out.append((f"(b) Evolved parameters against swarm size, information {info} (mean ± sd)",
                        tables.parameter_table(recs.strategies, groups) + note))
        if has_distances(recs):
            out.append(("(b) Dispersal: mean distance from the nest of searches and finds", _dispersal_table(recs, s)))
    out.append(("The abstract's claims", claims(recs, s)))
    return out


def draw(recs: Records, s: Settings, out: Path) -> list[tuple[Path, str]]:
    out = Path(out)
    made = []
    if "standard" in s.parts:
        sizes = sorted(s.standard_sizes)
        curve = best_curve(recs, sizes, "standard")
        fig, ax = plt.subplots(figsize=(6, 4))
        figures.ci_bars(ax, [str(n) for n in sizes],
                        [("the best strategy evolved for the size", [c["summary"].mean for c in curve],
                          [c["ci"] for c in curve])], "resources per robot per hour")
        for k, c in enumerate(curve):
            top = c["ci"][1] if np.isfinite(c["ci"][1]) else c["summary"].mean
            ax.annotate(f"E2/E1 {fmt_percent(c['ratio'])}", (k, top), xytext=(0, 3), textcoords="offset points",
                        ha="center", fontsize=8)
        ax.set_xlabel("swarm size (robots)")
        ax.set_title("(a) Standard arena, power law, with error: best strategies, 95 % CI", fontsize=10)
        save_figure(fig, out / "standard_efficiency.png")
        made.append((out / "standard_efficiency.png",
                     "(a) Efficiency per robot of each size's best strategy in the standard arena (mean and 95 % "
                     "confidence interval over its hours), E2/E1 above each bar"))
        panels = [(robots_label(n), [("evolved with error", {"part": "standard", "robots": n})]) for n in sizes]
        made.append((figures.fitness_panels(recs.generations, panels, out / "standard_fitness_curves.png",
                                            "(a) Fitness per generation, averaged over repeats", s.evaluations),
                     "(a) Best (solid) and mean (dashed) fitness per generation"))
    if "large" in s.parts:
        sizes = sorted(s.large_sizes)
        fig, ax = plt.subplots(figsize=(7, 4.5))
        for k, (c, label) in enumerate(CURVES):
            pts = best_curve(recs, sizes, "large", "off" if c == "off" else "on",
                             s.reference_size if c == "reference" else None)
            m = np.array([p["summary"].mean for p in pts])
            err = np.array([[max(0.0, mi - p["ci"][0]) if np.isfinite(p["ci"][0]) else 0.0 for mi, p in zip(m, pts)],
                            [p["ci"][1] - mi if np.isfinite(p["ci"][1]) else 0.0 for mi, p in zip(m, pts)]])
            ax.errorbar(sizes, m, yerr=err, marker="o", ms=4, capsize=3, color=figures.COLOURS[k],
                        label=label.format(ref=s.reference_size))
        ax.set_xscale("log")
        ax.set_xticks(sizes)
        ax.set_xticklabels([str(n) for n in sizes])
        ax.minorticks_off()
        ax.set_xlabel("swarm size (robots, log scale)")
        ax.set_ylabel("resources per robot per hour")
        ax.set_title("(b) Large arena, with error: best strategies, 95 % CI", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        save_figure(fig, out / "large_efficiency_per_robot.png")
        made.append((out / "large_efficiency_per_robot.png", "(b) Efficiency per robot against swarm size"))

        fig, axes = plt.subplots(2, 4, figsize=(16, 7))
        for ax, p in zip(axes.flat, PARAMETERS):
            # with information off only p_s, p_r and ω act: the other genes drift and mean nothing
            kinds = ("on", "off") if p.name in INFORMATION_FREE else ("on",)
            for k, info in enumerate(kinds):
                m, lo, hi = [], [], []
                for n in sizes:
                    vals = [r[p.name] for r in recs.strategies
                            if r.get("part") == "large" and r["robots"] == n and r["information"] == info]
                    sm, ci = summary(vals), ci95(vals)
                    m.append(sm.mean)
                    # the 95 % CI of the mean, cut at 0 (no parameter is negative)
                    lo.append(sm.mean - max(0.0, ci[0]) if np.isfinite(ci[0]) else 0.0)
                    hi.append(ci[1] - sm.mean if np.isfinite(ci[1]) else 0.0)
                ax.errorbar(sizes, m, yerr=[lo, hi], marker="o", ms=3, capsize=2, color=figures.COLOURS[k],
                            label=f"information {info}")
            ax.set_xscale("log")
            ax.set_xticks(sizes)
            ax.set_xticklabels([str(n) for n in sizes], fontsize=7)
            ax.minorticks_off()
            ax.set_title(f"{p.symbol}: {p.name}", fontsize=9)
            ax.set_xlabel("swarm size (robots)")
            ax.set_ylabel(figures.parameter_label(p))
            ax.grid(alpha=0.3)
        axes.flat[0].legend(fontsize=8)
        axes.flat[-1].set_visible(False)
        fig.suptitle("(b) Evolved parameters against swarm size (mean, 95 % CI clipped at 0); information off "
                     "is drawn for p_s, p_r and ω, the only ones that act without it")
        fig.tight_layout()
        save_figure(fig, out / "large_parameters.png")
        made.append((out / "large_parameters.png", "(b) Each parameter against swarm size"))
        if has_distances(recs):
            made.append(_draw_dispersal(recs, s, out / "large_dispersal.png"))
        panels = [(robots_label(n), [(f"information {i}", {"part": "large", "robots": n, "information": i})
                                   for i in ("on", "off")]) for n in sizes]
        made.append((figures.fitness_panels(recs.generations, panels, out / "large_fitness_curves.png",
                                            "(b) Fitness per generation, averaged over repeats", s.evaluations),
                     "(b) Best (solid) and mean (dashed) fitness per generation"))
    return made


def _draw_dispersal(recs: Records, s: Settings, path: Path) -> tuple[Path, str]:
    sizes = sorted(s.large_sizes)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for ax, (measure, _, _, what) in zip(axes, DISTANCES):
        for k, (c, label) in enumerate(CURVES):
            pts = strategy_distances(recs, s, c, measure)
            m, lo, hi = [], [], []
            for n in sizes:
                vals = [d for size, d in pts if size == n and np.isfinite(d)]
                sm, ci = summary(vals), ci95(vals, 0.0)
                m.append(sm.mean)
                lo.append(sm.mean - ci[0] if np.isfinite(ci[0]) else 0.0)
                hi.append(ci[1] - sm.mean if np.isfinite(ci[1]) else 0.0)
            ax.errorbar(sizes, m, yerr=[lo, hi], marker="o", ms=4, capsize=3, color=figures.COLOURS[k],
                        label=label.format(ref=s.reference_size))
        ax.set_xscale("log")
        ax.set_xticks(sizes)
        ax.set_xticklabels([str(n) for n in sizes], fontsize=8)
        ax.minorticks_off()
        ax.set_xlabel("swarm size (robots, log scale)")
        ax.set_ylabel("mean distance from the nest (m)")
        ax.set_title(f"where {what}", fontsize=10)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("(b) Large arena, with error: dispersal against swarm size (mean over strategies, 95 % CI "
                 "clipped at 0)")
    fig.tight_layout()
    save_figure(fig, path)
    return path, "(b) Mean distance from the nest of the searches begun and of the finds, against swarm size"
