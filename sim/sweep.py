"""Parameter sweeps: a grid or a random sample over CPFA parameters and world settings.

A sweep is planned before anything runs: a list of points (every setting's value at that
point) written to DIR/plan.json, each point measured for `runs` hours. Run i of every point uses
the layout and behaviour streams spawned from the root seed by (evaluate, layout|behaviour, i),
as `evaluate` and `compare` do, so points differ only by their settings (common random
numbers: differences between points are paired). A random sample draws its points from the
root seed's own stream, so the plan itself is seeded too.

A finished point is written atomically to DIR/points/NNNNN.json; `--resume` skips finished
points and measures the rest, so an interrupted sweep ends with the same table as an
uninterrupted one. The table, DIR/runs.csv (and DIR/runs.parquet when pyarrow is installed), has
one row per planned run and a column per setting (every CPFA parameter and every world
setting, swept or not), the strategy hash, the seeds and every statistic.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from harvester_common.bounds import MAX_SWEEP_POINTS, check_work
from harvester_common.errors import UserError
from harvester_common.params import BY_NAME, NAMES, parameter_hash

from . import __version__
from .options import GA_DEFAULTS, add_executor_options, strategy_defaults
from .resume import read_saved

# The engine and the seeds (numba) are imported in the functions that use them: the command's
# parser is built without them (harvester --help).
if TYPE_CHECKING:
    from .engine import WorldConfig

PLAN_FORMAT = 1
# The seed path of a random sample's draws (the evaluate keys use (3, 1|2, run)).
KEY_SWEEP_SAMPLE = (3, 7)
WORLD_SETTINGS = ("distribution", "robots", "error", "information", "ticks", "neighbour_detection",
                  "field_effects", "field_reading")
SETTINGS = WORLD_SETTINGS + NAMES
INTEGER_SETTINGS = {"robots", "ticks"}
NAMED_SETTINGS = {"distribution", "error", "information", "field_effects", "field_reading"}
# Settings a plan from before they existed lacks: their value there (sim.field_effects: none).
LATER_SETTINGS = {"field_effects": "none", "field_reading": "none"}
CHUNK_RUNS = 25  # runs per submitted job: small enough to spread a point over the workers


@dataclass(frozen=True)
class Axis:
    """One --set: a setting and its values (grid), or its range (random sample)."""
    name: str
    values: tuple  # the grid's values, in order
    low: float | None = None  # a continuous range a:b (random sample only)
    high: float | None = None

    def to_json(self) -> dict:
        return {"name": self.name, "values": list(self.values), "low": self.low, "high": self.high}


def _number(text: str, name: str):
    try:
        v = float(text)
    except ValueError:
        raise UserError(f"--set {name}: {text!r} is not a number") from None
    if not math.isfinite(v):
        raise UserError(f"--set {name}: {text!r} is not a finite number")
    if name in INTEGER_SETTINGS:
        if v != int(v):
            raise UserError(f"--set {name}: {text!r} is not a whole number")
        return int(v)
    return v


def _check_value(name: str, v):
    if name in BY_NAME:
        p = BY_NAME[name]
        if not p.lower <= v <= p.upper:
            upper = "∞" if math.isinf(p.upper) else f"{p.upper:g}"
            raise UserError(f"--set {name}: {v:g} is outside the parameter's bounds [{p.lower:g}, {upper}]")
    elif name == "robots" and not 1 <= v <= 100_000:
        raise UserError(f"--set robots: {v} is outside [1, 100000]")
    elif name == "ticks" and not 1 <= v <= 10_000_000:
        raise UserError(f"--set ticks: {v} is outside [1, 10000000]")
    elif name == "neighbour_detection" and not 0 <= v <= 1:
        raise UserError(f"--set neighbour_detection: {v:g} is outside [0, 1]")
    elif name == "information" and v not in ("on", "off"):
        raise UserError(f"--set information: {v!r} is neither on nor off")
    elif name == "field_effects":  # a+b: commas separate the values
        from .field_effects import effects_text, parse_effects

        return effects_text(parse_effects(v))
    elif name == "field_reading" and v != "none":
        from .field_effects import field_reading

        field_reading(v)
    return v


def parse_axis(text: str, sample: bool = False) -> Axis:
    """NAME=a:b:n (n values from a to b), NAME=a,b,c (a list), NAME=a (one value) or, for a
    random sample, NAME=a:b (a uniform range)."""
    name, sep, spec = text.partition("=")
    name = name.strip().replace("-", "_")
    if not sep:
        raise UserError(f"--set {text!r}: expected NAME=VALUES, e.g. probability_return_to_nest=0:0.2:5")
    if name not in SETTINGS:
        raise UserError(f"--set {name}: unknown setting; use a CPFA parameter ({', '.join(NAMES)}) "
                        f"or a world setting ({', '.join(WORLD_SETTINGS)})")
    spec = spec.strip()
    if not spec:
        raise UserError(f"--set {name}: empty range (no values given)")
    if ":" in spec:
        if name in NAMED_SETTINGS:
            raise UserError(f"--set {name}: a range a:b:n needs a numeric setting; list names with commas")
        parts = spec.split(":")
        if len(parts) == 2 and sample:
            low, high = (_number(x, name) for x in parts)
            if low > high:
                raise UserError(f"--set {name}: empty range {spec} (the start is above the end)")
            _check_value(name, low), _check_value(name, high)
            return Axis(name, (), float(low), float(high))
        if len(parts) != 3:
            raise UserError(f"--set {name}: a range is start:stop:count, e.g. 0:0.2:5"
                            + (" (or start:stop for --sample)" if sample else ""))
        low, high = (_number(x, name) for x in parts[:2])
        try:
            n = int(parts[2])
        except ValueError:
            raise UserError(f"--set {name}: the count {parts[2]!r} is not a whole number") from None
        if n < 1:
            raise UserError(f"--set {name}: empty range {spec} (count {n})")
        if n > MAX_SWEEP_POINTS:
            raise UserError(f"--set {name}: {n} values, more than a sweep holds ({MAX_SWEEP_POINTS})")
        if low > high:
            raise UserError(f"--set {name}: empty range {spec} (the start is above the end)")
        values = np.linspace(low, high, n).tolist() if n > 1 else [low]
        if name in INTEGER_SETTINGS:
            if any(v != round(v) for v in values):
                raise UserError(f"--set {name}: {spec} does not give whole numbers")
            values = [int(round(v)) for v in values]
        else:
            values = [float(v) for v in values]
    else:
        items = [x.strip() for x in spec.split(",")]
        if not all(items):
            raise UserError(f"--set {name}: empty value in {spec!r}")
        values = items if name in NAMED_SETTINGS else [_number(x, name) for x in items]
    if len(set(values)) != len(values):
        raise UserError(f"--set {name}: a value is given twice in {spec!r}")
    values = [_check_value(name, v) for v in values]
    if len(set(values)) != len(values):
        raise UserError(f"--set {name}: a value is given twice in {spec!r}")
    return Axis(name, tuple(values))


@dataclass
class Plan:
    base_label: str
    base_parameters: dict  # the base strategy's parameters; the sweep's settings replace some
    fixed: dict  # world settings not swept: distribution, robots, error, information, ticks, nd
    axes: list[Axis]
    runs: int
    seed: int
    sample: int | None  # None: the full grid; N: N points drawn at random
    points: list[dict] = field(default_factory=list)  # each: the swept settings' values

    def to_json(self) -> dict:
        return {"format": PLAN_FORMAT, "harvester_version": __version__, "base": self.base_label,
                "base_parameters": self.base_parameters, "fixed": self.fixed,
                "axes": [a.to_json() for a in self.axes], "runs": self.runs, "seed": self.seed,
                "sample": self.sample, "points": self.points}

    @classmethod
    def from_json(cls, data: dict) -> "Plan":
        if data.get("format") != PLAN_FORMAT:
            raise UserError(f"sweep plan format {data.get('format')!r} is not {PLAN_FORMAT}")
        axes = [Axis(a["name"], tuple(a["values"]), a["low"], a["high"]) for a in data["axes"]]
        return cls(data["base"], data["base_parameters"], data["fixed"], axes, int(data["runs"]),
                   int(data["seed"]), data["sample"], data["points"])

    def settings(self, i: int) -> dict:
        """Every setting at point i: the base parameters and fixed world, then the swept values."""
        return {**self.fixed, **self.base_parameters, **self.points[i]}

    def swept(self) -> list[str]:
        """The settings that take more than one value in the plan, in --set order."""
        return [a.name for a in self.axes if len({json.dumps(p[a.name]) for p in self.points}) > 1]


def make_plan(base, axes: list[Axis], fixed: dict, runs: int, seed: int, sample: int | None) -> Plan:
    """base: (label, strategy). The grid is every combination of the axes' values, the first
    axis varying slowest; a sample draws `sample` points from the seed's own stream."""
    label, strategy = base
    names = [a.name for a in axes]
    if len(set(names)) != len(names):
        raise UserError("--set: a setting is given twice")
    if runs < 1:
        raise UserError("--runs must be at least 1")
    reading = "field_reading" in names or fixed.get("field_reading", "none") != "none"
    if reading and ({"error", "field_effects", "neighbour_detection"} & set(names)):
        raise UserError("--set field_reading sets the error model and the field effects: sweep it without "
                        "error, neighbour_detection or field_effects")
    plan = Plan(label, {n: float(v) for n, v in zip(NAMES, strategy.vector)},
                {k: v for k, v in fixed.items() if k not in names}, list(axes), runs, seed, sample)
    if sample is None:
        if any(a.low is not None for a in axes):
            raise UserError("a range start:stop without a count needs --sample N")
        size = math.prod(len(a.values) for a in axes)  # counted before the grid is built
        if size > MAX_SWEEP_POINTS:
            raise UserError(f"the grid has {size} points, more than a sweep holds ({MAX_SWEEP_POINTS}): "
                            "use --sample N or fewer values")
        grid = [{}]
        for a in axes:
            grid = [{**g, a.name: v} for g in grid for v in a.values]
        plan.points = grid
    else:
        if not 1 <= sample <= MAX_SWEEP_POINTS:
            raise UserError(f"--sample must be 1…{MAX_SWEEP_POINTS}")
        from .rng import seeds  # heavy (numba): imported when the command runs

        g = np.random.Generator(np.random.PCG64(seeds(seed, *KEY_SWEEP_SAMPLE)))
        points = []
        for _ in range(sample):
            p = {}
            for a in axes:
                if a.low is not None:
                    if a.name in INTEGER_SETTINGS:
                        p[a.name] = int(g.integers(int(a.low), int(a.high), endpoint=True))
                    else:
                        p[a.name] = float(g.uniform(a.low, a.high))
                else:
                    p[a.name] = a.values[int(g.integers(0, len(a.values)))]
            points.append(p)
        plan.points = points
    work = 0
    for i in range(len(plan.points)):  # refuses a bad world (a file, a size) before anything runs
        world = world_of(plan.settings(i))
        work += runs * world.robots * world.ticks
    check_work(f"the sweep ({len(plan.points)} points × {runs} runs)", work)
    return plan


def world_of(settings: dict) -> WorldConfig:
    from .engine import Switches, WorldConfig  # heavy (numba): imported when the command runs
    from .errormodel import get_error_model
    from .worlds import get_distribution

    from .field_effects import field_reading, make_field_effects

    info = settings["information"]
    switches = Switches() if info == "on" else Switches.information_off()
    reading = settings.get("field_reading", "none")
    if reading != "none":  # the reading's own error model and every effect
        effects, error = field_reading(reading)
    else:
        effects = make_field_effects(settings.get("field_effects", "none"), settings.get("field_preset"))
        error = get_error_model(settings["error"], settings.get("neighbour_detection"))
    return WorldConfig(get_distribution(settings["distribution"]), int(settings["robots"]), error,
                       switches, int(settings["ticks"]), field_effects=effects)


def vector_of(settings: dict) -> np.ndarray:
    return np.array([float(settings[n]) for n in NAMES])


# -- running -------------------------------------------------------------------------------

def _point_path(out: Path, i: int) -> Path:
    return Path(out) / "points" / f"{i:05d}.json"


def _read_point(out: Path, i: int, runs: int):
    """A finished point's (counts, stats), or None if it is missing or unreadable (redo it)."""
    try:
        data = json.loads(_point_path(out, i).read_text())
        counts = np.array(data["counts"], dtype=np.int64)
        stats = np.array(data["stats"], dtype=np.int64)
    except (FileNotFoundError, json.JSONDecodeError, KeyError, TypeError, ValueError):
        return None
    if counts.shape != (runs,) or stats.shape[0] != runs:
        return None
    return counts, stats


def _later_settings(saved):
    """A saved plan with the settings added since it was written, at their value then."""
    if isinstance(saved, dict) and isinstance(saved.get("fixed"), dict):
        swept = {a.get("name") for a in saved.get("axes", []) if isinstance(a, dict)}
        saved = {**saved, "fixed": {**{k: v for k, v in LATER_SETTINGS.items() if k not in swept}, **saved["fixed"]}}
    return saved


def _jobs(plan: Plan, i: int):
    from .engine import KEY_BEHAVIOUR, KEY_EVALUATE, KEY_LAYOUT, make_batch, seeds  # heavy (numba)

    settings = plan.settings(i)
    world = world_of(settings)
    vector = vector_of(settings)
    layout = [seeds(plan.seed, KEY_EVALUATE, KEY_LAYOUT, r) for r in range(plan.runs)]
    behaviour = [seeds(plan.seed, KEY_EVALUATE, KEY_BEHAVIOUR, r) for r in range(plan.runs)]
    batch = make_batch(np.tile(vector, (plan.runs, 1)), layout, behaviour)
    return world, batch


def run(plan: Plan, out: Path, executor=None, resume: bool = False, force: bool = False,
        stop_after: int | None = None, progress=None) -> Path | None:
    """Measures every unfinished point of the plan in `out`, then writes the table and the
    figure. stop_after: return after that many points of this call (used to test resuming).
    Returns the CSV's path, or None when stopped early."""
    from harvester_common.storage import write_json_atomic

    from .engine import run_chunk  # heavy (numba): imported when the command runs

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UserError(f"{out} exists and is not a folder")
    plan_path = out / "plan.json"
    if resume:
        saved = read_saved(out, "plan.json")
        if _later_settings(saved) != json.loads(json.dumps(plan.to_json())):
            raise UserError(f"{out}: the options give another plan than the sweep's own; resume with "
                            "the same options (or only --out and --resume)")
    else:
        if out.exists() and any(out.iterdir()) and not force:
            raise UserError(f"{out} is not empty: use --resume to continue its sweep or --force to start over")
        if out.exists() and force:
            for name in ("plan.json", "runs.csv", "runs.parquet", "sweep.png"):
                (out / name).unlink(missing_ok=True)
            for p in (out / "points").glob("*.json") if (out / "points").is_dir() else []:
                p.unlink()
        write_json_atomic(plan_path, plan.to_json())
    pending = [i for i in range(len(plan.points)) if _read_point(out, i, plan.runs) is None]
    if progress:
        progress((len(plan.points) - len(pending)) * plan.runs)
    if stop_after is not None:
        pending = pending[:stop_after]
    submitted = []
    for i in pending:
        world, batch = _jobs(plan, i)
        bounds = list(range(0, plan.runs, CHUNK_RUNS)) + [plan.runs]
        if executor is None:
            submitted.append((i, [(a, b, None) for a, b in zip(bounds[:-1], bounds[1:])], world, batch))
        else:
            submitted.append((i, [(a, b, executor.submit(run_chunk, world, batch.chunk(a, b)))
                                  for a, b in zip(bounds[:-1], bounds[1:])], world, batch))
    from .kernel import N_STATS

    for i, parts, world, batch in submitted:
        counts = np.zeros(plan.runs, dtype=np.int64)
        stats = np.zeros((plan.runs, N_STATS), dtype=np.int64)
        for a, b, fut in parts:
            c, s = fut.result() if fut is not None else run_chunk(world, batch.chunk(a, b))
            counts[a:b], stats[a:b] = c, s
            if progress:
                progress(b - a)
        write_json_atomic(_point_path(out, i), {"point": i, "counts": counts.tolist(), "stats": stats.tolist()})
    if stop_after is not None and any(_read_point(out, i, plan.runs) is None for i in range(len(plan.points))):
        return None
    header, rows = table(plan, out)
    write_table(out, header, rows)
    plot(plan, header, rows, out / "sweep.png")
    return out / "runs.csv"


def table(plan: Plan, out: Path) -> tuple[list[str], list[list]]:
    """One row per planned run, in plan order: point, run, seed, base strategy and hash, every
    setting, then every statistic and collected per robot."""
    from .kernel import STAT_NAMES

    header = ["point", "run", "seed", "strategy", "strategy_hash", *WORLD_SETTINGS, *NAMES,
              *STAT_NAMES, "per_robot"]
    rows = []
    for i in range(len(plan.points)):
        got = _read_point(out, i, plan.runs)
        if got is None:
            raise UserError(f"{_point_path(out, i)}: missing or damaged; run the sweep again with --resume")
        counts, stats = got
        s = plan.settings(i)
        world = world_of(s)
        vector = vector_of(s)
        fixed = [world.distribution.name, world.robots, world.error.name, world.switches.information,
                 world.ticks, world.error.neighbour_detection, world.field_effects.text,
                 world.field_effects.reading or "none"]
        h = parameter_hash(vector)
        for r in range(plan.runs):
            rows.append([i, r, plan.seed, plan.base_label, h, *fixed, *vector.tolist(), *stats[r].tolist(),
                         float(counts[r]) / world.robots])
    return header, rows


def write_table(out: Path, header: list[str], rows: list[list]) -> list[Path]:
    """runs.csv always; runs.parquet too when pyarrow is installed. Both written atomically."""
    from harvester_common.storage import write_bytes_atomic, write_text_atomic

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    write_text_atomic(Path(out) / "runs.csv", buf.getvalue())
    written = [Path(out) / "runs.csv"]
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return written
    columns = {name: [r[k] for r in rows] for k, name in enumerate(header)}
    sink = pa.BufferOutputStream()
    pq.write_table(pa.table(columns), sink)
    write_bytes_atomic(Path(out) / "runs.parquet", sink.getvalue().to_pybytes())
    return written + [Path(out) / "runs.parquet"]


def _label(v) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def plot(plan: Plan, header: list[str], rows: list[list], path: Path) -> Path | None:
    """A line (one swept setting) or a heat map (two or more: the first two, averaged over the
    rest) of the mean resources collected; None when nothing is swept."""
    from .pictures import plt, save_figure

    axes = plan.swept()
    if not axes:
        return None
    col = {name: k for k, name in enumerate(header)}
    collected = col["collected"]
    rest = f" (mean over {', '.join(axes[2:])})" if len(axes) > 2 else ""
    values = {a: sorted({r[col[a]] for r in rows}, key=lambda v: (isinstance(v, str), v)) for a in axes[:2]}
    fig, ax = plt.subplots(figsize=(6.6, 4.4))
    title = f"{plan.base_label}: resources collected per hour, {plan.runs} runs a point, seed {plan.seed}"
    many = any(len(values[a]) > 40 for a in axes[:2])
    second_numeric = len(axes) > 1 and all(isinstance(v, (int, float)) for v in values[axes[1]])
    if many and second_numeric and all(isinstance(v, (int, float)) for v in values[axes[0]]):
        # a random sample: every point's mean, coloured by the second setting
        a, b = axes[:2]
        pts = {}
        for r in rows:
            pts.setdefault(r[col["point"]], (r[col[a]], r[col[b]], []))[2].append(r[collected])
        xs, cs, ms = zip(*[(x, c, float(np.mean(m))) for x, c, m in pts.values()])
        sc = ax.scatter(xs, ms, c=cs, cmap="viridis", s=18)
        fig.colorbar(sc, ax=ax, label=b)
        ax.set_xlabel(a)
        ax.set_ylabel("mean collected of the point's runs")
        rest = f" (colour: {b}" + (f"; {', '.join(axes[2:])} vary too)" if len(axes) > 2 else ")")
    elif len(axes) == 1 or many:
        a = axes[0]
        xs = values[a]
        groups = {v: [r[collected] for r in rows if r[col[a]] == v] for v in xs}
        means = np.array([np.mean(groups[v]) for v in xs])
        half = np.array([1.96 * np.std(groups[v], ddof=1) / math.sqrt(len(groups[v])) if len(groups[v]) > 1 else 0
                         for v in xs])
        numeric = all(isinstance(v, (int, float)) for v in xs)
        x = np.array(xs, dtype=float) if numeric else np.arange(len(xs))
        ax.errorbar(x, means, yerr=half, fmt="o-" if len(xs) <= 40 else "o", ms=4, capsize=3, color="tab:red")
        if not numeric:
            ax.set_xticks(x, xs)
        ax.set_xlabel(a)
        ax.set_ylabel("mean collected (±1.96 standard errors)")
        if len(axes) > 1:
            rest = f" (mean over {', '.join(axes[1:])})"
    else:
        a, b = axes[:2]
        xs, ys = values[a], values[b]
        grid = np.full((len(ys), len(xs)), np.nan)
        for i, vy in enumerate(ys):
            for j, vx in enumerate(xs):
                cell = [r[collected] for r in rows if r[col[a]] == vx and r[col[b]] == vy]
                if cell:
                    grid[i, j] = float(np.mean(cell))
        im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
        for i in range(len(ys)):
            for j in range(len(xs)):
                if np.isfinite(grid[i, j]) and len(xs) * len(ys) <= 100:
                    light = im.norm(grid[i, j]) > 0.6  # dark text on viridis' light end
                    ax.text(j, i, f"{grid[i, j]:.0f}", ha="center", va="center", fontsize=7,
                            color="black" if light else "white")
        ax.set_xticks(range(len(xs)), [_label(v) for v in xs], rotation=30, fontsize=8)
        ax.set_yticks(range(len(ys)), [_label(v) for v in ys], fontsize=8)
        ax.set_xlabel(a)
        ax.set_ylabel(b)
        fig.colorbar(im, ax=ax, label="mean collected")
    ax.set_title(title + rest, fontsize=8)
    save_figure(fig, path)
    return path


# -- the command ---------------------------------------------------------------------------

def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sweep", help="a grid or random sample over CPFA parameters and world settings",
        description="Measures a strategy at every point of a grid (or a random sample) of settings, each "
                    "point on the same --runs layouts and seeds, and writes one tidy table (runs.csv, and "
                    "runs.parquet when pyarrow is installed; a row per run, a column per setting and "
                    "statistic), plan.json and a figure (sweep.png) to --out. Settings: the CPFA parameters "
                    f"({', '.join(NAMES)}) and {', '.join(WORLD_SETTINGS)}.",
        epilog="Example: harvester sweep --set probability_return_to_nest=0:0.2:5 --set robots=1,3,6 "
               "--distributions clustered,powerlaw --runs 20 --out runs/sweep")
    p.add_argument("strategy", nargs="?", default="argos-example",
                   help="the base strategy (a strategy.json or a baseline name; default argos-example); "
                        "its world conditions are the defaults of the world settings")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUES", dest="sets",
                   help="a setting and its values: a:b:n (n values from a to b), a,b,c, or a; with --sample "
                        "also a:b (a uniform range). Repeat for more settings")
    p.add_argument("--distributions", help="shorthand for --set distribution=a,b,c (names or .toml/.json files)")
    p.add_argument("--sample", type=int, help="draw this many points at random instead of the full grid")
    p.add_argument("--runs", type=int, default=10, help="hours per point, each on a new layout (default 10)")
    p.add_argument("--seed", type=int, default=1, help="root seed of the layouts, runs and sample (default 1)")
    p.add_argument("--out", type=Path, required=True, help="the sweep's folder")
    p.add_argument("--resume", action="store_true", help="continue the sweep in --out (skips finished points)")
    p.add_argument("--force", action="store_true", help="start over in a non-empty --out")
    add_executor_options(p)
    p.set_defaults(func=cmd_sweep)


def _base_fixed(strategy, information: str | None) -> dict:
    """The world settings a sweep starts from: the base strategy's conditions where it has them."""
    d = {**{k: GA_DEFAULTS[k] for k in ("distribution", "robots", "error")}, **strategy_defaults(strategy)}
    from .kernel import TICKS_PER_HOUR

    own = strategy.conditions.get("information")
    fixed = {"distribution": d["distribution"], "robots": int(d["robots"]), "error": d["error"],
             "information": information or (own if own in ("on", "off") else "on"),
             "ticks": TICKS_PER_HOUR, "neighbour_detection": None,
             "field_effects": d.get("field_effects", "none"), "field_reading": d.get("field_reading", "none")}
    from .field_effects import DEFAULT_PRESET

    if d.get("field_preset") not in (None, DEFAULT_PRESET):  # a strategy evolved with another preset's values
        fixed["field_preset"] = d["field_preset"]
    for name in ("field_effects", "field_reading"):
        fixed[name] = _check_value(name, fixed[name])
    return fixed


def plan_from_args(args) -> Plan:
    from .baselines import resolve_strategy

    sample = args.sample
    axes = [parse_axis(text, sample is not None) for text in args.sets]
    if args.distributions is not None:
        axes.append(parse_axis(f"distribution={args.distributions}"))
    if not axes:
        raise UserError("give at least one --set NAME=VALUES (or --distributions)")
    label, strategy, information = resolve_strategy(args.strategy)
    return make_plan((label, strategy), axes, _base_fixed(strategy, information), args.runs, args.seed, sample)


def cmd_sweep(args) -> int:
    from .executors import open_executor
    from .progress import bar

    if args.resume and args.force:
        raise UserError("--resume and --force contradict each other")
    if args.resume and not args.sets and args.distributions is None:
        plan = read_saved(args.out, "plan.json", Plan.from_json)
    else:
        plan = plan_from_args(args)
    with open_executor(args.workers, args.dask_scheduler, args.dask_local) as executor, \
            bar(len(plan.points) * plan.runs, "sweep") as progress:
        path = run(plan, args.out, executor, resume=args.resume, force=args.force, progress=progress.update)
    figure = Path(args.out) / "sweep.png"
    extra = [p.name for p in (Path(args.out) / "runs.parquet", figure) if p.exists()]
    print(f"{len(plan.points)} points × {plan.runs} runs; wrote {path}"
          + (f" ({', '.join(extra)} beside it)" if extra else ""))
    return 0
