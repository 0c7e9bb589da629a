"""The statistics of spec §5: ratios of efficiencies, error tolerance, two-sample t-tests."""

from __future__ import annotations

import math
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
    r = _scipy.ttest_ind(a, b, equal_var=not welch)
    return TTest(float(r.statistic), float(r.df), float(r.pvalue), int(a.size), int(b.size), welch)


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
