"""The statistics of spec §5: ratios of efficiencies, error tolerance, two-sample t-tests."""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy import stats as _scipy


@dataclass(frozen=True)
class Summary:
    n: int
    mean: float
    sd: float  # sample standard deviation (ddof 1); nan for n < 2


def summary(values) -> Summary:
    x = np.asarray(values, dtype=np.float64)
    if x.size == 0:
        return Summary(0, math.nan, math.nan)
    return Summary(int(x.size), float(x.mean()), float(x.std(ddof=1)) if x.size > 1 else math.nan)


def ratio(e2: float, e1: float) -> float:
    """E2/E1 (flexibility, scalability); nan when E1 is 0."""
    return e2 / e1 if e1 != 0 else math.nan


def tolerance(e2: float, e1: float) -> float:
    """(E2 − E1)/E1: E2 evolved with error, E1 without, both measured with error."""
    return (e2 - e1) / e1 if e1 != 0 else math.nan


@dataclass(frozen=True)
class TTest:
    t: float
    df: float
    p: float  # two-sided
    n_a: int
    n_b: int
    welch: bool


def t_test(a, b, welch: bool = True) -> TTest:
    """Two-sample t-test of mean(a) − mean(b): Welch's (unequal variances) or Student's."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.size < 2 or b.size < 2:
        return TTest(math.nan, math.nan, math.nan, int(a.size), int(b.size), welch)
    with warnings.catch_warnings():
        if np.ptp(a) == 0 or np.ptp(b) == 0:
            # scipy warns of lost precision for a sample of equal values, whose variance is exactly 0
            # (counts of tags often are): its result is right, and the warning would say otherwise
            warnings.filterwarnings("ignore", "Precision loss occurred", RuntimeWarning)
        r = _scipy.ttest_ind(a, b, equal_var=not welch)
    return TTest(float(r.statistic), float(r.df), float(r.pvalue), int(a.size), int(b.size), welch)


def paired_t_test(a, b) -> TTest:
    """Paired t-test of mean(a − b) (a[i] and b[i] measured on the same layout and seed): scipy's
    `ttest_rel`, two-sided, df = n − 1; nan below 2 pairs or when every difference is the same."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.size != b.size:
        raise ValueError(f"a paired test needs as many values in each sample ({a.size} and {b.size})")
    d = a - b
    if a.size < 2 or np.all(d == d[0]):
        return TTest(math.nan, math.nan, math.nan, int(a.size), int(b.size), False)
    r = _scipy.ttest_rel(a, b)
    return TTest(float(r.statistic), float(a.size - 1), float(r.pvalue), int(a.size), int(b.size), False)


def fmt(x: float, digits: int = 1) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def fmt_mean_sd(s: Summary, digits: int = 1) -> str:
    if s.n == 0:
        return "n/a"
    return f"{s.mean:.{digits}f}" if s.n < 2 else f"{s.mean:.{digits}f} ± {s.sd:.{digits}f}"


def fmt_p(p: float) -> str:
    if p is None or not math.isfinite(p):
        return "n/a"
    return f"{p:.2g}" if p >= 1e-4 else f"{p:.1e}"


def fmt_percent(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{100 * x:.0f}%"


def ci95(values, floor: float | None = None) -> tuple[float, float]:
    """The 95 % confidence interval of the mean, Student's t with n − 1 df; (nan, nan) for n < 2.
    floor: the least value the quantity can take (0 for counts), where the interval is cut."""
    s = summary(values)
    if s.n < 2:
        return math.nan, math.nan
    half = float(_scipy.t.ppf(0.975, s.n - 1)) * s.sd / math.sqrt(s.n)
    low = s.mean - half if floor is None else max(floor, s.mean - half)
    return low, s.mean + half


def spearman(x, y) -> tuple[float, float]:
    """Spearman's rank correlation and its two-sided p; (nan, nan) for fewer than 3 pairs."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if x.size < 3 or np.all(x == x[0]) or np.all(y == y[0]):
        return math.nan, math.nan
    r = _scipy.spearmanr(x, y)
    return float(r.statistic), float(r.pvalue)


def fmt_t(t: TTest) -> str:
    """t(df) = …, p = … as the paper prints it."""
    if not math.isfinite(t.t):
        return "n/a"
    df = f"{t.df:.0f}" if not t.welch else f"{t.df:.1f}"
    return f"t({df}) = {t.t:.2f}, p = {fmt_p(t.p)}"


@dataclass(frozen=True)
class RankTest:
    u: float  # Mann–Whitney U of a: the pairs (x in a, y in b) with x > y, ties counting 1/2
    p: float  # two-sided
    n_a: int
    n_b: int
    method: str  # "exact" or "asymptotic" (normal, with the tie correction)


def mann_whitney(a, b) -> RankTest:
    """Two-sided Mann–Whitney U test of a against b (scipy's `mannwhitneyu`): exact without ties
    for samples of up to 50, otherwise the normal approximation with the tie correction. A rank
    test, for a few strategies' parameters that are skewed or sit at their floor of 0."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.size < 1 or b.size < 1:
        return RankTest(math.nan, math.nan, int(a.size), int(b.size), "none")
    both = np.concatenate([a, b])
    ties = np.unique(both).size < both.size
    method = "exact" if not ties and max(a.size, b.size) <= 50 else "asymptotic"
    if np.all(both == both[0]):  # every value equal: no evidence either way (scipy gives nan)
        return RankTest(a.size * b.size / 2, 1.0, int(a.size), int(b.size), method)
    r = _scipy.mannwhitneyu(a, b, alternative="two-sided", method=method)
    return RankTest(float(r.statistic), float(r.pvalue), int(a.size), int(b.size), method)


def fmt_u(r: RankTest) -> str:
    if not math.isfinite(r.u):
        return "n/a"
    return f"U = {r.u:g} of {r.n_a * r.n_b}, p = {fmt_p(r.p)}"


BOOTSTRAP_RESAMPLES = 10_000


def bootstrap_means(a, b, combine, seed: int, resamples: int = BOOTSTRAP_RESAMPLES,
                    level: float = 0.95) -> tuple[float, float, float]:
    """combine(mean(a), mean(b)) and its percentile bootstrap interval: each sample resampled
    with replacement on its own (two independent groups, e.g. the strategies of two conditions),
    `resamples` times from numpy's generator seeded with `seed`. The quantiles are order
    statistics (no interpolation), so an infinite ratio in a tail (a resampled denominator of
    only zeros) gives an infinite bound rather than nan; resamples where combine is undefined
    (nan, e.g. 0/0) are left out. (nan, nan, nan) for an empty sample."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.size == 0 or b.size == 0:
        return math.nan, math.nan, math.nan
    rng = np.random.default_rng(seed)
    ma = a[rng.integers(0, a.size, size=(resamples, a.size))].mean(axis=1)
    mb = b[rng.integers(0, b.size, size=(resamples, b.size))].mean(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        point = float(combine(np.float64(a.mean()), np.float64(b.mean())))
        values = np.asarray(combine(ma, mb), dtype=np.float64)
    values = values[~np.isnan(values)]
    if values.size == 0:
        return point, math.nan, math.nan
    tail = (1.0 - level) / 2.0
    low, high = np.quantile(values, [tail, 1.0 - tail], method="inverted_cdf")
    return point, float(low), float(high)


def ratio_of_means(a, b, seed: int, resamples: int = BOOTSTRAP_RESAMPLES) -> tuple[float, float, float]:
    """mean(a)/mean(b) with its 95 % percentile bootstrap interval (see bootstrap_means)."""
    return bootstrap_means(a, b, lambda x, y: x / y, seed, resamples)


def difference_of_means(a, b, seed: int, resamples: int = BOOTSTRAP_RESAMPLES) -> tuple[float, float, float]:
    """mean(a) − mean(b) with its 95 % percentile bootstrap interval (see bootstrap_means)."""
    return bootstrap_means(a, b, lambda x, y: x - y, seed, resamples)



def fieller_paired(a, b, level: float = 0.95) -> tuple[float, float, float]:
    """mean(a)/mean(b) of paired samples (a[i], b[i] measured on the same layout and seed) with
    Fieller's confidence interval: the ratios R for which the paired t-test of a − R·b does not
    reject at 1 − level (df n − 1), so the interval is exact for normal pairs, unlike a bootstrap
    of a few pairs. The interval is (nan, nan) when it is unbounded (mean(b) not significantly
    away from 0) or below 2 pairs."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.size != b.size:
        raise ValueError(f"a paired ratio needs as many values in each sample ({a.size} and {b.size})")
    n = a.size
    point = float(a.mean() / b.mean()) if n and b.mean() != 0 else math.nan
    if n < 2:
        return point, math.nan, math.nan
    q = float(_scipy.t.ppf(0.5 + level / 2.0, n - 1)) ** 2 / n
    cov = np.cov(a, b, ddof=1)
    saa, sbb, sab = cov[0, 0], cov[1, 1], cov[0, 1]
    ma, mb = a.mean(), b.mean()
    # (ma − R·mb)² ≤ q·(s_aa − 2R·s_ab + R²·s_bb), i.e. qa·R² − 2·qb·R + qc ≤ 0
    qa = mb * mb - q * sbb
    qb = ma * mb - q * sab
    qc = ma * ma - q * saa
    if qa <= 0:
        return point, math.nan, math.nan
    # ≥ 0 in exact arithmetic (R = the point satisfies the inequality); a and b proportional make it
    # 0, which rounding can take below
    root = math.sqrt(max(0.0, qb * qb - qa * qc))
    return point, float((qb - root) / qa), float((qb + root) / qa)
