"""One hour drawn from its trace (harvester_common.trace's rows): the resources left and
collected, every robot's path, the pheromone waypoints faded by their strength, the fence and
the nest, with a scale bar and a key below the arena. The simulator's render (sim.pictures) and
the nest's picture of a real run (host.nest.export) draw with it, so the two look alike.

Headless by default (matplotlib's Agg); a notebook keeps its inline figures.
"""

from __future__ import annotations

import io
import sys
from pathlib import Path

import matplotlib

if "ipykernel" not in sys.modules:  # headless by default; a notebook keeps its inline figures
    matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .rules import PHEROMONE_FLOOR, pheromone_strength  # noqa: E402
from .storage import write_bytes_atomic  # noqa: E402
from .trace import TR_FIND, TR_PHEROMONE  # noqa: E402
from .units import CELL_M  # noqa: E402


def save_figure(fig, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    write_bytes_atomic(Path(path), buf.getvalue())


def _scale_bar(ax, width_cells: int) -> None:
    """A bar of a round number of metres, about a fifth of the arena's width, bottom left."""
    from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

    target = width_cells * CELL_M / 5
    metres = max(m for m in (0.5, 1, 2, 5, 10, 20, 50, 100) if m <= max(target, 0.5))
    bar = AnchoredSizeBar(ax.transData, metres / CELL_M, f"{metres:g} m", "lower left", pad=0.4,
                          color="black", frameon=True, size_vertical=max(0.4, width_cells / 250), fontproperties={"size": 8})
    bar.patch.set_alpha(0.7)
    ax.add_artist(bar)


def draw_hour(ax, world, grid0, trace, t_end, rate_pheromone_decay: float, found_label: str | None = None):
    """Draws on ax the world at tick t_end (None: the end) from a trace (harvester_common.trace's rows),
    the pheromone waypoints faded by their strength under rate_pheromone_decay.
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
        strength = np.array([pheromone_strength(float(rate_pheromone_decay), float(now - t)) for t in ph[:, 0]])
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
