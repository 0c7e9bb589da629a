"""Figures shared by the studies, drawn from the flat records only."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..params import PARAMETERS  # noqa: E402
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
                   path: Path, title: str) -> Path:
    """One panel per (title, lines); each line (label, selection) drawn as best (solid) and mean
    (dashed) fitness per generation, averaged over repeats."""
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
        ax.set_ylabel("fitness (resources in the evaluations)")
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


def parameter_bars(strategies: list[dict], categories: list[tuple[str, dict]],
                   series: list[tuple[str, dict]], path: Path, title: str) -> Path:
    """Every parameter's mean ± sd over repeats, per category and series."""
    fig, axes = plt.subplots(2, 4, figsize=(16, 7), squeeze=False)
    for ax, p in zip(axes.flat, PARAMETERS):
        data = []
        for label, swhere in series:
            means, sds = [], []
            for _, cwhere in categories:
                vals = np.array([r[p.name] for r in strategies if matches(r, {**cwhere, **swhere})])
                means.append(float(vals.mean()) if vals.size else math.nan)
                sds.append(float(vals.std(ddof=1)) if vals.size > 1 else 0.0)
            data.append((label, means, sds))
        grouped_bars(ax, [c for c, _ in categories], data, p.symbol)
        ax.set_title(f"{p.symbol}: {p.name}", fontsize=9)
    axes.flat[0].legend(fontsize=8)
    axes.flat[-1].set_visible(False)
    fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path)
    return path
