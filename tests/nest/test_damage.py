"""Damage is reported, never served: a database with random pages written into its middle.

The server used to start and answer 503 "retry later" for ever, and `nest export` printed a
traceback."""

from __future__ import annotations

import os
import sqlite3
import subprocess

import numpy as np
import pytest

from host.nest import db, store
from nest_helpers import NEST, make_db


def _damaged(tmp_path, seed):
    tokens = make_db(tmp_path / "nest.db")
    conn = db.connect(tokens.path)
    conn.execute("BEGIN")
    run = store.start_run(conn, 1.8e9, name="t1", started_by="op", rate_pheromone_decay=0.1)
    conn.executemany("INSERT INTO poses (run_id, robot, seq, tick, x, y, heading_deg, state)"
                     " VALUES (?, 'r1', ?, 0, 0.1, 0.1, 0, 'search')", ((run.id, i) for i in range(20_000)))
    conn.execute("COMMIT")
    conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    conn.close()
    size = os.path.getsize(tokens.path)
    pages = size // 4096
    rng = np.random.default_rng(seed)
    with open(tokens.path, "r+b") as f:
        for page in rng.choice(np.arange(2, pages - 1), size=4, replace=False):
            f.seek(int(page) * 4096)
            f.write(rng.bytes(4096))
    return tokens.path


def _one_line_error(proc):
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_damaged_database_is_refused_at_start_with_how_to_recover(tmp_path, seed):
    path = _damaged(tmp_path, seed)
    proc = subprocess.run([*NEST, "serve", "--db", str(path), "--port", "1"], capture_output=True,
                          text=True, timeout=120)
    _one_line_error(proc)
    assert ("damaged" in proc.stderr or "not a usable" in proc.stderr) and str(path) in proc.stderr
    if "damaged" in proc.stderr:
        assert "last good copy" in proc.stderr and ".recover" in proc.stderr


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_export_of_a_damaged_database_never_prints_a_traceback(tmp_path, seed):
    path = _damaged(tmp_path, seed)
    proc = subprocess.run([*NEST, "export", "t1", "--db", str(path), "-o", str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=120)
    assert "Traceback" not in proc.stderr
    if proc.returncode != 0:  # what was readable may still export whole
        _one_line_error(proc)


def test_export_to_a_file_or_an_unwritable_place_is_a_one_line_error(tmp_path):
    tokens = make_db(tmp_path / "nest.db")
    conn = db.connect(tokens.path)
    conn.execute("BEGIN")
    store.start_run(conn, 1.8e9, name="t1", started_by="op", rate_pheromone_decay=0.1)
    conn.execute("COMMIT")
    conn.close()
    (tmp_path / "file").write_text("x")
    for target in (tmp_path / "file", "/proc/nest-export", "/etc/passwd"):
        proc = subprocess.run([*NEST, "export", "t1", "--db", str(tokens.path), "-o", str(target)],
                              capture_output=True, text=True, timeout=120)
        _one_line_error(proc)
    assert (tmp_path / "file").read_text() == "x"


def test_an_intact_database_passes_the_check(tmp_path):
    tokens = make_db(tmp_path / "nest.db")
    conn = db.connect(tokens.path)
    db.check_intact(conn, tokens.path)
    conn.close()
    assert sqlite3.connect(tokens.path).execute("PRAGMA quick_check").fetchone()[0] == "ok"
