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

from ..errors import UserError
from ..params import PARAMETERS
from ..pictures import save_figure
from . import figures, tables
from .records import Records
from .settings import COMMON, Settings
from .stats import fmt_mean_sd, fmt_percent, ratio, summary
from .units import Evaluation, Evolution

NAME = "scalability"
USES = COMMON + ("standard_sizes", "large_sizes", "reference_size", "parts")
TITLE = "Scalability"
ERROR = "iant"
STANDARD = "powerlaw"
LARGE = "large"
INFORMATION_FREE = ("probability_switch_to_search", "probability_return_to_nest", "uninformed_search_variation")
CURVES = (("own", "evolved for each size"), ("reference", "evolved for {ref} robots"),
          ("off", "information off, evolved for each size"))


def describe(s: Settings) -> str:
    parts = []
    if "standard" in s.parts:
        parts.append(f"(a) standard arena, power law, iAnt error: {s.repeats} evolutions for each of "
                     f"{', '.join(map(str, s.standard_sizes))} robots, each strategy measured on its own "
                     f"size ({s.runs} new layouts)")
    if "large" in s.parts:
        parts.append(f"(b) large arena, iAnt error: {s.repeats} evolutions for each of "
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
                labels = {"part": "standard", "distribution": STANDARD, "error": ERROR, "robots": n,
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
                    labels = {"part": "large", "distribution": LARGE, "error": ERROR, "robots": n,
                              "information": info, "repeat": r}
                    evo = Evolution(NAME, f"large/evolve/info-{info}/n{n:04d}/r{r:02d}", labels,
                                    s.world(LARGE, n, ERROR, info))
                    units += [evo, Evaluation(NAME, f"large/evaluate/info-{info}/n{n:04d}/r{r:02d}",
                                              _evaluation_labels(labels), evo.key, s.world(LARGE, n, ERROR, info),
                                              s.runs)]
        ref = s.reference_size
        for n in s.large_sizes:
            if n == ref:  # its own-size measurement already is the reference curve's point
                continue
            for r in range(s.repeats):
                labels = {"part": "large", "distribution": LARGE, "error": ERROR, "robots": ref,
                          "information": "on", "repeat": r}
                units.append(Evaluation(NAME, f"large/evaluate/reference-n{ref:04d}/on-n{n:04d}/r{r:02d}",
                                        _evaluation_labels(labels), f"large/evolve/info-on/n{ref:04d}/r{r:02d}",
                                        s.world(LARGE, n, ERROR), s.runs))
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


def sections(recs: Records, s: Settings) -> list[tuple[str, str]]:
    out = []
    if "standard" in s.parts:
        sizes = sorted(s.standard_sizes)
        rows = [r for r in recs.evaluations if r.get("part") == "standard"]
        table = []
        for n, sm, rel in per_robot_curve(rows, sizes):
            total = summary([r["collected"] for r in rows if r["robots"] == n])
            table.append([n, total.n // max(1, s.runs), fmt_mean_sd(total), fmt_mean_sd(sm, 2), fmt_percent(rel)])
        out.append(("(a) Standard arena, power law, with error",
                    tables.markdown(["robots", "strategies", "collected per hour", "per robot",
                                     f"E2/E1 (vs {sizes[0]} robot{'s' if sizes[0] > 1 else ''})"], table)
                    + f"\n\nEach strategy measured on its own swarm size, {s.runs} hours each; sd over all hours."))
        groups = [(f"{n} robots", {"part": "standard", "robots": n}) for n in sizes]
        out.append(("(a) Evolved parameters (mean ± sd over repeats)",
                    tables.parameter_table(recs.strategies, groups)))
    if "large" in s.parts:
        sizes = sorted(s.large_sizes)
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
        out.append(("(b) Large arena, with error: resources collected per robot per hour",
                    tables.markdown(header, table)
                    + f"\n\nE2/E1 is each column's per-robot efficiency relative to its own value at "
                      f"{sizes[0]} robot{'s' if sizes[0] > 1 else ''}; sd over all hours."))
        for info in ("on", "off"):
            groups = [(f"{n}", {"part": "large", "robots": n, "information": info}) for n in sizes]
            note = ("\n\nWith information off only p_s, p_r and ω act; the other four drift freely under "
                    "mutation and mean nothing.") if info == "off" else ""
            out.append((f"(b) Evolved parameters against swarm size, information {info} (mean ± sd)",
                        tables.parameter_table(recs.strategies, groups) + note))
    return out


def draw(recs: Records, s: Settings, out: Path) -> list[tuple[Path, str]]:
    out = Path(out)
    made = []
    if "standard" in s.parts:
        sizes = sorted(s.standard_sizes)
        rows = [r for r in recs.evaluations if r.get("part") == "standard"]
        curve = per_robot_curve(rows, sizes)
        fig, ax = plt.subplots(figsize=(6, 4))
        figures.grouped_bars(ax, [str(n) for n in sizes],
                             [("evolved for the size", [c[1].mean for c in curve], [c[1].sd for c in curve])],
                             "resources per robot per hour")
        for k, (_, sm, rel) in enumerate(curve):
            top = sm.mean + (sm.sd if np.isfinite(sm.sd) else 0.0)
            ax.annotate(f"E2/E1 {fmt_percent(rel)}", (k, top), xytext=(0, 3), textcoords="offset points",
                        ha="center", fontsize=8)
        ax.set_xlabel("robots")
        ax.set_title("(a) Standard arena, power law, with error (± one sd)")
        save_figure(fig, out / "standard_efficiency.png")
        made.append((out / "standard_efficiency.png",
                     "(a) Efficiency per robot in the standard arena, E2/E1 above each bar"))
        panels = [(f"{n} robots", [("evolved with error", {"part": "standard", "robots": n})]) for n in sizes]
        made.append((figures.fitness_panels(recs.generations, panels, out / "standard_fitness_curves.png",
                                            "(a) Fitness per generation, averaged over repeats"),
                     "(a) Best (solid) and mean (dashed) fitness per generation"))
    if "large" in s.parts:
        sizes = sorted(s.large_sizes)
        fig, ax = plt.subplots(figsize=(7, 4.5))
        for k, (c, label) in enumerate(CURVES):
            pts = per_robot_curve(curve_rows(recs, s, c), sizes)
            m = np.array([p[1].mean for p in pts])
            sd = np.array([0.0 if not np.isfinite(p[1].sd) else p[1].sd for p in pts])
            ax.errorbar(sizes, m, yerr=sd, marker="o", ms=4, capsize=3, color=figures.COLOURS[k],
                        label=label.format(ref=s.reference_size))
        ax.set_xscale("log")
        ax.set_xticks(sizes)
        ax.set_xticklabels([str(n) for n in sizes])
        ax.minorticks_off()
        ax.set_xlabel("swarm size (robots, log scale)")
        ax.set_ylabel("resources per robot per hour")
        ax.set_title("(b) Large arena, with error (± one sd)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        save_figure(fig, out / "large_efficiency_per_robot.png")
        made.append((out / "large_efficiency_per_robot.png", "(b) Efficiency per robot against swarm size"))

        fig, axes = plt.subplots(2, 4, figsize=(16, 7))
        for ax, p in zip(axes.flat, PARAMETERS):
            # with information off only p_s, p_r and ω act: the other genes drift and mean nothing
            kinds = ("on", "off") if p.name in INFORMATION_FREE else ("on",)
            for k, info in enumerate(kinds):
                m, sd = [], []
                for n in sizes:
                    sm = summary([r[p.name] for r in recs.strategies
                                  if r.get("part") == "large" and r["robots"] == n and r["information"] == info])
                    m.append(sm.mean)
                    sd.append(0.0 if not np.isfinite(sm.sd) else sm.sd)
                ax.errorbar(sizes, m, yerr=sd, marker="o", ms=3, capsize=2, color=figures.COLOURS[k],
                            label=f"information {info}")
            ax.set_xscale("log")
            ax.set_xticks(sizes)
            ax.set_xticklabels([str(n) for n in sizes], fontsize=7)
            ax.minorticks_off()
            ax.set_title(f"{p.symbol}: {p.name}", fontsize=9)
            ax.set_xlabel("swarm size")
            ax.grid(alpha=0.3)
        axes.flat[0].legend(fontsize=8)
        axes.flat[-1].set_visible(False)
        fig.suptitle("(b) Evolved parameters against swarm size (mean ± sd over repeats); information off "
                     "is drawn for p_s, p_r and ω, the only ones that act without it")
        fig.tight_layout()
        save_figure(fig, out / "large_parameters.png")
        made.append((out / "large_parameters.png", "(b) Each parameter against swarm size"))
        panels = [(f"{n} robots", [(f"information {i}", {"part": "large", "robots": n, "information": i})
                                   for i in ("on", "off")]) for n in sizes]
        made.append((figures.fitness_panels(recs.generations, panels, out / "large_fitness_curves.png",
                                            "(b) Fitness per generation, averaged over repeats"),
                     "(b) Best (solid) and mean (dashed) fitness per generation"))
    return made
