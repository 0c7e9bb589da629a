"""The statistics of paired samples (sim/experiments/stats.py): the paired t-test and Fieller's
interval for a ratio of paired means, against their closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats as scipy_stats

from sim.experiments.stats import fieller_paired, paired_t_test


def _t_of(x: np.ndarray) -> float:
    return x.mean() / (x.std(ddof=1) / math.sqrt(x.size))


def test_the_paired_test_is_the_one_sample_test_of_the_differences():
    a = np.array([12.0, 15.0, 11.0, 19.0, 14.0])
    b = np.array([10.0, 14.0, 12.0, 15.0, 11.0])
    r = paired_t_test(a, b)
    t = _t_of(a - b)
    assert r.t == pytest.approx(t) and r.df == 4 and not r.welch
    assert r.p == pytest.approx(2 * scipy_stats.t.sf(abs(t), 4))


def test_the_paired_test_has_nothing_to_say_below_two_pairs_or_on_equal_differences():
    assert math.isnan(paired_t_test([1.0], [2.0]).p)
    assert math.isnan(paired_t_test([3.0, 5.0, 7.0], [1.0, 3.0, 5.0]).p)  # every difference 2: no spread
    with pytest.raises(ValueError, match="as many values"):
        paired_t_test([1.0, 2.0], [1.0])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(50, 150), st.floats(50, 150)), min_size=3, max_size=12))
def test_fiellers_bounds_are_where_the_paired_test_of_a_minus_r_b_is_at_its_critical_value(pairs):
    a = np.array([p[0] for p in pairs])
    b = np.array([p[1] for p in pairs])
    point, lo, hi = fieller_paired(a, b)
    assert point == pytest.approx(a.mean() / b.mean())
    crit = scipy_stats.t.ppf(0.975, a.size - 1)
    t_b = math.inf if np.ptp(b) == 0 else abs(_t_of(b))
    if t_b <= crit:  # mean(b) not significantly away from 0: the interval has no bounds
        assert math.isnan(lo) and math.isnan(hi)
        return
    for r in (lo, hi):
        x = a - r * b
        if x.std(ddof=1) > 1e-6 * np.abs(a).max():  # else a − R·b is a constant, to rounding
            assert abs(_t_of(x)) == pytest.approx(crit, rel=1e-4)
    slack = 1e-9 * abs(point)  # every pair the same: the interval is the point, to rounding
    assert lo - slack <= point <= hi + slack


def test_fieller_is_unbounded_when_the_denominator_may_be_zero():
    a = np.array([5.0, 6.0, 4.0, 5.5])
    b = np.array([1.0, -1.0, 2.0, -1.5])  # mean 0.125, far from significant
    point, lo, hi = fieller_paired(a, b)
    assert point == pytest.approx(a.mean() / b.mean()) and math.isnan(lo) and math.isnan(hi)
    assert all(map(math.isnan, fieller_paired([1.0], [2.0])[1:]))  # one pair: no interval


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("a, b", [([41, 41, 41], [38, 44, 40]), ([12, 12, 12], [12, 12, 12]), ([3, 3], [5, 5])])
def test_a_sample_of_equal_counts_is_tested_without_a_warning_and_as_scipy_computes_it(a, b):
    """Equal counts (a variance of exactly 0) are no loss of precision: no warning, and scipy's values."""
    import warnings

    from sim.experiments.stats import t_test

    r = t_test(a, b)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        want = scipy_stats.ttest_ind(np.asarray(a, float), np.asarray(b, float), equal_var=False)
    for got, expected in ((r.t, want.statistic), (r.p, want.pvalue), (r.df, want.df)):
        assert (math.isnan(got) and math.isnan(expected)) or got == expected
