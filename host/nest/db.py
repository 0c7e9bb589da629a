"""The nest's database: one SQLite file in WAL mode, its schema migrations and connections.

Durability: journal_mode=WAL with synchronous=FULL, so a committed transaction is on disk
(fsync of the WAL) before the server answers; the writer (host.nest.writer) commits many
requests per transaction, so the fsync cost is shared.
"""

from __future__ import annotations

import sqlite3
from pathlib import Path

from harvester_common.errors import UserError

# Each entry upgrades the schema by one version (PRAGMA user_version). Append, never edit.
MIGRATIONS: tuple[str, ...] = (
    """
    CREATE TABLE principals (
        id INTEGER PRIMARY KEY,
        name TEXT NOT NULL UNIQUE,
        role TEXT NOT NULL CHECK (role IN ('robot', 'operator', 'viewer')),
        token_hash TEXT NOT NULL UNIQUE,
        created_at REAL NOT NULL,
        revoked_at REAL
    );
    CREATE TABLE runs (
        id INTEGER PRIMARY KEY,
        name TEXT NOT NULL UNIQUE,
        distribution TEXT NOT NULL,
        parameters TEXT,                      -- JSON object of the 7 CPFA parameters, or NULL
        rate_pheromone_decay REAL NOT NULL,   -- λ_pd, per tick
        arena TEXT NOT NULL,                  -- JSON {"width_m", "height_m"}
        tick_seconds REAL NOT NULL,
        seed INTEGER NOT NULL,
        notes TEXT NOT NULL DEFAULT '',
        started_at REAL NOT NULL,             -- unix seconds
        stopped_at REAL,
        started_by TEXT NOT NULL
    );
    -- At most one run is active at a time.
    CREATE UNIQUE INDEX runs_one_active ON runs ((stopped_at IS NULL)) WHERE stopped_at IS NULL;
    CREATE TABLE poses (
        id INTEGER PRIMARY KEY,
        run_id INTEGER NOT NULL REFERENCES runs (id),
        robot TEXT NOT NULL,
        seq INTEGER NOT NULL,
        t REAL,
        tick REAL NOT NULL,
        x REAL NOT NULL,
        y REAL NOT NULL,
        heading_deg REAL NOT NULL,
        state TEXT NOT NULL,
        UNIQUE (run_id, robot, seq)
    );
    CREATE TABLE events (
        id INTEGER PRIMARY KEY,
        run_id INTEGER NOT NULL REFERENCES runs (id),
        robot TEXT NOT NULL,
        seq INTEGER NOT NULL,
        t REAL,
        tick REAL NOT NULL,
        kind TEXT NOT NULL,
        data TEXT NOT NULL,
        UNIQUE (run_id, robot, seq)
    );
    CREATE TABLE claims (
        id INTEGER PRIMARY KEY,
        run_id INTEGER NOT NULL REFERENCES runs (id),
        tag TEXT NOT NULL,
        robot TEXT NOT NULL,
        request_id TEXT NOT NULL,
        x REAL NOT NULL,
        y REAL NOT NULL,
        tick REAL NOT NULL,
        UNIQUE (run_id, tag)
    );
    -- Every claim request's answer, so a retry gets the same one.
    CREATE TABLE claim_requests (
        run_id INTEGER NOT NULL REFERENCES runs (id),
        robot TEXT NOT NULL,
        request_id TEXT NOT NULL,
        tag TEXT NOT NULL,
        claim_id INTEGER NOT NULL REFERENCES claims (id),
        granted INTEGER NOT NULL,
        tick REAL NOT NULL,
        PRIMARY KEY (run_id, robot, request_id)
    );
    CREATE TABLE pheromones (
        id INTEGER PRIMARY KEY,
        run_id INTEGER NOT NULL REFERENCES runs (id),
        robot TEXT NOT NULL,
        request_id TEXT NOT NULL,
        x REAL NOT NULL,
        y REAL NOT NULL,
        count INTEGER NOT NULL,
        laid_tick REAL NOT NULL,
        UNIQUE (run_id, robot, request_id)
    );
    CREATE INDEX pheromones_by_age ON pheromones (run_id, laid_tick);
    CREATE TABLE pheromone_choices (
        id INTEGER PRIMARY KEY,
        run_id INTEGER NOT NULL REFERENCES runs (id),
        robot TEXT NOT NULL,
        tick REAL NOT NULL,
        u REAL NOT NULL,
        pheromone_id INTEGER REFERENCES pheromones (id)
    );
    """,
    # 2: the event stream reads a run's poses after a cursor (its rowid) along this index, so a
    # poll costs what it returns, not the run's size (it was a scan plus a temp B-tree).
    """
    CREATE INDEX poses_by_run ON poses (run_id, id);
    CREATE INDEX claims_by_run ON claims (run_id, id);
    """,
    # 3: records made before a run's stop are taken after it (a robot's age_s). A tag granted
    # after the stop is the run's until a claim made earlier arrives (store.claim_tag); one
    # granted while the run ran is final. Rows from before: granted while it ran.
    """
    ALTER TABLE claims ADD COLUMN granted_after_stop INTEGER NOT NULL DEFAULT 0;
    """,
)

SCHEMA_VERSION = len(MIGRATIONS)


SYNC_MODES = ("full", "normal")


def connect(path: Path | str, *, create: bool = True, sync: str = "full") -> sqlite3.Connection:
    """A connection in autocommit mode (transactions are explicit), migrated to SCHEMA_VERSION.

    sync="full" (the nest's): a commit is fsynced before it returns. "normal" (a virtual trial's
    nest, on the trial's own machine): a commit reaches the operating system before it returns, so it
    survives the server's crash (kill -9) but not the machine's power loss."""
    if sync not in SYNC_MODES:
        raise ValueError(f"sync must be one of {SYNC_MODES}, got {sync!r}")
    path = Path(path)
    if not create and not path.exists():
        raise UserError(f"{path}: no such nest database (start `harvester nest serve --db {path}` "
                        f"or add a principal first)")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        conn = sqlite3.connect(path, isolation_level=None, check_same_thread=False, timeout=30.0)
        conn.execute("PRAGMA journal_mode=WAL")
        conn.execute(f"PRAGMA synchronous={sync.upper()}")
        conn.execute("PRAGMA foreign_keys=ON")
        conn.execute("PRAGMA busy_timeout=30000")
        migrate(conn)
    except sqlite3.DatabaseError as exc:
        raise UserError(f"{path}: not a usable nest database ({exc})") from None
    conn.row_factory = sqlite3.Row
    return conn


def check_intact(conn: sqlite3.Connection, path: Path | str) -> None:
    """PRAGMA quick_check (every page and index entry readable, O(size), no full comparison of
    indexes with tables): a damaged file is refused, not served as 503s for ever."""
    try:
        problems = [r[0] for r in conn.execute("PRAGMA quick_check(5)")]
    except sqlite3.DatabaseError as exc:
        problems = [str(exc)]
    if problems != ["ok"]:
        raise UserError(f"{path} is damaged ({'; '.join(problems)[:200]}): serve its last good copy, or "
                        f"save what is readable with `harvester nest export RUN --db {path}` or "
                        f"`sqlite3 {path} .recover | sqlite3 RECOVERED.db`")


def schema_version(conn: sqlite3.Connection) -> int:
    return conn.execute("PRAGMA user_version").fetchone()[0]


def migrate(conn: sqlite3.Connection) -> int:
    """Applies the missing migrations, each in its own transaction; returns the new version."""
    conn.execute("BEGIN IMMEDIATE")  # one migrator at a time when several processes open the file
    try:
        version = schema_version(conn)
        if version > SCHEMA_VERSION:
            raise UserError(f"the nest database has schema version {version}, newer than this "
                            f"harvester's {SCHEMA_VERSION}: upgrade harvester")
        for number in range(version, SCHEMA_VERSION):
            # Statement by statement: executescript would commit halfway.
            for statement in split_statements(MIGRATIONS[number]):
                conn.execute(statement)
            conn.execute(f"PRAGMA user_version = {number + 1}")  # an int we control, not input
        conn.execute("COMMIT")
    except BaseException:
        conn.execute("ROLLBACK")
        raise
    return SCHEMA_VERSION


def split_statements(script: str) -> list[str]:
    """The statements of a migration script, split where sqlite3 says a statement is complete."""
    out, current = [], ""
    for line in script.splitlines(keepends=True):
        current += line
        if sqlite3.complete_statement(current):
            if current.strip():
                out.append(current.strip())
            current = ""
    if current.strip().strip(";").strip():
        out.append(current.strip())
    return out
