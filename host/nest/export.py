"""A run's full log as files for analysis: CSV per table, one time-ordered JSON lines file, and
the simulator's trace format (so sim.pictures can draw a real run like a simulated hour).

Coordinates are metres from the nest; the cell columns and trace.csv use the simulator's grid
(8 cm cells, nest at the grid's centre cell), as spec §1 defines it.
"""

from __future__ import annotations

import csv
import json
import math
import time
from pathlib import Path

from harvester_common.errors import UserError
from harvester_common.storage import atomic_file
from harvester_common.trace import TR_FIND, TR_PHEROMONE, TR_STEP
from harvester_common.units import CELL_M, TICK_S

from . import store

TRACE_HEADER = ["tick", "robot", "x", "y", "kind"]  # the trace columns of harvester_common.trace


class Grid:
    """The simulator's grid over a run's arena."""

    def __init__(self, arena: dict):
        self.width = max(3, math.ceil(arena["width_m"] / CELL_M))
        self.height = max(3, math.ceil(arena["height_m"] / CELL_M))
        self.nest = (self.width // 2, self.height // 2)

    def cell(self, x: float, y: float) -> tuple[int, int]:
        cx = min(max(int(round(x / CELL_M)) + self.nest[0], 0), self.width - 1)
        cy = min(max(int(round(y / CELL_M)) + self.nest[1], 0), self.height - 1)
        return cx, cy


WALL_CLOCK = {"name": "wall", "about": "the nest server's clock: started_at, stopped_at and every tick are wall time"}
SIMULATED_CLOCK = {"name": "simulated", "about": "a virtual trial's clock: started_at is the wall time the trial "
                                                 "began; every later time, stopped_at too, is that plus simulated "
                                                 "seconds"}
VIRTUAL_NOTES = "harvester trial --virtual"  # how a virtual trial's run begins its notes (host.field.trial)


def run_clock(notes: str | None) -> dict:
    """Which clock a run's times are on, by its notes: a virtual trial's runs are on its simulated clock."""
    return dict(SIMULATED_CLOCK if (notes or "").startswith(VIRTUAL_NOTES) else WALL_CLOCK)


def export_run(conn, run_name: str, out: Path, clock: dict | None = None) -> list[Path]:
    """The run's records as files in out; run.json says which clock its times are on (clock, or
    the run's own: run_clock)."""
    try:
        run = store.get_run(conn, run_name)
    except store.NestError as exc:
        raise UserError(exc.detail) from None
    out = Path(out)
    grid = Grid(run.arena)
    conn.execute("BEGIN")  # one consistent snapshot, even while the server is writing
    try:
        robots = [r[0] for r in conn.execute(
            "SELECT robot FROM poses WHERE run_id = ? UNION SELECT robot FROM events WHERE run_id = ?"
            " UNION SELECT robot FROM claims WHERE run_id = ? UNION SELECT robot FROM pheromones"
            " WHERE run_id = ? ORDER BY 1", (run.id,) * 4)]
        index = {name: i for i, name in enumerate(robots)}
        written = []
        tables = {
            "poses": ("SELECT tick, robot, seq, t, x, y, heading_deg, state FROM poses WHERE run_id = ?"
                      " ORDER BY id", ["tick", "robot", "seq", "t", "x_m", "y_m", "heading_deg", "state"]),
            "events": ("SELECT tick, robot, seq, t, kind, data FROM events WHERE run_id = ? ORDER BY id",
                       ["tick", "robot", "seq", "t", "kind", "data"]),
            "claims": ("SELECT tick, robot, tag, x, y, request_id FROM claims WHERE run_id = ? ORDER BY id",
                       ["tick", "robot", "tag", "x_m", "y_m", "request_id"]),
            "pheromones": ("SELECT laid_tick, robot, id, x, y, count FROM pheromones WHERE run_id = ?"
                           " ORDER BY id", ["tick", "robot", "id", "x_m", "y_m", "count"]),
            "pheromone_choices": ("SELECT tick, robot, pheromone_id, u FROM pheromone_choices"
                                  " WHERE run_id = ? ORDER BY id", ["tick", "robot", "pheromone_id", "u"]),
        }
        spatial = {"poses", "claims", "pheromones"}
        for name, (sql, header) in tables.items():
            path = out / f"{name}.csv"
            with atomic_file(path, "w") as f:
                w = csv.writer(f)
                w.writerow(header + (["x_cell", "y_cell"] if name in spatial else []))
                for row in conn.execute(sql, (run.id,)):
                    row = list(row)
                    if name in spatial:
                        row += grid.cell(row[header.index("x_m")], row[header.index("y_m")])
                    w.writerow(row)
            written.append(path)

        # Every record, ordered by the run clock (ties: the order they were stored in).
        path = out / "log.jsonl"
        with atomic_file(path, "w") as f:
            rows = conn.execute(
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
                " ORDER BY 1, 2, 3", (run.id,))
            for tick, _, _, kind, robot, fields in rows:
                f.write(json.dumps({"type": kind, "tick": tick, "robot": robot, **json.loads(fields)})
                        + "\n")
        written.append(path)

        # The simulator's trace: steps for poses, finds for read tags, waypoints for pheromones.
        path = out / "trace.csv"
        with atomic_file(path, "w") as f:
            w = csv.writer(f)
            w.writerow(TRACE_HEADER)
            rows = conn.execute(
                "SELECT tick, robot, x, y, ?2 FROM poses WHERE run_id = ?1"
                " UNION ALL SELECT tick, robot, x, y, ?3 FROM claims WHERE run_id = ?1"
                " UNION ALL SELECT laid_tick, NULL, x, y, ?4 FROM pheromones WHERE run_id = ?1"
                " ORDER BY 1", (run.id, TR_STEP, TR_FIND, TR_PHEROMONE))
            for tick, robot, x, y, kind in rows:
                w.writerow([int(math.floor(tick)), index[robot] if robot is not None else -1,
                            *grid.cell(x, y), kind])
        written.append(path)

        meta = {"run": run.to_json(time.time()), "clock": clock or run_clock(run.notes), "robots": robots,
                "grid": {"width": grid.width, "height": grid.height, "nest": list(grid.nest),
                         "cell_m": CELL_M},
                "counts": {name: conn.execute(f"SELECT COUNT(*) FROM {name} WHERE run_id = ?",
                                              (run.id,)).fetchone()[0] for name in tables},
                "files": [p.name for p in written]}
    finally:
        conn.execute("COMMIT")
    path = out / "run.json"
    with atomic_file(path, "w") as f:
        f.write(json.dumps(meta, indent=2, ensure_ascii=False) + "\n")
    written.append(path)
    return written


def render_export(folder: Path, png: Path) -> None:
    """Draws an exported run with the shared picture of an hour (harvester_common.hour_picture),
    the one the simulator's render draws."""
    from types import SimpleNamespace

    import numpy as np

    from harvester_common import hour_picture as pictures  # heavy (matplotlib): imported when drawing

    folder = Path(folder)
    try:
        meta = json.loads((folder / "run.json").read_text())
        trace = np.loadtxt(folder / "trace.csv", delimiter=",", skiprows=1, dtype=np.int64, ndmin=2)
    except (OSError, ValueError) as exc:
        raise UserError(f"{folder}: not a nest export ({exc})") from None
    g = meta["grid"]
    dist = SimpleNamespace(name=meta["run"]["distribution"], width=g["width"], height=g["height"],
                           nest=tuple(g["nest"]))
    ticks = int(math.ceil(meta["run"]["tick"]))
    world = SimpleNamespace(distribution=dist, robots=len(meta["robots"]), ticks=ticks)
    # The tags the robots read are the resources we know of (the others were never seen).
    grid0 = np.zeros((g["width"], g["height"]), dtype=np.int8)
    finds = trace[trace[:, 4] == TR_FIND] if trace.size else trace
    if finds.size:
        grid0[finds[:, 2], finds[:, 3]] = 1
    decay = meta["run"]["rate_pheromone_decay"]  # the picture fades waypoints with it
    fig, ax = pictures.plt.subplots(figsize=(7, 7))
    pictures.draw_hour(ax, world, grid0, trace.reshape(-1, 5), None, decay, found_label="tag read")
    n_read = int(finds.shape[0]) if finds.size else 0
    n_robots = len(meta["robots"])
    ax.set_title(f"nest run {meta['run']['name']}: {n_robots} robot{'' if n_robots == 1 else 's'}, "
                 f"{n_read} tag{'' if n_read == 1 else 's'} read in {ticks * TICK_S / 60:.1f} min")
    pictures.key(ax)
    pictures.save_figure(fig, png)
