"""The nest's operations on its database: runs, read-once tags, pheromones, telemetry, views.

Every function takes a connection and the current time (unix seconds) as arguments, so the
web app, the operator commands and the tests share one implementation and the tests can drive
the run clock. A robot's record is taken as made at its arrival less its `age_s` (the seconds
it waited in the robot's outbox): the run keeps what was made between its start and its stop,
whenever it arrives, and its ticks are the ticks the records were made at. Write functions
are called inside a transaction (host.nest.writer); they refuse with NestError, which rolls
back their own savepoint. Every value from a request reaches SQL as a bound parameter.
"""

from __future__ import annotations

import json
import math
import sqlite3
from dataclasses import dataclass

import numpy as np

from harvester_common.params import as_dict, as_vector, parameter_hash
from harvester_common.units import ARENA_M, TICK_S
from harvester_common.rules import PHEROMONE_FLOOR, pheromone_lifetime, pheromone_strength, weighted_choice

from .errors import NestError
from .principals import iso

DEFAULT_ARENA = {"width_m": ARENA_M, "height_m": ARENA_M}  # the standard arena, nest at the centre
DEFAULT_TICK_SECONDS = TICK_S
# A record made at the run's start comes out a hair before it: unix seconds near 2e9 are floats
# good to 2e-7 s, and robots floor their ages to the microsecond. Nothing as small is a real
# record of before.
START_SLACK_S = 0.01


# ---- runs -------------------------------------------------------------------------------

class Run:
    """A run's row, with its clock: tick = (now − started_at) / tick_seconds, frozen at the stop."""

    def __init__(self, row: sqlite3.Row):
        self.id = row["id"]
        self.name = row["name"]
        self.distribution = row["distribution"]
        self.parameters = json.loads(row["parameters"]) if row["parameters"] else None
        self.rate_pheromone_decay = row["rate_pheromone_decay"]
        self.arena = json.loads(row["arena"])
        self.tick_seconds = row["tick_seconds"]
        self.seed = row["seed"]
        self.notes = row["notes"]
        self.started_at = row["started_at"]
        self.stopped_at = row["stopped_at"]
        self.started_by = row["started_by"]  # "trial": a virtual trial's, whose run clock is simulated

    @property
    def running(self) -> bool:
        return self.stopped_at is None

    def tick(self, now: float) -> float:
        """The run clock at `now` (unix seconds): a time before the stop keeps its own tick."""
        end = now if self.stopped_at is None else min(now, self.stopped_at)
        if not (isinstance(self.tick_seconds, (int, float)) and self.tick_seconds > 0
                and math.isfinite(self.tick_seconds)):
            return 0.0  # a row written before start-run checked its input: still listable
        # The elapsed time to the microsecond: unix seconds (~1.7e9) carry up to ~2.4e-7 s of float
        # rounding each, which would otherwise show as ticks like 61.90000009536743 in the records.
        return max(0.0, round(end - self.started_at, 6) / self.tick_seconds)

    def after_stop(self, made: "Made") -> bool:
        return self.stopped_at is not None and (not made.stamped or made.at > self.stopped_at)

    def refusal(self, made: "Made") -> str | None:
        """Why a record made then is not this run's, or None. Only the stop and the start bound
        it, not its arrival: a record the robot made before the stop and could deliver only after
        it (a Wi-Fi gap at the end) still belongs."""
        if self.after_stop(made):
            return f"run {self.name!r} is stopped" + (
                f": this was made {made.at - self.stopped_at:.3f} s after its stop" if made.stamped else "")
        if made.at < self.started_at - START_SLACK_S:
            return f"run {self.name!r} began {self.started_at - made.at:.3f} s after this was made"
        return None

    def check_made(self, made: "Made") -> None:
        why = self.refusal(made)
        if why is not None:
            raise NestError(409, why)

    def check_inside(self, x: float, y: float, where: str) -> None:
        hw, hh = self.arena["width_m"] / 2, self.arena["height_m"] / 2
        if not (-hw <= x <= hw and -hh <= y <= hh):
            raise NestError(422, f"{where}: ({x}, {y}) is outside the arena of run {self.name} "
                                 f"(x in [{-hw}, {hw}], y in [{-hh}, {hh}] metres)")

    def _parameter_hash(self) -> str | None:
        try:
            return parameter_hash(as_vector(self.parameters)) if self.parameters else None
        except (ValueError, TypeError):  # a row written before the parameters were checked
            return None

    def to_json(self, now: float) -> dict:
        return {"name": self.name, "distribution": self.distribution,
                "parameters": self.parameters,
                "parameter_hash": self._parameter_hash(),
                "rate_pheromone_decay": self.rate_pheromone_decay, "arena": self.arena,
                "tick_seconds": self.tick_seconds, "seed": self.seed, "notes": self.notes,
                "status": "running" if self.running else "stopped",
                "started_at": iso(self.started_at), "stopped_at": iso(self.stopped_at),
                "tick": round(self.tick(now), 4)}


def get_run(conn: sqlite3.Connection, name: str) -> Run:
    row = conn.execute("SELECT * FROM runs WHERE name = ?", (name,)).fetchone()
    if row is None:
        raise NestError(404, f"no run named {name!r}")
    return Run(row)


@dataclass(frozen=True)
class Made:
    """When a robot made a record, on the nest's clock: the request's arrival (host.nest.arrival;
    the write's own time when not known) less the `age_s` the robot sent (≥ 0, the models check:
    an age cannot put a record in the future). A record without an age is made at the write,
    and a write after the stop is after it whatever the clock reads."""
    at: float
    stamped: bool

    @classmethod
    def of(cls, now: float, age_s: float | None, arrived: float | None = None) -> "Made":
        if age_s is None:
            return cls(now, False)
        return cls((now if arrived is None else min(arrived, now)) - age_s, True)


def running_run(conn: sqlite3.Connection, name: str) -> Run:
    run = get_run(conn, name)
    if not run.running:
        raise NestError(409, f"run {name!r} is stopped")
    return run


def current_run(conn: sqlite3.Connection) -> Run | None:
    row = conn.execute("SELECT * FROM runs WHERE stopped_at IS NULL").fetchone()
    return Run(row) if row else None


def list_runs(conn: sqlite3.Connection) -> list[Run]:
    return [Run(r) for r in conn.execute("SELECT * FROM runs ORDER BY started_at DESC, id DESC")]


def start_run(conn, now: float, *, name: str, started_by: str, distribution: str = "unspecified",
              parameters: dict | None = None, rate_pheromone_decay: float | None = None,
              arena: dict | None = None, tick_seconds: float = DEFAULT_TICK_SECONDS,
              seed: int = 0, notes: str = "") -> Run:
    if parameters is not None:
        try:
            vector = as_vector(parameters)
        except ValueError as exc:
            raise NestError(422, f"parameters: {exc}") from None
        parameters = as_dict(vector)
        own = parameters["rate_pheromone_decay"]
        if rate_pheromone_decay is not None and not math.isclose(rate_pheromone_decay, own):
            raise NestError(422, f"rate_pheromone_decay {rate_pheromone_decay} disagrees with the "
                                 f"strategy's {own}: give one of them")
        rate_pheromone_decay = own
    elif rate_pheromone_decay is None:
        raise NestError(422, "give the strategy's parameters, or rate_pheromone_decay (λ_pd) "
                             "when the robots run their own parameters")
    if not (math.isfinite(rate_pheromone_decay) and rate_pheromone_decay >= 0):
        raise NestError(422, "rate_pheromone_decay must be a finite number ≥ 0")
    arena = dict(arena or DEFAULT_ARENA)
    if conn.execute("SELECT 1 FROM runs WHERE name = ?", (name,)).fetchone():
        raise NestError(409, f"a run named {name!r} already exists")
    active = current_run(conn)
    if active is not None:
        raise NestError(409, f"run {active.name!r} is still running: stop it first")
    conn.execute(
        "INSERT INTO runs (name, distribution, parameters, rate_pheromone_decay, arena, tick_seconds,"
        " seed, notes, started_at, started_by) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        (name, distribution, json.dumps(parameters) if parameters else None, rate_pheromone_decay,
         json.dumps(arena), tick_seconds, seed, notes, now, started_by))
    return get_run(conn, name)


def stop_run(conn, now: float, name: str) -> Run:
    run = running_run(conn, name)
    conn.execute("UPDATE runs SET stopped_at = ? WHERE id = ?", (now, run.id))
    return get_run(conn, name)


# ---- tags are read once -------------------------------------------------------------------

def claim_tag(conn, now: float, run_name: str, robot: str, tag: str, request_id: str,
              x: float, y: float, age_s: float | None = None,
              arrived: float | None = None) -> tuple[int, dict]:
    """(200, answer) for the robot that gets the tag, (409, refusal) for every later claim.

    The answer to each (robot, request_id) is stored, so a retry gets it again, even after the
    run stopped; a refusal is an answer too, not an error, so it is committed.

    A claim made (read) after the run's stop is refused; one made before is judged whenever it
    arrives. While the run runs, the first claim to arrive gets the tag for good: the robot acts
    on the answer (it carries the tag home, another searches on). After the stop no robot acts
    on an answer, and every claim still to come was made before the stop, so the tag goes to the
    one made first: a tag granted after the stop passes to a claim made earlier that arrives
    later (the first one's retries then get 409). What the run records then does not depend on
    which robot's outbox reached the nest first.
    """
    run = get_run(conn, run_name)
    prev = conn.execute(
        "SELECT tag, claim_id, granted FROM claim_requests WHERE run_id = ? AND robot = ?"
        " AND request_id = ?", (run.id, robot, request_id)).fetchone()
    if prev is not None:
        if prev["tag"] != tag:
            raise NestError(409, f"request id {request_id!r} was used for tag {prev['tag']!r}")
        return claim_answer(conn, prev["claim_id"], bool(prev["granted"]))
    made = Made.of(now, age_s, arrived)
    run.check_made(made)
    run.check_inside(x, y, "claim")
    tick = run.tick(made.at)
    late = not run.running
    winner = conn.execute("SELECT id, tick, granted_after_stop FROM claims WHERE run_id = ? AND tag = ?",
                          (run.id, tag)).fetchone()
    if winner is None:
        claim_id = conn.execute(
            "INSERT INTO claims (run_id, tag, robot, request_id, x, y, tick, granted_after_stop)"
            " VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            (run.id, tag, robot, request_id, x, y, tick, int(late))).lastrowid
        granted = True
    elif late and winner["granted_after_stop"] and tick < winner["tick"]:
        claim_id, granted = winner["id"], True  # read before the one granted after the stop
        conn.execute("UPDATE claim_requests SET granted = 0 WHERE claim_id = ?", (claim_id,))
        conn.execute("UPDATE claims SET robot = ?, request_id = ?, x = ?, y = ?, tick = ? WHERE id = ?",
                     (robot, request_id, x, y, tick, claim_id))
    else:
        claim_id, granted = winner["id"], False
    conn.execute("INSERT INTO claim_requests (run_id, robot, request_id, tag, claim_id, granted, tick)"
                 " VALUES (?, ?, ?, ?, ?, ?, ?)", (run.id, robot, request_id, tag, claim_id,
                                                   int(granted), tick))
    return claim_answer(conn, claim_id, granted)


def claim_answer(conn, claim_id: int, granted: bool) -> tuple[int, dict]:
    row = conn.execute("SELECT tag, robot, tick FROM claims WHERE id = ?", (claim_id,)).fetchone()
    body = {"tag": row["tag"], "granted": granted, "robot": row["robot"], "tick": row["tick"]}
    if granted:
        return 200, body
    return 409, {"detail": f"tag {row['tag']} was already read", **body}


# ---- pheromones ---------------------------------------------------------------------------

def waypoint_json(row, run: Run, tick: float, strength: float | None = None) -> dict:
    if strength is None:
        strength = pheromone_strength(run.rate_pheromone_decay, tick - row["laid_tick"])
    return {"id": row["id"], "robot": row["robot"], "x": row["x"], "y": row["y"],
            "count": row["count"], "laid_tick": row["laid_tick"], "strength": float(f"{strength:.6g}")}


def lay_pheromone(conn, now: float, run_name: str, robot: str, x: float, y: float, count: int,
                  request_id: str, age_s: float | None = None, arrived: float | None = None) -> dict:
    """Lays a waypoint at the tick it was made (a late one has decayed since, as it would have
    at the nest); one made after the run's stop is refused."""
    run = get_run(conn, run_name)
    prev = conn.execute("SELECT * FROM pheromones WHERE run_id = ? AND robot = ? AND request_id = ?",
                        (run.id, robot, request_id)).fetchone()
    if prev is not None:
        if (prev["x"], prev["y"], prev["count"]) != (x, y, count):
            raise NestError(409, f"request id {request_id!r} was used for another waypoint")
        return waypoint_json(prev, run, prev["laid_tick"])  # the same answer as the first time
    made = Made.of(now, age_s, arrived)
    run.check_made(made)
    run.check_inside(x, y, "pheromone")
    pid = conn.execute("INSERT INTO pheromones (run_id, robot, request_id, x, y, count, laid_tick)"
                       " VALUES (?, ?, ?, ?, ?, ?, ?)",
                       (run.id, robot, request_id, x, y, count, run.tick(made.at))).lastrowid
    row = conn.execute("SELECT * FROM pheromones WHERE id = ?", (pid,)).fetchone()
    return waypoint_json(row, run, run.tick(now))


def live_pheromones(conn, run: Run, tick: float) -> list[tuple[sqlite3.Row, float]]:
    """The waypoints whose strength e^(−λ_pd·age) is still at least PHEROMONE_FLOOR, oldest first."""
    lifetime = pheromone_lifetime(run.rate_pheromone_decay)
    oldest = tick - lifetime - 1.0 if math.isfinite(lifetime) else -math.inf  # index pre-filter
    rows = conn.execute("SELECT * FROM pheromones WHERE run_id = ? AND laid_tick >= ? AND laid_tick <= ?"
                        " ORDER BY laid_tick, id", (run.id, oldest, tick)).fetchall()
    out = []
    for row in rows:
        s = pheromone_strength(run.rate_pheromone_decay, tick - row["laid_tick"])
        if s >= PHEROMONE_FLOOR:
            out.append((row, s))
    return out


def list_pheromones(conn, now: float, run_name: str) -> dict:
    run = get_run(conn, run_name)
    tick = run.tick(now)
    return {"tick": round(tick, 4),
            "waypoints": [waypoint_json(r, run, tick, s) for r, s in live_pheromones(conn, run, tick)]}


def choose_pheromone(conn, now: float, run_name: str, robot: str) -> dict:
    """A strength-weighted random live waypoint, or none; every choice is logged.

    The uniform draw of the k-th choice comes from SeedSequence([run seed, k]), so the run's
    choices are reproducible from its seed and survive a restart of the server.
    """
    run = running_run(conn, run_name)
    tick = run.tick(now)
    live = live_pheromones(conn, run, tick)
    k = conn.execute("SELECT COALESCE(MAX(id), 0) + 1 FROM pheromone_choices").fetchone()[0]
    u = float(np.random.default_rng(np.random.SeedSequence([run.seed, k])).random())
    strengths = np.array([s for _, s in live], dtype=np.float64)
    index = weighted_choice(strengths, len(live), u)
    chosen = live[index] if index >= 0 else None
    conn.execute("INSERT INTO pheromone_choices (id, run_id, robot, tick, u, pheromone_id)"
                 " VALUES (?, ?, ?, ?, ?, ?)",
                 (k, run.id, robot, tick, u, chosen[0]["id"] if chosen else None))
    return {"tick": round(tick, 4),
            "waypoint": waypoint_json(chosen[0], run, tick, chosen[1]) if chosen else None}


# ---- telemetry ----------------------------------------------------------------------------

def add_telemetry(conn, now: float, run_name: str, robot: str, poses: list[dict],
                  events: list[dict], arrived: float | None = None) -> dict:
    """Stores a batch; a record whose seq is already stored (a retry) is counted as duplicate.
    A record the run cannot take is not stored and is named in `rejected`: a pose outside the
    run's arena (422), a record made after the run's stop or before its start (409); one bad
    record does not cost the batch's good ones. A batch to a stopped run with nothing made
    before the stop is refused whole (409), as every write to a stopped run once was."""
    run = get_run(conn, run_name)
    rejected = []
    kept: dict[str, list[tuple[dict, float]]] = {"pose": [], "event": []}
    made_before_stop = False
    for kind, records in (("pose", poses), ("event", events)):
        for i, r in enumerate(records):
            made = Made.of(now, r.get("age_s"), arrived)
            made_before_stop = made_before_stop or not run.after_stop(made)
            why, status = run.refusal(made), 409
            if why is None and kind == "pose":
                try:
                    run.check_inside(r["x"], r["y"], f"poses[{i}]")
                except NestError as exc:
                    why, status = exc.detail, exc.status
            if why is None:
                kept[kind].append((r, run.tick(made.at)))
            else:
                rejected.append({"kind": kind, "index": i, "seq": r["seq"], "status": status, "detail": why})
    if not run.running and not made_before_stop:
        raise NestError(409, f"run {run_name!r} is stopped")
    before = conn.total_changes
    conn.executemany(
        "INSERT OR IGNORE INTO poses (run_id, robot, seq, t, tick, x, y, heading_deg, state)"
        " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
        [(run.id, robot, p["seq"], p.get("t"), tick, p["x"], p["y"], p["heading_deg"], p["state"])
         for p, tick in kept["pose"]])
    poses_stored = conn.total_changes - before
    before = conn.total_changes
    conn.executemany(
        "INSERT OR IGNORE INTO events (run_id, robot, seq, t, tick, kind, data)"
        " VALUES (?, ?, ?, ?, ?, ?, ?)",
        [(run.id, robot, e["seq"], e.get("t"), tick, e["kind"], json.dumps(e.get("data") or {}))
         for e, tick in kept["event"]])
    events_stored = conn.total_changes - before
    return {"poses_stored": poses_stored, "poses_duplicate": len(kept["pose"]) - poses_stored,
            "events_stored": events_stored, "events_duplicate": len(kept["event"]) - events_stored,
            "tick": round(run.tick(now), 4), "rejected": rejected}


# ---- views for the dashboard ------------------------------------------------------------------

def claims_since(conn, run: Run, after_id: int = 0) -> list[dict]:
    return [{"id": r["id"], "tag": r["tag"], "robot": r["robot"], "x": r["x"], "y": r["y"],
             "tick": r["tick"]}
            for r in conn.execute("SELECT * FROM claims WHERE run_id = ? AND id > ? ORDER BY id",
                                  (run.id, after_id))]


STREAM_POSES = 1000  # poses a stream reads per poll at most: its memory and time are bounded


def poses_since(conn, run: Run, after_id: int, limit: int = STREAM_POSES) -> list[dict]:
    """The run's newest poses after a pose id (at most `limit`), oldest first.

    Read backwards along the index poses_by_run (run_id, id), so a poll costs the rows it
    returns whatever the run's size; a stream that is further behind skips to the newest
    `limit` (it shows where robots are; /state and the export hold every pose)."""
    rows = conn.execute("SELECT id, robot, x, y, heading_deg, state, tick FROM poses"
                        " INDEXED BY poses_by_run WHERE run_id = ? AND id > ? ORDER BY id DESC LIMIT ?",
                        (run.id, after_id, limit)).fetchall()
    return [{"id": r[0], "robot": r[1], "x": r[2], "y": r[3], "heading_deg": r[4], "state": r[5],
             "tick": r[6]} for r in reversed(rows)]


def pheromones_laid(conn, run: Run) -> dict[str, int]:
    """Waypoints laid so far in the run, per robot (decayed ones included)."""
    return dict(conn.execute("SELECT robot, COUNT(*) FROM pheromones WHERE run_id = ? GROUP BY robot",
                             (run.id,)).fetchall())


def run_state(conn, now: float, run_name: str, track: int = 200) -> dict:
    """The dashboard's snapshot: every robot's last pose and recent track, tags, pheromones."""
    run = get_run(conn, run_name)
    tick = run.tick(now)
    claims = claims_since(conn, run)
    claims_by_robot: dict[str, int] = {}
    for c in claims:
        claims_by_robot[c["robot"]] = claims_by_robot.get(c["robot"], 0) + 1
    laid = pheromones_laid(conn, run)
    robots = []
    names = [r[0] for r in conn.execute("SELECT name FROM principals WHERE role = 'robot' ORDER BY name")]
    for name in names:
        rows = conn.execute("SELECT x, y, heading_deg, state, tick FROM poses WHERE run_id = ?"
                            " AND robot = ? ORDER BY seq DESC LIMIT ?", (run.id, name, track)).fetchall()
        if not rows:
            continue
        last = rows[0]
        robots.append({"name": name, "state": last["state"], "x": last["x"], "y": last["y"],
                       "heading_deg": last["heading_deg"], "tick": last["tick"],
                       "claims": claims_by_robot.get(name, 0), "pheromones": laid.get(name, 0),
                       "track": [[r["x"], r["y"]] for r in reversed(rows)]})
    # The stream resumes after this pose (a global rowid: MAX over the rowid is instant).
    last_pose = conn.execute("SELECT COALESCE(MAX(id), 0) FROM poses").fetchone()[0]
    return {"run": run.to_json(now), "tick": round(tick, 4), "robots": robots,
            "tags": claims,
            "pheromones": [waypoint_json(r, run, tick, s) for r, s in live_pheromones(conn, run, tick)],
            "collected": [[c["tick"], i + 1] for i, c in enumerate(sorted(claims, key=lambda c: c["tick"]))],
            "last_pose_id": last_pose}
