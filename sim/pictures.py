"""Pictures: a run's fitness curve, and one simulated hour drawn (PNG, optionally a GIF)."""

from __future__ import annotations

import csv
import io
import sys
from pathlib import Path

import matplotlib

if "ipykernel" not in sys.modules:  # headless by default; a notebook keeps its inline figures
    matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from harvester_common.errors import UserError  # noqa: E402
from harvester_common.storage import write_bytes_atomic  # noqa: E402
from harvester_common.trace import TR_FIND, TR_PHEROMONE  # noqa: E402
from harvester_common.units import CELL_M, TICK_S, TICKS_PER_HOUR  # noqa: E402

from . import kernel  # noqa: E402
from .decisions import PHEROMONE_FLOOR, pheromone_strength  # noqa: E402
from .engine import WorldConfig, trace_hour  # noqa: E402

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


def save_figure(fig, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    write_bytes_atomic(Path(path), buf.getvalue())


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


def _scale_bar(ax, width_cells: int) -> None:
    """A bar of a round number of metres, about a fifth of the arena's width, bottom left."""
    from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

    target = width_cells * CELL_M / 5
    metres = max(m for m in (0.5, 1, 2, 5, 10, 20, 50, 100) if m <= max(target, 0.5))
    bar = AnchoredSizeBar(ax.transData, metres / CELL_M, f"{metres:g} m", "lower left", pad=0.4,
                          color="black", frameon=True, size_vertical=max(0.4, width_cells / 250), fontproperties={"size": 8})
    bar.patch.set_alpha(0.7)
    ax.add_artist(bar)


def simulate_traced(vector, world: WorldConfig, seed: int):
    """One hour with its trace: (initial grid, final grid, trace rows, stats)."""
    # every event of every robot fits, up to TRACE_ROWS_MAX (later events of a huge swarm are
    # not drawn rather than exhausting memory)
    capacity = min(world.robots * world.ticks * 2 + 16, TRACE_ROWS_MAX)
    _, stats, trace, grid0, grid = trace_hour(vector, world, seed, capacity)
    return grid0, grid, trace, stats


def draw_hour(ax, world, grid0, trace, t_end, vector, found_label: str | None = None):
    """Draws on ax the world at tick t_end (None: the end) from a trace (harvester_common.trace's rows).
    found_label: when the resources known are only those found (a real run's tags read), the
    one key entry for them, instead of "not yet collected" and "collected"."""
    d = world.distribution
    ax.set_facecolor("#f4efe6")
    ax.set_xlim(-0.5, d.width - 0.5)
    ax.set_ylim(-0.5, d.height - 0.5)
    ax.set_aspect("equal")
    # resources picked up by t_end
    finds = trace[(trace[:, 4] == TR_FIND) & (trace[:, 0] <= (t_end if t_end is not None else 1 << 62))]
    taken = np.zeros_like(grid0, dtype=bool)
    taken[finds[:, 2], finds[:, 3]] = True
    # the grid as an image: green = resource left, grey = collected (grid is indexed [x, y])
    image = np.zeros((d.height, d.width, 4))
    image[(grid0 != 0).T & ~taken.T] = matplotlib.colors.to_rgba("#2e7d32")
    image[taken.T] = matplotlib.colors.to_rgba("#9e9e9e")
    ax.imshow(image, origin="lower", interpolation="nearest", zorder=1)
    if found_label is None:
        ax.plot([], [], "s", ms=6, color="#2e7d32", label="resource not yet collected")
    ax.plot([], [], "s", ms=6, color="#9e9e9e", label=found_label or "resource collected")
    cmap = plt.get_cmap("tab10")
    limit = t_end if t_end is not None else 1 << 62
    keyed = world.robots <= 6  # a key entry per robot for small swarms, one for all otherwise
    for r in range(world.robots):
        rows = trace[(trace[:, 1] == r) & (trace[:, 0] <= limit)]
        if rows.size:
            ax.plot(rows[:, 2], rows[:, 3], lw=0.4, alpha=0.6, color=cmap(r % 10),
                    label=f"robot {r + 1}: path" if keyed else None)
            ax.plot(rows[-1, 2], rows[-1, 3], "o", ms=3, color=cmap(r % 10))
    if not keyed:
        ax.plot([], [], lw=1, color=cmap(0), label=f"robot paths ({world.robots} robots, a colour each)")
    ax.plot([], [], "o", ms=3, color="black", label="robot's position now")
    ph = trace[(trace[:, 4] == TR_PHEROMONE) & (trace[:, 0] <= limit)]
    if ph.size:
        now = t_end if t_end is not None else world.ticks
        strength = np.array([pheromone_strength(float(vector[6]), float(now - t)) for t in ph[:, 0]])
        alive = strength >= PHEROMONE_FLOOR
        if alive.any():
            colours = np.tile(matplotlib.colors.to_rgba("#7b1fa2"), (int(alive.sum()), 1))
            colours[:, 3] = np.clip(strength[alive], 0.15, 1.0)  # fainter as it decays
            ax.scatter(ph[alive, 2], ph[alive, 3], s=40 * strength[alive] + 4, facecolors="none",
                       edgecolors=colours)
            # the key shows a full-strength waypoint (the drawn ones fade as they decay)
            ax.scatter([], [], s=30, facecolors="none", edgecolors="#7b1fa2",
                       label="pheromone waypoint (fainter: decayed)")
    nx, ny = d.nest
    fence = getattr(world, "fence_cells", 0.0)
    if fence > 0:
        from matplotlib.patches import Circle

        ax.add_patch(Circle((nx, ny), fence, fill=False, ls="--", lw=1.0, color="#c62828", zorder=4))
        ax.plot([], [], ls="--", lw=1.0, color="#c62828", label=f"fence ({world.fence_cm / 100:g} m)")
    ax.plot(nx, ny, marker="*", ms=14, color="#f9a825", markeredgecolor="black", zorder=5)
    # the key's star is smaller than the map's, so it stays beside its text
    ax.plot([], [], marker="*", ms=9, ls="", color="#f9a825", markeredgecolor="black", label="nest")
    ax.set_xticks([])
    ax.set_yticks([])
    _scale_bar(ax, d.width)


def key(ax) -> None:
    """The key below the arena, so it never hides part of it."""
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.01), ncol=3, fontsize=7, framealpha=0.9,
              markerscale=1.0)


def render_hour(vector, world: WorldConfig, seed: int, png: Path, gif: Path | None = None,
                frames: int = 60) -> int:
    grid0, grid, trace, stats = simulate_traced(vector, world, seed)
    fig, ax = plt.subplots(figsize=(7, 7))
    draw_hour(ax, world, grid0, trace, None, vector)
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
            draw_hour(ax, world, grid0, trace, times[i], vector)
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
