"""Draws host/'s packages and the floors below them as boxes on their floors, with an arrow for
each package that imports another (read from the source by tools/imports.py: every import, those
inside functions too).

A part's floor is one above the highest floor of the parts it imports, so every arrow runs down;
an arrow that ran up (a circle) would be drawn red and reported. The label on an arrow is how many
module-to-module imports make it.

    python tools/import_drawing.py                # → docs/imports-host.png
    python tools/import_drawing.py -o FILE.png
"""

from __future__ import annotations

import argparse
import io
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script from anywhere

from harvester_common.errors import UserError  # noqa: E402
from harvester_common.storage import write_bytes_atomic  # noqa: E402

from tools.imports import (ROOT, CycleError, arrows_up, circles, floors, host_graph, host_part,  # noqa: E402
                           module_name, modules)

DEFAULT_OUT = ROOT / "docs" / "imports-host.png"
BOX_W, BOX_H = 2.3, 0.62  # data units: a floor is 1.5 high, boxes 3.0 apart
FLOOR_GAP, COLUMN_GAP = 1.5, 4.2
NOTES = {"host.cli": "harvester's host commands", "host.nest.__main__": "python -m host.nest",
         "harvester_common": "units, rules, registry", "sim": "the simulator"}


def part_sizes() -> dict[str, int]:
    """How many modules each part has (the boxes' second line)."""
    sizes: dict[str, int] = {}
    for path in modules("host", "sim", "harvester_common"):
        part = host_part(module_name(path))
        if part is not None:
            sizes[part] = sizes.get(part, 0) + 1
    return sizes


def layout(graph: dict[str, dict[str, int]], levels: list[list[str]]) -> dict[str, tuple[float, float]]:
    """Each part's centre: floors bottom to top, the most connected part of each floor on the
    middle column, the others beside it (right, left, right, …)."""
    degree = {n: len(graph.get(n, ())) + sum(n in d for d in graph.values()) for n in graph}
    where = {}
    for k, names in enumerate(levels):
        for i, name in enumerate(sorted(names, key=lambda n: (-degree.get(n, 0), n))):
            column = (i + 1) // 2 * (1 if i % 2 else -1)
            where[name] = (column * COLUMN_GAP, k * FLOOR_GAP)
    return where


def _spread(n: int, width: float) -> list[float]:
    """n offsets spread evenly over width, centred on 0."""
    return [0.0] if n == 1 else [(i / (n - 1) - 0.5) * width for i in range(n)]


def routes(graph: dict[str, dict[str, int]], where: dict[str, tuple[float, float]]):
    """(a, b, start, end, rad) for each arrow. Between neighbouring floors, or from a part beside
    the middle column, an arrow runs from the bottom of a's box to the top of b's (to b's side
    when b is on the middle column and a is not); an arrow down the middle column past other
    floors leaves and enters by the boxes' sides, bowed out, alternately left and right, so that
    it passes beside the boxes between."""
    arrows = [(a, b) for a in sorted(graph) for b in sorted(graph[a], key=lambda b: (where[b][1], where[b][0]))]
    plan = {}
    for a, b in arrows:
        (xa, ya), (xb, yb) = where[a], where[b]
        skip = round((ya - yb) / FLOOR_GAP)
        if xa == xb == 0 and skip > 1:
            plan[(a, b)] = "side"
        elif xa != xb and xb == 0 and skip > 1:
            plan[(a, b)] = "left" if xa < 0 else "right"
        else:
            plan[(a, b)] = "straight"
    # sides: alternate the middle column's long arrows left and right, source by source
    flip = {}
    for a, b in arrows:
        if plan[(a, b)] == "side":
            flip[a] = flip.get(a, len(flip) % 2)
            plan[(a, b)] = ("left", "right")[(flip[a] + sum(1 for x, y in arrows if x == a and plan[(x, y)] in
                                                            ("left", "right") and where[x][0] == 0)) % 2]
    # the points on each box's edges, spread so that arrows do not meet at one point
    leave: dict[tuple[str, str], list] = {}
    enter: dict[tuple[str, str], list] = {}
    for a, b in arrows:
        how = plan[(a, b)]
        leave.setdefault((a, how if where[a][0] == 0 and how != "straight" else "bottom"), []).append((a, b))
        enter.setdefault((b, how if where[b][0] == 0 and how != "straight" else "top"), []).append((a, b))
    start, end = {}, {}
    for (name, edge), items in leave.items():
        x, y = where[name]
        if edge == "bottom":
            items.sort(key=lambda ab: where[ab[1]][0])
            for (a, b), dx in zip(items, _spread(len(items), BOX_W * 0.7)):
                start[(a, b)] = (x + dx, y - BOX_H / 2)
        else:
            items.sort(key=lambda ab: -where[ab[1]][1])
            for (a, b), dy in zip(items, _spread(len(items), BOX_H * 0.6)):
                start[(a, b)] = (x + (BOX_W / 2 if edge == "right" else -BOX_W / 2), y + dy)
    for (name, edge), items in enter.items():
        x, y = where[name]
        if edge == "top":
            items.sort(key=lambda ab: where[ab[0]][0])
            for (a, b), dx in zip(items, _spread(len(items), BOX_W * 0.7)):
                end[(a, b)] = (x + dx, y + BOX_H / 2)
        else:
            items.sort(key=lambda ab: where[ab[0]][1])
            for (a, b), dy in zip(items, _spread(len(items), BOX_H * 0.6)):
                end[(a, b)] = (x + (BOX_W / 2 if edge == "right" else -BOX_W / 2), y + dy)
    out = []
    for a, b in arrows:
        how = plan[(a, b)]
        skip = round((where[a][1] - where[b][1]) / FLOOR_GAP)
        if how == "straight" or where[a][0] != 0:
            rad = 0.0 if how == "straight" else (-0.15 if how == "left" else 0.15)
        else:  # down a box side: bowed outwards, more the farther it goes
            rad = (0.28 + 0.1 / skip) * (1 if how == "left" else -1)
        out.append((a, b, start[(a, b)], end[(a, b)], rad))
    return out


def along(p, q, rad: float, t: float = 0.5) -> tuple[float, float]:
    """The point at t of matplotlib's arc3 curve from p to q (a quadratic Bézier)."""
    (x1, y1), (x2, y2) = p, q
    cx, cy = (x1 + x2) / 2 + rad * (y2 - y1), (y1 + y2) / 2 - rad * (x2 - x1)
    w1, w2, w3 = (1 - t) ** 2, 2 * t * (1 - t), t * t
    return w1 * x1 + w2 * cx + w3 * x2, w1 * y1 + w2 * cy + w3 * y2


def draw(graph: dict[str, dict[str, int]], out: Path) -> Path:
    # heavy: matplotlib, only when the drawing is made
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure  # heavy: as above
    from matplotlib.patches import FancyArrowPatch, FancyBboxPatch  # heavy: as above

    try:
        levels = floors(graph)
    except CycleError:  # a circle: no floors; draw the parts in one row so the circle shows
        levels = [sorted(graph)]
    where = layout(graph, levels)
    up = set(arrows_up(graph))
    sizes = part_sizes()
    xs = [x for x, _ in where.values()]
    left, right = min(xs) - BOX_W / 2 - 1.6, max(xs) + BOX_W / 2 + 1.6
    bottom, top = -BOX_H / 2 - 0.4, (len(levels) - 1) * FLOOR_GAP + BOX_H / 2 + 0.8
    fig = Figure(figsize=((right - left) * 1.1, (top - bottom) * 1.1), dpi=120)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(left, right)
    ax.set_ylim(bottom, top)
    ax.axis("off")
    for k in range(len(levels)):
        ax.text(left + 0.15, k * FLOOR_GAP, f"floor {k}", fontsize=8, color="0.45", va="center")
    for name, (x, y) in where.items():
        entry = name == "host.cli" or name.endswith("__main__")
        ax.add_patch(FancyBboxPatch((x - BOX_W / 2, y - BOX_H / 2), BOX_W, BOX_H,
                                    boxstyle="round,pad=0.02,rounding_size=0.08",
                                    facecolor="#fdf1d6" if entry else "#dde8f5" if name.startswith("host") else "#e6efe0",
                                    edgecolor="0.25", linewidth=1.0, zorder=3))
        detail = NOTES.get(name, "")
        count = f"{sizes.get(name, 0)} module{'s' * (sizes.get(name, 0) != 1)}"
        ax.text(x, y + 0.1, name, ha="center", va="center", fontsize=10, weight="bold", zorder=4)
        ax.text(x, y - 0.16, f"{count}{' · ' + detail if detail else ''}", ha="center", va="center", fontsize=7,
                color="0.3", zorder=4)
    for a, b, p, q, rad in routes(graph, where):
        bad = f"{a} → {b}" in up
        colour = "#c0392b" if bad else "0.3"
        ax.add_patch(FancyArrowPatch(p, q, arrowstyle="-|>", mutation_scale=10, linewidth=1.6 if bad else 0.8,
                                     color=colour, connectionstyle=f"arc3,rad={rad:.3f}", shrinkA=0, shrinkB=1,
                                     zorder=2))
        # the label halfway along; near its start for an arrow from beside the middle column, whose
        # middle crosses the long arrows there
        mx, my = along(p, q, rad, 0.5 if where[a][0] == 0 else 0.2)
        ax.text(mx, my, str(graph[a][b]), fontsize=6.5, ha="center", va="center", color=colour, zorder=5,
                bbox={"boxstyle": "round,pad=0.15", "facecolor": "white", "edgecolor": "0.75", "linewidth": 0.4})
    ax.text((left + right) / 2, top - 0.3, "host/'s imports: an arrow for each package that imports another, labelled "
            "with how many module imports make it (tools/import_drawing.py)", ha="center", va="center", fontsize=8,
            color="0.25")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", metadata={"Software": None})
    write_bytes_atomic(out, buf.getvalue())
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="tools/import_drawing.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("-o", "--out", type=Path, default=DEFAULT_OUT, help=f"the PNG (default {DEFAULT_OUT.relative_to(ROOT)})")
    args = parser.parse_args(argv)
    try:
        if not args.out.parent.is_dir():
            raise UserError(f"{args.out.parent}: no such folder")
        graph = host_graph()
        draw(graph, args.out)
    except UserError as exc:
        print(f"import_drawing: error: {exc}", file=sys.stderr)
        return 2
    found, up = circles(graph), arrows_up(graph)
    print(f"wrote {args.out}: {len(graph)} parts, {sum(len(d) for d in graph.values())} arrows, "
          f"{len(found)} circles, {len(up)} arrows against the stated floors")
    for line in [" ↔ ".join(c) for c in found] + up:
        print(f"  {line}")
    return 1 if found or up else 0


if __name__ == "__main__":
    sys.exit(main())
