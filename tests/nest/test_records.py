"""host.nest.records, the read-only reader of a run's record: it never writes the file, reads one
consistent snapshot while the server writes, and gives each table in run-clock order."""

from __future__ import annotations

import sqlite3

import pytest

from harvester_common.errors import UserError
from host.nest import db, records, store


def _nest(path, runs=("t1",)):
    conn = db.connect(path)
    ids = []
    for i, name in enumerate(runs):
        conn.execute("BEGIN IMMEDIATE")
        ids.append(store.start_run(conn, 1_800_000_000.0 + i, name=name, started_by="test",
                                    rate_pheromone_decay=0.05).id)
        store.stop_run(conn, 1_800_000_100.0 + i, name)
        conn.execute("COMMIT")
    return conn, ids


def _pose(conn, run_id, robot, seq, tick):
    conn.execute("INSERT INTO poses (run_id, robot, seq, t, tick, x, y, heading_deg, state)"
                 " VALUES (?, ?, ?, NULL, ?, 0.5, -0.25, 90.0, 'search')", (run_id, robot, seq, tick))


def test_a_reader_cannot_write_the_file(tmp_path):
    path = tmp_path / "nest.db"
    conn, (rid,) = _nest(path)
    conn.close()
    ro = records.open_readonly(path)
    with pytest.raises(sqlite3.OperationalError, match="readonly"):
        ro.execute("INSERT INTO poses (run_id, robot, seq, tick, x, y, heading_deg, state)"
                   " VALUES (?, 'r1', 0, 0, 0, 0, 0, 'x')", (rid,))
    assert records.counts(ro, rid)["poses"] == 0


def test_a_snapshot_sees_what_was_committed_before_it_only(tmp_path):
    path = tmp_path / "nest.db"
    writer, (rid,) = _nest(path)
    _pose(writer, rid, "r1", 0, 4.0)
    ro = records.open_readonly(path)
    writer.execute("BEGIN IMMEDIATE")  # the server in the middle of a write
    _pose(writer, rid, "r1", 1, 5.0)
    with records.snapshot(ro, path):
        assert [r["seq"] for r in records.poses(ro, rid)] == [0]
        writer.execute("COMMIT")
        assert [r["seq"] for r in records.poses(ro, rid)] == [0]  # the snapshot holds
    with records.snapshot(ro, path):
        assert [r["seq"] for r in records.poses(ro, rid)] == [0, 1]


def test_each_table_comes_in_run_clock_order_and_after_a_cursor(tmp_path):
    path = tmp_path / "nest.db"
    writer, (rid,) = _nest(path)
    for seq, (robot, tick) in enumerate([("r2", 9.0), ("r1", 3.0), ("r1", 7.5), ("r2", 3.0)]):
        _pose(writer, rid, robot, seq, tick)  # as a late outbox delivers them: out of tick order
    ro = records.open_readonly(path)
    rows = list(records.poses(ro, rid))
    assert [(r["tick"], r["id"]) for r in rows] == [(3.0, 2), (3.0, 4), (7.5, 3), (9.0, 1)]
    assert [r["id"] for r in records.poses(ro, rid, after_id=2)] == [4, 3]
    assert records.robots(ro, rid) == ["r1", "r2"]


def test_a_run_is_named_or_the_only_one(tmp_path):
    path = tmp_path / "nest.db"
    _nest(path, runs=("a", "b"))
    ro = records.open_readonly(path)
    assert records.run(ro, "b").name == "b"
    assert records.run(ro, "a").started_by == "test"
    with pytest.raises(UserError, match=r"holds 2 runs \(a, b\): name one"):
        records.run(ro)
    with pytest.raises(UserError, match="no run named 'c'"):
        records.run(ro, "c")


def test_what_is_not_a_nest_database_is_one_line(tmp_path):
    with pytest.raises(UserError, match="no such nest database"):
        records.open_readonly(tmp_path / "missing.db")
    (tmp_path / "folder.db").mkdir()
    with pytest.raises(UserError, match="no such nest database"):
        records.open_readonly(tmp_path / "folder.db")
    junk = tmp_path / "junk.db"
    junk.write_bytes(b"SQLite format 2\0" + b"\xff" * 4000)
    with pytest.raises(UserError, match="not a readable nest database"):
        records.open_readonly(junk)
    other = tmp_path / "other.db"
    sqlite3.connect(other).execute("CREATE TABLE runs (id INTEGER)")
    with pytest.raises(UserError, match="no poses, events, claims, pheromones, pheromone_choices table"):
        records.open_readonly(other)
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith("missing")] == []  # nothing made


def test_a_file_name_with_uri_characters_opens_as_itself(tmp_path):
    folder = tmp_path / "run?mode=rw#1 %20"
    folder.mkdir()
    path = folder / "nest.db"
    _nest(path)
    (tmp_path / "run").mkdir()  # where a name cut at '?' would point
    ro = records.open_readonly(path)
    assert records.run(ro).name == "t1"
    with pytest.raises(sqlite3.OperationalError, match="readonly"):  # '?mode=rw' in the name changed nothing
        ro.execute("DELETE FROM runs")


def test_each_order_is_one_of_the_tables_own(tmp_path):
    path = tmp_path / "nest.db"
    writer, (rid,) = _nest(path)
    for seq, (robot, tick) in enumerate([("r2", 9.0), ("r1", 3.0), ("r1", 7.5), ("r2", 3.0)]):
        _pose(writer, rid, robot, seq, tick)
    ro = records.open_readonly(path)
    assert [r["id"] for r in records.poses(ro, rid, order="stored")] == [1, 2, 3, 4]
    assert [(r["robot"], r["seq"]) for r in records.poses(ro, rid, order="robot")] == [
        ("r1", 1), ("r1", 2), ("r2", 0), ("r2", 3)]
    with pytest.raises(ValueError, match="no order 'robot'"):
        records.claims(ro, rid, order="robot")
    with pytest.raises(ValueError, match="not a table of a run's record"):
        records.rows(ro, "principals", rid)
    assert records.last_id(ro, "poses", rid) == 4 and records.last_id(ro, "claims", rid) == 0
    assert tuple(records.last_pose(ro, "r2")) == (0.5, -0.25, 90.0) and records.last_pose(ro, "r9") is None


def test_the_principals_names_are_read_on_any_connection(tmp_path):
    from host.nest import principals

    path = tmp_path / "nest.db"
    writer, _ = _nest(path)
    writer.execute("BEGIN IMMEDIATE")
    principals.add(writer, "scout-1", "robot")
    assert records.principal_names(writer) == {"scout-1"}  # inside the writer's own transaction
    writer.execute("COMMIT")
    principals.add(writer, "wall", "viewer")
    assert records.principal_names(records.open_readonly(path)) == {"scout-1", "wall"}


def test_a_finished_file_is_read_without_leaving_wal_files(tmp_path):
    path = tmp_path / "nest.db"
    writer, (rid,) = _nest(path)
    _pose(writer, rid, "r1", 0, 4.0)
    writer.close()  # the last writer: its WAL is checkpointed and removed
    beside = lambda: sorted(p.name for p in tmp_path.iterdir())  # noqa: E731
    assert beside() == ["nest.db"]
    record = records.read_run(path, "t1", finished=True)
    assert record["poses"] == [("r1", 4.0, 0.5, -0.25)] and record["robots"] == ["r1"] and record["stopped"]
    assert beside() == ["nest.db"]
    records.read_run(path, "t1").keys()  # a reader that cannot know leaves the WAL index there
    assert beside() == ["nest.db", "nest.db-shm", "nest.db-wal"]
    with pytest.raises(UserError, match="no run named 'x'"):
        records.read_run(path, "x")
