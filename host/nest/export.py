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
from types import SimpleNamespace

import numpy as np

from harvester_common.errors import UserError
from harvester_common.storage import atomic_file
from harvester_common.trace import TR_FIND, TR_PHEROMONE, TR_STEP
from harvester_common.units import CELL_M, TICK_S

from . import records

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


# Each CSV: the record table it is read from, (its column, the header's name) in the file's order.
CSV_TABLES = {
    "poses": [("tick", "tick"), ("robot", "robot"), ("seq", "seq"), ("t", "t"), ("x", "x_m"), ("y", "y_m"),
              ("heading_deg", "heading_deg"), ("state", "state")],
    "events": [("tick", "tick"), ("robot", "robot"), ("seq", "seq"), ("t", "t"), ("kind", "kind"), ("data", "data")],
    "claims": [("tick", "tick"), ("robot", "robot"), ("tag", "tag"), ("x", "x_m"), ("y", "y_m"),
               ("request_id", "request_id")],
    "pheromones": [("laid_tick", "tick"), ("robot", "robot"), ("id", "id"), ("x", "x_m"), ("y", "y_m"),
                   ("count", "count")],
    "pheromone_choices": [("tick", "tick"), ("robot", "robot"), ("pheromone_id", "pheromone_id"), ("u", "u")],
}
SPATIAL = {"poses", "claims", "pheromones"}  # with the cell columns
# The robots run.json lists (and trace.csv numbers): those with a pose, an event, a claim or a pheromone.
ROBOT_TABLES = ("poses", "events", "claims", "pheromones")


def export_run(conn, run_name: str, out: Path, clock: dict | None = None, where: Path | str = "the nest database"
               ) -> list[Path]:
    """The run's records (read through host.nest.records, on `conn`) as files in out; run.json says
    which clock its times are on (clock, or the run's own: run_clock). where: the database's name
    for a message when it cannot be read."""
    run = records.run(conn, run_name)
    out = Path(out)
    grid = Grid(run.arena)
    with records.snapshot(conn, where):  # one consistent snapshot, even while the server is writing
        robots = records.robots(conn, run.id, ROBOT_TABLES)
        index = {name: i for i, name in enumerate(robots)}
        written = []
        for name, columns in CSV_TABLES.items():
            header = [h for _, h in columns]
            path = out / f"{name}.csv"
            with atomic_file(path, "w") as f:
                w = csv.writer(f)
                w.writerow(header + (["x_cell", "y_cell"] if name in SPATIAL else []))
                for r in records.rows(conn, name, run.id, order="stored"):
                    row = [r[c] for c, _ in columns]
                    if name in SPATIAL:
                        row += grid.cell(r["x"], r["y"])
                    w.writerow(row)
            written.append(path)

        # Every record, ordered by the run clock (ties: the order they were stored in).
        path = out / "log.jsonl"
        with atomic_file(path, "w") as f:
            for tick, _, _, kind, robot, fields in records.timeline(conn, run.id):
                f.write(json.dumps({"type": kind, "tick": tick, "robot": robot, **json.loads(fields)})
                        + "\n")
        written.append(path)

        # The simulator's trace: steps for poses, finds for read tags, waypoints for pheromones.
        path = out / "trace.csv"
        with atomic_file(path, "w") as f:
            w = csv.writer(f)
            w.writerow(TRACE_HEADER)
            for tick, robot, x, y, kind in records.places(conn, run.id, (TR_STEP, TR_FIND, TR_PHEROMONE)):
                w.writerow([int(math.floor(tick)), index[robot] if robot is not None else -1,
                            *grid.cell(x, y), kind])
        written.append(path)

        meta = {"run": run.to_json(time.time()), "clock": clock or run_clock(run.notes), "robots": robots,
                "grid": {"width": grid.width, "height": grid.height, "nest": list(grid.nest),
                         "cell_m": CELL_M},
                "counts": records.counts(conn, run.id),
                "files": [p.name for p in written]}
    path = out / "run.json"
    with atomic_file(path, "w") as f:
        f.write(json.dumps(meta, indent=2, ensure_ascii=False) + "\n")
    written.append(path)
    return written


def render_export(folder: Path, png: Path) -> None:
    """Draws an exported run with the shared picture of an hour (harvester_common.hour_picture),
    the one the simulator's render draws."""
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
