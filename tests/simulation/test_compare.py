"""`harvester compare` and the named baselines: pairing, the statistics, the README's numbers."""

import csv
import math
import re

import numpy as np
import pytest
from scipy import stats as scipy_stats
from test_cli import harvester
from in_process import harvester_here

from harvester_common.errors import UserError
from harvester_common.params import as_vector
from sim import compare as cmp
from sim.baselines import ARGOS_EXAMPLE_RAW, BASELINES, argos_to_ours, resolve_strategy
from sim.engine import WorldConfig, evaluate_strategy
from sim.kernel import STAT_NAMES
from sim.worlds import BUILTIN

DEFAULT = "firmware/default_strategy.json"


def test_paired_difference_matches_the_closed_form_for_two_degrees_of_freedom():
    a = np.array([10.0, 20.0, 30.0])
    b = a + np.array([1.0, 2.0, 3.0])  # differences 1, 2, 3: mean 2, sd 1
    d = cmp.paired_difference(b, a)
    t = 2.0 / (1.0 / math.sqrt(3))
    assert d.mean == pytest.approx(2.0)
    assert d.t == pytest.approx(t)
    assert d.df == 2
    # Student's t with 2 degrees of freedom: two-sided p = 1 − |t| / sqrt(t² + 2)
    assert d.p == pytest.approx(1 - t / math.sqrt(t * t + 2))
    assert d.cohens_dz == pytest.approx(2.0)
    half = scipy_stats.t.ppf(0.975, 2) / math.sqrt(3)
    assert (d.low, d.high) == (pytest.approx(2 - half), pytest.approx(2 + half))


def test_paired_difference_of_identical_and_of_constantly_shifted_samples():
    a = np.array([3.0, 5.0, 9.0, 1.0])
    same = cmp.paired_difference(a, a)
    assert (same.mean, same.t, same.p, same.cohens_dz) == (0.0, 0.0, 1.0, 0.0)
    shifted = cmp.paired_difference(a + 2, a)
    assert shifted.mean == 2.0 and shifted.p == 0.0 and shifted.t == math.inf
    with pytest.raises(UserError):
        cmp.paired_difference([1.0], [2.0])


def test_mean_ci_is_student_t():
    x = np.array([4.0, 6.0, 8.0, 10.0, 12.0])
    m, sd, lo, hi = cmp.mean_ci(x)
    half = scipy_stats.t.ppf(0.975, 4) * x.std(ddof=1) / math.sqrt(5)
    assert m == 8.0 and sd == pytest.approx(x.std(ddof=1))
    assert (lo, hi) == (pytest.approx(8 - half), pytest.approx(8 + half))


@pytest.mark.parametrize("level", [0.5, 0.9, 0.95, 0.99])
def test_mean_ci_is_scipy_stats_t_to_the_bit(level):
    # mean_ci takes the quantile from scipy.special (lighter to import); it is t.ppf's own value
    rng = np.random.default_rng(7)
    for n in [2, 3, 5, 10, 31, 100, 1000]:
        x = rng.normal(10.0, 3.0, n)
        m, sd, lo, hi = cmp.mean_ci(x, level)
        half = float(scipy_stats.t.ppf(0.5 + level / 2, n - 1)) * float(x.std(ddof=1)) / math.sqrt(n)
        assert (lo, hi) == (m - half, m + half)


def test_argos_example_conversion():
    ours = argos_to_ours(ARGOS_EXAMPLE_RAW)
    assert ours["uninformed_search_variation"] == pytest.approx(7.0 * math.pi / 180)
    assert ours["rate_pheromone_decay"] == pytest.approx(0.03 * 0.5)  # per second → per 0.5 s tick
    assert ours["probability_switch_to_search"] == 0.504  # drawn every 0.5 s there, every tick here
    assert ours["probability_return_to_nest"] == 0.001
    assert (ours["rate_site_fidelity"], ours["rate_laying_pheromone"]) == (4.27, 3.75)
    assert BASELINES["argos-example"].parameters == ours
    as_vector(ours)  # within the registry's bounds


def test_compare_is_paired_with_evaluate_and_random_walk_uses_no_information():
    world = WorldConfig(BUILTIN["clustered"], 4)
    entries = [cmp.make_entry(DEFAULT, world), cmp.make_entry("random-walk", world)]
    c = cmp.compare(entries, 12, 5)
    counts, stats = evaluate_strategy(entries[0].vector, world, 12, 5)
    assert (c.counts[DEFAULT] == counts).all()  # run i is evaluate's run i: the same seeds
    rw = c.stats["random-walk"]
    for name in ("pheromones_laid", "site_fidelity_trips", "pheromone_trips"):
        assert (rw[:, STAT_NAMES.index(name)] == 0).all(), name
    assert entries[1].world.switches.information == "off"
    assert entries[0].world.switches.information == "on"
    d = c.differences[0]
    assert d.mean == pytest.approx(float((c.counts["random-walk"] - counts).mean()))


@pytest.mark.slow
def test_compare_two_copies_finds_exactly_no_difference(tmp_path, repo_root):
    p = harvester("compare", DEFAULT, DEFAULT, "--runs", "10", "--seed", "3", "--robots", "3",
                  "-o", tmp_path / "c.png", "--csv", tmp_path / "c.csv", "--workers", "2", cwd=repo_root)
    line = [x for x in p.stdout.splitlines() if x.strip().startswith(f"{DEFAULT} #2")]
    assert len(line) == 2  # its mean, then its difference
    assert re.search(r"\s0\.00\s+95% CI \[0\.00, 0\.00\]\s+t\(9\) = 0\.00\s+p = 1\s", line[1]), line[1]
    assert (tmp_path / "c.png").stat().st_size > 10_000
    rows = list(csv.DictReader((tmp_path / "c.csv").open()))
    assert len(rows) == 20
    first = [r["collected"] for r in rows[:10]]
    assert first == [r["collected"] for r in rows[10:]]
    for r in rows:
        assert r["strategy_hash"] == "f89b7b8a" and r["seed"] == "3" and r["robots"] == "3"
        assert r["distribution"] == "clustered" and r["error"] == "iant" and r["ticks"] == "7200"


@pytest.mark.slow
def test_readme_quotes_what_compare_against_the_random_walk_finds(repo_root, tmp_path):
    """The README's example is the command's own output (its numbers are rerun here)."""
    text = (repo_root / "README.md").read_text()
    block = re.search(r"```sh\n(harvester compare [^\n]*random-walk[^\n]*)\n(.*?)```", text, re.S)
    assert block, "README: the compare example is missing"
    command, quoted = block.group(1), block.group(2)
    args = command.split()[1:]
    p = harvester(*args, "-o", tmp_path / "c.png", cwd=repo_root)
    want = [line.rstrip() for line in quoted.splitlines() if "random-walk" in line]
    got = [line.rstrip() for line in p.stdout.splitlines() if "random-walk" in line]
    assert want and got == want


def test_resolve_strategy_refuses_an_unknown_name():
    with pytest.raises(UserError, match="baseline"):
        resolve_strategy("random-wlak")


@pytest.mark.parametrize("args,message", [
    (["compare", DEFAULT], "at least two"),
    (["compare", DEFAULT, "random-wlak"], "no such strategy file nor baseline"),
    (["compare", DEFAULT, "random-walk", "--runs", "1"], "--runs"),
    (["compare", DEFAULT, "{tmp}/missing.json"], "no such file"),
    (["compare", DEFAULT, "argos-example", "--robots", "0"], "robots"),
])
def test_compare_bad_input(tmp_path, repo_root, args, message, monkeypatch):
    monkeypatch.chdir(repo_root)
    p = harvester_here(*[a.format(tmp=tmp_path) for a in args], "-o", tmp_path / "x.png")
    assert p.returncode == 2, p.stderr
    assert message in p.stderr and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_the_csvs_name_an_error_model_file_by_its_path_and_hash(tmp_path, repo_root):
    """A fitted model is mostly called "robot": the tables name its file and SHA-256, so a row says
    which exact model it ran with; a built-in model leaves both empty."""
    import hashlib

    model = tmp_path / "robot.toml"
    model.write_text('localisation_x = [0.1, -1.0]\nlocalisation_y = [0.1, -1.0]\ntravel_x = [0.3, 0.0]\n'
                     'travel_y = [0.3, 0.0]\nresource_detection = 0.5\nneighbour_detection = 0.4\n')
    digest = hashlib.sha256(model.read_bytes()).hexdigest()
    harvester("evaluate", "default", "--error", model, "--runs", "2", "--ticks", "200", "--csv", tmp_path / "e.csv",
              cwd=repo_root)
    harvester("compare", "default", "random-walk", "--error", model, "--runs", "2", "--ticks", "200",
              "-o", tmp_path / "c.png", "--csv", tmp_path / "c.csv", cwd=repo_root)
    for name in ("e.csv", "c.csv"):
        rows = list(csv.DictReader((tmp_path / name).open()))
        assert rows and {(r["error"], r["error_file"], r["error_sha256"]) for r in rows} == {("robot", str(model), digest)}
    harvester("evaluate", "default", "--runs", "2", "--ticks", "200", "--csv", tmp_path / "b.csv", cwd=repo_root)
    rows = list(csv.DictReader((tmp_path / "b.csv").open()))
    assert {(r["error"], r["error_file"], r["error_sha256"]) for r in rows} == {("iant", "", "")}
