"""The decision rules (sim.decisions) against independent computations."""

import math

import numpy as np
import pytest
from scipy import stats

from sim import decisions as d


@pytest.mark.parametrize("lam", [0.0, 0.3, 1.0, 4.2, 10.0, 19.9])
@pytest.mark.parametrize("k", [-1, 0, 0.5, 1, 2, 3.7, 8, 30])
def test_poisson_cdf_matches_scipy(k, lam):
    expected = stats.poisson.cdf(math.floor(k), lam) if k >= 0 else 0.0
    assert d.poisson_cdf(float(k), lam) == pytest.approx(expected, rel=1e-9, abs=1e-12)


def test_informed_sigma_decays_from_4pi_to_omega():
    omega, lam = 0.4, 0.25
    sig = [d.informed_sigma(omega, lam, float(t)) for t in range(60)]
    assert sig[0] == pytest.approx(4 * math.pi)
    assert all(a > b for a, b in zip(sig, sig[1:]))
    assert sig[-1] == pytest.approx(omega, abs=1e-5)
    # halfway between 4π and ω after ln 2 / λ steps
    t_half = math.log(2) / lam
    assert d.informed_sigma(omega, lam, t_half) == pytest.approx((4 * math.pi + omega) / 2)


@pytest.mark.parametrize("dtheta,ticks", [(0.0, 1), (0.5, 1), (math.pi / 4, 1), (math.pi / 4 + 0.002, 2),
                                         (-1.6, 3), (math.pi, 4)])
def test_turning_cost(dtheta, ticks):
    assert d.turning_ticks(dtheta) == ticks


def test_pheromone_decay_and_lifetime():
    lam = 0.05
    assert d.pheromone_strength(lam, 0.0) == 1.0
    assert d.pheromone_strength(lam, 20.0) == pytest.approx(math.exp(-1.0))
    life = d.pheromone_lifetime(lam)
    assert d.pheromone_strength(lam, life - 1e-6) >= d.PHEROMONE_FLOOR
    assert d.pheromone_strength(lam, life + 1e-6) < d.PHEROMONE_FLOOR
    assert d.pheromone_lifetime(0.0) == math.inf


def test_weighted_choice_frequencies_follow_strengths():
    strengths = np.array([1.0, 0.5, 0.25, 0.05, 0.0])
    g = np.random.default_rng(4)
    n = 40000
    picks = np.array([d.weighted_choice(strengths, 5, u) for u in g.random(n)])
    observed = np.bincount(picks, minlength=5)
    assert observed[4] == 0
    expected = strengths[:4] / strengths.sum() * n
    chi2 = stats.chisquare(observed[:4], expected)
    assert chi2.pvalue > 1e-3
    assert d.weighted_choice(strengths, 0, 0.3) == -1
    assert d.weighted_choice(np.zeros(3), 3, 0.3) == -1


def test_nest_decision_readings():
    # with a find: site fidelity when Pois(c, λ_sf) > u
    assert d.nest_decision(True, 3.0, 1.0, True, 0.0, False) == d.GO_SITE_FIDELITY
    assert d.nest_decision(True, 3.0, 1.0, True, 0.999999, False) == d.GO_PHEROMONE
    assert d.nest_decision(True, 3.0, 1.0, False, 0.999999, False) == d.GO_UNINFORMED
    # without a find: pheromone if any (the paper's reading) ...
    assert d.nest_decision(False, 0.0, 0.1, True, 0.0, False) == d.GO_PHEROMONE
    # ... while iAnt-Sim's reading draws fidelity with c = 0 and a pass blocks pheromones
    assert d.nest_decision(False, 0.0, 0.1, True, 0.5, True) == d.GO_UNINFORMED
    assert d.nest_decision(False, 0.0, 0.1, True, 0.95, True) == d.GO_PHEROMONE


def test_rules_run_as_plain_python():
    """The host app may import the rules without numba: the undecorated code gives the same."""
    for name in ("poisson_cdf", "informed_sigma", "turning_ticks", "pheromone_strength"):
        fn = getattr(d, name)
        py = fn.py_func
        args = {"poisson_cdf": (4.0, 2.5), "informed_sigma": (0.3, 0.2, 5.0),
                "turning_ticks": (1.7,), "pheromone_strength": (0.1, 7.0)}[name]
        assert py(*args) == pytest.approx(fn(*args))
