"""Pictures: a run's fitness curve, and one simulated hour drawn (PNG, optionally a GIF) with the shared
drawing of an hour (harvester_common.hour_picture)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from harvester_common.errors import UserError
from harvester_common.hour_picture import draw_hour, key, plt, save_figure  # noqa: F401 (the figures' plt, save_figure)
from harvester_common.params import NAMES
from harvester_common.trace import TR_FIND
from harvester_common.units import TICK_S, TICKS_PER_HOUR

from . import kernel
from .engine import WorldConfig, trace_hour

TRACE_ROWS_MAX = 4_000_000  # 160 MB of trace at most


def read_generations(run: Path) -> np.ndarray:
    """(G, 3): generation, best, mean from a run folder's generations.csv."""
    path = Path(run) / "generations.csv"
    try:
        rows = list(csv.DictReader(path.read_text().splitlines()))
    except FileNotFoundError:
        raise UserError(f"{run}: no generations.csv (is it a run folder of `harvester evolve`?)") from None
    try:
        data = np.array([[float(r["generation"]), float(r["best"]), float(r["mean"])] for r in rows])
    except (KeyError, ValueError, TypeError) as exc:
        raise UserError(f"{path}: damaged ({exc})") from None
    if data.size == 0:
        raise UserError(f"{path}: no generation recorded yet")
    return data


def plot_fitness(run: Path, out: Path) -> None:
    data = read_generations(run)
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ax.plot(data[:, 0], data[:, 1], label="best", color="tab:red")
    ax.plot(data[:, 0], data[:, 2], label="mean", color="tab:blue")
    ax.set_xlabel("generation")
    ax.set_ylabel(f"fitness: resources collected, total over {_evaluation_hours(run)}")
    ax.set_title(f"{Path(run).name}: fitness per generation")
    ax.grid(alpha=0.3)
    ax.legend()
    save_figure(fig, out)


def _evaluation_hours(run: Path) -> str:
    """"8 hours": the hours a swarm is evaluated on per generation, from the run's config.json."""
    import json

    try:
        ga = json.loads((Path(run) / "config.json").read_text()).get("ga", {})
        n = int(ga["evaluations"])
        return f"{n} hour{'s' if n != 1 else ''}"
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return "a generation's evaluation hours"


def simulate_traced(vector, world: WorldConfig, seed: int):
    """One hour with its trace: (initial grid, final grid, trace rows, stats)."""
    # every event of every robot fits, up to TRACE_ROWS_MAX (later events of a huge swarm are
    # not drawn rather than exhausting memory)
    capacity = min(world.robots * world.ticks * 2 + 16, TRACE_ROWS_MAX)
    _, stats, trace, grid0, grid = trace_hour(vector, world, seed, capacity)
    return grid0, grid, trace, stats


def render_hour(vector, world: WorldConfig, seed: int, png: Path, gif: Path | None = None,
                frames: int = 60) -> int:
    grid0, grid, trace, stats = simulate_traced(vector, world, seed)
    decay = float(vector[NAMES.index("rate_pheromone_decay")])  # the waypoints fade by it
    fig, ax = plt.subplots(figsize=(7, 7))
    draw_hour(ax, world, grid0, trace, None, decay)
    ax.set_title(f"{world.distribution.name}, {world.robots} robot{'' if world.robots == 1 else 's'}, error {world.error.name}: "
                 f"{stats[kernel.ST_COLLECTED]} of {int(grid0.sum())} collected in "
                 f"{world.ticks / TICKS_PER_HOUR:.2g} h", fontsize=10)
    key(ax)
    save_figure(fig, png)
    if gif is not None:
        from matplotlib.animation import FuncAnimation, PillowWriter

        fig, ax = plt.subplots(figsize=(5.6, 6.4))
        times = np.linspace(0, world.ticks, frames).astype(int)

        def frame(i):
            ax.clear()
            draw_hour(ax, world, grid0, trace, times[i], decay)
            finds = int(((trace[:, 4] == TR_FIND) & (trace[:, 0] <= times[i])).sum())
            ax.set_title(f"t = {times[i] * TICK_S / 60:4.1f} of {world.ticks * TICK_S / 60:.0f} min · "
                         f"{finds} resources picked up", fontsize=9, family="monospace")
            key(ax)


        anim = FuncAnimation(fig, frame, frames=frames)
        tmp = Path(gif).with_name(f".{Path(gif).name}.tmp.gif")
        anim.save(tmp, writer=PillowWriter(fps=10))
        plt.close(fig)
        tmp.replace(gif)
    return int(stats[kernel.ST_COLLECTED])
