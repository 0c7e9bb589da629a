"""Arenas and resource distributions (spec §1), built-in and from a file, and their layouts.

A distribution is a grid size plus a list of pile sizes; its layout (where the piles lie) is
drawn afresh from a seed for every evaluation by place_resources, compiled with numba.
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit

from harvester_common.bounds import MAX_GRID_CELLS
from harvester_common.errors import UserError
from harvester_common.units import CELL_CM, STANDARD_CELLS  # noqa: F401 (CELL_CM: sim.worlds.CELL_CM for the engine)

from . import rng
from .header import check_name


@dataclass(frozen=True)
class Distribution:
    name: str
    width: int
    height: int
    piles: tuple[tuple[int, int], ...]  # (pile size, how many such piles)

    @property
    def nest(self) -> tuple[int, int]:
        return (self.width // 2, self.height // 2)

    @property
    def resources(self) -> int:
        return sum(size * count for size, count in self.piles)

    def pile_sizes(self) -> np.ndarray:
        """Every pile's size, largest first (large piles are placed first: they fit best)."""
        sizes = [size for size, count in self.piles for _ in range(count)]
        return np.array(sorted(sizes, reverse=True), dtype=np.int64)

    def describe(self) -> str:
        parts = ", ".join(f"{count}×{size}" for size, count in self.piles)
        return f"{self.name}: {self.width}×{self.height} cells, {self.resources} resources ({parts})"


STANDARD = STANDARD_CELLS  # cells a side: 10 m at 8 cm a cell
LARGE = 1323

BUILTIN: dict[str, Distribution] = {
    "clustered": Distribution("clustered", STANDARD, STANDARD, ((64, 4),)),
    "powerlaw": Distribution("powerlaw", STANDARD, STANDARD, ((64, 1), (16, 4), (4, 16), (1, 64))),
    "random": Distribution("random", STANDARD, STANDARD, ((1, 256),)),
    "large": Distribution("large", LARGE, LARGE, ((4096, 1), (1024, 4), (256, 16), (64, 64),
                                                   (16, 256), (4, 1024), (1, 4096))),
}


def get_distribution(name_or_path: str) -> Distribution:
    """A built-in distribution by name, or one described in a TOML or JSON file."""
    if name_or_path in BUILTIN:
        return BUILTIN[name_or_path]
    path = Path(name_or_path)
    if path.suffix.lower() in (".toml", ".json") or path.exists():
        return load_distribution(path)
    raise UserError(f"unknown distribution {name_or_path!r}: use one of "
                    f"{', '.join(BUILTIN)} or a .toml/.json file")


def load_distribution(path: Path) -> Distribution:
    """Reads a custom distribution, e.g. (TOML)

        name = "two-piles"
        grid = [125, 125]            # or: width = 125, height = 125
        piles = [ {size = 100, count = 2}, {size = 1, count = 56} ]   # or [[100, 2], [1, 56]]
    """
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise UserError(f"{path}: no such distribution file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: cannot read: {exc}") from None
    try:
        data = json.loads(text) if path.suffix.lower() == ".json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError, RecursionError) as exc:
        raise UserError(f"{path}: not valid {path.suffix.lstrip('.').upper() or 'TOML'}: {exc}") from None
    if not isinstance(data, dict):
        raise UserError(f"{path}: the top level must be a table/object")
    return distribution_from_dict(data, source=str(path))


def _positive_int(value, field: str, source: str, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise UserError(f"{source}: field '{field}' must be an integer ≥ {minimum}, got {value!r}")
    return value


def distribution_from_dict(data: dict, source: str = "distribution") -> Distribution:
    known = {"name", "grid", "width", "height", "piles"}
    unknown = set(data) - known
    if unknown:
        raise UserError(f"{source}: unknown field(s) {', '.join(sorted(unknown))}; "
                        f"expected {', '.join(sorted(known))}")
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str):
        raise UserError(f"{source}: field 'name' must be a string")
    try:  # the name goes into strategy files and the firmware's header
        check_name(name, "field 'name'")
    except ValueError as exc:
        raise UserError(f"{source}: {exc}") from None
    if "grid" in data:
        grid = data["grid"]
        if not (isinstance(grid, list) and len(grid) == 2):
            raise UserError(f"{source}: field 'grid' must be [width, height]")
        width = _positive_int(grid[0], "grid[0]", source, 3)
        height = _positive_int(grid[1], "grid[1]", source, 3)
    elif "width" in data and "height" in data:
        width = _positive_int(data["width"], "width", source, 3)
        height = _positive_int(data["height"], "height", source, 3)
    else:
        raise UserError(f"{source}: missing field 'grid' (or 'width' and 'height')")
    if width > 20000 or height > 20000 or width * height > MAX_GRID_CELLS:
        raise UserError(f"{source}: field 'grid' is too large (at most 20000 cells a side and "
                        f"{MAX_GRID_CELLS} cells in all: 4096 × 4096)")
    raw = data.get("piles")
    if not isinstance(raw, list) or not raw:
        raise UserError(f"{source}: missing field 'piles': a non-empty list of {{size, count}}")
    piles = []
    for i, item in enumerate(raw):
        where = f"piles[{i}]"
        if isinstance(item, dict):
            extra = set(item) - {"size", "count"}
            if extra:
                raise UserError(f"{source}: {where}: unknown field(s) {', '.join(sorted(extra))}")
            if "size" not in item:
                raise UserError(f"{source}: {where}: missing field 'size'")
            size, count = item["size"], item.get("count", 1)
        elif isinstance(item, list) and len(item) == 2:
            size, count = item
        else:
            raise UserError(f"{source}: {where} must be {{size = S, count = N}} or [S, N]")
        piles.append((_positive_int(size, f"{where}.size", source),
                      _positive_int(count, f"{where}.count", source)))
    dist = Distribution(name, width, height, tuple(piles))
    check_fits(dist, source)
    return dist


def pile_radius(size: int) -> float:
    return math.sqrt(size / math.pi)


def check_fits(dist: Distribution, source: str) -> None:
    """Refuses a distribution whose piles (with a cell of margin) would fill too much of the grid."""
    largest = max(size for size, _ in dist.piles)
    span = 2 * math.ceil(pile_radius(largest) + 1) + 1
    if span > min(dist.width, dist.height):
        raise UserError(f"{source}: field 'piles': a pile of {largest} does not fit in a "
                        f"{dist.width}×{dist.height} grid")
    need = sum(count * (size if size == 1 else (math.sqrt(size) + 2) ** 2) for size, count in dist.piles)
    if need > 0.6 * dist.width * dist.height:
        raise UserError(f"{source}: field 'piles': {dist.resources} resources in piles are too "
                        f"dense for a {dist.width}×{dist.height} grid")


_OFFSETS_CACHE: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def pile_offsets(max_size: int) -> tuple[np.ndarray, np.ndarray]:
    """Cell offsets sorted by distance from a pile's centre (ties by angle): the first n make
    the compact, round pile of n resources. The centre is a cell corner, so 4 make a 2×2
    square and 16 a 4×4 one rather than a lopsided cross."""
    if max_size not in _OFFSETS_CACHE:
        r = int(math.ceil(pile_radius(max_size))) + 2
        ys, xs = np.mgrid[-r:r + 1, -r:r + 1]
        xs, ys = xs.ravel(), ys.ravel()
        fx, fy = xs - 0.5, ys - 0.5
        order = np.lexsort((np.arctan2(fy, fx), np.round(fx * fx + fy * fy, 9)))[:max_size]
        _OFFSETS_CACHE[max_size] = (xs[order].astype(np.int64), ys[order].astype(np.int64))
    return _OFFSETS_CACHE[max_size]


PLACE_ATTEMPTS = 10000  # per pile, before the layout is declared impossible


@njit(cache=True)
def place_resources(grid, nest_x, nest_y, pile_sizes, off_x, off_y, state):
    """Fills grid (zeros, shape (width, height)) with piles placed at random; returns the number
    of resources placed, or −1 if a pile found no room.

    Piles larger than one cell keep a free cell between them and any other resource, so piles
    never touch; single resources only need a free cell. No resource lies on the nest.
    """
    width, height = grid.shape
    placed = 0
    for p in range(pile_sizes.shape[0]):
        n = pile_sizes[p]
        # the pile's extent, to draw centres that keep it inside the grid
        ext = 0
        for k in range(n):
            ext = max(ext, abs(off_x[k]), abs(off_y[k]))
        margin = 1 if n > 1 else 0
        lo = ext
        hi_x = width - 1 - ext
        hi_y = height - 1 - ext
        ok = False
        for _ in range(PLACE_ATTEMPTS):
            cx = lo + rng.below(state, hi_x - lo + 1)
            cy = lo + rng.below(state, hi_y - lo + 1)
            ok = True
            for k in range(n):
                x = cx + off_x[k]
                y = cy + off_y[k]
                if x == nest_x and y == nest_y:
                    ok = False
                    break
                for dx in range(-margin, margin + 1):
                    for dy in range(-margin, margin + 1):
                        xx = x + dx
                        yy = y + dy
                        if 0 <= xx < width and 0 <= yy < height and grid[xx, yy] != 0:
                            ok = False
                if not ok:
                    break
            if ok:
                for k in range(n):
                    grid[cx + off_x[k], cy + off_y[k]] = 1
                placed += n
                break
        if not ok:
            return -1
    return placed


def make_layout(dist: Distribution, seed: np.random.SeedSequence | int) -> np.ndarray:
    """A (width, height) uint8 grid with the distribution's resources placed from seed."""
    seq = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    grid = np.zeros((dist.width, dist.height), dtype=np.uint8)
    sizes = dist.pile_sizes()
    off_x, off_y = pile_offsets(int(sizes.max()))
    nx, ny = dist.nest
    if place_resources(grid, nx, ny, sizes, off_x, off_y, rng.seed_words(seq)) < 0:
        raise UserError(f"{dist.name}: could not place every pile without overlap; "
                        "make the grid larger or the piles fewer")
    return grid
