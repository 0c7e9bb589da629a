"""Group commit: one thread owns the write connection and commits many requests at once.

Each request hands the writer a function of the connection; the writer runs a batch of them,
each in its own savepoint (so one refusal does not undo its neighbours), commits the batch with
one fsync, and only then answers the requests. SQLite allows one writer at a time anyway, and
serialising the writes here is what makes "exactly one claim wins" a plain consequence of the
UNIQUE constraint instead of a race. The answers of a batch reach the event loop in one
wake-up, not one per request.

How large a batch is: every request queued when it begins, and every one that arrives while its
work runs, until that work has lasted MAX_BATCH_S (the latency a batch adds to its first request
beyond one commit) or it holds MAX_BATCH requests (a bound on its memory). A batch never waits for
requests that have not come: with one request at a time, each is its own batch and is answered
after its own commit.
"""

from __future__ import annotations

import asyncio
import queue
import sqlite3
import threading
import time
from concurrent.futures import Future
from typing import Any, Callable

from . import db

MAX_BATCH_S = 0.02  # a batch takes in requests while its work has lasted less than this
MAX_BATCH = 4096  # and while it holds fewer than this many
_STOP = object()


class Writer:
    def __init__(self, path, *, max_batch: int = MAX_BATCH, max_batch_s: float = MAX_BATCH_S, sync: str = "full"):
        self._conn = db.connect(path, sync=sync)
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._max_batch, self._max_batch_s = max_batch, max_batch_s
        self.batches = self.requests = 0  # committed so far (for the benchmark and the tests)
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
            outcomes, stop = self._run_batch(item)
            self._answer(outcomes)
            if stop:
                return

    def _next_request(self, started: float, taken: int):
        """The next request for the open batch, or None when the batch is full, has lasted its
        time, or nothing waits; _STOP when the writer is being closed."""
        if taken >= self._max_batch or time.perf_counter() - started >= self._max_batch_s:
            return None
        try:
            nxt = self._queue.get_nowait()
        except queue.Empty:
            return None
        return _STOP if nxt is None else nxt

    def _run_batch(self, item) -> tuple[list, bool]:
        """Runs the first request and those that join it (_next_request) in one transaction, then
        commits; (the outcomes, whether the writer was asked to stop meanwhile)."""
        conn = self._conn
        outcomes, targets, stop = [], [], False
        started = time.perf_counter()
        try:
            conn.execute("BEGIN IMMEDIATE")
            while item is not None:
                fn, target = item
                targets.append(target)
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
                item = self._next_request(started, len(targets))
                if item is _STOP:
                    item, stop = None, True  # finish this batch, then stop
            conn.execute("COMMIT")
        except BaseException as exc:  # the commit itself failed: nothing of the batch is durable
            try:
                conn.execute("ROLLBACK")
            except sqlite3.Error:
                pass
            return [(target, None, exc) for target in targets], stop
        self.batches += 1
        self.requests += len(targets)
        return outcomes, stop  # acknowledged only now, after the commit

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
