"""Paired comparison of strategies: every strategy runs on the same layouts and seeds.

Run i of every strategy uses the layout and behaviour streams spawned from the root seed by
(evaluate, layout|behaviour, i), exactly as `harvester evaluate` does, so strategy A's run i and
strategy B's run i share their world: the difference of two strategies is measured run by run
(a paired design), which removes the layout-to-layout variation from the comparison. Two copies
of one strategy therefore differ by exactly 0 in every run.

Reported per strategy: the mean of resources collected per run with its 95 % confidence
interval (Student's t). Per strategy against the first one (the reference): the mean paired
difference with its 95 % CI, the paired t-test (scipy.stats.ttest_rel, two-sided) and the effect
size Cohen's d_z = mean(difference) / sd(difference).
"""

from __future__ import annotations

import argparse
import csv
import io
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from harvester_common.errors import UserError

from .options import (add_executor_options, add_world_options, fence_text, fence_words, strategy_defaults,
                      world_from_args)

# scipy.stats and the engine (numba) are imported in the functions that use them: the
# command's parser is built without them (harvester --help).
if TYPE_CHECKING:
    from .engine import WorldConfig


@dataclass(frozen=True)
class Entry:
    """One strategy of a comparison: its label, parameter vector and hash, and its world."""
    label: str
    vector: np.ndarray
    hash: str
    world: WorldConfig


@dataclass(frozen=True)
class MeanCI:
    label: str
    hash: str
    n: int
    mean: float
    sd: float
    low: float
    high: float


@dataclass(frozen=True)
class PairedDifference:
    label: str  # the strategy …
    reference: str  # … minus this one, run by run
    n: int
    mean: float
    low: float
    high: float
    t: float
    df: int
    p: float
    cohens_dz: float


@dataclass
class Comparison:
    entries: list[Entry]
    runs: int
    seed: int
    counts: dict[str, np.ndarray]  # label → resources collected per run
    stats: dict[str, np.ndarray]  # label → (runs, N_STATS)
    means: list[MeanCI]
    differences: list[PairedDifference]


def mean_ci(values, level: float = 0.95) -> tuple[float, float, float, float]:
    """(mean, sd, low, high): the Student-t confidence interval of the mean."""
    x = np.asarray(values, dtype=np.float64)
    m = float(x.mean())
    if x.size < 2:
        return m, math.nan, math.nan, math.nan
    sd = float(x.std(ddof=1))
    # stdtrit is the kernel of scipy.stats.t.ppf (the same values: tests/simulation/test_compare.py),
    # without importing scipy.stats, a second of every trial's and command's start
    from scipy.special import stdtrit  # heavy: imported when the command runs

    half = float(stdtrit(x.size - 1, 0.5 + level / 2)) * sd / math.sqrt(x.size)
    return m, sd, m - half, m + half


def paired_difference(b, a, label: str = "b", reference: str = "a") -> PairedDifference:
    """b − a run by run: mean, 95 % CI, paired t-test and Cohen's d_z.

    When every difference is the same number the t statistic is undefined (sd 0): identical
    strategies (all differences 0) get t = 0, p = 1, d_z = 0; a constant non-zero difference
    gets t = ±inf, p = 0, d_z = ±inf.
    """
    d = np.asarray(b, dtype=np.float64) - np.asarray(a, dtype=np.float64)
    n = int(d.size)
    if n < 2:
        raise UserError("a paired comparison needs at least 2 runs")
    mean, sd, low, high = mean_ci(d)
    if sd == 0.0:
        if mean == 0.0:
            return PairedDifference(label, reference, n, 0.0, 0.0, 0.0, 0.0, n - 1, 1.0, 0.0)
        inf = math.copysign(math.inf, mean)
        return PairedDifference(label, reference, n, mean, mean, mean, inf, n - 1, 0.0, inf)
    from scipy import stats as _scipy  # heavy: imported when the command runs

    res = _scipy.ttest_rel(b, a)
    return PairedDifference(label, reference, n, mean, low, high, float(res.statistic), n - 1,
                            float(res.pvalue), mean / sd)


def make_entry(name_or_path, world: WorldConfig) -> Entry:
    """A strategy file or a baseline name; a baseline that switches information off gets it off."""
    from .baselines import resolve_strategy
    from .engine import Switches  # heavy (numba): imported when the command runs

    label, s, information = resolve_strategy(name_or_path)
    if information == "off":
        world = replace(world, switches=Switches.information_off())
    return Entry(label, s.vector, s.hash, world)


def compare(entries: list[Entry], runs: int, seed: int, executor=None, progress=None) -> Comparison:
    """Every entry for `runs` hours on the same layouts and seeds; the first is the reference."""
    from .engine import evaluate_strategy  # heavy (numba): imported when the command runs

    if len(entries) < 2:
        raise UserError("compare needs at least two strategies")
    if runs < 2:
        raise UserError("--runs must be at least 2 for confidence intervals and a paired test")
    labels = [e.label for e in entries]
    if len(set(labels)) != len(labels):  # the same file twice: number the copies
        seen: dict[str, int] = {}
        fixed = []
        for e in entries:
            k = seen.get(e.label, 0)
            seen[e.label] = k + 1
            fixed.append(e if k == 0 else replace(e, label=f"{e.label} #{k + 1}"))
        entries = fixed
    counts, stats = {}, {}
    for e in entries:
        counts[e.label], stats[e.label] = evaluate_strategy(e.vector, e.world, runs, seed, executor, progress)
    means = []
    for e in entries:
        m, sd, lo, hi = mean_ci(counts[e.label])
        means.append(MeanCI(e.label, e.hash, runs, m, sd, lo, hi))
    ref = entries[0].label
    diffs = [paired_difference(counts[e.label], counts[ref], e.label, ref) for e in entries[1:]]
    return Comparison(entries, runs, seed, counts, stats, means, diffs)


def _fmt(x: float, digits: int = 2) -> str:
    return "nan" if math.isnan(x) else ("inf" if math.isinf(x) and x > 0 else
                                          "-inf" if math.isinf(x) else f"{x:.{digits}f}")


def _p(p: float) -> str:
    return "nan" if math.isnan(p) else f"{p:.3g}"


def report(c: Comparison) -> str:
    """The printed table: means with 95 % CIs, then paired differences against the reference."""
    w0 = c.entries[0].world
    lines = [f"{w0.distribution.name}, {w0.robots} robots, error {w0.error.name}{fence_words(w0)}, {c.runs} "
             f"paired runs, seed {c.seed} (the same layouts and seeds for every strategy)"]
    width = max(len(m.label) for m in c.means)
    lines.append(f"{'strategy':<{width}}  hash      information  mean     95% CI")
    for m, e in zip(c.means, c.entries):
        lines.append(f"{m.label:<{width}}  {m.hash}  {e.world.switches.information:<11}  "
                     f"{_fmt(m.mean):>7}  [{_fmt(m.low)}, {_fmt(m.high)}]")
    lines.append(f"paired differences against {c.entries[0].label} (strategy − reference, run by run):")
    for d in c.differences:
        lines.append(f"  {d.label:<{width}}  {_fmt(d.mean):>7}  95% CI [{_fmt(d.low)}, {_fmt(d.high)}]  "
                     f"t({d.df}) = {_fmt(d.t)}  p = {_p(d.p)}  Cohen's d_z = {_fmt(d.cohens_dz)}")
    return "\n".join(lines)


def rows(c: Comparison) -> tuple[list[str], list[list]]:
    """The tidy table: one row per strategy and run, with its conditions, hash and seeds."""
    from .options import error_columns, field_cells
    from .kernel import STAT_NAMES

    header = ["strategy", "strategy_hash", "distribution", "robots", "error", "error_file", "error_sha256",
              "information", "ticks", "fence_cm", "field_effects", "field_reading", "seed", "run", *STAT_NAMES]
    out = []
    for e in c.entries:
        w = e.world
        for i, st in enumerate(c.stats[e.label]):
            out.append([e.label, e.hash, w.distribution.name, w.robots, *error_columns(w.error),
                        w.switches.information, w.ticks, fence_text(w), *field_cells(w), c.seed, i, *st.tolist()])
    return header, out


def write_csv(c: Comparison, path: Path) -> None:
    from harvester_common.storage import write_text_atomic

    header, data = rows(c)
    buf = io.StringIO()
    wr = csv.writer(buf, lineterminator="\n")
    wr.writerow(header)
    wr.writerows(data)
    write_text_atomic(path, buf.getvalue())


def short_labels(labels: list[str]) -> dict[str, str]:
    """Figure labels: a file's name (with its folder when names repeat), a baseline's name."""
    def short(label: str, parts: int) -> str:
        head, sep, copy = label.partition(" #")
        p = Path(head)
        text = "/".join(p.parts[-parts:]) if len(p.parts) > 1 else head
        return text + (sep + copy if sep else "")

    for parts in (1, 2, 3):
        out = {label: short(label, parts) for label in labels}
        if len(set(out.values())) == len(labels):
            return out
    return {label: label for label in labels}


def plot(c: Comparison, path: Path) -> None:
    """Left: every strategy's runs, mean and 95 % CI. Right: paired differences and their CI."""
    from .pictures import plt, save_figure

    names = short_labels([e.label for e in c.entries])

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.4), gridspec_kw={"width_ratios": [3, 2]},
                                 layout="constrained")
    jitter = np.random.default_rng(0).uniform(-0.15, 0.15, c.runs)  # fixed: the figure is reproducible
    for k, m in enumerate(c.means):
        ax.scatter(k + jitter, c.counts[m.label], s=6, alpha=0.35, color="tab:gray")
        ax.errorbar([k], [m.mean], yerr=[[m.mean - m.low], [m.high - m.mean]], fmt="o", color="tab:red",
                    capsize=6, ms=6)
    ax.set_xticks(range(len(c.means)), [names[m.label] for m in c.means], rotation=15, ha="right", fontsize=8)
    ax.set_ylabel("resources collected per hour")
    ax.set_title("each run, the mean and its 95 % CI", fontsize=9)
    ax.grid(axis="y", alpha=0.3)
    for k, d in enumerate(c.differences):
        bx.errorbar([d.mean], [k], xerr=[[d.mean - d.low], [d.high - d.mean]], fmt="o", color="tab:blue",
                    capsize=6)
        bx.annotate(f"p = {_p(d.p)}, d_z = {_fmt(d.cohens_dz)}", (d.mean, k), textcoords="offset points",
                    xytext=(0, 8), ha="center", fontsize=7)
    bx.axvline(0, color="black", lw=0.8)
    bx.set_yticks(range(len(c.differences)), [names[d.label] for d in c.differences], fontsize=8)
    bx.set_ylim(-0.7, len(c.differences) - 0.3)
    bx.set_xlabel(f"paired difference to {names[c.entries[0].label]}")
    bx.set_title("paired differences, 95 % CI", fontsize=9)
    w = c.entries[0].world
    fig.suptitle(f"{w.distribution.name}, {w.robots} robots, error {w.error.name}{fence_words(w)}: {c.runs} "
                 f"paired runs, seed {c.seed}", fontsize=10)
    save_figure(fig, path)


# -- the command ---------------------------------------------------------------------------

def register(sub: argparse._SubParsersAction) -> None:
    from .baselines import BASELINES

    p = sub.add_parser("compare", help="compare strategies on the same layouts and seeds (paired)",
                       description="Runs every strategy on the same --runs layouts and seeds and prints "
                                   "each mean with its 95% CI, the paired differences against the first "
                                   "strategy with a paired t-test and Cohen's d_z, and draws a figure. "
                                   "Baselines can stand in for a file: "
                                   + "; ".join(f"{b.name}: {b.doc}" for b in BASELINES.values())
                                   + ". The world defaults to the first strategy file's conditions.")
    p.add_argument("strategies", nargs="+", help="strategy.json files or baseline names")
    add_world_options(p, "the first strategy file's conditions")
    p.add_argument("--runs", type=int, default=100, help="paired hours, each on a new layout (default 100)")
    p.add_argument("--seed", type=int, default=1, help="root seed (default 1)")
    p.add_argument("-o", "--output", type=Path, default=Path("compare.png"),
                   help="the figure (default compare.png)")
    p.add_argument("--csv", type=Path, help="write one row per strategy and run to this file")
    add_executor_options(p)
    p.set_defaults(func=cmd_compare)


def cmd_compare(args) -> int:
    from .baselines import get_baseline
    from .executors import open_executor
    from .progress import bar
    from .strategy import load_strategy

    if len(args.strategies) < 2:
        raise UserError("give at least two strategies (files or baseline names)")
    if args.runs < 2:
        raise UserError("--runs must be at least 2")
    first_file = next((s for s in args.strategies if get_baseline(s) is None), None)
    defaults = strategy_defaults(load_strategy(Path(first_file))) if first_file else {}
    world = world_from_args(args, defaults)
    entries = [make_entry(s, world) for s in args.strategies]
    from harvester_common.bounds import check_work

    check_work(f"compare ({len(entries)} strategies × {args.runs} runs)",
               len(entries) * args.runs * world.robots * world.ticks)
    with open_executor(args.workers, args.dask_scheduler, args.dask_local) as executor, \
            bar(args.runs * len(entries), "compare") as progress:
        c = compare(entries, args.runs, args.seed, executor, progress.update)
    print(report(c))
    plot(c, args.output)
    if args.csv:
        write_csv(c, args.csv)
    print(f"wrote {args.output}" + (f" and {args.csv}" if args.csv else ""))
    return 0
