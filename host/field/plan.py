"""The field plan: where each tag lies on the floor of a trial, around the beacon at (0, 0).

Tags are placed by the simulator's own generator (sim.worlds.place_resources: the
distribution's pile sizes and counts, compact round piles that never touch, 8 cm cells) on the
distribution's grid with the nest at its centre cell, restricted to the floor the robots can
reach: cells whose centre lies within `radius_cm` of the beacon (the 5 m fence less the robots'
6 % dead-reckoning margin, 470 cm) and not within `clear_cm` of it (the beacon's cylinder and the
robots' parking ring; the simulator has no beacon to keep clear). The restriction is laid as
occupied cells before the generator runs, so the placement rule itself is the simulator's.

`plan.csv` (`tag,x_cm,y_cm`, x east, y north, the beacon at (0, 0), `tag` the payload a robot
reports) drives virtual and real trials alike; `plan.pdf` is the map an operator lays the tags
from, `tags.pdf` the sheet of exactly those tags.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from harvester_common.errors import UserError
from harvester_common.storage import write_text_atomic
from host.robot.tags import parse_qr_payload, qr_number, qr_payload

FENCE_CM = 500.0
PLAN_RADIUS_CM = 470.0  # the fence less the robots' 6 % margin (host.robot.body.Settings)
CLEAR_CM = 30.0
MAX_TAGS = 10_000
COLUMNS = ("tag", "x_cm", "y_cm")
CELL_CM = 8.0  # the simulator's cell (spec §1)


@dataclass(frozen=True)
class PlanTag:
    tag: str  # the payload, T000 …
    x_cm: float
    y_cm: float

    @property
    def tag_id(self) -> int:
        return parse_qr_payload(self.tag)


@dataclass
class Plan:
    tags: list[PlanTag]
    distribution: str = "custom"
    seed: int | None = None
    piles: list[list[int]] | None = None  # indices into tags, known when the plan was made here

    def __len__(self) -> int:
        return len(self.tags)

    def by_tag(self) -> dict[str, PlanTag]:
        return {t.tag: t for t in self.tags}

    def world_tags(self, seed: int = 0) -> dict[int, tuple[float, float, float]]:
        """Tags for the virtual field: id → (x, y, angle); each lies at its own random angle."""
        angles = np.random.default_rng(np.random.SeedSequence([int(seed), 77])).uniform(0, 360, len(self.tags))
        return {t.tag_id: (t.x_cm, t.y_cm, float(a)) for t, a in zip(self.tags, angles)}

    def csv_text(self) -> str:
        out = io.StringIO()
        w = csv.writer(out, lineterminator="\n")
        w.writerow(COLUMNS)
        for t in self.tags:
            w.writerow((t.tag, f"{t.x_cm:g}", f"{t.y_cm:g}"))
        return out.getvalue()


def make_plan(distribution: str, seed: int, radius_cm: float = PLAN_RADIUS_CM, clear_cm: float = CLEAR_CM) -> Plan:
    from sim import rng as simrng  # heavy (numba): imported when a plan is made, not when one is read
    from sim.worlds import get_distribution, pile_offsets, place_resources

    dist = get_distribution(distribution)
    if not (0 < clear_cm < radius_cm <= FENCE_CM):
        raise UserError(f"the plan's radius must lie between the beacon's clearance ({clear_cm:g} cm) and the "
                        f"fence ({FENCE_CM:g} cm), got {radius_cm:g} cm")
    nx, ny = dist.nest
    xs, ys = np.mgrid[0:dist.width, 0:dist.height]
    r = np.hypot(xs - nx, ys - ny) * CELL_CM
    floor = (r <= radius_cm) & (r >= clear_cm)
    if dist.resources > 0.5 * floor.sum():
        raise UserError(f"{dist.name}: {dist.resources} resources do not fit on the {int(floor.sum())} cells "
                        f"within {radius_cm:g} cm of the beacon")
    if dist.resources > MAX_TAGS:
        raise UserError(f"{dist.name}: {dist.resources} tags is more than a plan holds ({MAX_TAGS})")
    grid = np.where(floor, 0, 2).astype(np.uint8)  # 2: off the robots' floor, taken before placement
    sizes = dist.pile_sizes()
    off_x, off_y = pile_offsets(int(sizes.max()))
    state = simrng.seed_words(np.random.SeedSequence(int(seed)))
    # One pile at a time (the generator's state runs on from call to call, so the layout is the one
    # a single call gives) to know which cells make each pile.
    tags, piles = [], []
    for size in sizes:
        before = grid == 1
        if place_resources(grid, nx, ny, np.array([size], dtype=sizes.dtype), off_x, off_y, state) < 0:
            raise UserError(f"{dist.name}: could not place every pile within {radius_cm:g} cm of the beacon "
                            "without touching; make the piles fewer or smaller")
        cells = np.argwhere((grid == 1) & ~before)
        # In a pile, ids run row by row, south to north, west to east.
        cells = sorted(map(tuple, cells), key=lambda c: (c[1], c[0]))
        piles.append(list(range(len(tags), len(tags) + len(cells))))
        for i, j in cells:
            tags.append(PlanTag(qr_payload(len(tags)), float((i - nx) * CELL_CM), float((j - ny) * CELL_CM)))
    plan = Plan(tags, dist.name, int(seed))
    plan.piles = piles
    return plan


def load_plan(path: Path) -> Plan:
    """Reads plan.csv, refusing what a trial could not use, with the line named."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise UserError(f"{path}: no such plan file") from None
    except IsADirectoryError:
        raise UserError(f"{path}: is a folder; give its plan.csv") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: cannot read the plan ({exc})") from None
    rows = csv.reader(io.StringIO(text))
    header = next(rows, None)
    if header is None or tuple(h.strip() for h in header) != COLUMNS:
        raise UserError(f"{path}: a plan's first line is {','.join(COLUMNS)}")
    tags, seen = [], set()
    for line, row in enumerate(rows, start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != 3:
            raise UserError(f"{path}:{line}: expected 3 fields (tag,x_cm,y_cm), got {len(row)}")
        tag = row[0].strip()
        number = qr_number(tag)
        if number is not None and tag != qr_payload(number):
            raise UserError(f"{path}:{line}: tag id {tag} is another spelling of {qr_payload(number)}: a tag is "
                            "written T and its number in at least three digits, with no extra leading zero")
        if parse_qr_payload(tag) is None:
            raise UserError(f"{path}:{line}: unknown tag id {tag[:40]!r} (harvester tags are T followed by "
                            "at least three digits, T000 …)")
        if tag in seen:
            raise UserError(f"{path}:{line}: duplicate tag id {tag}")
        try:
            x, y = float(row[1]), float(row[2])
        except ValueError:
            raise UserError(f"{path}:{line}: x_cm and y_cm must be numbers") from None
        if not (math.isfinite(x) and math.isfinite(y)) or math.hypot(x, y) > FENCE_CM:
            raise UserError(f"{path}:{line}: tag {tag} at ({row[1]}, {row[2]}) cm is not within the "
                            f"{FENCE_CM:g} cm fence")
        seen.add(tag)
        tags.append(PlanTag(tag, x, y))
        if len(tags) > MAX_TAGS:
            raise UserError(f"{path}: more than {MAX_TAGS} tags")
    if not tags:
        raise UserError(f"{path}: the plan has no tags")
    return Plan(tags)


def write_plan(plan: Plan, out: Path, pdfs: bool = True) -> list[Path]:
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{out}: cannot make the plan's folder ({exc.strerror or exc})") from None
    written = [out / "plan.csv"]
    write_text_atomic(written[0], plan.csv_text())
    if pdfs:
        from host.robot.tagsheet import write_sheet

        written.append(draw_plan(plan, out / "plan.pdf"))
        written += write_sheet(out / "tags.pdf", [t.tag_id for t in plan.tags])
    return written


def plan_piles(plan: Plan) -> list[list[PlanTag]]:
    """The plan's tags grouped into piles, largest first: as placed when the plan was made here,
    else as tags on touching 8 cm cells (a single tag may lie against a pile, as in the simulator)."""
    from scipy import ndimage

    if plan.piles is not None:
        return sorted(([plan.tags[i] for i in pile] for pile in plan.piles), key=lambda g: -len(g))
    if not plan.tags:
        return []
    ij = np.array([(round(t.x_cm / CELL_CM), round(t.y_cm / CELL_CM)) for t in plan.tags])
    lo = ij.min(axis=0)
    grid = np.zeros(tuple(ij.max(axis=0) - lo + 1), dtype=np.int32)
    grid[ij[:, 0] - lo[0], ij[:, 1] - lo[1]] = 1
    labels, _ = ndimage.label(grid, structure=np.ones((3, 3)))
    groups: dict[int, list[PlanTag]] = {}
    for t, (i, j) in zip(plan.tags, ij - lo):
        groups.setdefault(int(labels[i, j]), []).append(t)
    return sorted(groups.values(), key=lambda g: -len(g))


def draw_plan(plan: Plan, path: Path) -> Path:
    """A printable map: an overview on a 1 m grid (every single tag's id, every pile's id range),
    then a page per pile with each tag's id on its 8 cm cell. PDF: all pages; PNG: the overview."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.backends.backend_pdf import PdfPages
    from matplotlib.patches import Circle

    piles = plan_piles(plan)
    fig, ax = plt.subplots(figsize=(11.69, 16.54))  # A3 portrait, inches
    m = FENCE_CM / 100.0 + 0.25
    ax.set_xlim(-m, m)
    ax.set_ylim(-m, m)
    ax.set_aspect("equal")
    ticks = np.arange(-5, 6)
    ax.set_xticks(ticks)
    ax.set_yticks(ticks)
    ax.grid(True, color="0.75", linewidth=0.6)
    ax.add_patch(Circle((0, 0), FENCE_CM / 100.0, fill=False, linestyle="--", color="tab:red", linewidth=1.2,
                        label="fence (5 m)"))
    ax.add_patch(Circle((0, 0), 0.089, color="gold", ec="k", zorder=3, label="beacon (r 8.9 cm)"))
    x = np.array([t.x_cm for t in plan.tags]) / 100.0
    y = np.array([t.y_cm for t in plan.tags]) / 100.0
    ax.scatter(x, y, s=6, marker="s", color="k", zorder=4, label=f"tag ({len(plan)})")
    for k, pile in enumerate(piles):
        px = np.mean([t.x_cm for t in pile]) / 100.0
        py = max(t.y_cm for t in pile) / 100.0
        text = pile[0].tag if len(pile) == 1 else f"pile {k + 1}: {pile[0].tag}–{pile[-1].tag} ({len(pile)})"
        ax.annotate(text, (px, py), xytext=(0, 4), textcoords="offset points", ha="center",
                    fontsize=5 if len(pile) == 1 else 7, zorder=5)
    ax.set_xlabel("x (m, east of the beacon)")
    ax.set_ylabel("y (m, north of the beacon)")
    title = f"field plan: {plan.distribution}, {len(plan)} tags in {len(piles)} piles"
    if plan.seed is not None:
        title += f", seed {plan.seed}"
    ax.set_title(title + "\n1 m grid; the beacon at (0, 0); y points north; each pile on a page of its own")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    tmp = path.with_name(path.name + ".tmp")
    if path.suffix.lower() == ".pdf":
        with PdfPages(tmp) as pdf:
            pdf.savefig(fig)
            plt.close(fig)
            for k, pile in enumerate(p for p in piles if len(p) > 1):
                page = _pile_page(plan, pile, k + 1)
                pdf.savefig(page)
                plt.close(page)
    else:
        fig.savefig(tmp, format=path.suffix.lstrip(".") or "png", dpi=60)
        plt.close(fig)
    tmp.replace(path)
    return path


def _pile_page(plan: Plan, pile: list[PlanTag], number: int):
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8.27, 11.69))  # A4
    xs = [t.x_cm for t in pile]
    ys = [t.y_cm for t in pile]
    for t in pile:
        ax.add_patch(plt.Rectangle((t.x_cm - CELL_CM / 2, t.y_cm - CELL_CM / 2), CELL_CM, CELL_CM,
                                   fill=False, lw=0.4, color="0.6"))
        ax.text(t.x_cm, t.y_cm, t.tag, ha="center", va="center", fontsize=6 if len(pile) > 30 else 8)
    pad = CELL_CM
    ax.set_xlim(min(xs) - pad, max(xs) + pad)
    ax.set_ylim(min(ys) - pad, max(ys) + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x (cm, east of the beacon)")
    ax.set_ylabel("y (cm, north of the beacon)")
    ax.set_title(f"pile {number}: {len(pile)} tags, {pile[0].tag}–{pile[-1].tag}; one tag at the centre of "
                 f"each 8 cm cell\nits south-west tag at ({min(xs):g}, {min(ys):g}) cm from the beacon")
    fig.tight_layout()
    return fig
