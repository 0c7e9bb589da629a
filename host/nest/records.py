"""Reading a run's record from the nest's database, read-only: the runs, their poses, events,
claims, pheromones and pheromone choices, and the principals' names. Every query of the record
is here; the field's report, the trial, the virtual robot, calibration and the exports read
through it (tests/test_architecture.py finds no SQL over these tables outside host/nest/).

The file is opened with SQLite's `mode=ro`, so a reader never changes it (nor migrates it),
and can read it while the server writes (WAL mode). A read-only connection cannot take the WAL
index apart when it is the last to close, so it leaves `-wal` and `-shm` files beside the
database; a reader of a file whose writers have all closed (a finished virtual trial's, with no
`-wal` left) says so (`finished=True`) and reads it as immutable, leaving the folder as it was.

Each table comes in one of three orders: `clock` (the run clock, ties in the order stored: what
a replay wants), `stored` (the order the nest stored the rows in) or, for the tables a robot
numbers (poses, events), `robot` (each robot's rows in its own sequence).
"""

from __future__ import annotations

import json
import os
import sqlite3
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from urllib.parse import quote

from harvester_common.errors import UserError

# The tables a run's record is read from; a file without them is not a nest's database.
TABLES = ("runs", "poses", "events", "claims", "pheromones", "pheromone_choices")
RECORD_TABLES = TABLES[1:]  # the run's records, each row with its robot

# Each record table: its columns (as read) and its orders.
COLUMNS = {
    "poses": "id, robot, seq, t, tick, x, y, heading_deg, state",
    "events": "id, robot, seq, t, tick, kind, data",
    "claims": "id, tag, robot, request_id, tick, x, y",
    "pheromones": "id, robot, request_id, x, y, count, laid_tick",
    "pheromone_choices": "id, robot, tick, u, pheromone_id",
}
ORDERS = {
    "poses": {"clock": "tick, id", "stored": "id", "robot": "robot, seq"},
    "events": {"clock": "tick, id", "stored": "id", "robot": "robot, seq"},
    "claims": {"clock": "tick, id", "stored": "id"},
    "pheromones": {"clock": "laid_tick, id", "stored": "id"},
    "pheromone_choices": {"clock": "tick, id", "stored": "id"},
}


def open_readonly(path: Path | str, finished: bool = False) -> sqlite3.Connection:
    """A read-only connection to a nest's database; a missing, unreadable or foreign file is a
    one-line UserError. finished: every writer of the file has closed (none will open it while
    this connection reads), so it is read as immutable and no -wal or -shm file is made."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: no such nest database")
    # immutable only with no WAL beside it: what an immutable reader would not see
    immutable = "&immutable=1" if finished and not Path(f"{path}-wal").exists() else ""
    try:
        # the path's own bytes, percent-encoded: any file name, UTF-8 or not, opens as itself
        conn = sqlite3.connect(f"file:{quote(os.fsencode(path.resolve()))}?mode=ro{immutable}", uri=True,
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


# ----------------------------------------------------------------------------- runs and principals

def run(conn: sqlite3.Connection, name: str | None = None):
    """The run named `name` (a host.nest.store.Run); with no name, the file's only run."""
    # heavy: host.nest.store takes numba with the shared rules (harvester_common.rules); a reader
    # imported where the CLI is built (calibration's commands) stays light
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


def principal_names(conn: sqlite3.Connection) -> set[str]:
    """Every principal's name, revoked ones too (a name is never given twice)."""
    return {r[0] for r in conn.execute("SELECT name FROM principals")}


# ----------------------------------------------------------------------------- a run's records

def robots(conn: sqlite3.Connection, run_id: int, tables: tuple[str, ...] = RECORD_TABLES) -> list[str]:
    """Every robot with a record in the run (in any of `tables`), by name."""
    union = " UNION ".join(f"SELECT robot FROM {_table(t)} WHERE run_id = ?1" for t in tables)
    return [r[0] for r in conn.execute(f"{union} ORDER BY 1", (run_id,))]


def rows(conn: sqlite3.Connection, table: str, run_id: int, after_id: int = 0,
         order: str = "clock") -> Iterator[sqlite3.Row]:
    """A record table's rows of the run after row id `after_id`, in `order` (the module's words)."""
    orders = ORDERS[_table(table)]
    if order not in orders:
        raise ValueError(f"{table} has no order {order!r} (one of {', '.join(orders)})")
    # table, columns and order from this module's constants, never from input
    return conn.execute(f"SELECT {COLUMNS[table]} FROM {table} WHERE run_id = ? AND id > ?"
                        f" ORDER BY {orders[order]}", (run_id, after_id))


def poses(conn: sqlite3.Connection, run_id: int, after_id: int = 0, order: str = "clock") -> Iterator[sqlite3.Row]:
    """(id, robot, seq, t, tick, x, y, heading_deg, state): x, y metres from the nest, heading a
    compass bearing (degrees clockwise from +y)."""
    return rows(conn, "poses", run_id, after_id, order)


def events(conn: sqlite3.Connection, run_id: int, after_id: int = 0, order: str = "clock") -> Iterator[sqlite3.Row]:
    """(id, robot, seq, t, tick, kind, data): data is the event's JSON text."""
    return rows(conn, "events", run_id, after_id, order)


def claims(conn: sqlite3.Connection, run_id: int, after_id: int = 0, order: str = "clock") -> Iterator[sqlite3.Row]:
    """(id, tag, robot, request_id, tick, x, y): the tags the run granted, where the robot read each."""
    return rows(conn, "claims", run_id, after_id, order)


def pheromones(conn: sqlite3.Connection, run_id: int, after_id: int = 0, order: str = "clock") -> Iterator[sqlite3.Row]:
    """(id, robot, request_id, x, y, count, laid_tick): the waypoints laid (clock: by the tick laid at)."""
    return rows(conn, "pheromones", run_id, after_id, order)


def pheromone_choices(conn: sqlite3.Connection, run_id: int, after_id: int = 0,
                      order: str = "clock") -> Iterator[sqlite3.Row]:
    """(id, robot, tick, u, pheromone_id): each draw of a waypoint to follow (None: none chosen)."""
    return rows(conn, "pheromone_choices", run_id, after_id, order)


def counts(conn: sqlite3.Connection, run_id: int) -> dict[str, int]:
    """How many records of each kind the run holds."""
    return {table: conn.execute(f"SELECT COUNT(*) FROM {table} WHERE run_id = ?", (run_id,)).fetchone()[0]
            for table in RECORD_TABLES}  # names from TABLES, never from input


def last_id(conn: sqlite3.Connection, table: str, run_id: int) -> int:
    """The last row id of a record table in the run (0: none): the cursor of a reader that has it all."""
    return conn.execute(f"SELECT COALESCE(MAX(id), 0) FROM {_table(table)} WHERE run_id = ?", (run_id,)).fetchone()[0]


def last_pose(conn: sqlite3.Connection, robot: str) -> sqlite3.Row | None:
    """(x, y, heading_deg) of the last pose stored of the robot, in any run; None when it has none."""
    return conn.execute("SELECT x, y, heading_deg FROM poses WHERE robot = ? ORDER BY id DESC LIMIT 1",
                        (robot,)).fetchone()


def timeline(conn: sqlite3.Connection, run_id: int) -> Iterator[tuple]:
    """Every record of the run as (tick, kind order, id, type, robot, its fields as JSON text), by the
    run clock (ties: poses, events, claims, pheromones, choices, each in the order stored)."""
    return conn.execute(
        "SELECT tick, 0 AS k, id, 'pose' AS type, robot, json_object('seq', seq, 't', t,"
        " 'x', x, 'y', y, 'heading_deg', heading_deg, 'state', state) FROM poses WHERE run_id = ?1"
        " UNION ALL SELECT tick, 1, id, 'event', robot, json_object('seq', seq, 't', t,"
        " 'kind', kind, 'data', json(data)) FROM events WHERE run_id = ?1"
        " UNION ALL SELECT tick, 2, id, 'claim', robot, json_object('tag', tag, 'x', x, 'y', y,"
        " 'request_id', request_id) FROM claims WHERE run_id = ?1"
        " UNION ALL SELECT laid_tick, 3, id, 'pheromone', robot, json_object('id', id, 'x', x,"
        " 'y', y, 'count', count) FROM pheromones WHERE run_id = ?1"
        " UNION ALL SELECT tick, 4, id, 'pheromone_choice', robot, json_object('pheromone_id',"
        " pheromone_id, 'u', u) FROM pheromone_choices WHERE run_id = ?1"
        " ORDER BY 1, 2, 3", (run_id,))


def places(conn: sqlite3.Connection, run_id: int, kinds: tuple[int, int, int]) -> Iterator[tuple]:
    """(tick, robot, x, y, kind) of every pose, claim and pheromone, by tick: the simulator's
    trace's rows (kinds: the step's, the find's and the pheromone's codes; a pheromone's robot None)."""
    step, find, pheromone = kinds
    return conn.execute(
        "SELECT tick, robot, x, y, ?2 FROM poses WHERE run_id = ?1"
        " UNION ALL SELECT tick, robot, x, y, ?3 FROM claims WHERE run_id = ?1"
        " UNION ALL SELECT laid_tick, NULL, x, y, ?4 FROM pheromones WHERE run_id = ?1"
        " ORDER BY 1", (run_id, step, find, pheromone))


# ----------------------------------------------------------------------------- a trial's record

def read_run(db_path: Path | str, run_name: str, finished: bool = False) -> dict:
    """Everything a trial's report and a calibration need of one run, read in one snapshot: the
    run, the claims (by the run clock), each robot's poses in its own order, the pheromones and
    the events (in the order stored), the robots (with a pose, a claim or an event). finished:
    open_readonly's."""
    db_path = Path(db_path)
    conn = open_readonly(db_path, finished=finished)
    try:
        with snapshot(conn, db_path):
            the_run = run(conn, run_name)
            rid = the_run.id
            claim_rows = [{"tag": r["tag"], "robot": r["robot"], "tick": r["tick"], "x": r["x"], "y": r["y"]}
                          for r in claims(conn, rid)]
            pose_rows = [(r["robot"], r["tick"], r["x"], r["y"]) for r in poses(conn, rid, order="robot")]
            pheromone_rows = [{"robot": r["robot"], "x": r["x"], "y": r["y"], "count": r["count"],
                               "laid_tick": r["laid_tick"]} for r in pheromones(conn, rid, order="stored")]
            event_rows = [(r["robot"], r["kind"], json.loads(r["data"] or "{}"))
                          for r in events(conn, rid, order="stored")]
    finally:
        conn.close()
    robot_names = sorted({r[0] for r in pose_rows} | {c["robot"] for c in claim_rows} | {e[0] for e in event_rows})
    r = the_run
    return {"run": r.to_json(r.stopped_at if r.stopped_at is not None else r.started_at),
            "stopped": r.stopped_at is not None, "ticks": r.tick(r.stopped_at or r.started_at),
            "claims": claim_rows, "poses": pose_rows, "pheromones": pheromone_rows, "events": event_rows,
            "robots": robot_names}


def _table(name: str) -> str:
    if name not in RECORD_TABLES:
        raise ValueError(f"not a table of a run's record: {name!r}")
    return name
