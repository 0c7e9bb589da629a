"""The group-committing writer: answers only after the commit, and one request's refusal in a
batch does not undo the others."""

from __future__ import annotations

import asyncio
import sqlite3
import threading

import pytest

from host.nest.writer import Writer


class Refused(Exception):
    pass


def insert(tag):
    def fn(conn):
        conn.execute("INSERT INTO claims (run_id, tag, robot, request_id, x, y, tick)"
                     " VALUES (1, ?, 'r', ?, 0, 0, 0)", (tag, tag))
        return tag
    return fn


def refuse_after_insert(conn):
    insert("undone")(conn)
    raise Refused("no")


@pytest.fixture
def writer(tmp_path):
    path = tmp_path / "nest.db"
    w = Writer(path)
    w.submit(lambda conn: conn.execute(
        "INSERT INTO runs (id, name, distribution, rate_pheromone_decay, arena, tick_seconds, seed,"
        " started_at, started_by) VALUES (1, 'r', 'x', 0.1, '{}', 0.5, 0, 0, 'op')")).result(timeout=30)
    yield w, path
    w.close()


def test_a_refusal_is_rolled_back_alone_and_answers_come_after_the_commit(writer):
    w, path = writer
    gate = threading.Event()
    w.submit(lambda conn: gate.wait(30))  # holds the writer so the next ones form one batch
    futures = [w.submit(insert(f"t{i}")) for i in range(5)]
    futures.insert(2, w.submit(refuse_after_insert))
    futures.append(w.submit(insert("t0")))  # violates UNIQUE (run_id, tag): refused too
    gate.set()
    results = []
    for f in futures:
        try:
            results.append(f.result(timeout=30))
        except (Refused, sqlite3.IntegrityError) as exc:
            results.append(type(exc).__name__)
    assert results == ["t0", "t1", "Refused", "t2", "t3", "t4", "IntegrityError"]
    # Everything answered is visible to another connection: it was committed before the answer.
    other = sqlite3.connect(path)
    assert [t for (t,) in other.execute("SELECT tag FROM claims ORDER BY tag")] == ["t0", "t1", "t2", "t3", "t4"]


def test_asyncio_callers_get_their_results_and_refusals(writer):
    w, _ = writer

    async def go():
        ok = await asyncio.gather(*(w.run(insert(f"a{i}")) for i in range(50)))
        with pytest.raises(Refused):
            await w.run(refuse_after_insert)
        return ok
    assert asyncio.run(go()) == [f"a{i}" for i in range(50)]


def test_a_closed_writer_refuses_new_work(writer):
    w, _ = writer
    w.close()
    with pytest.raises(RuntimeError):
        w.submit(insert("late")).result(timeout=5)


def _batch_of(w, log):
    """A request that notes the batch it ran in (the batches committed before it)."""
    def fn(conn):
        log.append(w.batches)
    return fn


def test_a_batch_takes_in_the_requests_that_arrive_while_it_runs(tmp_path):
    w = Writer(tmp_path / "nest.db", max_batch_s=30.0)
    try:
        gate = threading.Event()
        log = []
        first = w.submit(lambda conn: (gate.wait(30), log.append(w.batches)))
        later = [w.submit(_batch_of(w, log)) for _ in range(20)]  # queued while the first one runs
        gate.set()
        for f in [first, *later]:
            f.result(timeout=30)
        assert len(set(log)) == 1 and w.requests == 21  # one batch, one commit (it was two)
    finally:
        w.close()


def test_the_latency_bound_ends_a_batch(tmp_path):
    import time

    w = Writer(tmp_path / "nest.db", max_batch_s=0.05)
    try:
        gate = threading.Event()
        log = []
        w.submit(lambda conn: gate.wait(30))  # holds the writer while the rest queue
        slow = [w.submit(lambda conn: (time.sleep(0.02), log.append(w.batches))) for _ in range(12)]
        gate.set()
        for f in slow:
            f.result(timeout=30)
        sizes = [log.count(b) for b in sorted(set(log))]
        # a request joins while the batch's work has lasted under 50 ms: at most 3 of 20 ms each
        # (a sleep never ends early)
        assert sum(sizes) == 12 and max(sizes) <= 3 and len(sizes) >= 4
    finally:
        w.close()


def test_one_request_at_a_time_is_answered_after_its_own_commit(tmp_path):
    w = Writer(tmp_path / "nest.db")
    try:
        for i in range(5):
            w.submit(lambda conn: None).result(timeout=30)
        assert (w.batches, w.requests) == (5, 5)  # none waited for a request that had not come
    finally:
        w.close()
