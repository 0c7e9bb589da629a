"""The robot's client of the nest server (host/nest/README.md, API v1), with an outbox on disk.

Every claim, pheromone and telemetry record is first written to the outbox (a SQLite file, so
a crash or a power cut loses nothing that was queued), then delivered in order. When the
server is unreachable the records wait there and go out, oldest first, as soon as it answers
again; each carries the request id or sequence number it was queued with, so a delivery that
was answered but whose answer was lost is repeated without a second effect. A tag claimed
twice is settled by the server's read-once rule (409: someone had it first).

Questions whose answer only matters now (which pheromone to follow) are not queued: without
the server, the robot goes on with site fidelity and uninformed search.

The outbox never wedges. Every record is checked with the server's own request models
(host.nest.models) before it is queued, and again when it is sent (an outbox written by an
older version may hold one the server cannot take). A record that cannot be valid, or that the
server refuses for good (a 4xx other than 401, 403 and 429: 401/403 stop the app with a clear
error, 429 waits like an outage), is set aside with a log line and everything behind it flows.
A telemetry batch the server refuses whole is sent again record by record, so only the bad one
is set aside; the server itself stores the good records of a batch and names the ones it
refused (the `rejected` list of its answer), which are set aside too.

Every record is stamped with the time it was made, on the client's clock (a monotonic one: the
robot's, or a virtual field's simulated clock), and goes out with its age: the seconds it has
waited (`age_s`). The nest takes it as made that long before it arrived, so what was made before
a run's stop is kept even when a Wi-Fi gap delays it past the stop; what was made after is
refused (409) and set aside. An age needs no clock shared with the nest, only one that counts
seconds. Across a reboot the monotonic clock starts again from zero, so an age computed then
comes out too short, never too long: a record can be judged later than it was made (and
refused at a stop), never earlier; an age that comes out negative is sent as 0 (made now). A
record queued while the robot knew no run goes without an age: it joins the run current at
its delivery, which may have begun after it was made.

Set-aside records go to the `settled` table of the outbox file, with the status (0: refused
before sending) and the server's answer; inspect them with
`sqlite3 OUTBOX "SELECT kind, status, body, answer FROM settled WHERE status >= 400 OR status = 0"`
or `Outbox(OUTBOX).set_aside()`.
"""

from __future__ import annotations

import functools
import json
import logging
import math
import sqlite3
import ssl
import threading
import time
import uuid
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import httpx

from harvester_common.errors import UserError

log = logging.getLogger(__name__)
API = "/api/v1"
TELEMETRY_BATCH = 1000  # the server's limit per list


@functools.lru_cache(maxsize=1)
def tls_context() -> ssl.SSLContext:
    """httpx's default TLS context (certifi's roots; SSL_CERT_FILE and SSL_CERT_DIR as httpx reads
    them), made once for the process: making one loads the whole CA bundle, about 40 ms of CPU,
    which httpx would spend on every client, and on every call of httpx.get or httpx.post."""
    return httpx.create_ssl_context(verify=True, trust_env=True)


class NestUnavailable(Exception):
    """The server did not answer (network, timeout, 5xx): try again later."""


class NestRefused(UserError):
    """The server answered no for a reason retrying will not change (token, role, bad data)."""


@functools.lru_cache(maxsize=1)
def _models():
    from host.nest.models import Claim, Event, NewPheromone, Pose  # heavy: pydantic, the server's models
    return {"claim": Claim, "pheromone": NewPheromone, "pose": Pose, "event": Event}


def invalid(kind: str, body) -> str | None:
    """Why the server could never accept this record (its own models say), or None."""
    from pydantic import ValidationError  # heavy: pydantic, as _models

    model = _models().get(kind)
    if model is None:
        return f"unknown record kind {kind!r}"
    try:
        model.model_validate(body)
    except ValidationError as exc:
        return "; ".join(f"{'.'.join(map(str, e['loc'])) or kind}: {e['msg']}" for e in exc.errors())[:500]
    return None


@dataclass(frozen=True)
class ClaimResult:
    tag: str
    granted: bool
    robot: str | None
    tick: float | None


_SCHEMA = """
CREATE TABLE IF NOT EXISTS outbox (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    kind TEXT NOT NULL,           -- claim | pheromone | pose | event
    run TEXT,                     -- the run it belongs to (NULL: the current one at delivery)
    body TEXT NOT NULL,
    queued_at REAL NOT NULL,
    made_at REAL                  -- the client's clock when it was made (NULL: an older outbox's)
);
CREATE TABLE IF NOT EXISTS counters (name TEXT PRIMARY KEY, value INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS settled (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    kind TEXT NOT NULL, run TEXT, body TEXT NOT NULL, status INTEGER NOT NULL, answer TEXT NOT NULL,
    settled_at REAL NOT NULL
);
"""


SYNC_MODES = ("full", "normal")
_SETTLE_CHUNK = 500  # ids a settle names in one statement (SQLite allows 32,766 parameters)
_RETURNING = sqlite3.sqlite_version_info >= (3, 35)  # UPDATE … RETURNING (older SQLite: a select first)


class Outbox:
    """Queued records in a SQLite file: FIFO, durable per record, counters that survive restarts.

    A put returns once its record is on disk (WAL, synchronous=FULL: the log fsynced), so a crash or a
    power cut loses nothing queued. What costs an fsync, and what does not:
    - a record and the sequence number it carries are one transaction (`put(…, counter="pose")`);
    - records queued together (`with outbox.together():`, where the robot makes several at one moment)
      are one transaction, on disk when the block ends, or before anything reads the outbox within it;
    - a delivery's settle (the delivered records removed, the answers kept) has no fsync of its own: the
      next commit's fsync carries it (the log is one file, written in order), and if the power goes
      first, the records come back and are delivered again, which the nest takes without a second
      effect (a seq or request id it holds already).

    sync="normal" (a virtual robot, whose computer is the trial's) commits without fsync: a record
    survives the app's crash (kill -9: it is with the operating system) but not the machine's power loss.
    """

    def __init__(self, path: Path, sync: str = "full"):
        if sync not in SYNC_MODES:
            raise ValueError(f"sync must be one of {SYNC_MODES}, got {sync!r}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        self._sync = sync.upper()
        self._staged: list | None = None  # records queued in a together() block, not yet written
        self._checked: set[int] = set()  # ids this outbox queued, checked with the models as it did
        try:
            self._db = sqlite3.connect(str(self.path), isolation_level=None, check_same_thread=False)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute(f"PRAGMA synchronous={self._sync}")
            self._db.executescript(_SCHEMA)
            columns = [r[1] for r in self._db.execute("PRAGMA table_info(outbox)")]
            if "made_at" not in columns:  # written by a version that did not stamp its records
                self._db.execute("ALTER TABLE outbox ADD COLUMN made_at REAL")
        except sqlite3.DatabaseError as exc:
            raise UserError(f"{self.path}: cannot use it as the robot's outbox ({exc})") from None

    def close(self) -> None:
        with self._lock:
            self._write_staged()
        self._db.close()

    def next_counter(self, name: str) -> int:
        with self._lock:
            self._write_staged()
            self._db.execute("BEGIN IMMEDIATE")
            value = self._next(name)
            self._db.execute("COMMIT")
            return value

    def _next(self, name: str) -> int:
        """The counter's next value, in the open transaction (0 the first time)."""
        if _RETURNING:  # one statement a record
            row = self._db.execute("UPDATE counters SET value = value + 1 WHERE name = ? RETURNING value",
                                   (name,)).fetchone()
            if row is not None:
                return row[0]
        else:
            row = self._db.execute("SELECT value FROM counters WHERE name = ?", (name,)).fetchone()
            if row is not None:
                self._db.execute("UPDATE counters SET value = ? WHERE name = ?", (row[0] + 1, name))
                return row[0] + 1
        self._db.execute("INSERT INTO counters (name, value) VALUES (?, 0)", (name,))
        return 0

    def put(self, kind: str, run: str | None, body: dict, made_at: float | None = None,
            counter: str | None = None) -> int | None:
        """Queues a record the server's models accept, made at `made_at` on the client's clock
        (None: unknown, sent as made on arrival); sets any other aside (logged). `counter`: the
        name of a counter whose next value is the record's `seq`, taken in the same transaction.
        Returns the record's id; None when it was set aside, or when it waits for its together() block."""
        record = (kind, run, body, made_at, counter)
        with self._lock:
            if self._staged is not None:
                self._staged.append(record)
                return None
            return self._write([record])[0]

    @contextmanager
    def together(self):
        """Records put within the block are written as one transaction when it ends (one fsync);
        reading the outbox within it (a delivery) writes those put so far first."""
        with self._lock:
            if self._staged is not None:  # within a block already: one group
                nested = True
            else:
                nested, self._staged = False, []
        try:
            yield self
        finally:
            if not nested:
                with self._lock:
                    self._write_staged()
                    self._staged = None

    def write_pending(self) -> None:
        """Writes now what a together() block has queued so far (before the robot waits on anything)."""
        with self._lock:
            self._write_staged()

    def _write_staged(self) -> None:
        """Writes what a together() block has queued so far (under the lock)."""
        if self._staged:
            staged, self._staged[:] = list(self._staged), []
            self._write(staged)

    def _write(self, records: list) -> list[int | None]:
        """The records in one transaction (under the lock); the ids, None for one set aside."""
        ids: list[int | None] = []
        self._db.execute("BEGIN IMMEDIATE")
        try:
            for kind, run, body, made_at, counter in records:
                if counter is not None:
                    body = {"seq": self._next(counter), **body}
                why = invalid(kind, body)
                if why is not None:
                    log.error("a %s was not queued, it could never be delivered (%s); set aside in %s",
                              kind, why, self.path)
                    self._settled_unsent(kind, run, body, why)
                    ids.append(None)
                    continue
                cur = self._db.execute("INSERT INTO outbox (kind, run, body, queued_at, made_at) VALUES (?, ?, ?, ?, ?)",
                                       (kind, run, json.dumps(body, allow_nan=False), time.time(), made_at))
                ids.append(cur.lastrowid)
            self._db.execute("COMMIT")
        except BaseException:
            self._db.execute("ROLLBACK")
            raise
        self._checked.update(i for i in ids if i is not None)
        return ids

    def checked(self, record_id: int) -> bool:
        """Whether this outbox queued the record itself, checked with the server's models then (one
        queued by an older version, or by another process, is not)."""
        return record_id in self._checked

    def _settled_unsent(self, kind: str, run: str | None, body, why: str) -> None:
        self._db.execute("INSERT INTO settled (kind, run, body, status, answer, settled_at) VALUES (?, ?, ?, 0, ?, ?)",
                         (kind, run, json.dumps(body), json.dumps({"detail": why}), time.time()))

    def set_aside_unsent(self, kind: str, run: str | None, body, why: str, ids: list[int] = ()) -> None:
        """Keeps a record that cannot be sent in the settled log with status 0 (and drops it
        from the queue when it was queued)."""
        with self._lock:
            self._write_staged()
            self._db.execute("BEGIN IMMEDIATE")
            self._settled_unsent(kind, run, body, why)
            for i in ids:
                self._db.execute("DELETE FROM outbox WHERE id = ?", (i,))
                self._checked.discard(i)
            self._db.execute("COMMIT")

    def head(self, limit: int) -> list[tuple[int, str, str | None, dict, float | None]]:
        """The oldest records: (id, kind, run, body, made_at)."""
        with self._lock:
            self._write_staged()
            rows = self._db.execute("SELECT id, kind, run, body, made_at FROM outbox ORDER BY id LIMIT ?",
                                    (limit,)).fetchall()
        return [(i, k, r, json.loads(b), m) for i, k, r, b, m in rows]

    def settle(self, ids: list[int], status: int, answer: dict) -> None:
        """Removes delivered records, keeping the server's answer (a claim's outcome, a refusal);
        committed without an fsync of its own (the class's docstring says why that is safe)."""
        with self._lock:
            self._write_staged()
            if self._sync == "FULL":
                self._db.execute("PRAGMA synchronous=NORMAL")
            try:
                self._db.execute("BEGIN IMMEDIATE")
                ids = list(dict.fromkeys(ids))  # each once, in order
                answer_text, now = json.dumps(answer), time.time()
                for start in range(0, len(ids), _SETTLE_CHUNK):  # a statement's ids, a bounded number
                    chunk = ids[start:start + _SETTLE_CHUNK]
                    marks = ",".join("?" * len(chunk))
                    found = {r[0]: r[1:] for r in self._db.execute(
                        f"SELECT id, kind, run, body FROM outbox WHERE id IN ({marks})", chunk)}
                    kept = [(*found[i], status, answer_text, now) for i in chunk
                            if i in found and (found[i][0] in ("claim", "pheromone") or status >= 400)]
                    if kept:  # in the order delivered
                        self._db.executemany("INSERT INTO settled (kind, run, body, status, answer, settled_at) "
                                             "VALUES (?, ?, ?, ?, ?, ?)", kept)
                    self._db.execute(f"DELETE FROM outbox WHERE id IN ({marks})", chunk)
                    self._checked.difference_update(found)
                self._db.execute("COMMIT")
            finally:
                if self._sync == "FULL":
                    self._db.execute("PRAGMA synchronous=FULL")

    def __len__(self) -> int:
        with self._lock:
            self._write_staged()
            return self._db.execute("SELECT COUNT(*) FROM outbox").fetchone()[0]

    def counts(self) -> dict[str, int]:
        """Records still queued, by kind."""
        with self._lock:
            self._write_staged()
            return dict(self._db.execute("SELECT kind, COUNT(*) FROM outbox GROUP BY kind ORDER BY kind").fetchall())

    def set_aside(self) -> list[dict]:
        """Records refused for good: by the server (4xx) or before sending (status 0)."""
        return [r for r in self.settled() if r["status"] == 0 or r["status"] >= 400]

    def settled(self, kind: str | None = None) -> list[dict]:
        with self._lock:
            self._write_staged()
            rows = self._db.execute("SELECT kind, run, body, status, answer FROM settled ORDER BY id").fetchall()
        return [{"kind": k, "run": r, "body": json.loads(b), "status": s, "answer": json.loads(a)}
                for k, r, b, s, a in rows if kind is None or k == kind]


class NestClient:
    def __init__(self, url: str, token: str, outbox: Path, robot: str | None = None, timeout: float = 2.0,
                 transport: httpx.BaseTransport | None = None, backoff_s: float = 2.0, max_backoff_s: float = 30.0,
                 clock=time.monotonic, sync: str = "full"):
        self.url = url.rstrip("/")
        self.outbox = Outbox(outbox, sync=sync)  # sync: Outbox's (a virtual robot's may be "normal")
        self._http = httpx.Client(base_url=self.url, timeout=timeout, transport=transport, verify=tls_context(),
                                  headers={"Authorization": f"Bearer {token}"})
        # A transport given (the virtual field's in-process hop) takes each request as it is:
        # the client's redirect, cookie and auth layers, which no call of a robot uses, cost a
        # third of a request there. Over the network the client keeps them, with its proxy settings.
        self._transport = transport
        self._timeouts = httpx.Timeout(timeout).as_dict()
        self.robot = robot
        self.run: str | None = None
        self.run_info: dict | None = None  # the current run's record (its strategy, conditions)
        self.reachable = False
        self.claims: list[ClaimResult] = []  # outcomes known so far, in delivery order
        # After a failed delivery, wait before the next try (doubling up to max_backoff_s): an
        # unreachable host costs a timeout per try, and the robot should not stand still for it.
        self._backoff, self._min_backoff, self._max_backoff = 0.0, backoff_s, max_backoff_s
        self._next_try = -float("inf")
        self._clock = clock
        self._one_by_one_until = 0  # outbox id: send records singly up to it (after a refused batch)

    def close(self) -> None:
        self._http.close()
        self.outbox.close()

    # ------------------------------------------------------------------ HTTP

    def _call(self, method: str, path: str, body: dict | None = None) -> httpx.Response:
        self.outbox.write_pending()  # a group's records are on disk before the robot waits for the nest
        try:
            if self._transport is None:
                r = self._http.request(method, API + path, json=body)
            else:
                r = self._direct(method, path, body)
        except httpx.TransportError as exc:
            self.reachable = False
            raise NestUnavailable(f"{self.url}: {exc.__class__.__name__}: {exc}") from None
        if r.status_code >= 500 or r.status_code == 429:  # 429: too many requests, later
            self.reachable = False
            raise NestUnavailable(f"{self.url}{API}{path}: server error {r.status_code}")
        self.reachable = True
        if r.status_code in (401, 403):
            raise NestRefused(f"the nest refused this robot's token ({r.status_code}: {_detail(r)}): "
                              "check the token given with --token (harvester nest add-robot NAME prints one)")
        return r

    def _direct(self, method: str, path: str, body: dict | None) -> httpx.Response:
        """The request httpx.Client would send (its URL, headers, JSON body and timeouts),
        handed straight to the transport."""
        request = httpx.Request(method, self.url + API + path, json=body, headers=self._http.headers,
                                extensions={"timeout": self._timeouts})
        r = self._transport.handle_request(request)
        r.read()
        return r

    def connect(self) -> str:
        """Learns who this token is and which run is active; raises NestUnavailable if unreachable."""
        who = self._call("GET", "/whoami").json()
        if who.get("role") != "robot":
            raise NestRefused(f"the token given is a {who.get('role')}'s ({who.get('name')}), not a robot's")
        self.robot = who["name"]
        self.refresh_run()
        return self.robot

    def refresh_run(self) -> str | None:
        r = self._call("GET", "/runs/current")
        self.run_info = r.json() if r.status_code == 200 else None
        self.run = self.run_info["name"] if self.run_info else None
        return self.run

    # ------------------------------------------------------------------ what the robot sends

    def _request_id(self) -> str:
        return f"{self.robot or 'robot'}-{uuid.uuid4().hex[:16]}"

    def claim(self, tag: str, x_m: float, y_m: float) -> ClaimResult | None:
        """Reports a tag read at (x, y) m; the outcome if the server answered now, else None (queued)."""
        self.outbox.put("claim", self.run, {"tag": str(tag), "request_id": self._request_id(),
                                            "x": round(x_m, 4), "y": round(y_m, 4)}, self._clock())
        before = len(self.claims)
        self.flush()
        return self.claims[-1] if len(self.claims) > before and self.claims[-1].tag == str(tag) else None

    def lay_pheromone(self, x_m: float, y_m: float, count: int) -> None:
        self.outbox.put("pheromone", self.run, {"x": round(x_m, 4), "y": round(y_m, 4), "count": int(count),
                                                "request_id": self._request_id()}, self._clock())
        self.flush()

    def pose(self, t: float, x_m: float, y_m: float, heading_deg: float, state: str) -> None:
        """Queues a pose; poses go out with the next flush (batched)."""
        self.outbox.put("pose", self.run, {"t": round(t, 3), "x": round(x_m, 4), "y": round(y_m, 4),
                                           "heading_deg": round(heading_deg % 360.0, 2), "state": state},
                        self._clock(), counter="pose")

    def event(self, t: float, kind: str, data: dict | None = None) -> None:
        self.outbox.put("event", self.run, {"t": round(t, 3), "kind": kind, "data": data or {}}, self._clock(),
                        counter="event")

    def together(self):
        """A block whose records are queued as one (Outbox.together): for records the robot makes at
        one moment, with no motion between them; written before any request to the nest within it."""
        return self.outbox.together()

    def pheromone_choice(self) -> dict | None:
        """A waypoint chosen by the server (∝ strength), or None; NestUnavailable when unreachable."""
        run = self._run_for(None)
        r = self._call("POST", f"/runs/{run}/robots/{self.robot}/pheromone-choice", {})
        if r.status_code != 200:
            raise NestUnavailable(f"pheromone choice: {r.status_code} {_detail(r)}")
        return r.json()["waypoint"]

    # ------------------------------------------------------------------ delivery

    def _run_for(self, queued_run: str | None) -> str:
        if queued_run:
            return queued_run
        if self.robot is None:
            self.connect()
        if self.run is None:
            self.refresh_run()
        if self.run is None:
            raise NestUnavailable("no run is active at the nest")
        return self.run

    def flush(self, force: bool = False) -> int:
        """Delivers queued records in order until the outbox is empty or the server is unreachable;
        returns how many records went out. Never raises NestUnavailable. Soon after a failure it
        does not try again unless forced."""
        sent = 0
        if not force and self._clock() < self._next_try:
            return 0
        try:
            if self.robot is None:
                self.connect()
            while True:
                head = self.outbox.head(TELEMETRY_BATCH)
                if not head:
                    self._backoff, self._next_try = 0.0, -float("inf")
                    return sent
                first_id, kind, queued_run, body, made = head[0]
                why = None if self.outbox.checked(first_id) else invalid(kind, body)
                if why is not None:  # queued by an older version, say: never sendable
                    log.error("a queued %s can never be delivered (%s): set aside", kind, why)
                    self.outbox.set_aside_unsent(kind, queued_run, body, why, [first_id])
                    continue
                run = self._run_for(queued_run)
                base = f"/runs/{run}/robots/{self.robot}"
                if kind in ("pose", "event"):
                    # Consecutive telemetry of one run goes in one batch, still in order.
                    batch = [(i, k, self._stamped(b, m, r)) for i, k, r, b, m in _prefix(
                        head, lambda k, r: k in ("pose", "event") and (r or run) == run)]
                    # (a record this outbox queued was checked then; its age keeps it valid)
                    batch = [item for item in batch
                             if self.outbox.checked(item[0]) or invalid(item[1], item[2]) is None] or batch[:1]
                    if first_id <= self._one_by_one_until:
                        batch = batch[:1]
                    payload = {"poses": [b for _, k, b in batch if k == "pose"],
                               "events": [b for _, k, b in batch if k == "event"]}
                    r = self._call("POST", base + "/telemetry", payload)
                    if r.status_code == 422 and len(batch) > 1:
                        # Refused whole: again one by one, so only the bad record is set aside.
                        self._one_by_one_until = batch[-1][0]
                        continue
                    self._settle_telemetry(batch, r)
                    sent += len(batch)
                    continue
                path = base + ("/claims" if kind == "claim" else "/pheromones")
                r = self._call("POST", path, self._stamped(body, made, queued_run))
                if kind == "claim" and r.status_code in (200, 409):
                    a = r.json()
                    self.claims.append(ClaimResult(a.get("tag", body["tag"]), bool(a.get("granted")),
                                                   a.get("robot"), a.get("tick")))
                self._settle([first_id], r, kind)
                sent += 1
        except NestUnavailable as exc:
            self._backoff = min(self._max_backoff, max(self._min_backoff, 2 * self._backoff))
            self._next_try = self._clock() + self._backoff
            log.info("nest unreachable, %d record(s) wait in the outbox (next try in %.0f s): %s",
                     len(self.outbox), self._backoff, exc)
            return sent

    def _stamped(self, body: dict, made: float | None, queued_run: str | None) -> dict:
        """The body as sent: with its age now, floored to the microsecond (never made older than
        it is). Without one when the outbox does not know when it was made, or when it was queued
        while the robot knew no run: such a record goes to the run current at its delivery,
        which may have begun after it was made, and is taken as made on arrival (as before ages)."""
        from host.nest.models import MAX_AGE_S  # heavy: pydantic, as _models

        if made is None or queued_run is None:
            return body
        age = max(0.0, self._clock() - made)
        return {**body, "age_s": min(MAX_AGE_S, math.floor(age * 1e6) / 1e6)}

    def _settle_telemetry(self, batch: list[tuple[int, str, dict]], r: httpx.Response) -> None:
        """Settles a delivered batch; the records the server names in `rejected` are set aside."""
        rejected = []
        if r.status_code == 200:
            try:
                rejected = r.json().get("rejected") or []
            except (ValueError, AttributeError):
                rejected = []
        ids = {(k, b.get("seq")): i for i, k, b in batch}
        refused = {}
        for item in rejected if isinstance(rejected, list) else []:
            if isinstance(item, dict) and (item.get("kind"), item.get("seq")) in ids:
                refused[ids[(item["kind"], item["seq"])]] = item
        for i, item in refused.items():
            log.error("the nest refused a %s (seq %s): %s; kept in the settled log",
                      item["kind"], item["seq"], item.get("detail"))
            status = item.get("status")
            self.outbox.settle([i], status if isinstance(status, int) and status >= 400 else 422, item)
        self._settle([i for i, _, _ in batch if i not in refused], r, "telemetry")

    def _settle(self, ids: list[int], r: httpx.Response, what: str) -> None:
        try:
            answer = r.json()
        except ValueError:
            answer = {"detail": r.text[:200]}
        if r.status_code == 404:
            # The run is gone from the server; retrying cannot help, and blocking would lose later records.
            log.error("%s dropped to the settled log: %s", what, _detail(r))
        elif r.status_code >= 400 and not (what == "claim" and r.status_code == 409):
            log.error("the nest refused a %s (%s: %s); kept in the settled log", what, r.status_code, _detail(r))
        self.outbox.settle(ids, r.status_code, answer if isinstance(answer, dict) else {"answer": answer})


def _prefix(head, keep):
    out = []
    for item in head:
        if not keep(item[1], item[2]):
            break
        out.append(item)
    return out


def _detail(r: httpx.Response) -> str:
    try:
        d = r.json().get("detail")
    except (ValueError, AttributeError):
        return r.text[:200]
    return d if isinstance(d, str) else json.dumps(d)[:300]
