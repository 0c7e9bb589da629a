"""Self-describing outputs: CSVs carry conditions, hash and seeds; defaults follow the strategy;
`plot RUN` writes RUN/fitness.png; output piped into a reader that has gone ends quietly."""

import csv
import json
import subprocess
import sys

import pytest

from test_cli import harvester


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("tidy") / "run"
    harvester("evolve", "--distribution", "powerlaw", "--robots", "3", "--population", "6",
              "--generations", "3", "--evaluations", "2", "--seed", "7", "--workers", "2", "--out", out)
    return out


@pytest.mark.slow
def test_evaluate_defaults_to_the_strategys_conditions_and_its_csv_says_so(run_dir, tmp_path):
    p = harvester("evaluate", run_dir / "strategy.json", "--runs", "4", "--seed", "5", "--csv", tmp_path / "e.csv")
    assert p.stdout.startswith("powerlaw, 3 robots, error iant"), p.stdout
    explicit = harvester("evaluate", run_dir / "strategy.json", "--runs", "4", "--seed", "5",
                         "--distribution", "powerlaw", "--robots", "3")
    assert explicit.stdout == p.stdout
    other = harvester("evaluate", run_dir / "strategy.json", "--runs", "4", "--seed", "5", "--robots", "6")
    assert other.stdout.startswith("powerlaw, 6 robots")
    s = json.loads((run_dir / "strategy.json").read_text())
    rows = list(csv.DictReader((tmp_path / "e.csv").open()))
    assert [r["run"] for r in rows] == ["0", "1", "2", "3"]
    for r in rows:
        assert (r["strategy_hash"], r["distribution"], r["robots"], r["error"], r["information"],
                r["ticks"], r["seed"]) == (s["hash"], "powerlaw", "3", "iant", "on", "7200", "5")


def test_generations_csv_carries_the_best_hash_conditions_and_seed(run_dir):
    rows = list(csv.DictReader((run_dir / "generations.csv").open()))
    assert [r["generation"] for r in rows] == ["0", "1", "2"]
    s = json.loads((run_dir / "strategy.json").read_text())
    assert rows[-1]["best_hash"] == s["hash"]  # the last generation's best is the strategy
    assert float(rows[-1]["best"]) == s["fitness"]
    for r in rows:
        assert (r["distribution"], r["robots"], r["error"], r["information"], r["ticks"], r["seed"]) == \
            ("powerlaw", "3", "iant", "on", "7200", "7")
        assert len(r["best_hash"]) == 8


def test_plot_of_a_run_writes_its_fitness_png_by_default(run_dir):
    (run_dir / "fitness.png").unlink(missing_ok=True)
    p = harvester("plot", run_dir)
    assert (run_dir / "fitness.png").stat().st_size > 10_000
    assert str(run_dir / "fitness.png") in p.stdout


def _into_a_closed_pipe(repo_root, args):
    proc = subprocess.Popen([sys.executable, "-m", "sim.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, cwd=repo_root, text=True)
    proc.stdout.close()  # the reader is gone before harvester writes its first byte
    _, err = proc.communicate(timeout=300)
    return proc.returncode, err


@pytest.mark.parametrize("args", [["evaluate", "firmware/default_strategy.json", "--runs", "2"],
                                  ["compare", "random-walk", "argos-example", "--runs", "3", "-o", "{tmp}/c.png"]])
def test_output_into_a_closed_pipe_ends_quietly(repo_root, tmp_path, args):
    """As `| head` once it has its lines: no BrokenPipeError traceback, and the status a shell
    gives a process ended by SIGPIPE."""
    code, err = _into_a_closed_pipe(repo_root, [a.format(tmp=tmp_path) for a in args])
    assert "Traceback" not in err and "BrokenPipeError" not in err, err
    assert code == 141


@pytest.mark.parametrize("args", [["--help"], ["sweep", "--help"]])
def test_help_into_a_closed_pipe_ends_quietly(repo_root, args):
    code, err = _into_a_closed_pipe(repo_root, args)
    assert "Traceback" not in err and "BrokenPipeError" not in err, err
    assert code in (0, 141)  # argparse drops a failed help write itself and exits 0
