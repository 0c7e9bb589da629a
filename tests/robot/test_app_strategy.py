"""Which strategy a robot runs: the run's, said loudly when the firmware carries another; a
--strategy that is not the run's is refused; without a run strategy, the firmware's or the
file's. A virtual session never joins an earlier run, and a run takes its strategy's conditions."""

from __future__ import annotations

import json
import sqlite3

import pytest

from harvester_common.errors import UserError
from harvester_common.params import NAMES, as_vector, parameter_hash
from sim.cli import main

from host.robot.app import choose_strategy, same_parameters

A = dict(zip(NAMES, (0.1, 0.01, 0.45, 0.58, 10.7, 0.99, 0.0101)))
B = dict(zip(NAMES, (0.2, 0.02, 0.50, 0.60, 9.0, 1.50, 0.0500)))


def _run(params, name="trial-1", rate=None):
    return {"name": name, "parameters": params, "rate_pheromone_decay": rate if params is None else params[NAMES[6]],
            "parameter_hash": parameter_hash(as_vector(params)) if params else None}


def test_the_run_s_strategy_wins_over_the_firmware_s_and_says_so():
    choice = choose_strategy(_run(A), B, "bbbbbbbb", None, None)
    assert same_parameters(choice.parameters, A) and "run 'trial-1'" in choice.source
    assert len(choice.warnings) == 1 and "bbbbbbbb" in choice.warnings[0] and "flash" in choice.warnings[0]


def test_a_firmware_that_carries_the_run_s_strategy_runs_it_quietly():
    # the firmware reports float32 values with 7 digits: equal to its precision is equal
    firmware = {k: float(f"{v:.6e}") for k, v in A.items()}
    choice = choose_strategy(_run(A), firmware, "aaaaaaaa", None, None)
    assert choice.warnings == () and "flashed" in choice.source and choice.hash == parameter_hash(as_vector(A))


def test_a_strategy_file_that_is_not_the_run_s_is_refused():
    with pytest.raises(UserError, match="not the strategy of run 'trial-1'"):
        choose_strategy(_run(A), A, "aaaaaaaa", B, "b.json")
    assert choose_strategy(_run(A), B, "bbbbbbbb", A, "a.json").source.startswith("a.json")


def test_without_a_run_strategy_the_firmware_or_the_file_runs_and_a_decay_mismatch_is_said():
    assert same_parameters(choose_strategy(None, A, "a", None, None).parameters, A)
    choice = choose_strategy(_run(None, rate=0.3), A, "a", B, "b.json")
    assert same_parameters(choice.parameters, B)
    assert any("λ_pd = 0.3" in w for w in choice.warnings) and any("not the firmware" in w for w in choice.warnings)


def test_a_virtual_session_never_joins_an_earlier_run(tmp_path, capsys):
    db = tmp_path / "nest.db"
    argv = ["robot", "--virtual", "--trips", "1", "--speed", "200", "--seed", "2", "--world", "scattered",
            "--db", str(db), "--outbox", str(tmp_path / "o.sqlite")]
    assert main(["nest", "start-run", "left-over", "--rate-pheromone-decay", "0.01", "--db", str(db)]) == 0
    assert main(argv) == 0
    assert "stopped run 'left-over'" in capsys.readouterr().out
    assert main(argv) == 0
    with sqlite3.connect(db) as conn:
        runs = conn.execute("SELECT name, stopped_at IS NOT NULL FROM runs ORDER BY id").fetchall()
        per_run = conn.execute("SELECT run_id, COUNT(*) FROM poses GROUP BY run_id").fetchall()
    assert len(runs) == 3 and all(stopped for _, stopped in runs)  # each session its own run, all ended
    assert len(per_run) == 2  # the two sessions' poses in two runs


def test_start_run_takes_the_conditions_from_the_strategy(tmp_path, capsys):
    strategy = tmp_path / "s.json"
    strategy.write_text(json.dumps({"parameters": A, "conditions": {"distribution": "powerlaw", "robots": 3,
                                                                    "error": "iant", "information": "on"}}))
    db = tmp_path / "nest.db"
    assert main(["nest", "start-run", "t1", "--strategy", str(strategy), "--db", str(db)]) == 0
    assert "distribution powerlaw" in capsys.readouterr().out
    with sqlite3.connect(db) as conn:
        distribution, notes, params = conn.execute("SELECT distribution, notes, parameters FROM runs").fetchone()
    assert distribution == "powerlaw" and "3 robots" in notes and "error iant" in notes
    assert same_parameters(json.loads(params), A)
    # an explicit --distribution still wins
    assert main(["nest", "stop-run", "t1", "--db", str(db)]) == 0
    assert main(["nest", "start-run", "t2", "--strategy", str(strategy), "--distribution", "random",
                 "--db", str(db)]) == 0
    with sqlite3.connect(db) as conn:
        assert conn.execute("SELECT distribution FROM runs WHERE name = 't2'").fetchone()[0] == "random"
