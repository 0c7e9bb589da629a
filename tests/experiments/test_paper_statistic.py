"""The paper's statistic on fixed records: the best of the repeats by final GA fitness, its hours,
Student's t-test over them (checked against hand-computed values), and the paper's numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.experiments import error_tolerance, flexibility, paper, scalability, stats, tables
from sim.experiments.records import Records
from sim.experiments.report import not_converged
from sim.experiments.settings import PRESETS, Settings


def strategy(repeat, fitness, **labels):
    return {"unit": f"evolve/{repeat}", "repeat": repeat, "fitness": fitness, "information": "on", "robots": 6,
            **labels}


def hours(repeat, values, **labels):
    return [{"unit": f"evaluate/{labels}/{repeat}", "repeat": repeat, "run": i, "collected": v, "robots": 6,
             "per_robot": v / 6, "evolved_information": "on", "evolved_robots": 6, **labels}
            for i, v in enumerate(values)]


def et_records() -> Records:
    # clustered: without error repeat 1 is best (fitness 90 > 80); with error repeat 0 (70 > 60)
    strategies = [strategy(0, 80.0, distribution="clustered", error="none"),
                  strategy(1, 90.0, distribution="clustered", error="none"),
                  strategy(0, 70.0, distribution="clustered", error="iant"),
                  strategy(1, 60.0, distribution="clustered", error="iant")]
    ev = (hours(0, [100, 100], evolved_distribution="clustered", evolved_error="none")
          + hours(1, [1, 3], evolved_distribution="clustered", evolved_error="none")
          + hours(0, [4, 6], evolved_distribution="clustered", evolved_error="iant")
          + hours(1, [200, 200], evolved_distribution="clustered", evolved_error="iant"))
    return Records(ev, [], strategies)


def test_best_repeat_is_the_highest_final_fitness_and_ties_go_to_the_first():
    recs = et_records()
    assert tables.best_repeat(recs.strategies, distribution="clustered", error="none") == 1
    assert tables.best_repeat(recs.strategies, distribution="clustered", error="iant") == 0
    assert tables.best_repeat(recs.strategies, distribution="random") is None
    tied = [strategy(3, 5.0, distribution="x"), strategy(2, 5.0, distribution="x")]
    assert tables.best_repeat(tied, distribution="x") == 2
    # the best strategy's hours, not the pooled ones, and not the best measured
    assert tables.best_hours(recs, distribution="clustered", error="none") == [1, 3]
    assert tables.best_hours(recs, distribution="clustered", error="iant") == [4, 6]


def test_error_tolerance_headline_by_hand():
    (row,) = error_tolerance.best_rows(et_records(), ["clustered"], "iant")
    # E1 = mean(1, 3) = 2, E2 = mean(4, 6) = 5: tolerance (5 − 2)/2 = 150 %
    assert (row["E1"].mean, row["E2"].mean, row["tolerance"]) == (2.0, 5.0, 1.5)
    assert row["repeats"] == (1, 0)
    # Student: pooled variance (2 + 2)/2 = 2, t = 3/√(2·(1/2 + 1/2)) = 3/√2 with df 2; for 2 df
    # the two-sided p is 1 − |t|/√(2 + t²)
    t = 3 / math.sqrt(2)
    assert not row["test"].welch and row["test"].df == 2
    assert row["test"].t == pytest.approx(t)
    assert row["test"].p == pytest.approx(1 - t / math.sqrt(2 + t * t))
    # 95 % CI of E1: 2 ± t_{0.975, 1}·√2/√2 = 2 ± 12.706, cut at 0 (a count)
    assert row["ci1"][0] == 0.0 and row["ci1"][1] == pytest.approx(2 + 12.7062047, rel=1e-6)
    # the pooled view keeps Welch over the strategies: means (100, 2) against (5, 200)
    (pooled,) = error_tolerance.tolerance_rows(et_records(), ["clustered"], "iant")
    assert pooled["E1"].mean == pytest.approx(51.0) and pooled["test_strategies"].welch


def test_student_over_100_plus_100_hours_has_198_df():
    rng = np.random.default_rng(1)
    a, b = rng.poisson(110, 100), rng.poisson(100, 100)
    t = stats.t_test(a, b, welch=False)
    assert t.df == 198
    diff = a.mean() - b.mean()
    sp2 = ((a.size - 1) * a.var(ddof=1) + (b.size - 1) * b.var(ddof=1)) / 198
    assert t.t == pytest.approx(diff / math.sqrt(sp2 * (2 / 100)))
    assert stats.fmt_t(t).startswith("t(198) = ")


def test_flexibility_headline_uses_each_distributions_best_strategy():
    names = ["clustered", "random"]
    strategies = [strategy(0, 10.0, distribution="clustered"), strategy(1, 20.0, distribution="clustered"),
                  strategy(0, 30.0, distribution="random"), strategy(1, 5.0, distribution="random")]
    ev = []
    for on, ev_for, rep, vals in [("clustered", "clustered", 0, [0, 2]), ("clustered", "clustered", 1, [10, 12]),
                                  ("clustered", "random", 0, [5, 7]), ("clustered", "random", 1, [98, 100]),
                                  ("random", "random", 0, [7, 9]), ("random", "random", 1, [0, 1]),
                                  ("random", "clustered", 0, [49, 51]), ("random", "clustered", 1, [3, 5])]:
        ev += hours(rep, vals, distribution=on, evolved_distribution=ev_for)
    b = flexibility.best_matrix(Records(ev, [], strategies), names)
    assert b["repeats"] == [1, 0]
    # on clustered: own best (r1) 11, random's best (r0) 6 → 6/11; on random: own 8, clustered's best (r1) 4
    assert b["flex"] == pytest.approx(np.array([[1.0, 6 / 11], [0.5, 1.0]]))
    t = b["tests"][0][1]  # [5, 7] against [10, 12]: t = −5/√(2·1) with df 2
    assert t.t == pytest.approx(-5 / math.sqrt(2)) and t.df == 2
    assert flexibility.stars(0.04) == "*" and flexibility.stars(0.004) == "**" and flexibility.stars(1e-4) == "***"
    assert flexibility.stars(0.2) == "" and flexibility.stars(math.nan) == ""


def test_scalability_headline_per_robot_of_the_best():
    strategies = [{**strategy(0, 5.0, part="standard", robots=1), "distribution": "powerlaw"},
                  {**strategy(1, 9.0, part="standard", robots=1), "distribution": "powerlaw"},
                  {**strategy(0, 40.0, part="standard", robots=3), "distribution": "powerlaw"}]
    ev = []
    for n, rep, vals in [(1, 0, [100, 100]), (1, 1, [10, 14]), (3, 0, [30, 36])]:
        for r in hours(rep, vals, part="standard", evolved_robots=n):
            r.update(robots=n, per_robot=r["collected"] / n)
            ev.append(r)
    curve = scalability.best_curve(Records(ev, [], strategies), [1, 3], "standard")
    assert [c["repeat"] for c in curve] == [1, 0]
    assert curve[0]["summary"].mean == 12 and curve[1]["summary"].mean == 11  # (30 + 36)/2/3
    assert curve[1]["ratio"] == pytest.approx(11 / 12)
    assert scalability.robots_label(1) == "1 robot" and scalability.robots_label(3) == "3 robots"


def test_paper_values_come_with_their_source():
    for group in paper.values().values():
        entries = group.values() if all(isinstance(v, dict) for v in group.values()) else [group]
        for e in entries:
            assert e.get("source"), e
            assert "value" in e or "p" in e or "localisation" in e or "without_error" in e, e
    assert paper.get("error_tolerance", "clustered")["value"] == 0.14
    assert paper.percent(paper.get("error_tolerance", "powerlaw")) == "3.6%"
    assert paper.percent(paper.get("error_tolerance", "random")) == "not significant"
    assert paper.difference(0.10, paper.get("error_tolerance", "clustered")) == "-4.0 pp"
    assert paper.difference(0.10, paper.get("error_tolerance", "random")) == "–"
    assert paper.get("nothing", "here") == {}


def test_not_converged_names_what_is_below_the_paper():
    assert not_converged(PRESETS["paper"]) == []
    quick = not_converged(PRESETS["quick"])
    assert "generations 15 < 100" in quick and "runs 30 < 100" in quick
    assert not_converged(Settings(runs=200)) == []


def test_stable_generation_by_hand():
    # best fitness rises 0, 10, …, 90 then stays at 100 for 30 generations: the 10-generation mean
    # is within 5 % of 100 from the window starting at generation 8 ((80 + 90 + 8·100)/10 = 97; the
    # window at 7 averages 94)
    curve = [10.0 * g for g in range(10)] + [100.0] * 30
    gens = [{"generation": g, "best": b, "mean": b / 2, "distribution": "d", "error": "none"}
            for g, b in enumerate(curve)]
    recs = Records([], gens, [])
    assert error_tolerance.stable_generation(recs, {"distribution": "d"}) == 8
    assert error_tolerance.stable_generation(recs, {"distribution": "nowhere"}) is None
    # fall in mean fitness: with error the mean is 30 % lower in the last generation
    gens += [{**r, "error": "iant", "mean": 0.7 * r["mean"]} for r in gens]
    assert error_tolerance.fitness_fall(Records([], gens, []), "d", "iant") == pytest.approx(0.3)
