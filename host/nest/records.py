"""Reading a run's record from the nest's database, read-only: the run, its poses, events,
claims, pheromones and pheromone choices, each in the order it happened on the run clock.

The file is opened with SQLite's `mode=ro`, so a reader never changes it (nor migrates it),
and can read it while the server writes (WAL mode). Every query of the record is here.
"""

from __future__ import annotations

import os
import sqlite3
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from urllib.parse import quote

from harvester_common.errors import UserError

# The tables a run's record is read from; a file without them is not a nest's database.
TABLES = ("runs", "poses", "events", "claims", "pheromones", "pheromone_choices")


def open_readonly(path: Path | str) -> sqlite3.Connection:
    """A read-only connection to a nest's database; a missing, unreadable or foreign file is a
    one-line UserError."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: no such nest database")
    try:
        # the path's own bytes, percent-encoded: any file name, UTF-8 or not, opens as itself
        conn = sqlite3.connect(f"file:{quote(os.fsencode(path.resolve()))}?mode=ro", uri=True,
                               isolation_level=None, check_same_thread=False, timeout=30.0)
        conn.row_factory = sqlite3.Row
        conn.execute("PRAGMA busy_timeout=30000")
        have = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    except sqlite3.DatabaseError as exc:
        raise UserError(f"{path}: not a readable nest database ({exc})") from None
    missing = [t for t in TABLES if t not in have]
    if missing:
        conn.close()
        raise UserError(f"{path}: not a nest database (no {', '.join(missing)} table)")
    return conn


@contextmanager
def snapshot(conn: sqlite3.Connection, path: Path | str) -> Iterator[sqlite3.Connection]:
    """One consistent view of the file for the block (a read transaction), even while the server
    writes; a file damaged past reading is a UserError naming it."""
    try:
        conn.execute("BEGIN")
        try:
            yield conn
        finally:
            conn.execute("COMMIT")
    except sqlite3.DatabaseError as exc:
        raise UserError(f"{path}: the nest database cannot be read ({exc})") from None


def run(conn: sqlite3.Connection, name: str | None = None):
    """The run named `name` (a host.nest.store.Run); with no name, the file's only run."""
    from .store import Run

    if name is None:
        rows = conn.execute("SELECT * FROM runs ORDER BY id").fetchall()
        if len(rows) != 1:
            names = ", ".join(r["name"] for r in rows) or "none"
            raise UserError(f"the nest database holds {len(rows)} runs ({names}): name one")
        return Run(rows[0])
    row = conn.execute("SELECT * FROM runs WHERE name = ?", (name,)).fetchone()
    if row is None:
        raise UserError(f"no run named {name!r}")
    return Run(row)


def robots(conn: sqlite3.Connection, run_id: int) -> list[str]:
    """Every robot with a record in the run, by name."""
    return [r[0] for r in conn.execute(
        "SELECT robot FROM poses WHERE run_id = ?1 UNION SELECT robot FROM events WHERE run_id = ?1"
        " UNION SELECT robot FROM claims WHERE run_id = ?1 UNION SELECT robot FROM pheromones"
        " WHERE run_id = ?1 UNION SELECT robot FROM pheromone_choices WHERE run_id = ?1 ORDER BY 1", (run_id,))]


def poses(conn: sqlite3.Connection, run_id: int, after_id: int = 0) -> Iterator[sqlite3.Row]:
    """(id, robot, seq, t, tick, x, y, heading_deg, state): x, y metres from the nest, heading a
    compass bearing (degrees clockwise from +y), by tick."""
    return conn.execute("SELECT id, robot, seq, t, tick, x, y, heading_deg, state FROM poses"
                        " WHERE run_id = ? AND id > ? ORDER BY tick, id", (run_id, after_id))


def events(conn: sqlite3.Connection, run_id: int, after_id: int = 0) -> Iterator[sqlite3.Row]:
    """(id, robot, seq, t, tick, kind, data): data is the event's JSON text, by tick."""
    return conn.execute("SELECT id, robot, seq, t, tick, kind, data FROM events"
                        " WHERE run_id = ? AND id > ? ORDER BY tick, id", (run_id, after_id))


def claims(conn: sqlite3.Connection, run_id: int, after_id: int = 0) -> Iterator[sqlite3.Row]:
    """(id, tag, robot, tick, x, y): the tags the run granted, where the robot read each, by tick."""
    return conn.execute("SELECT id, tag, robot, tick, x, y FROM claims"
                        " WHERE run_id = ? AND id > ? ORDER BY tick, id", (run_id, after_id))


def pheromones(conn: sqlite3.Connection, run_id: int, after_id: int = 0) -> Iterator[sqlite3.Row]:
    """(id, robot, x, y, count, laid_tick): the waypoints laid, by the tick they were laid at."""
    return conn.execute("SELECT id, robot, x, y, count, laid_tick FROM pheromones"
                        " WHERE run_id = ? AND id > ? ORDER BY laid_tick, id", (run_id, after_id))


def pheromone_choices(conn: sqlite3.Connection, run_id: int, after_id: int = 0) -> Iterator[sqlite3.Row]:
    """(id, robot, tick, u, pheromone_id): each draw of a waypoint to follow (None: none chosen)."""
    return conn.execute("SELECT id, robot, tick, u, pheromone_id FROM pheromone_choices"
                        " WHERE run_id = ? AND id > ? ORDER BY tick, id", (run_id, after_id))


def counts(conn: sqlite3.Connection, run_id: int) -> dict[str, int]:
    """How many records of each kind the run holds."""
    return {table: conn.execute(f"SELECT COUNT(*) FROM {table} WHERE run_id = ?", (run_id,)).fetchone()[0]
            for table in TABLES[1:]}  # names from TABLES, never from input
