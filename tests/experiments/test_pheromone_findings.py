"""The paper's Fig. 7 statistics (sim/experiments/pheromone_findings.py) on synthetic strategies
with known answers, the rank test and bootstrap intervals they rest on, and the error-tolerance
report's Fig. 7 section at a tiny size, rendered again from its records alone (`--render`)."""

from __future__ import annotations

import gzip
import itertools
import json
import math
import shutil
from math import comb
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats as scipy_stats

from in_process import harvester_here
from sim import decisions
from sim.experiments import error_tolerance, pheromone_findings as pf, records, report, stats
from sim.experiments.commands import run_experiment

ALPHA = 0.05


def three_sd(p: float, n: int) -> float:
    """Three binomial standard deviations of a rate p estimated from n trials."""
    return 3.0 * math.sqrt(p * (1.0 - p) / n)


def strategies(d: str, error: str, laying, decay) -> list[dict]:
    return [{"distribution": d, "error": error, "repeat": i, "rate_laying_pheromone": float(lp),
             "rate_pheromone_decay": float(pd)} for i, (lp, pd) in enumerate(zip(laying, decay))]


# --- the laying probability is the CPFA's rule ---------------------------------------------

@settings(max_examples=200, deadline=None)
@given(c=st.integers(min_value=0, max_value=20), lam=st.floats(min_value=0.0, max_value=40.0))
def test_laying_probability_is_the_poisson_cdf(c, lam):
    assert pf.laying_probability(lam, c) == pytest.approx(scipy_stats.poisson.cdf(c, lam), rel=1e-9, abs=1e-12)


def test_laying_probability_is_what_the_kernel_draws_against():
    # the kernel lays when Pois(c, λ_lp) > u: just below the probability lays, at it does not
    for lam, c in ((3.66, 1), (1.02, 4), (16.3, 9)):
        p = pf.laying_probability(lam, c)
        assert decisions.lays_pheromone(float(c), lam, max(0.0, p - 1e-9))
        assert not decisions.lays_pheromone(float(c), lam, p)
    # c = 1 + neighbours detected: 1 … 9, and "c ≤ 4" is 1 … 4
    assert pf.C_VALUES == tuple(range(1, 10)) and pf.LOW_C == 4
    curves = pf.laying_curves([0.0, 2.0])
    assert curves.shape == (2, 9) and np.all(curves[0] == 1.0)
    assert curves[1] == pytest.approx(scipy_stats.poisson.cdf(np.arange(1, 10), 2.0))
    assert pf.low_c_probability([2.0])[0] == pytest.approx(scipy_stats.poisson.cdf([1, 2, 3, 4], 2.0).mean())


# --- the rank test --------------------------------------------------------------------------

def exact_size(n: int, m: int, alpha: float) -> float:
    """The exact two-sided Mann–Whitney test's chance of p ≤ alpha when both samples come from one
    continuous distribution: U's null distribution by counting (the number of arrangements with
    U = u is the number of partitions of u into at most n parts no larger than m)."""
    # f(i, j, u): arrangements of i a's and j b's with U = u; U gains j when an a follows j b's
    table = {(0, j): np.eye(1, n * m + 1, 0)[0] for j in range(m + 1)}
    for i in range(1, n + 1):
        table[(i, 0)] = np.eye(1, n * m + 1, 0)[0]
        for j in range(1, m + 1):
            shifted = np.roll(table[(i - 1, j)], j)
            shifted[:j] = 0
            table[(i, j)] = shifted + table[(i, j - 1)]
    ways = table[(n, m)]
    prob = ways / comb(n + m, n)
    cdf, sf = np.cumsum(prob), np.cumsum(prob[::-1])[::-1]
    p = np.minimum(1.0, 2.0 * np.minimum(cdf, sf))
    return float(prob[p <= alpha].sum())


def test_mann_whitney_against_closed_forms():
    # 3 + 3, every a above every b: U = 9 of 9, exact two-sided p = 2/C(6, 3) = 0.1
    r = stats.mann_whitney([4, 5, 6], [1, 2, 3])
    assert (r.u, r.n_a, r.n_b, r.method) == (9.0, 3, 3, "exact") and r.p == pytest.approx(0.1)
    assert stats.mann_whitney([1, 2, 3], [4, 5, 6]).u == 0.0
    # ties (two strategies at λ_pd = 0): the normal approximation, ties counting 1/2
    t = stats.mann_whitney([0.0, 0.01, 0.02], [0.0, 0.0, 0.005])
    assert t.method == "asymptotic" and t.u == pytest.approx(1 + 3 + 3)  # the a at 0 ties two zeros: 1/2 + 1/2
    same = stats.mann_whitney([0.0, 0.0], [0.0, 0.0])
    assert same.p == 1.0 and same.u == 2.0
    assert stats.fmt_u(r) == "U = 9 of 9, p = 0.1"
    # the counted null distribution of U gives the size of scipy's exact test: every one of the
    # C(8, 4) = 70 ways to split the ranks 1 … 8 into two samples of 4 is equally likely
    ranks = set(range(1, 9))
    splits = [sorted(a) for a in itertools.combinations(sorted(ranks), 4)]
    for alpha in (0.05, 0.1, 0.2):
        size = sum(stats.mann_whitney(a, sorted(ranks - set(a))).p <= alpha for a in splits) / len(splits)
        assert exact_size(4, 4, alpha) == pytest.approx(size)


def decay_trial(ratio: float, seed: int, n: int = 10, sd: float = 0.5):
    """λ_pd of n strategies without error and n with, log-normal with sd 0.5 on the log scale
    (about the spread of the committed clustered strategies), the means ratio apart."""
    rng = np.random.default_rng([seed, n])
    return 0.03 * np.exp(rng.normal(0.0, sd, n)), (0.03 / ratio) * np.exp(rng.normal(0.0, sd, n))


TRIALS = 400


def test_decay_test_detects_three_times_slower_and_not_equal():
    hits = {}
    for ratio in (3.0, 1.0):
        hits[ratio] = sum(stats.mann_whitney(*decay_trial(ratio, seed)).p < ALPHA for seed in range(TRIALS)) / TRIALS
    # equal decay: the false alarms are the exact test's own size (below α, as the test is discrete)
    size = exact_size(10, 10, ALPHA)
    assert 0.03 < size <= ALPHA
    assert abs(hits[1.0] - size) <= three_sd(size, TRIALS), hits
    # three times slower with error, ten strategies each: found nearly always
    assert hits[3.0] >= 0.95, hits


def test_ratio_interval_covers_the_true_ratio_at_its_level():
    covered = 0
    for seed in range(TRIALS):
        a, b = decay_trial(3.0, seed)
        _, lo, hi = stats.ratio_of_means(a, b, seed=seed, resamples=2000)
        covered += lo <= 3.0 <= hi
    assert abs(covered / TRIALS - 0.95) <= three_sd(0.95, TRIALS), covered


def test_difference_interval_is_the_normal_one_for_large_samples():
    rng = np.random.default_rng(3)
    a, b = rng.normal(1.0, 1.0, 2000), rng.normal(0.5, 2.0, 2000)
    d, lo, hi = stats.difference_of_means(a, b, seed=5)
    se = math.sqrt(a.var(ddof=1) / a.size + b.var(ddof=1) / b.size)
    assert d == pytest.approx(a.mean() - b.mean())
    # the percentile interval of a mean difference is d ± 1.96 se to within its Monte Carlo error
    assert lo == pytest.approx(d - 1.96 * se, abs=0.1 * se) and hi == pytest.approx(d + 1.96 * se, abs=0.1 * se)
    # the same seed, the same interval
    assert stats.difference_of_means(a, b, seed=5) == (d, lo, hi)


def test_ratio_with_zero_decays_has_an_infinite_bound():
    # half the strategies with error at λ_pd = 0: a quarter of the resamples of two are all zeros
    r, lo, hi = stats.ratio_of_means([0.02, 0.03], [0.0, 0.01], seed=1)
    assert r == pytest.approx(5.0) and hi == math.inf and 0 < lo < r
    assert pf.fmt_ratio(hi) == "∞"
    assert math.isnan(stats.ratio_of_means([], [1.0], seed=1)[0])


# --- Fig. 7 on synthetic strategies ------------------------------------------------------

def synthetic(seed: int, lay_without: float, lay_with: float, decay_ratio: float) -> list[dict]:
    rng = np.random.default_rng(seed)
    out = []
    for e, lay, dec in (("none", lay_without, 0.03), ("iant", lay_with, 0.03 / decay_ratio)):
        out += strategies("clustered", e, lay * np.exp(rng.normal(0, 0.3, 10)), dec * np.exp(rng.normal(0, 0.4, 10)))
    return out


def test_fig7_findings_on_strategies_like_the_papers():
    recs = synthetic(11, lay_without=3.7, lay_with=1.0, decay_ratio=3.3)
    (lay,) = pf.laying_rows(recs, ["clustered"], "iant", seed=1)
    # each strategy's value is its own curve's mean over c = 1 … 4
    lams = [r["rate_laying_pheromone"] for r in recs if r["error"] == "iant"]
    assert lay.with_error == pytest.approx([scipy_stats.poisson.cdf([1, 2, 3, 4], x).mean() for x in lams])
    assert lay.per_c[0][2] == pytest.approx(np.mean(scipy_stats.poisson.cdf(1, lams)))
    assert lay.more_likely_at_low_c is True and lay.significant_up_to() >= 4
    assert lay.ranks.u == 100.0  # every λ_lp without error above every one with: Pois(c, λ) falls with λ
    (dec,) = pf.decay_rows(recs, ["clustered"], "iant", seed=1)
    assert dec.slower_with_error is True and dec.ratio[1] <= 3.3 <= dec.ratio[2]
    v = pf.verdicts(recs, ["clustered"], "iant", seed=1)
    assert v["a"][1] is True and v["b"][1] is True and "inside the interval" in v["b"][0]


def test_fig7_findings_fail_where_nothing_differs():
    recs = synthetic(12, lay_without=2.0, lay_with=2.0, decay_ratio=1.0)
    (lay,) = pf.laying_rows(recs, ["clustered"], "iant", seed=1)
    (dec,) = pf.decay_rows(recs, ["clustered"], "iant", seed=1)
    assert lay.more_likely_at_low_c is False and lay.test.p > ALPHA
    assert dec.slower_with_error is False and dec.ratio[1] <= 1.0 <= dec.ratio[2]
    assert dec.holds_paper_ratio(3.3) is False
    # the other way round (laying less with error) is not "more likely"
    (rev,) = pf.laying_rows(synthetic(13, 1.0, 3.7, 1.0), ["clustered"], "iant", seed=1)
    assert rev.more_likely_at_low_c is False and rev.test.t < 0
    assert pf.verdicts(recs, ["powerlaw"], "iant", seed=1) == {}


def test_fig7_section_reports_each_distribution():
    recs = synthetic(11, 3.7, 1.0, 3.3) + [
        {**r, "distribution": "random"} for r in synthetic(12, 16.0, 16.0, 1.0)]
    text = pf.section(recs, ["clustered", "random"], "iant", seed=1, repeats=10)
    rows = {line.split("|")[1].strip(): line for line in text.splitlines() if line.startswith("| clustered")
            or line.startswith("| random")}
    assert "| yes |" in rows["clustered"] and "3.3 (p < 0.001)" in text
    assert "| c | clustered: without → with (p) | random: without → with (p) |" in text
    assert "10,000" in text and "seed 1" in text


# --- the report at a tiny size, and rendered again from its packed records ----------------------

TINY = {"population": 6, "generations": 2, "evaluations": 1, "repeats": 3, "runs": 3,
        "distributions": ("clustered",)}


def harvester(*args):
    return harvester_here(*args)  # the command line in this process (tests/in_process.py)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("fig7") / "et"
    run_experiment("error-tolerance", root, "quick", dict(TINY), log=lambda _: None)
    return root


def test_the_report_has_the_fig7_section_and_figure(tiny):
    text = (tiny / "report.md").read_text()
    assert f"## {pf.TITLE}\n" in text and "](pheromones.png)" in text and (tiny / "pheromones.png").is_file()
    recs = records.load(tiny)
    s = report.settings_of(json.loads((tiny / "experiment.json").read_text()))
    assert f"## {pf.TITLE}\n\n{pf.section(recs.strategies, ['clustered'], 'iant', s.seed, 3)}\n" in text
    claims = text.split("## The abstract's claims")[1].split("\n## ")[0]
    assert "| claim | stands for it | statistic (measured) | verdict |" in claims
    assert "| 1, Fig. 7a: " in claims and "| 1, Fig. 7b: " in claims and "Fig. 6a" in claims
    assert "share of trips following a pheromone: clustered without error" not in claims  # the old proxy
    assert json.loads((tiny / "experiment.json").read_text())["unit_seconds"]["evolution"] > 0


@pytest.mark.slow
def test_render_rewrites_a_packed_report_from_its_records(tiny, tmp_path):
    packed = tmp_path / "packed"
    shutil.copytree(tiny, packed, ignore=shutil.ignore_patterns("units"))
    for name in ("evaluations", "generations", "strategies"):  # as tools/pack_results.py keeps them
        path = packed / "records" / f"{name}.jsonl"
        path.with_name(path.name + ".gz").write_bytes(gzip.compress(path.read_bytes(), mtime=0))
        path.unlink()
    (packed / "report.md").write_text("stale\n")
    (packed / "pheromones.png").unlink()
    before = json.loads((packed / "experiment.json").read_text())
    p = harvester("experiment", "error-tolerance", "--out", packed, "--render")
    assert p.returncode == 0, p.stderr
    fresh, again = (tiny / "report.md").read_text(), (packed / "report.md").read_text()
    # the same report, compute times (kept in experiment.json) included; only the folder's name differs
    assert again == fresh.replace(str(tiny), str(packed))
    assert (packed / "pheromones.png").is_file()
    assert json.loads((packed / "experiment.json").read_text()) == before  # no session: nothing ran
    assert not (packed / "units").exists()


@pytest.mark.parametrize("args, message", [
    (["--render", "--repeats", "2"], "--render takes no preset or setting"),
    (["--render", "--resume"], "--render and --resume exclude each other"),
])
def test_render_refuses_settings(tiny, args, message):
    p = harvester_here("experiment", "error-tolerance", "--out", tiny, *args)
    assert p.returncode == 2 and message in p.stderr and "Traceback" not in p.stderr, p.stderr


@pytest.mark.slow
def test_render_needs_a_finished_experiment(tiny, tmp_path):
    p = harvester_here("experiment", "error-tolerance", "--out", tmp_path / "nothing", "--render")
    assert p.returncode == 2 and "not an experiment's folder" in p.stderr
    p = harvester_here("experiment", "flexibility", "--out", tiny, "--render")
    assert p.returncode == 2 and "holds a error-tolerance experiment" in p.stderr
    half = tmp_path / "half"
    half.mkdir()
    shutil.copy(tiny / "experiment.json", half / "experiment.json")
    p = harvester_here("experiment", "error-tolerance", "--out", half, "--render")
    assert p.returncode == 2 and "missing" in p.stderr and "Traceback" not in p.stderr


def test_committed_report_tests_fig7_on_its_strategies():
    root = Path(__file__).resolve().parents[2] / "results" / "paper-error-tolerance"
    recs = records.load(root)
    assert len(recs.strategies) == 60  # the best final strategy of each of the 60 evolutions, no populations
    text = (root / "report.md").read_text()
    assert f"## {pf.TITLE}" in text and "](pheromones.png)" in text
    s = report.settings_of(report.read_experiment(root))
    v = pf.verdicts(recs.strategies, error_tolerance.distribution_names(s), s.error_name, s.seed)
    claims = text.split("## The abstract's claims")[1]
    assert f"| {v['a'][0]} | {'holds' if v['a'][1] else 'does not hold'} |" in claims
    assert f"| {v['b'][0]} | {'holds' if v['b'][1] else 'does not hold'} |" in claims
