"""The field plan: where each tag lies on the floor of a trial, around the beacon at (0, 0).

By default the floor is the simulator's own arena: the distribution's grid of 8 cm cells with the
beacon on the nest's cell (125 × 125 cells, 10 m square, for the standard distributions), and
the tags lie on the very cells of the simulator's layout of the same seed (sim.worlds'
generator, place_resources: the distribution's pile sizes and counts, compact round piles that
never touch). One thing differs, because the simulator has no beacon: nothing lies within
`clear_cm` (62 cm) of it — the beacon's cylinder and the ring the robots are set down on — and a
pile the layout puts there is slid straight out until it is clear (`Plan.moved` counts its
tags). So some tags lie beyond the robots' 5 m fence, as in the simulator (`Plan.beyond`); a
simulator with the same fence (`--fence-cm 500`) counts them the same way.

`radius_cm` lays the older, smaller floor instead: only cells within radius_cm of the beacon (470
cm: the fence less the robots' 6 % margin) and not within clear_cm of it, laid as taken before
the generator runs, so the placement rule is still the simulator's but the layout is not its.

`plan.csv` (`tag,x_cm,y_cm`, x east, y north, the beacon at (0, 0), `tag` the payload a robot
reports) drives virtual and real trials alike; `plan.pdf` is the map an operator lays the tags
from, `tags.pdf` the sheet of exactly those tags.
"""

from __future__ import annotations

import csv
import hashlib
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from harvester_common.errors import UserError
from harvester_common.units import CELL_CM, FENCE_CM, STANDARD_CELLS

from host.robot.body import Settings
from host.robot.tags import parse_qr_payload, qr_number, qr_payload

PLAN_RADIUS_CM = FENCE_CM * (1.0 - Settings.fence_margin)  # 470: the fence less the robots' 6 % margin
# Nothing is laid within this of the beacon: its cylinder (8.9 cm), and the ring the robots are
# set down on, 50 cm out (host.field.trial.START_RING_CM), under their 12 cm chassis
# (host.field.world.BODY_RADIUS_CM). Inside that ring a robot's ranger sees the beacon within
# its 30 cm obstacle range, so the robots seldom look at that floor anyway.
CLEAR_CM = 62.0
# The floor `field plan` laid before it took the simulator's arena: within PLAN_RADIUS_CM of the
# beacon, this clear of it. The calibration's benchmark and known answers were drawn on it.
FENCED_CLEAR_CM = 30.0
FLOOR_HALF_CM = STANDARD_CELLS / 2 * CELL_CM  # 500: a tag lies on the 10 m square floor round the beacon
MAX_TAGS = 10_000
COLUMNS = ("tag", "x_cm", "y_cm")


@dataclass(frozen=True)
class PlanTag:
    tag: str  # the payload, T000 …
    x_cm: float
    y_cm: float

    @property
    def tag_id(self) -> int:
        return parse_qr_payload(self.tag)

    @property
    def distance_cm(self) -> float:
        return math.hypot(self.x_cm, self.y_cm)


@dataclass
class Plan:
    tags: list[PlanTag]
    distribution: str = "custom"
    seed: int | None = None
    piles: list[list[int]] | None = None  # indices into tags, known when the plan was made here
    # How it was made (known when made here): the floor (None: the simulator's whole arena; a
    # number: only within that of the beacon), the clearance round the beacon, and how many tags
    # the clearance moved from where the simulator's layout of the same seed has them.
    radius_cm: float | None = None
    clear_cm: float | None = None
    moved: int | None = None
    # The distribution it was made from (distribution_source: name, built in or
    # a file with its SHA-256, grid and piles): known when made here or read from its plan.json.
    source: dict | None = None

    def __len__(self) -> int:
        return len(self.tags)

    def by_tag(self) -> dict[str, PlanTag]:
        return {t.tag: t for t in self.tags}

    def beyond(self, fence_cm: float = FENCE_CM) -> int:
        """How many tags lie farther than fence_cm from the beacon (beyond the robots' fence)."""
        return sum(t.distance_cm > fence_cm for t in self.tags)

    def floor_words(self) -> str:
        """Where the tags were laid, in words."""
        if self.radius_cm is not None:
            return f"within {self.radius_cm:g} cm of the beacon"
        if self.clear_cm is None:
            return "as the plan file has them"
        return f"on the simulator's arena, none within {self.clear_cm:g} cm of the beacon"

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


def distribution_source(argument: str, dist) -> dict:
    """The distribution a plan is made from: a built-in name, or a file with its SHA-256; its
    definition either way (what sim.worlds.distribution_from_dict reads)."""
    from sim.worlds import BUILTIN  # heavy (numba): imported when a plan is made

    builtin = argument in BUILTIN
    source = {"name": dist.name, "builtin": builtin, "file": None, "sha256": None,
              "grid": [int(dist.width), int(dist.height)], "piles": [[int(s), int(c)] for s, c in dist.piles]}
    if not builtin:
        path = Path(argument)
        source["file"] = str(path)
        try:
            source["sha256"] = hashlib.sha256(path.read_bytes()).hexdigest()
        except OSError as exc:
            raise UserError(f"{path}: cannot read the distribution file ({exc.strerror or exc})") from None
    return source


def make_plan(distribution: str, seed: int, radius_cm: float | None = None, clear_cm: float = CLEAR_CM) -> Plan:
    """The tags of a distribution, placed by the simulator's own generator from seed: on the
    simulator's whole arena (radius_cm None, the default), or only within radius_cm of the beacon."""
    from sim.worlds import get_distribution  # heavy (numba): imported when a plan is made, not when one is read

    dist = get_distribution(distribution)
    if not (math.isfinite(clear_cm) and 0 < clear_cm):
        raise UserError(f"the beacon's clearance must be a positive number of cm, got {clear_cm:g}")
    plan = _arena_plan(dist, int(seed), clear_cm) if radius_cm is None else \
        _disc_plan(dist, int(seed), radius_cm, clear_cm)
    plan.source = distribution_source(str(distribution), dist)
    return plan


def fenced_plan(distribution: str, seed: int) -> Plan:
    """The older floor within the fence (PLAN_RADIUS_CM, FENCED_CLEAR_CM): the plans `field plan
    --radius-cm 470 --clear-cm 30` makes, and made by default before; the calibration's."""
    return make_plan(distribution, seed, radius_cm=PLAN_RADIUS_CM, clear_cm=FENCED_CLEAR_CM)


def _check_tags(dist) -> None:
    if dist.resources > MAX_TAGS:
        raise UserError(f"{dist.name}: {dist.resources} tags is more than a plan holds ({MAX_TAGS})")


def _placement(sizes, seed: int):
    """The pile shapes' offsets and the generator's state from seed: what place_resources runs on."""
    from sim import rng as simrng  # heavy (numba): imported when a plan is made
    from sim.worlds import pile_offsets

    off_x, off_y = pile_offsets(int(sizes.max()))
    return off_x, off_y, simrng.seed_words(np.random.SeedSequence(seed))


def _place_piles(grid, nx, ny, sizes, seed: int, failure: str):
    """Every pile by the simulator's rule, one at a time on grid (so which cells make each pile is
    known); UserError(failure) when one does not fit. Returns the piles' cells and the placement
    (offsets, the generator's state run on), for a pile placed afresh later."""
    placement = _placement(sizes, seed)
    piles = []
    for size in sizes:
        cells = _placed_pile(grid, nx, ny, int(size), *placement)
        if cells is None:
            raise UserError(failure)
        piles.append(cells)
    return piles, placement


def _placed_pile(grid, nx, ny, size, off_x, off_y, state) -> list[tuple[int, int]] | None:
    """One pile placed by the simulator's rule (sim.worlds.place_resources) on grid, continuing the
    generator's state; its cells (None: no room). The generator's state runs on from call to
    call, so piles placed one at a time lie where a single call puts them."""
    before = grid == 1
    from sim.worlds import place_resources  # heavy (numba): imported when a plan is made

    if place_resources(grid, nx, ny, np.array([size], dtype=np.int64), off_x, off_y, state) < 0:
        return None
    return [(int(i), int(j)) for i, j in np.argwhere((grid == 1) & ~before)]


def _distances_cm(dist, cells) -> np.ndarray:
    nx, ny = dist.nest
    c = np.asarray(cells, dtype=np.float64).reshape(-1, 2)
    return np.hypot(c[:, 0] - nx, c[:, 1] - ny) * CELL_CM


def _arena_plan(dist, seed: int, clear_cm: float) -> Plan:
    """The simulator's layout of this seed (sim.worlds.make_layout: the same generator, the same
    cells), except that a pile with a cell within clear_cm of the beacon (which the simulator does
    not have) is slid straight out, away from the beacon, until it is clear of it and touches
    nothing — the least change to the layout, keeping the pile's shape and the simulator's rule
    that piles never touch."""
    nx, ny = dist.nest
    reach = max(nx, dist.width - 1 - nx, ny, dist.height - 1 - ny) * CELL_CM
    if reach > FLOOR_HALF_CM:
        raise UserError(f"{dist.name}: its {dist.width}×{dist.height}-cell grid is larger than the "
                        f"{2 * FLOOR_HALF_CM / 100:g} m floor of a trial; lay it within the fence with --radius-cm "
                        f"{PLAN_RADIUS_CM:g}")
    _check_tags(dist)
    grid = np.zeros((dist.width, dist.height), dtype=np.uint8)
    sizes = dist.pile_sizes()
    piles, placement = _place_piles(grid, nx, ny, sizes, seed,
                                    f"{dist.name}: could not place every pile without overlap; make the piles fewer")
    # That is make_layout(dist, seed). Now the piles in the beacon's clearance, largest first.
    near = [k for k, cells in enumerate(piles) if (_distances_cm(dist, cells) < clear_cm).any()]
    xs, ys = np.mgrid[0:dist.width, 0:dist.height]
    clearance = np.hypot(xs - nx, ys - ny) * CELL_CM < clear_cm
    for k in near:
        for i, j in piles[k]:
            grid[i, j] = 0
    grid[clearance] = 2  # taken: no resource goes there
    for k in near:
        cells = _slid_out(grid, nx, ny, piles[k])
        if cells is None:  # (no room on its line: placed afresh, by the simulator's generator)
            cells = _placed_pile(grid, nx, ny, len(piles[k]), *placement)
        if cells is None:
            raise UserError(f"{dist.name}: could not place every pile clear of the beacon ({clear_cm:g} cm) "
                            "without touching; make the piles fewer or smaller")
        for i, j in cells:
            grid[i, j] = 1
        piles[k] = cells
    plan = _plan_of(dist, seed, piles)
    plan.clear_cm, plan.moved = float(clear_cm), sum(len(piles[k]) for k in near)
    return plan


def _slid_out(grid, nx, ny, cells) -> list[tuple[int, int]] | None:
    """The pile's cells shifted along the line from the nest through its centre, by the fewest
    cells that put it where place_resources could have put it: on the grid, on free cells, and
    (a pile of more than one) with a free cell between it and anything taken. None: no room."""
    width, height = grid.shape
    c = np.asarray(cells, dtype=np.int64)
    u = c.mean(axis=0) - (nx, ny)
    u = u / max(float(np.hypot(*u)), 1e-9)
    margin = 1 if len(cells) > 1 else 0
    for step in range(1, width + height):
        moved = c + np.round(step * u).astype(np.int64)
        if (moved < 0).any() or (moved[:, 0] >= width).any() or (moved[:, 1] >= height).any():
            return None
        lo = np.maximum(moved - margin, 0)
        hi = moved + margin + 1
        if all(not grid[a:b, e:f].any() for (a, e), (b, f) in zip(lo, hi)):
            return [(int(i), int(j)) for i, j in moved]
    return None


def _disc_plan(dist, seed: int, radius_cm: float, clear_cm: float) -> Plan:
    """Only the cells within radius_cm of the beacon and not within clear_cm of it, laid as taken
    before the generator runs, so the placement rule itself is the simulator's."""
    if not (math.isfinite(radius_cm) and clear_cm < radius_cm <= FENCE_CM):
        raise UserError(f"the plan's radius must lie between the beacon's clearance ({clear_cm:g} cm) and the "
                        f"fence ({FENCE_CM:g} cm), got {radius_cm:g} cm")
    nx, ny = dist.nest
    xs, ys = np.mgrid[0:dist.width, 0:dist.height]
    r = np.hypot(xs - nx, ys - ny) * CELL_CM
    floor = (r <= radius_cm) & (r >= clear_cm)
    if dist.resources > 0.5 * floor.sum():
        raise UserError(f"{dist.name}: {dist.resources} resources do not fit on the {int(floor.sum())} cells "
                        f"within {radius_cm:g} cm of the beacon")
    _check_tags(dist)
    grid = np.where(floor, 0, 2).astype(np.uint8)  # 2: off the robots' floor, taken before placement
    sizes = dist.pile_sizes()
    piles, _ = _place_piles(grid, nx, ny, sizes, seed,
                            f"{dist.name}: could not place every pile within {radius_cm:g} cm of the beacon "
                            "without touching; make the piles fewer or smaller")
    plan = _plan_of(dist, seed, piles)
    plan.radius_cm, plan.clear_cm = float(radius_cm), float(clear_cm)
    return plan


def _plan_of(dist, seed: int, piles: list[list[tuple[int, int]]]) -> Plan:
    """Tags numbered pile by pile (in placement order), in a pile row by row, south to north, west
    to east; x east and y north of the beacon, which stands on the nest's cell."""
    nx, ny = dist.nest
    tags, groups = [], []
    for cells in piles:
        cells = sorted(cells, key=lambda c: (c[1], c[0]))
        groups.append(list(range(len(tags), len(tags) + len(cells))))
        for i, j in cells:
            tags.append(PlanTag(qr_payload(len(tags)), float((i - nx) * CELL_CM), float((j - ny) * CELL_CM)))
    return Plan(tags, dist.name, seed, groups)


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
        if not (math.isfinite(x) and math.isfinite(y) and abs(x) <= FLOOR_HALF_CM and abs(y) <= FLOOR_HALF_CM):
            raise UserError(f"{path}:{line}: tag {tag} at ({row[1]}, {row[2]}) cm is off the floor: the "
                            f"{2 * FLOOR_HALF_CM / 100:g} m square round the beacon (the simulator's arena)")
        seen.add(tag)
        tags.append(PlanTag(tag, x, y))
        if len(tags) > MAX_TAGS:
            raise UserError(f"{path}: more than {MAX_TAGS} tags")
    if not tags:
        raise UserError(f"{path}: the plan has no tags")
    return Plan(tags)


def plan_piles(plan: Plan) -> list[list[PlanTag]]:
    """The plan's tags grouped into piles, largest first: as placed when the plan was made here,
    else as tags on touching 8 cm cells (a single tag may lie against a pile, as in the simulator)."""
    from scipy import ndimage  # heavy: scipy, for a plan read without its piles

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


def plan_tags(path: Path) -> list[tuple[str, float, float]]:
    """A plan.csv's tags as (name, x m, y m): the floor's tags in the nest's frame."""
    return plan_tags_of(load_plan(path))


def plan_tags_of(plan: Plan) -> list[tuple[str, float, float]]:
    """A Plan's tags as (name, x m, y m)."""
    return [(t.tag, t.x_cm / 100.0, t.y_cm / 100.0) for t in plan.tags]
