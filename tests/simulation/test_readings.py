"""The named readings: the random-walk turn clipped or wrapped (--turn) and the paper's printed
error regressions (--error paper). Each changes what it should, and the defaults nothing."""

import hashlib
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats as scipy_stats
from simhelpers import STRATEGY

from harvester_common.errors import UserError
from sim import kernel, rng
from sim.decisions import bound_turn, clip_turn, wrap_turn
from sim.engine import Switches, WorldConfig, evaluate_strategy
from sim.errormodel import IANT, NONE, PAPER, get_error_model
from sim.strategy import load_strategy
from sim.worlds import BUILTIN

ROOT = Path(__file__).resolve().parents[2]


# --- the turn ----------------------------------------------------------------------------

def test_a_wrapped_turn_is_the_same_direction_within_a_half_turn():
    xs = np.concatenate([np.linspace(-60.0, 60.0, 4001), np.random.default_rng(5).normal(0, 1e4, 2000),
                         [math.pi, -math.pi, 3 * math.pi, -3 * math.pi, 0.0]])
    for x in xs:
        w = wrap_turn(x)
        assert -math.pi <= w <= math.pi
        k = (x - w) / (2 * math.pi)  # a whole number of full turns was taken off
        assert abs(k - round(k)) < 1e-9 * max(1.0, abs(k)), x
        assert math.isclose(math.cos(w), math.cos(x), abs_tol=1e-9) and math.isclose(math.sin(w), math.sin(x), abs_tol=1e-9)
        assert bound_turn(x, True) == w
        assert bound_turn(x, False) == clip_turn(x) == max(-math.pi, min(math.pi, x))


def test_wrapped_turns_at_four_pi_are_uniform_and_clipped_ones_mostly_reversals():
    sigma = 4 * math.pi
    z = np.random.default_rng(12).normal(0.0, sigma, 20_000)
    wrapped = np.array([wrap_turn(v) for v in z])
    clipped = np.array([clip_turn(v) for v in z])
    # a wrapped N(0, 4π) is uniform on [−π, π) to within 1e-8 of its density: KS test
    assert scipy_stats.kstest(wrapped, "uniform", args=(-math.pi, 2 * math.pi)).pvalue > 1e-3
    # clipped, a turn is an exact reversal (±π) with probability P(|N(0, 4π)| > π) = 2(1 − Φ(1/4))
    p = 2 * (1 - scipy_stats.norm.cdf(0.25))
    share = np.mean(np.abs(clipped) == math.pi)
    assert abs(share - p) < 4 * math.sqrt(p * (1 - p) / z.size)
    assert np.mean(np.abs(wrapped) == math.pi) == 0.0


def test_small_turns_are_the_same_either_way():
    z = np.random.default_rng(3).normal(0.0, 0.5, 2000)
    z = z[np.abs(z) < math.pi]
    assert np.allclose([wrap_turn(v) for v in z], [clip_turn(v) for v in z], atol=1e-12)


def test_turn_setting_is_checked():
    with pytest.raises(UserError, match="clip or wrap"):
        Switches(turn="bounce")


def test_wrap_changes_a_wide_search_and_nothing_else():
    wide = STRATEGY.copy()
    wide[2] = 4 * math.pi  # ω = 4π: most clipped turns are reversals, wrapped ones are uniform
    base = WorldConfig(BUILTIN["powerlaw"], 6, NONE)
    clip_c, clip_s = evaluate_strategy(wide, base, 30, 4)
    same_c, same_s = evaluate_strategy(wide, WorldConfig(BUILTIN["powerlaw"], 6, NONE, Switches(turn="clip")), 30, 4)
    wrap_c, wrap_s = evaluate_strategy(wide, WorldConfig(BUILTIN["powerlaw"], 6, NONE, Switches(turn="wrap")), 30, 4)
    assert np.array_equal(clip_c, same_c) and np.array_equal(clip_s, same_s)
    assert not np.array_equal(clip_s, wrap_s)
    # reversals keep a clipped walk near its start: a wrapped walk covers more ground, finds more
    t = scipy_stats.ttest_rel(wrap_c, clip_c)
    assert wrap_c.mean() > clip_c.mean() and t.pvalue < 0.01, (wrap_c.mean(), clip_c.mean(), t)


def test_default_results_are_unchanged():
    """The committed default strategy's evaluation on fixed seeds, as computed before the readings
    existed (the counts, and a digest of every per-run counter)."""
    s = load_strategy(ROOT / "firmware" / "default_strategy.json")
    expected = {
        ("clustered", "iant"): ([155, 163, 105, 89, 147, 128, 119, 120, 123, 116, 113, 120], "803bd72fec168d22"),
        ("clustered", "none"): ([183, 184, 181, 173, 185, 160, 176, 224, 174, 144, 174, 139], "8f62dcc5ec871fac"),
        ("powerlaw", "iant"): ([82, 103, 99, 70, 127, 95, 84, 85, 70, 87, 93, 73], "bcc4f372ce735b9a"),
        ("powerlaw", "none"): ([107, 168, 143, 90, 149, 144, 157, 156, 95, 147, 164, 144], "5914bd53cef4c632"),
    }
    for (d, e), (counts, digest) in expected.items():
        c, stats = evaluate_strategy(s.vector, WorldConfig(BUILTIN[d], 6, get_error_model(e)), 12, 5)
        assert c.tolist() == counts, (d, e)
        assert hashlib.sha256(stats.tobytes()).hexdigest()[:16] == digest, (d, e)


# --- the paper's error regressions ----------------------------------------------------------

def test_paper_model_is_the_printed_regressions_in_cells():
    # localisation σ = 0.12·d − 16 cm and travel σ = 0.37·d cm with d in cm; a cell is 8 cm, so
    # σ_cells = 0.12·d_cells − 2 and 0.37·d_cells, the same on both axes
    assert PAPER.localisation_x == PAPER.localisation_y == (0.12, -2.0)
    assert PAPER.travel_x == PAPER.travel_y == (0.37, 0.0)
    assert (PAPER.resource_detection, PAPER.neighbour_detection) == (0.55, 0.43)
    assert get_error_model("paper") is PAPER and get_error_model("iant") is IANT
    for d_cm in (50.0, 200.0, 400.0):
        d = d_cm / 8
        assert math.isclose(8 * max(0.0, 0.12 * d - 2.0), max(0.0, 0.12 * d_cm - 16))
        assert math.isclose(8 * 0.37 * d, 0.37 * d_cm)


@pytest.mark.parametrize("kind", ["localisation", "travel"])
@pytest.mark.parametrize("d", [10.0, 30.0, 60.0])
def test_paper_model_sigma_against_distance(kind, d):
    ax, bx = getattr(PAPER, f"{kind}_x")
    ay, by = getattr(PAPER, f"{kind}_y")
    state = rng.seed_words(np.random.SeedSequence([int(d), len(kind)]))
    n = 6000
    pts = np.array([kernel.perturb(600, 600, d, ax, bx, ay, by, 1323, 1323, state) for _ in range(n)])
    sigma = max(0.0, ax * d + bx)
    if sigma == 0.0:  # localisation within 2/0.12 ≈ 16.7 cells (133 cm) of the nest: no error
        assert (pts == 600).all()
        return
    for axis in (0, 1):
        sd = pts[:, axis].std(ddof=1)
        expected = math.sqrt(sigma ** 2 + 1 / 12)  # rounding to a cell adds variance 1/12
        assert abs(sd - expected) < 5 * expected / math.sqrt(2 * n) + 0.02, (axis, sd, expected)
    # the two axes are independent
    assert abs(np.corrcoef(pts[:, 0], pts[:, 1])[0, 1]) < 5 / math.sqrt(n)


def test_paper_model_travel_error_is_larger_than_iants_and_changes_results():
    d = 40.0
    for slope_offset in (IANT.travel_x, IANT.travel_y):
        assert max(0.0, PAPER.travel_x[0] * d + PAPER.travel_x[1]) > 2 * max(0.0, slope_offset[0] * d + slope_offset[1])
    a, _ = evaluate_strategy(STRATEGY, WorldConfig(BUILTIN["clustered"], 6, IANT), 30, 2)
    b, _ = evaluate_strategy(STRATEGY, WorldConfig(BUILTIN["clustered"], 6, PAPER), 30, 2)
    assert not np.array_equal(a, b)
