"""`harvester robot` and `harvester link` through the real CLI: the documented commands run for
a few steps with a fixed seed, and bad input gives a clear error and exit 2."""

import json

import pytest

from sim.cli import main


def test_robot_virtual_forages_with_the_local_nest(tmp_path, capsys):
    argv = ["robot", "--virtual", "--trips", "2", "--speed", "200", "--seed", "3", "--world", "scattered",
            "--db", str(tmp_path / "nest.db"), "--outbox", str(tmp_path / "outbox.sqlite")]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "dashboard#token=" in out and "CPFA from the firmware's flashed strategy" in out
    assert "trip 1:" in out and "trip 2:" in out and "done: 2 trips" in out
    assert "0 records still queued" in out
    # What the dashboard shows came through: the robot's track in the nest's database.
    import sqlite3

    with sqlite3.connect(tmp_path / "nest.db") as db:
        poses = db.execute("SELECT COUNT(*), COUNT(DISTINCT state) FROM poses").fetchone()
    assert poses[0] > 10 and poses[1] >= 4  # at_nest, travel, search, return, …


def test_robot_virtual_with_a_strategy_file(tmp_path, capsys):
    strategy = tmp_path / "s.json"
    strategy.write_text(json.dumps({"parameters": {
        "probability_switch_to_search": 0.5, "probability_return_to_nest": 0.1, "uninformed_search_variation": 1.0,
        "rate_informed_search_decay": 0.1, "rate_site_fidelity": 1.0, "rate_laying_pheromone": 1.0,
        "rate_pheromone_decay": 0.05}}))
    argv = ["robot", "--virtual", "--trips", "1", "--speed", "200", "--seed", "1", "--strategy", str(strategy),
            "--db", str(tmp_path / "nest.db"), "--outbox", str(tmp_path / "o.sqlite")]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert f"CPFA from {strategy}" in out and "the firmware carries" in out


@pytest.mark.parametrize("argv, message", [
    (["robot", "--port", "/dev/nonexistent-robot", "--down-camera", "0", "--front-camera", "1"], "--nest URL"),
    (["robot", "--port", "/dev/nonexistent-robot", "--nest", "http://127.0.0.1:9", "--token", "x",
      "--down-camera", "/nonexistent/folder", "--front-camera", "1"], "not a device number, a folder"),
    (["robot", "--virtual", "--strategy", "/nonexistent/s.json"], "no such file"),
    (["robot", "--virtual", "--trips", "0"], "--trips"),
    (["link", "--port", "/dev/nonexistent-robot", "PING"], "cannot open serial port"),
])
def test_bad_input_is_a_clear_error(argv, message, capsys):
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_link_sends_commands_and_prints_replies_and_events(capsys):
    assert main(["link", "--virtual", "INFO", "TURN 45", "HEADING", "DRIVE 900"]) == 1  # one refusal
    out = capsys.readouterr().out
    assert "INFO: OK fw=" in out and "proto=1" in out
    assert "TURN 45: OK, then !DONE" in out and "heading=45.0" in out
    assert "HEADING: OK 45.0" in out
    assert "DRIVE 900: ERR 7 OUT_OF_RANGE" in out


def test_link_console_reads_commands_from_stdin(monkeypatch, capsys):
    import io

    monkeypatch.setattr("sys.stdin", io.StringIO("PING\nRANGE\nquit\nPING\n"))
    assert main(["link", "--virtual"]) == 0
    out = capsys.readouterr().out
    assert "PING: OK" in out and "RANGE: OK 300" in out and out.count("PING: OK") == 1
