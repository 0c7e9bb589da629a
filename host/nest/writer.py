"""Group commit: one thread owns the write connection and commits many requests at once.

Each request hands the writer a function of the connection; the writer runs a batch of them,
each in its own savepoint (so one refusal does not undo its neighbours), commits the batch with
one fsync, and only then answers the requests. SQLite allows one writer at a time anyway, and
serialising the writes here is what makes "exactly one claim wins" a plain consequence of the
UNIQUE constraint instead of a race. The answers of a batch reach the event loop in one
wake-up, not one per request.
"""

from __future__ import annotations

import asyncio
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
        """From any thread: a concurrent.futures.Future of fn's result, set after the commit."""
        fut: Future = Future()
        if self._closed:
            fut.set_exception(RuntimeError("the nest's writer is closed"))
        else:
            self._queue.put((fn, fut))
        return fut

    async def run(self, fn: Callable[[sqlite3.Connection], Any]) -> Any:
        """From the event loop: fn's result once committed, or the exception it raised."""
        if self._closed:
            raise RuntimeError("the nest's writer is closed")
        loop = asyncio.get_running_loop()
        fut = loop.create_future()
        self._queue.put((fn, (loop, fut)))
        return await fut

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
            self._answer(self._run_batch(batch))

    def _run_batch(self, batch) -> list:
        conn = self._conn
        outcomes = []
        try:
            conn.execute("BEGIN IMMEDIATE")
            for fn, target in batch:
                conn.execute("SAVEPOINT request")
                try:
                    result = fn(conn)
                except BaseException as exc:  # the request's own refusal or failure
                    conn.execute("ROLLBACK TO request")
                    conn.execute("RELEASE request")
                    outcomes.append((target, None, exc))
                else:
                    conn.execute("RELEASE request")
                    outcomes.append((target, result, None))
            conn.execute("COMMIT")
        except BaseException as exc:  # the commit itself failed: nothing of the batch is durable
            try:
                conn.execute("ROLLBACK")
            except sqlite3.Error:
                pass
            return [(target, None, exc) for _, target in batch]
        return outcomes  # acknowledged only now, after the commit

    @staticmethod
    def _answer(outcomes) -> None:
        by_loop: dict = {}
        for target, result, exc in outcomes:
            if isinstance(target, Future):
                if exc is None:
                    target.set_result(result)
                else:
                    target.set_exception(exc)
            else:
                loop, fut = target
                by_loop.setdefault(loop, []).append((fut, result, exc))
        for loop, items in by_loop.items():
            try:
                loop.call_soon_threadsafe(_resolve, items)
            except RuntimeError:  # that loop has closed: nobody is waiting any more
                pass


def _resolve(items) -> None:
    for fut, result, exc in items:
        if fut.cancelled():  # the client went away; the write is committed all the same
            continue
        if exc is None:
            fut.set_result(result)
        else:
            fut.set_exception(exc)
