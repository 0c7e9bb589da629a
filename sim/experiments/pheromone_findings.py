"""The paper's Fig. 7 (spec §8) tested on the error-tolerance study's evolved strategies.

Fig. 7 compares, on clustered resources, strategies evolved with the iAnt error against those
evolved without it: (a) error-adapted strategies are significantly more likely to lay a pheromone
when c ≤ 4, and (b) their pheromones decay 3.3 times slower (λ_pd, p < 0.001). Both are
statements about the evolved parameters, so they are tested on the strategies themselves: one
value per evolution (its best final strategy, the independent replicates), per distribution.

(a) The laying probability is the CPFA's own rule (`sim.decisions.lays_pheromone`): a robot lays
a waypoint when Pois(c, λ_lp) > U(0, 1), with Pois the lower-tail Poisson CDF
(`sim.decisions.poisson_cdf`) and c = 1 + the neighbours detected in the find's 3 × 3
neighbourhood (spec §2, step 4), so c runs over 1 … 9 and "c ≤ 4" is c = 1 … 4. Each strategy's
probability at each c; Welch's t-test of with against without error at each c; the summary is a
strategy's mean probability over c = 1 … 4, with the bootstrap interval of the difference and
Welch's test. Pois(c, λ) falls strictly as λ grows, so a rank test gives the same answer at
every c: it is the Mann–Whitney test of λ_lp itself, printed beside as a check.

(b) The ratio mean λ_pd without error / mean λ_pd with error ("3.3 times slower with error"),
its 95 % percentile bootstrap interval (strategies resampled within each condition), and the
two-sided Mann–Whitney U test of the two sets of λ_pd: a rank test, because λ_pd sits at its
floor of 0 in some strategies (the GA floors genes at 0), which rules out the log scale.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..decisions import poisson_cdf
from . import paper
from .stats import (BOOTSTRAP_RESAMPLES, RankTest, TTest, difference_of_means, fmt, fmt_p, fmt_t, fmt_u,
                    mann_whitney, ratio_of_means, summary, t_test)
from .tables import markdown

C_VALUES = tuple(range(1, 10))  # c = 1 + 0 … 8 neighbours detected
LOW_C = int(paper.get("fig7", "laying").get("low_c", 4))  # the paper's "c ≤ 4"
NO_ERROR = "none"
TITLE = "The paper's Fig. 7: laying and decay of pheromones, evolved with error against without"


def laying_probability(rate_laying_pheromone: float, c: float) -> float:
    """The chance that a robot lays a waypoint after a find of density c: Pois(c, λ_lp)."""
    return float(poisson_cdf(float(c), float(rate_laying_pheromone)))


def laying_curves(rates, cs=C_VALUES) -> np.ndarray:
    """Pois(c, λ_lp) for every strategy (rows, one rate each) and every c (columns)."""
    return np.array([[laying_probability(lam, c) for c in cs] for lam in rates], dtype=np.float64).reshape(
        len(rates), len(cs))


def low_c_probability(rates, low_c: int = LOW_C) -> np.ndarray:
    """Each strategy's laying probability averaged over c = 1 … low_c."""
    return laying_curves(rates, tuple(range(1, low_c + 1))).mean(axis=1)


def _genes(strategies: list[dict], d: str, e: str, gene: str) -> np.ndarray:
    rows = sorted((r for r in strategies if r["distribution"] == d and r["error"] == e), key=lambda r: r["repeat"])
    return np.array([float(r[gene]) for r in rows], dtype=np.float64)


@dataclass(frozen=True)
class Laying:
    distribution: str
    without: np.ndarray  # each strategy's mean laying probability over c = 1 … LOW_C
    with_error: np.ndarray
    difference: tuple[float, float, float]  # with − without, and its 95 % bootstrap interval
    test: TTest  # Welch, with against without
    ranks: RankTest  # Mann–Whitney of λ_lp, without against with (the same at every c)
    per_c: list[tuple[int, float, float, TTest]]  # c, mean without, mean with, Welch with against without

    @property
    def more_likely_at_low_c(self) -> bool | None:
        """With error more likely to lay at every c ≤ LOW_C, each with Welch p < 0.05; None untested."""
        low = [t for c, _, _, t in self.per_c if c <= LOW_C]
        if not low or any(not math.isfinite(t.p) for t in low):
            return None
        return all(t.t > 0 and t.p < 0.05 for t in low)

    def significant_up_to(self) -> int | None:
        """The largest c up to which every c has with error significantly above without."""
        top = None
        for c, _, _, t in self.per_c:
            if not (math.isfinite(t.p) and t.t > 0 and t.p < 0.05):
                break
            top = c
        return top


@dataclass(frozen=True)
class Decay:
    distribution: str
    without: np.ndarray  # λ_pd of each strategy
    with_error: np.ndarray
    ratio: tuple[float, float, float]  # mean without / mean with, and its 95 % bootstrap interval
    ranks: RankTest  # Mann–Whitney, without against with

    @property
    def slower_with_error(self) -> bool | None:
        """λ_pd lower with error (ratio > 1) with the rank test's p < 0.05; None untested."""
        if math.isnan(self.ratio[0]) or not math.isfinite(self.ranks.p):
            return None
        return self.ratio[0] > 1 and self.ranks.p < 0.05

    def holds_paper_ratio(self, value: float) -> bool | None:
        lo, hi = self.ratio[1], self.ratio[2]
        if math.isnan(lo) or math.isnan(hi):
            return None
        return lo <= value <= hi


def laying_rows(strategies: list[dict], names: list[str], with_error: str, seed: int) -> list[Laying]:
    out = []
    for d in names:
        r0, r1 = _genes(strategies, d, NO_ERROR, "rate_laying_pheromone"), _genes(strategies, d, with_error,
                                                                                  "rate_laying_pheromone")
        p0, p1 = low_c_probability(r0), low_c_probability(r1)
        c0, c1 = laying_curves(r0), laying_curves(r1)
        per_c = [(c, float(c0[:, k].mean()) if c0.size else math.nan, float(c1[:, k].mean()) if c1.size else math.nan,
                  t_test(c1[:, k], c0[:, k])) for k, c in enumerate(C_VALUES)]
        out.append(Laying(d, p0, p1, difference_of_means(p1, p0, seed), t_test(p1, p0), mann_whitney(r0, r1), per_c))
    return out


def decay_rows(strategies: list[dict], names: list[str], with_error: str, seed: int) -> list[Decay]:
    out = []
    for d in names:
        a, b = _genes(strategies, d, NO_ERROR, "rate_pheromone_decay"), _genes(strategies, d, with_error,
                                                                               "rate_pheromone_decay")
        out.append(Decay(d, a, b, ratio_of_means(a, b, seed), mann_whitney(a, b)))
    return out


def fmt_ratio(x: float, digits: int = 2) -> str:
    if x == math.inf:
        return "∞"
    return fmt(x, digits)


def _interval(lo: float, hi: float, digits: int, fmt_one=fmt) -> str:
    return f"[{fmt_one(lo, digits)}, {fmt_one(hi, digits)}]"


def _yes_no(x: bool | None) -> str:
    return "n/a" if x is None else ("yes" if x else "no")


def section(strategies: list[dict], names: list[str], with_error: str, seed: int, repeats: int) -> str:
    """The Fig. 7 tables: (a) laying at c ≤ LOW_C and by c, (b) the decay ratio; with notes."""
    lay = laying_rows(strategies, names, with_error, seed)
    dec = decay_rows(strategies, names, with_error, seed)
    ref_ratio = paper.get("fig7", "decay")
    rows_a = []
    for r in lay:
        s0, s1 = summary(r.without), summary(r.with_error)
        diff = r.difference
        rows_a.append([r.distribution, f"{fmt(s0.mean, 3)} ± {fmt(s0.sd, 3)}", f"{fmt(s1.mean, 3)} ± {fmt(s1.sd, 3)}",
                       f"{fmt(diff[0], 3)} {_interval(diff[1], diff[2], 3)}", fmt_t(r.test), fmt_u(r.ranks),
                       _yes_no(r.more_likely_at_low_c),
                       "none" if r.significant_up_to() is None else f"c ≤ {r.significant_up_to()}"])
    t_a = markdown(["distribution", f"P(lay), c ≤ {LOW_C}: evolved without error",
                    f"P(lay), c ≤ {LOW_C}: evolved with error", "difference (with − without) [95 % bootstrap CI]",
                    f"Welch t-test (c ≤ {LOW_C})", "Mann–Whitney of λ_lp (without vs with)",
                    f"more likely with error at every c ≤ {LOW_C} (Welch p < 0.05 at each)",
                    "with error significantly more likely for"], rows_a)
    head = ["c"] + [f"{r.distribution}: without → with (p)" for r in lay]
    rows_c = []
    for k, c in enumerate(C_VALUES):
        rows_c.append([str(c)] + [f"{fmt(r.per_c[k][1], 3)} → {fmt(r.per_c[k][2], 3)} ({fmt_p(r.per_c[k][3].p)})"
                                  for r in lay])
    t_c = markdown(head, rows_c)
    rows_b = []
    for r in dec:
        s0, s1 = summary(r.without), summary(r.with_error)
        paper_cell = (f"{ref_ratio['value']} ({ref_ratio['p']})" if r.distribution == "clustered" and ref_ratio
                      else "–")
        inside = (_yes_no(r.holds_paper_ratio(ref_ratio["value"])) if r.distribution == "clustered" and ref_ratio
                  else "–")
        rows_b.append([r.distribution, f"{fmt(s0.mean, 4)} ± {fmt(s0.sd, 4)} ({int((r.without == 0).sum())})",
                       f"{fmt(s1.mean, 4)} ± {fmt(s1.sd, 4)} ({int((r.with_error == 0).sum())})",
                       f"{fmt_ratio(r.ratio[0])} {_interval(r.ratio[1], r.ratio[2], 2, fmt_ratio)}",
                       fmt_u(r.ranks), _yes_no(r.slower_with_error), paper_cell, inside])
    t_b = markdown(["distribution", "λ_pd evolved without error (strategies at 0)",
                    "λ_pd evolved with error (strategies at 0)",
                    "ratio without / with [95 % bootstrap CI]", "Mann–Whitney (without vs with)",
                    "slower with error (ratio > 1, p < 0.05)", "paper (clustered)", "paper's ratio inside the CI"],
                   rows_b)
    n = f"{repeats} + {repeats}"
    notes = [
        f"**(a) Laying a pheromone.** Each of the {repeats} strategies of a condition (the best final strategy of "
        f"each evolution) gives its laying probability Pois(c, λ_lp) at each c, the CPFA's rule (a waypoint is laid "
        f"when Pois(c, λ_lp) > U(0, 1); `sim/decisions.py`), with c = 1 + the neighbours detected around the find, "
        f"so c = 1 … 9 and c ≤ {LOW_C} is c = 1 … {LOW_C}. P(lay), c ≤ {LOW_C} is a strategy's mean probability over "
        f"c = 1 … {LOW_C} (mean ± sd over the strategies). Welch's two-sample t-tests (with against without error, "
        f"two-sided, n = {n}); the bootstrap resamples the strategies of each condition "
        f"({BOOTSTRAP_RESAMPLES:,} times, seed {seed}). Pois(c, λ) falls as λ_lp grows, so a rank test is the same "
        f"at every c: it is the Mann–Whitney test of λ_lp (U counts the pairs in which the strategy evolved without "
        f"error has the larger λ_lp, so the lower laying probability at every c).",
        "",
        f"Mean laying probability by c, evolved without error → with error (Welch p of the difference, n = {n}):",
        "",
        t_c,
        "",
        f"**(b) Pheromone decay.** λ_pd of each strategy (1/tick; mean ± sd over the {repeats} strategies, and how "
        f"many sit at the GA's floor of 0). The ratio is mean λ_pd evolved without error over mean λ_pd evolved with "
        f"error, so a ratio above 1 means the pheromones of the error-adapted strategies last longer; its 95 % "
        f"interval is the percentile bootstrap ({BOOTSTRAP_RESAMPLES:,} resamples of the strategies within each "
        f"condition, seed {seed}; ∞ where a resample's strategies with error all have λ_pd = 0). The test is the "
        f"two-sided Mann–Whitney U test of the two sets of λ_pd (U counts the pairs in which the strategy evolved "
        f"without error decays faster; exact without ties, else the normal approximation), a rank test because "
        f"λ_pd = 0 rules out the log scale. λ_pd acts only through the waypoints a strategy lays: where the "
        f"strategies lay almost none (at c ≤ {LOW_C} above), λ_pd is hardly under selection.",
        "",
        "The paper gives Fig. 7 for clustered resources only; the other distributions are shown for comparison. "
        + paper.sources([paper.get("fig7", "laying"), ref_ratio]),
    ]
    a_note, _, c_intro, _, _, _, b_note, _, last = notes
    return "\n\n".join([a_note, t_a, c_intro, t_c, b_note, t_b, last])


def verdicts(strategies: list[dict], names: list[str], with_error: str, seed: int) -> dict:
    """For the claims table: the statistic text and verdict of Fig. 7a, Fig. 7b (clustered)."""
    if "clustered" not in names:
        return {}
    (lay,) = laying_rows(strategies, ["clustered"], with_error, seed)
    (dec,) = decay_rows(strategies, ["clustered"], with_error, seed)
    ref = paper.get("fig7", "decay")
    s0, s1 = summary(lay.without), summary(lay.with_error)
    low = [t for c, _, _, t in lay.per_c if c <= LOW_C]
    text_a = (f"clustered, P(lay) at c ≤ {LOW_C}: {fmt(s0.mean, 3)} evolved without error → {fmt(s1.mean, 3)} with "
              f"error ({fmt_t(lay.test)}); at each c = 1 … {LOW_C} the largest p is "
              f"{fmt_p(max((t.p for t in low), default=math.nan))}")
    inside = dec.holds_paper_ratio(ref["value"]) if ref else None
    text_b = (f"clustered, λ_pd {fmt(summary(dec.without).mean, 4)} without error, "
              f"{fmt(summary(dec.with_error).mean, 4)} with: {fmt_ratio(dec.ratio[0])} times slower with error "
              f"{_interval(dec.ratio[1], dec.ratio[2], 2, fmt_ratio)} ({fmt_u(dec.ranks)}); the paper's "
              f"{ref.get('value', '–')} is {'inside' if inside else 'outside' if inside is not None else 'not compared with'} "
              f"the interval")
    return {"a": (text_a, lay.more_likely_at_low_c), "b": (text_b, dec.slower_with_error)}


def figure(strategies: list[dict], names: list[str], path: Path, with_error: str, seed: int) -> Path:
    """Pois(c, λ_lp) against c (each strategy thin, the mean over strategies bold with its 95 %
    interval) and each strategy's λ_pd, per distribution, with error against without."""
    import matplotlib.pyplot as plt  # heavy: only when drawing

    from ..pictures import save_figure
    from .figures import COLOURS
    from .stats import ci95

    cols = max(1, len(names))
    fig, axes = plt.subplots(2, cols, figsize=(4.4 * cols, 7.6), squeeze=False)
    decay = {r.distribution: r for r in decay_rows(strategies, names, with_error, seed)}
    kinds = ((NO_ERROR, "evolved without error", COLOURS[0], "--"), (with_error, "evolved with error", COLOURS[1], "-"))
    cs = np.array(C_VALUES)
    for k, d in enumerate(names):
        ax, bx = axes[0, k], axes[1, k]
        ax.axvspan(cs[0] - 0.5, LOW_C + 0.5, color="0.92", zorder=0)
        for j, (e, text, colour, style) in enumerate(kinds):
            rates = _genes(strategies, d, e, "rate_laying_pheromone")
            if rates.size == 0:
                continue
            curves = laying_curves(rates)
            for row in curves:
                ax.plot(cs, row, style, color=colour, lw=0.6, alpha=0.35)
            mean = curves.mean(axis=0)
            cis = np.array([ci95(curves[:, i], 0.0) for i in range(cs.size)])
            ax.plot(cs, mean, style, color=colour, lw=2.2, marker="o", ms=3.5, label=f"{text} (mean of {rates.size})")
            if rates.size > 1:
                ax.fill_between(cs, cis[:, 0], np.minimum(cis[:, 1], 1.0), color=colour, alpha=0.18)
            vals = _genes(strategies, d, e, "rate_pheromone_decay")
            x = j + np.linspace(-0.12, 0.12, vals.size) if vals.size > 1 else np.array([float(j)])
            bx.plot(x, vals, "o", color=colour, ms=4, alpha=0.8)
            if vals.size:
                lo, hi = ci95(vals, 0.0) if vals.size > 1 else (math.nan, math.nan)
                m = float(vals.mean())
                bx.errorbar([j + 0.3], [m], yerr=None if math.isnan(lo) else [[m - lo], [hi - m]], fmt="s",
                            color=colour, capsize=4, ms=6)
        ax.set_title(d, fontsize=10)
        ax.set_xlabel("c: resources sensed at the find (1 + neighbours detected)", fontsize=8)
        ax.set_ylabel("Pois(c, λ_lp): probability of laying a pheromone", fontsize=8)
        ax.set_xticks(cs)
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
        r = decay.get(d)
        bx.set_xticks([0, 1], ["evolved\nwithout error", "evolved\nwith error"], fontsize=8)
        bx.set_xlim(-0.5, 1.6)
        bx.set_ylim(bottom=0.0)
        bx.set_ylabel("λ_pd, rate of pheromone decay (1/tick)", fontsize=8)
        bx.grid(alpha=0.3, axis="y")
        if r is not None:
            bx.set_title(f"without / with = {fmt_ratio(r.ratio[0])} "
                         f"{_interval(r.ratio[1], r.ratio[2], 2, fmt_ratio)}, Mann–Whitney p = {fmt_p(r.ranks.p)}",
                         fontsize=8)
    fig.suptitle(f"Fig. 7 reading: shaded c ≤ {LOW_C}; each strategy thin or a dot, the mean bold or a square "
                 "with its 95 % CI", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path)  # closes the figure
    return path
