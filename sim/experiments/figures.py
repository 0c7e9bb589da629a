"""Figures shared by the studies, drawn from the flat records only."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from harvester_common.params import PARAMETERS  # noqa: E402

from ..pictures import save_figure  # noqa: E402

COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink",
           "tab:grey", "tab:olive", "tab:cyan")


def matches(row: dict, where: dict) -> bool:
    return all(row.get(k) == v for k, v in where.items())


def mean_curve(generations: list[dict], where: dict, column: str) -> tuple[np.ndarray, np.ndarray]:
    """Generation numbers and the column averaged over the units (repeats) that match."""
    by_gen: dict[int, list[float]] = {}
    for r in generations:
        if matches(r, where):
            by_gen.setdefault(int(r["generation"]), []).append(float(r[column]))
    gens = np.array(sorted(by_gen))
    return gens, np.array([np.mean(by_gen[g]) for g in gens])


def fitness_panels(generations: list[dict], panels: list[tuple[str, list[tuple[str, dict]]]],
                   path: Path, title: str, evaluations: int | None = None) -> Path:
    """One panel per (title, lines); each line (label, selection) drawn as best (solid) and mean
    (dashed) fitness per generation, averaged over repeats. Fitness is the total collected over a
    swarm's `evaluations` hours of a generation, which the axis says."""
    cols = min(3, len(panels))
    rows = math.ceil(len(panels) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 3.6 * rows), squeeze=False, sharey=False)
    for ax, (panel_title, lines) in zip(axes.flat, panels):
        for k, (label, where) in enumerate(lines):
            colour = COLOURS[k % len(COLOURS)]
            g, best = mean_curve(generations, where, "best")
            _, mean = mean_curve(generations, where, "mean")
            if g.size:
                ax.plot(g, best, color=colour, label=f"{label}: best")
                ax.plot(g, mean, color=colour, ls="--", label=f"{label}: mean")
        ax.set_title(panel_title)
        ax.set_xlabel("generation")
        ax.set_ylabel("fitness: resources collected, total over "
                      + (f"{evaluations} hour{'' if evaluations == 1 else 's'}" if evaluations
                         else "the evaluation hours"), fontsize=8)
        ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(panels):]:
        ax.set_visible(False)
    fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path)
    return path


def grouped_bars(ax, categories: list[str], series: list[tuple[str, list[float], list[float]]],
                 ylabel: str) -> None:
    """Bars of `series` (label, means, sds) side by side for every category, ± one sd."""
    width = 0.8 / max(1, len(series))
    x = np.arange(len(categories))
    for k, (label, means, sds) in enumerate(series):
        sds = [0.0 if not math.isfinite(s) else s for s in sds]
        ax.bar(x + (k - (len(series) - 1) / 2) * width, means, width, yerr=sds, capsize=3,
               label=label, color=COLOURS[k % len(COLOURS)])
    ax.set_xticks(x)
    ax.set_xticklabels(categories)
    ax.set_ylabel(ylabel)
    ax.grid(axis="y", alpha=0.3)


def ci_bars(ax, categories: list[str], series: list[tuple[str, list[float], list[tuple[float, float]]]],
            ylabel: str, floor: float | None = 0.0) -> None:
    """Bars of `series` (label, means, (low, high) 95 % confidence intervals) side by side for every
    category; the interval is drawn asymmetric around the mean and cut at `floor` (0 for quantities
    that cannot be negative), so a bar never claims an impossible value."""
    width = 0.8 / max(1, len(series))
    x = np.arange(len(categories))
    for k, (label, means, cis) in enumerate(series):
        m = np.array(means, dtype=float)
        lo = np.array([c[0] for c in cis], dtype=float)
        hi = np.array([c[1] for c in cis], dtype=float)
        if floor is not None:
            lo = np.maximum(lo, floor)
        ok = np.isfinite(lo) & np.isfinite(hi) & np.isfinite(m)
        err = np.where(ok, np.vstack([m - lo, hi - m]), 0.0)
        ax.bar(x + (k - (len(series) - 1) / 2) * width, np.nan_to_num(m), width, yerr=err, capsize=3,
               label=label, color=COLOURS[k % len(COLOURS)])
    ax.set_xticks(x)
    ax.set_xticklabels(categories)
    ax.set_ylabel(ylabel)
    ax.grid(axis="y", alpha=0.3)


def parameter_label(p) -> str:
    """A parameter panel's axis: its symbol and unit ("–" for a pure number)."""
    unit = "dimensionless" if p.unit in ("-", "") else p.unit
    return f"{p.symbol} ({unit})"


def parameter_bars(strategies: list[dict], categories: list[tuple[str, dict]],
                   series: list[tuple[str, dict]], path: Path, title: str) -> Path:
    """Every parameter's mean over repeats with the 95 % CI of the mean (clipped at 0: every
    parameter is ≥ 0), per category and series."""
    from .stats import ci95

    fig, axes = plt.subplots(2, 4, figsize=(16, 7), squeeze=False)
    for ax, p in zip(axes.flat, PARAMETERS):
        data = []
        for label, swhere in series:
            means, cis = [], []
            for _, cwhere in categories:
                vals = np.array([r[p.name] for r in strategies if matches(r, {**cwhere, **swhere})])
                means.append(float(vals.mean()) if vals.size else math.nan)
                cis.append(ci95(vals))
            data.append((label, means, cis))
        ci_bars(ax, [c for c, _ in categories], data, parameter_label(p), floor=0.0)
        ax.set_title(f"{p.symbol}: {p.name}", fontsize=9)
    axes.flat[0].legend(fontsize=8)
    axes.flat[-1].set_visible(False)
    fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path)
    return path
