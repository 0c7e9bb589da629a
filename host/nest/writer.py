"""Group commit: one thread owns the write connection and commits many requests at once.

Each request hands the writer a function of the connection; the writer runs a batch of them,
each in its own savepoint (so one refusal does not undo its neighbours), commits the batch with
one fsync, and only then resolves the requests' futures. SQLite allows one writer at a time
anyway, and serialising the writes here is what makes "exactly one claim wins" a plain
consequence of the UNIQUE constraint instead of a race.
"""

from __future__ import annotations

import queue
import sqlite3
import threading
from concurrent.futures import Future
from typing import Any, Callable

from . import db

MAX_BATCH = 512  # requests per transaction: bounds the latency one commit adds


class Writer:
    def __init__(self, path, *, max_batch: int = MAX_BATCH):
        self._conn = db.connect(path)
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._max_batch = max_batch
        self._thread = threading.Thread(target=self._loop, name="nest-writer", daemon=True)
        self._closed = False
        self._thread.start()

    def submit(self, fn: Callable[[sqlite3.Connection], Any]) -> Future:
        fut: Future = Future()
        if self._closed:
            fut.set_exception(RuntimeError("the nest's writer is closed"))
            return fut
        self._queue.put((fn, fut))
        return fut

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._queue.put(None)
            self._thread.join(timeout=30)
            self._conn.close()

    def _loop(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            batch = [item]
            while len(batch) < self._max_batch:
                try:
                    nxt = self._queue.get_nowait()
                except queue.Empty:
                    break
                if nxt is None:
                    self._queue.put(None)  # finish this batch, then stop
                    break
                batch.append(nxt)
            self._run_batch(batch)

    def _run_batch(self, batch) -> None:
        conn = self._conn
        outcomes = []
        try:
            conn.execute("BEGIN IMMEDIATE")
            for fn, fut in batch:
                if not fut.set_running_or_notify_cancel():
                    continue
                conn.execute("SAVEPOINT request")
                try:
                    result = fn(conn)
                except BaseException as exc:  # the request's own refusal or failure
                    conn.execute("ROLLBACK TO request")
                    conn.execute("RELEASE request")
                    outcomes.append((fut, None, exc))
                else:
                    conn.execute("RELEASE request")
                    outcomes.append((fut, result, None))
            conn.execute("COMMIT")
        except BaseException as exc:  # the commit itself failed: nothing of the batch is durable
            try:
                conn.execute("ROLLBACK")
            except sqlite3.Error:
                pass
            for fn, fut in batch:
                if not fut.done():
                    fut.set_exception(exc)
            for fut, _, _ in outcomes:
                if not fut.done():
                    fut.set_exception(exc)
            return
        for fut, result, exc in outcomes:  # acknowledged only now, after the commit
            if exc is None:
                fut.set_result(result)
            else:
                fut.set_exception(exc)
