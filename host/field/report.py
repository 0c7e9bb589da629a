"""A trial's record and report, from the nest's database and the field plan — the same for a
virtual trial and for a real run exported from the nest.

What a real run gives: the claims (tag, robot, time), every pose the robots reported (their own
estimates), the pheromones, the events, and the plan. What only a virtual trial adds is the
ground truth: where each robot really was (the fence check, with every crossing of the fence,
host.field.fence) and how far a robot's reported find lay from the tag's planned place.
`harvester trial report` says so in the report.

The simulator's prediction is `evaluate` of the same strategy, distribution and robot count
over the same minutes, with a model it names (`paper`: the `iant` error and none of the field's
effects; a profile's field reading: every field effect and the error model fitted from that
profile's calibration, sim.field_effects), in a world with the fence the trial's robots keep
(500 cm round the nest: they do not go beyond it, so neither do the simulator's), on fresh layouts
(100 hours; an hour of the simulator takes about a millisecond), and on the plan's own layout
(also when the plan has no named distribution). The plan's tags beyond the fence count the same
in both: there, but out of the robots' reach.
"""

from __future__ import annotations

import hashlib
import math
import os
from pathlib import Path

import numpy as np

from harvester_common.storage import write_json_atomic, write_text_atomic
from harvester_common.units import CELL_CM, TICK_S
from host.nest import records as nest_records
from host.nest.export import export_run
from host.plan.layout import FENCE_CM, Plan
from host.plan.origin import describe, sim_distribution
from sim.compare import mean_ci
from sim.errormodel import IANT
from sim.field_effects import FieldEffects, field_reading, readings

from . import faultcost
from .fence import FenceWatch, with_estimates

CURVE_POINTS = 12
# Which clock a time is on: a virtual trial's run clock is its simulated one (the nest's too);
# a real run's is the nest server's, wall time.
CLOCK_WORDS = {"simulated": "the virtual trial's clock", "wall": "the nest's run clock"}
RATIO_HELP = "Why the ratio is not 1"  # the README's section
PREDICTION_KEYS = ("mean", "sd", "runs", "model", "error", "field_effects", "ci95", "range95", "layouts", "fence_cm")
PAPER_MODEL = "paper"  # the prediction's model without the field's effects: the `iant` error


def prediction_model(name: str, without: tuple[str, ...] = ()):
    """(the model's name, the world's field effects, its error model) for a prediction: `paper`, or
    a measured profile's field reading; `without`: those field effects off (an ablation, or a
    trial whose robots pass through one another: no congestion to predict)."""
    if name == PAPER_MODEL:
        return PAPER_MODEL, FieldEffects(), IANT
    effects, error = field_reading(name)
    if without:
        effects = effects.without(*without)
        return f"field reading {name} without {' and '.join(without)}", effects, error
    return f"field reading {name}", effects, error


def auto_model(profile: str | None) -> str:
    """The prediction's model for a trial of robots of this profile: its field reading when measured."""
    return profile if profile in readings() else PAPER_MODEL


# ----------------------------------------------------------------------------- the nest's records (host.nest.records.read_run)

def per_robot(records: dict) -> dict[str, dict]:
    rows = {name: {"claims": 0, "trips": 0, "finds": 0, "pheromones_laid": 0, "localisation_failures": 0,
                   "distance_m": 0.0, "strategy": None, "strategy_warnings": 0}
            for name in records["robots"]}
    for c in records["claims"]:
        rows[c["robot"]]["claims"] += 1
    for robot, kind, data in records["events"]:
        r = rows[robot]
        if kind in ("uninformed", "site_fidelity", "pheromone_followed"):
            r["trips"] += 1  # one decision at the nest per trip home
        elif kind == "find":
            r["finds"] += 1
        elif kind == "pheromone_laid":
            r["pheromones_laid"] += 1
        elif kind == "error" and data.get("what") == "beacon lost at the nest":
            r["localisation_failures"] += 1
        elif kind == "strategy":
            r["strategy"] = data.get("hash")
            r["strategy_warnings"] += len(data.get("warnings") or [])
    last: dict[str, tuple[float, float]] = {}
    for robot, _, x, y in records["poses"]:
        if robot in last:
            rows[robot]["distance_m"] += math.hypot(x - last[robot][0], y - last[robot][1])
        last[robot] = (x, y)
    for r in rows.values():
        r["distance_m"] = round(r["distance_m"], 2)
    return rows


# ----------------------------------------------------------------------------- the simulator's prediction

def predict(strategy_vector, distribution: str | None, plan: Plan, robots: int, minutes: float, seed: int,
            runs: int, on_plan: bool = False, fence_cm: float | None = FENCE_CM, model: str = PAPER_MODEL,
            without: tuple[str, ...] = ()) -> dict:
    """The simulator's collection over the same minutes: mean, sd, the mean's 95 % CI (ci95), the
    2.5–97.5 % range of the runs (range95: where one trial is expected), and the curve over time;
    on fresh layouts of the distribution, or (on_plan, or a plan without a named distribution) on
    the plan's own layout; in a world with the robots' fence (fence_cm None: the paper's,
    without); with `model` (prediction_model: paper, or a profile's field reading) and the field
    effects `without` off."""
    # heavy: numba and scipy (the simulator's kernel and generator), when a prediction is made
    from sim import engine, kernel
    from sim.worlds import BUILTIN

    model_name, effects, error = prediction_model(model, without)

    ticks = max(1, int(round(minutes * 60.0 / TICK_S)))
    points = np.unique(np.linspace(ticks / CURVE_POINTS, ticks, CURVE_POINTS).round().astype(int).clip(1, None))
    vector = np.asarray(strategy_vector, dtype=np.float64)
    dist = distribution if not isinstance(distribution, str) else BUILTIN.get(distribution)  # a loaded file's
    if not on_plan and dist is not None and dist.width == 125:
        layouts = "fresh layouts of the distribution"
        curve = []
        for t in points:
            counts, _ = engine.evaluate_strategy(vector, engine.WorldConfig(dist, robots, error, ticks=int(t),
                                                                            fence_cm=fence_cm, field_effects=effects),
                                                 runs, seed)
            curve.append(counts)
    else:
        grid = plan_grid(plan)
        layouts = "the plan's own layout"
        curve = []
        for t in points:
            counts = []
            for k in range(runs):
                world = engine.WorldConfig(_grid_distribution(grid), robots, error, ticks=int(t), fence_cm=fence_cm,
                                           field_effects=effects)
                delivered, *_ = engine.trace_hour(vector, world, seed + k, 1, grid=grid)
                counts.append(delivered)
            curve.append(np.asarray(counts, dtype=np.float64))
    final = np.asarray(curve[-1], dtype=np.float64)
    _, _, low, high = mean_ci(final)
    return {"mean": round(float(final.mean()), 3), "sd": round(float(final.std(ddof=1)) if runs > 1 else 0.0, 3),
            "runs": int(runs), "model": model_name, "error": error.name, "field_effects": effects.text,
            "ci95": None if runs < 2 else [round(low, 3), round(high, 3)],
            "range95": [round(float(v), 3) for v in np.percentile(final, [2.5, 97.5])],
            "layouts": layouts, "fence_cm": fence_cm, "minutes": minutes,
            "curve": [{"minute": round(float(t) * TICK_S / 60.0, 3), "mean": round(float(np.mean(c)), 3),
                       "sd": round(float(np.std(c, ddof=1)) if runs > 1 else 0.0, 3)}
                      for t, c in zip(points, curve)],
            "kernel_ticks": int(ticks), "ticks_per_hour": kernel.TICKS_PER_HOUR}


def plan_grid(plan: Plan, size: int = 125) -> np.ndarray:
    """The plan's tags on the simulator's standard grid (8 cm cells, the nest at the centre)."""
    grid = np.zeros((size, size), dtype=np.uint8)
    n = size // 2
    for t in plan.tags:
        i, j = int(round(t.x_cm / CELL_CM)) + n, int(round(t.y_cm / CELL_CM)) + n
        if 0 <= i < size and 0 <= j < size:
            grid[i, j] = 1
    return grid


def _grid_distribution(grid):
    from sim.worlds import Distribution  # heavy: numba and scipy, as above

    return Distribution("plan", grid.shape[0], grid.shape[1], ((1, int(grid.sum())),))


# ----------------------------------------------------------------------------- the record

def ratio_interval(collected: int, prediction: dict | None) -> list[float | None] | None:
    """The 95 % interval of the ratio collected / predicted, from the prediction's runs: if the
    trial collects r times what a simulated hour does, and one hour's spread is the runs' (their
    2.5th to 97.5th percentile, q_lo to q_hi), then r lies in [collected / q_hi, collected / q_lo].
    It holds 1 exactly when the trial lies within the simulator's own spread. None (upper end):
    unbounded, the simulator collecting nothing in some of its hours."""
    if not prediction or prediction.get("range95") is None or not prediction["mean"] > 0:
        return None
    lo, hi = prediction["range95"]
    return [round(collected / hi, 4) if hi > 0 else None, round(collected / lo, 4) if lo > 0 else None]


def two_digits(x: float | None) -> str:
    """x to 2 significant digits, as a report prints a ratio: 1.4, 0.44, 14, 1.0."""
    if x is None:
        return "–"
    if x == 0 or not math.isfinite(x):
        return f"{x:g}"
    digits = max(0, 1 - math.floor(math.log10(abs(x))))
    text = f"{x:.{digits}f}"
    if abs(float(text)) >= 10 ** (2 - digits) and digits > 0:  # 0.996 → 1.0, not 1.00
        text = f"{x:.{digits - 1}f}"
    return text


def interval_words(interval) -> str:
    if not interval:
        return "–"
    lo, hi = interval
    return f"{two_digits(lo)}–{two_digits(hi) if hi is not None else '∞'}"


def trial_record(records: dict, plan: Plan, prediction: dict | None, extra: dict,
                 on_plan: dict | None = None) -> dict:
    run = records["run"]
    rows = per_robot(records)
    collected = len(records["claims"])
    rec = {
        "run": run["name"],
        "robots": extra.get("robots", len(records["robots"])),
        "minutes": extra.get("minutes", round(records["ticks"] * TICK_S / 60.0, 3)),
        "distribution": extra.get("distribution", run["distribution"]),
        "seed": extra.get("seed", run["seed"]),
        "strategy": run.get("parameter_hash"),
        "collected": collected,
        "collected_per_robot": {name: rows[name]["claims"] for name in rows},
        "tags_in_plan": len(plan),
        # the plan's tags beyond the fence the robots keep: on the floor, out of their reach
        "fence_cm": FENCE_CM,
        "tags_beyond_fence": plan.beyond(FENCE_CM),
        "sim_prediction": None if prediction is None else {k: prediction.get(k) for k in PREDICTION_KEYS},
        "ratio": (round(collected / prediction["mean"], 4) if prediction and prediction["mean"] > 0 else None),
        "ratio_interval_95": ratio_interval(collected, prediction),
        # The same, on this plan's own layout: the floor's part of the ratio taken out.
        "sim_prediction_on_plan": None if on_plan is None else {k: on_plan.get(k) for k in PREDICTION_KEYS},
        "ratio_on_plan": (round(collected / on_plan["mean"], 4) if on_plan and on_plan["mean"] > 0 else None),
        "ratio_on_plan_interval_95": ratio_interval(collected, on_plan),
        "per_robot": rows,
        "claims": [{"tag": c["tag"], "robot": c["robot"], "tick": round(c["tick"], 3)} for c in records["claims"]],
        "pheromones_laid": len(records["pheromones"]),
    }
    rec.update({k: v for k, v in extra.items() if k not in rec})
    return rec


def ground_truth(truth: dict[str, list], records: dict, plan: Plan, fence: FenceWatch | None = None) -> dict:
    """What only a virtual trial knows: the true farthest reach, every crossing of the fence (with
    the robot's estimate at its farthest point), and each claim's localisation error."""
    crossings = []
    if fence is None:
        farthest = {name: max((math.hypot(x, y) for _, x, y in pts), default=0.0) for name, pts in truth.items()}
    else:  # seen exactly after every quantum of the clock, the truth's sampling instants included (the
        # truth's coordinates are rounded to 0.01 cm, so their distance may pass the exact one by a hair)
        farthest = dict(fence.farthest())
        crossings = [c.to_json() for c in with_estimates(fence.crossings(), records["poses"])]
    farthest = {name: round(d, 1) for name, d in farthest.items()}
    where = plan.by_tag()
    errors = [math.hypot(x * 100.0 - where[tag].x_cm, y * 100.0 - where[tag].y_cm)
              for _, tag, x, y in recorded_finds(records) if tag in where]
    return {"farthest_cm": farthest, "fence_cm": FENCE_CM, "inside_fence": all(v <= FENCE_CM for v in farthest.values()),
            "fence_crossing_count": len(crossings), "fence_crossings": crossings,
            "claim_position_error_cm": {"median": round(float(np.median(errors)), 1) if errors else None,
                                        "max": round(float(np.max(errors)), 1) if errors else None,
                                        "n": len(errors)},
            "claim_position_error_by_distance": claim_errors_by_distance(records, where),
            "unknown_tags_claimed": sorted({c["tag"] for c in records["claims"]} - set(where))}


DISTANCE_BANDS_CM = (0.0, 100.0, 200.0, 300.0, 400.0, 500.0, math.inf)


def recorded_finds(records: dict) -> list[tuple[str, str, float, float]]:
    """(robot, tag, x m, y m) of each claim where the robot recorded the find: at the fix it takes
    where it stands after the search (its `find` event), else where it read the tag (the claim)."""
    fixed = {(robot, d.get("tag")): (d["x"], d["y"]) for robot, kind, d in records["events"]
             if kind == "find" and isinstance(d, dict) and d.get("fixed") is True
             and all(isinstance(d.get(k), (int, float)) and not isinstance(d.get(k), bool) for k in ("x", "y"))}
    return [(c["robot"], c["tag"], *fixed.get((c["robot"], c["tag"]), (c["x"], c["y"]))) for c in records["claims"]]


def claim_errors_by_distance(records: dict, where: dict) -> list[dict]:
    """Each claimed tag's recorded position (recorded_finds) against its true one, by the tag's
    distance from the beacon: n, the per-axis sd (the fit's convention, README: the virtual iAnt)
    and the median miss."""
    rows = []
    pairs = [(math.hypot(t.x_cm, t.y_cm), x * 100.0 - t.x_cm, y * 100.0 - t.y_cm)
             for _, tag, x, y in recorded_finds(records) if (t := where.get(tag)) is not None]
    for lo, hi in zip(DISTANCE_BANDS_CM, DISTANCE_BANDS_CM[1:]):
        band = [(ex, ey) for d, ex, ey in pairs if lo <= d < hi]
        if not band:
            continue
        e = np.asarray(band)
        rows.append({"from_cm": lo, "to_cm": None if math.isinf(hi) else hi, "n": len(band),
                     "sd_per_axis_cm": round(float(np.sqrt(np.mean(e ** 2))), 1),
                     "median_miss_cm": round(float(np.median(np.hypot(e[:, 0], e[:, 1]))), 1)})
    return rows


# ----------------------------------------------------------------------------- pictures

ROBOT_COLOURS = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink",
                 "tab:olive", "tab:cyan", "tab:gray"]


def draw_trial(records: dict, plan: Plan, path: Path, truth: dict | None = None, faults: list[dict] | None = None,
               clock: str = "simulated", title: str | None = None) -> Path:
    # heavy: matplotlib, and the shared rules (numba), when the picture is drawn
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle

    from harvester_common.rules import pheromone_strength

    fig, ax = plt.subplots(figsize=(8.5, 8))
    lim = FENCE_CM / 100.0 + 0.3
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.add_patch(Circle((0, 0), FENCE_CM / 100.0, fill=False, ls="--", color="0.5", lw=1))
    colour = {name: ROBOT_COLOURS[i % len(ROBOT_COLOURS)] for i, name in enumerate(records["robots"])}
    tracks: dict[str, list] = {}
    for robot, _, x, y in records["poses"]:
        tracks.setdefault(robot, []).append((x, y))
    for robot, pts in tracks.items():
        a = np.asarray(pts)
        ax.plot(a[:, 0], a[:, 1], lw=0.6, alpha=0.55, color=colour[robot])
    if truth:
        for robot, pts in truth.items():
            if pts and robot in colour:
                a = np.asarray([(x / 100.0, y / 100.0) for _, x, y in pts])
                ax.plot(a[:, 0], a[:, 1], lw=0.5, ls=":", alpha=0.6, color=colour[robot])
    read = {c["tag"]: c["robot"] for c in records["claims"]}
    left = [t for t in plan.tags if t.tag not in read]
    if left:
        ax.scatter([t.x_cm / 100 for t in left], [t.y_cm / 100 for t in left], s=7, marker="s", color="0.6",
                   zorder=3)
    where = plan.by_tag()
    for tag, robot in read.items():
        if tag in where:
            ax.scatter(where[tag].x_cm / 100, where[tag].y_cm / 100, s=16, marker="s", color=colour[robot],
                       edgecolors="k", linewidths=0.4, zorder=4)
    ticks = records["ticks"]
    rate = records["run"]["rate_pheromone_decay"]
    for p in records["pheromones"]:
        s = float(pheromone_strength(rate, ticks - p["laid_tick"]))
        ax.scatter(p["x"], p["y"], s=60, marker="*", color="magenta", alpha=max(0.15, min(1.0, s)), zorder=5,
                   edgecolors="none")
    ax.add_patch(Circle((0, 0), 0.089, color="gold", ec="k", zorder=6))
    fault_handles = faultcost.shade_tracks(ax, faults or [], records["poses"])
    # a 1 m scale bar in the lower left corner
    x0, y0 = -lim + 0.2, -lim + 0.15
    ax.plot([x0, x0 + 1.0], [y0, y0], color="k", lw=3, solid_capstyle="butt")
    ax.text(x0 + 0.5, y0 + 0.08, "1 m", ha="center", fontsize=8)
    handles = [Line2D([], [], color=colour[r], lw=1.5, label=f"{r}: track as reported") for r in records["robots"]]
    if truth:
        handles.append(Line2D([], [], color="0.3", lw=1, ls=":", label="true track (virtual)"))
    handles += [
        Line2D([], [], marker="s", ls="", color="0.6", markersize=4, label=f"tag left ({len(left)})"),
        Line2D([], [], marker="s", ls="", color="w", markeredgecolor="k", markersize=5,
               label=f"tag read ({len(read)}), robot's colour"),
        Line2D([], [], marker="*", ls="", color="magenta", markersize=8,
               label=f"pheromone ({len(records['pheromones'])}), faded by strength"),
        Line2D([], [], marker="o", ls="", color="gold", markeredgecolor="k", markersize=7, label="beacon"),
        Line2D([], [], ls="--", color="0.5", label="fence, 5 m"),
    ] + fault_handles
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)
    run = records["run"]
    ax.set_title(title or f"{run['name']}: {len(records['robots'])} robots, {len(read)} of {len(plan)} tags read "
                          f"in {ticks * TICK_S / 60:.1f} {clock} min")
    ax.set_xlabel("x (m, east of the beacon)")
    ax.set_ylabel("y (m, north)")
    fig.tight_layout()
    _save(fig, path)
    return path


def draw_collection(records: dict, prediction: dict | None, path: Path, faults: list[dict] | None = None,
                    clock: str = "simulated") -> Path:
    import matplotlib  # heavy: matplotlib, when the curve is drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2))
    minutes = [c["tick"] * TICK_S / 60.0 for c in records["claims"]]
    end = records["ticks"] * TICK_S / 60.0
    ax.step([0.0] + minutes + [end], [0] + list(range(1, len(minutes) + 1)) + [len(minutes)], where="post",
            color="tab:blue", lw=1.8, label="this trial (tags claimed at the nest)")
    if prediction:
        m = [0.0] + [p["minute"] for p in prediction["curve"]]
        mean = np.array([0.0] + [p["mean"] for p in prediction["curve"]])
        sd = np.array([0.0] + [p["sd"] for p in prediction["curve"]])
        ax.plot(m, mean, color="tab:orange", lw=1.5,
                label=f"simulator, mean of {prediction['runs']} runs ({prediction['layouts']})")
        ax.fill_between(m, np.clip(mean - sd, 0, None), mean + sd, color="tab:orange", alpha=0.2,
                        label="simulator, ±1 sd (clipped at 0)")
    faultcost.shade_timeline(ax, faults or [])
    ax.set_xlabel(f"time (minutes, {clock}: {CLOCK_WORDS[clock]})")
    ax.set_ylabel("resources collected (tags)")
    ax.set_xlim(0, max(end, 1e-6))
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    _save(fig, path)
    return path


def _save(fig, path: Path) -> None:
    import matplotlib.pyplot as plt  # heavy: matplotlib (loaded already by whoever drew fig)

    tmp = path.with_name(path.name + ".tmp")
    fig.savefig(tmp, dpi=130, format=path.suffix.lstrip("."), bbox_inches="tight")
    plt.close(fig)
    tmp.replace(path)


# ----------------------------------------------------------------------------- report.md

def readme_link(out: Path) -> str:
    """The README's section on the ratio, relative to the report's folder when the README is there."""
    readme = Path(__file__).resolve().parents[2] / "README.md"
    anchor = "#" + RATIO_HELP.lower().replace(" ", "-")
    if not readme.is_file():
        return "the harvester README, section \"" + RATIO_HELP + "\""
    try:
        target = os.path.relpath(readme, Path(out).resolve())
    except ValueError:  # another drive
        target = str(readme)
    return f"[{RATIO_HELP}]({Path(target).as_posix()}{anchor})"


def plan_words(rec: dict) -> str:
    plan = rec.get("plan") or {}
    source = plan.get("source")
    if source is None:
        return "a custom plan (no plan.json: the prediction is on its own layout only)"
    seed = "" if plan.get("seed") is None else f", layout seed {plan['seed']}"
    return f"a plan of {describe(source)}{seed} (its plan.json)"


def _prediction_rows(rec: dict, link: str) -> list[str]:
    pred = rec.get("sim_prediction")
    if not pred:
        return []
    fence = f", fence {pred['fence_cm']:g} cm" if pred.get("fence_cm") else ", no fence"
    rows = [f"| simulator's prediction | {pred['mean']:.1f} ± {pred['sd']:.1f} (sd; {pred['runs']} runs, "
            f"{_model_words(pred)}, {pred['layouts']}{fence}) |",
            f"| ratio collected / predicted | {two_digits(rec['ratio'])} (95 % interval "
            f"{interval_words(rec.get('ratio_interval_95'))}; {link}) |"]
    op = rec.get("sim_prediction_on_plan")
    if op and op["layouts"] != pred["layouts"]:
        rows += [f"| simulator on this plan's own layout | {op['mean']:.1f} ± {op['sd']:.1f} (sd; {op['runs']} runs"
                 f"{_interval_words(op)}) |",
                 f"| ratio collected / predicted on the plan | {two_digits(rec['ratio_on_plan'])} (95 % interval "
                 f"{interval_words(rec.get('ratio_on_plan_interval_95'))}) |"]
    return rows


def clock_words(rec: dict) -> str:
    clock = rec.get("clock") or {}
    if clock.get("name") == "simulated":
        wall = clock.get("wall_s")
        simulated = clock.get("simulated_s", rec["minutes"] * 60.0) / 60.0
        took = f" ({simulated:.4g} simulated minutes took {wall:.0f} s of wall time)" if wall is not None else ""
        return (f"Every time here is on the virtual trial's simulated clock{took}. The nest's records keep the "
                "same clock: its run's started_at (export/run.json) is the wall time the trial began, and every "
                "later time, stopped_at too, is that plus simulated seconds.")
    return ("Every time here is on the nest's run clock: the nest server's wall-clock time (export/run.json: "
            "started_at, stopped_at).")


def report_markdown(rec: dict, virtual: bool, out: Path | None = None) -> str:
    link = readme_link(out or Path("."))
    clock = (rec.get("clock") or {}).get("name", "simulated" if virtual else "wall")
    lines = [f"# Field trial {rec['run']}", ""]
    kind = "a virtual field trial (harvester trial --virtual)" if virtual else "a run from the nest's database"
    lines += [f"This is {kind}: {rec['robots']} robots, {rec['minutes']:g} {clock} minutes, "
              f"{plan_words(rec)}, the trial's seed {rec['seed']}, strategy {rec['strategy']}.", "", clock_words(rec), ""]
    lines += ["| measure | value |", "|---|---|",
              f"| tags collected (claimed at the nest) | {rec['collected']} of {rec['tags_in_plan']} |",
              f"| the plan's tags beyond the robots' fence ({rec['fence_cm']:g} cm) | {rec['tags_beyond_fence']} |"]
    lines += _prediction_rows(rec, link)
    lines += [f"| pheromones laid | {rec['pheromones_laid']} |", ""]
    if rec.get("sim_prediction"):
        lines += ["The interval: if this trial collected r times what a simulated hour does, and one hour varies "
                  "as the prediction's runs do (their middle 95 %), r lies within it; it holds 1 when the trial is "
                  f"within the simulator's own spread. {link} (README) says what the virtual field models that "
                  "the simulator does not.", ""]
    if rec.get("lost"):
        lines += ["**Incomplete:** records that never reached the nest (left in the robots' outboxes, or refused): "
                  + ", ".join(f"{n} {kind}{'s' if n != 1 else ''}" for kind, n in rec["lost"].items()) + ".", ""]
    lines += ["![the trial](trial.png)", "", "![resources collected over time](collection.png)", ""]
    lines += faultcost.markdown(rec.get("fault_costs") or [], rec.get("restarts"), clock)
    lines += ["## Per robot", "",
              "| robot | tags claimed | finds | trips | pheromones laid | localisation failures | "
              "distance (m, as reported) | strategy run |",
              "|---|---|---|---|---|---|---|---|"]
    for name, r in rec["per_robot"].items():
        warn = f" ({r['strategy_warnings']} warning(s))" if r["strategy_warnings"] else ""
        lines.append(f"| {name} | {r['claims']} | {r['finds']} | {r['trips']} | {r['pheromones_laid']} | "
                     f"{r['localisation_failures']} | {r['distance_m']:.1f} | {r['strategy'] or '–'}{warn} |")
    lines.append("")
    truth = rec.get("ground_truth")
    if truth:
        err = truth["claim_position_error_cm"]
        found = (f"- A claim's reported position against the tag's planned one: median {err['median']} cm, "
                 f"max {err['max']} cm over {err['n']} claims." if err["n"] else
                 "- No tag was claimed, so no claim's position is checked.")
        lines += ["## Ground truth (virtual trial only)", "",
                  "- Farthest true distance from the beacon: "
                  + ", ".join(f"{k} {v:.0f} cm" for k, v in truth["farthest_cm"].items())
                  + f" (fence {truth['fence_cm']:.0f} cm: "
                  + ("kept" if truth["inside_fence"] else
                     f"CROSSED, {truth.get('fence_crossing_count', 0)} time(s): the crossings below") + ").",
                  found, ""]
        lines += _crossings_markdown(truth)
        if rec.get("errors"):
            lines += ["Robot apps that ended with an error: " + "; ".join(rec["errors"]), ""]
    else:
        lines += ["## What this report leaves out", "",
                  "A real run has no ground truth: the tracks are the robots' own estimates (dead reckoning "
                  "corrected at the beacon), not where they were; nothing here checks that they kept the fence, "
                  "nor how far a reported find lay from its tag; tags left are those of the plan nobody claimed "
                  "(a tag that was never laid, or fell off, counts as left).", ""]
    lines += ["Files: `trial.json` (this record), `export/` (the nest's export: claims with time and robot, "
              "poses, events, pheromones, the log in time order), `nest.db` where the trial ran its own nest.", ""]
    return "\n".join(lines)


def _model_words(pred: dict) -> str:
    """The prediction's model and intervals, in the report (a record from before them: its error)."""
    model = pred.get("model") or "paper"
    effects = "every field effect" if pred.get("field_effects") in (None, "all") else f"field effects {pred['field_effects']}"
    words = f"{pred['error']} error" if model == "paper" else f"{model}: error {pred['error']}, {effects}"
    return words + _interval_words(pred)


def _interval_words(pred: dict) -> str:
    parts = []
    if pred.get("ci95"):
        parts.append(f"mean's 95 % CI [{pred['ci95'][0]:.1f}, {pred['ci95'][1]:.1f}]")
    if pred.get("range95"):
        parts.append(f"95 % of runs in [{pred['range95'][0]:.0f}, {pred['range95'][1]:.0f}]")
    return "".join(f"; {p}" for p in parts)


def _crossings_markdown(truth: dict) -> list[str]:
    crossings = truth.get("fence_crossings") or []
    fence = truth["fence_cm"]
    if not crossings:
        return [f"No robot crossed the fence ({fence:.0f} cm from the beacon), by its true position after every "
                "step of the clock.", ""]
    lines = [f"### Crossings of the fence ({len(crossings)})", "",
             f"Each time a robot's true position went past the fence ({fence:.0f} cm from the beacon) until it came "
             "back, seen after every step of the clock; the estimate is the robot's own distance from the beacon "
             "in the last pose it had reported to the nest at the farthest point (and how long before). The robots "
             "keep the fence on that estimate, less a 6 % margin.", "",
             "| robot | start (simulated s) | end (s) | farthest at (s) | true distance (cm) | "
             "estimated distance (cm) | estimate reported (s before) |",
             "|---|---|---|---|---|---|---|"]
    for c in crossings:
        end = "still beyond at the end" if c["end_s"] is None else f"{c['end_s']:.1f}"
        est = "–" if c["estimate_cm"] is None else f"{c['estimate_cm']:.0f}"
        age = "–" if c["estimate_age_s"] is None else f"{c['estimate_age_s']:.1f}"
        lines.append(f"| {c['robot']} | {c['start_s']:.1f} | {end} | {c['farthest_s']:.1f} | {c['true_cm']:.0f} | "
                     f"{est} | {age} |")
    return lines + [""]


def plan_record(plan: Plan) -> dict:
    """What the record keeps of the plan: what it was made from (plan.json), and its tags' hash."""
    return {"source": plan.source, "seed": plan.seed, "floor": plan.floor_words(),
            "sha256": hashlib.sha256(plan.csv_text().encode("utf-8")).hexdigest()}


def write_report(out: Path, records: dict, plan: Plan, prediction: dict | None, extra: dict,
                 truth: dict | None = None, db_path: Path | None = None, on_plan: dict | None = None,
                 fence: FenceWatch | None = None, report: bool = True, finished: bool = False) -> dict:
    """trial.json, the nest's export, the figures and report.md (report False: a calibration
    run's, whose report host.calibration writes). finished: the nest's database has no writer
    left (a virtual trial's, at its end: host.nest.records.open_readonly)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    plan_info = plan_record(plan)
    extra = {"plan": plan_info, "plan_sha256": plan_info["sha256"], **extra}
    rec = trial_record(records, plan, prediction, extra, on_plan)
    if prediction is not None:
        rec["sim_prediction"]["curve"] = prediction["curve"]
    if truth is not None:
        rec["ground_truth"] = ground_truth(truth, records, plan, fence)
    clock = rec.get("clock", {}).get("name", "wall")
    end_s = records["ticks"] * TICK_S
    windows = faultcost.windows(rec.get("faults") or [], end_s)
    if windows:
        rec["fault_costs"] = faultcost.costs(rec, windows, end_s, faultcost.fault_free_sibling(out, rec))
    if db_path is not None:
        conn = nest_records.open_readonly(db_path, finished=finished)
        try:
            export_run(conn, records["run"]["name"], out / "export", clock=rec.get("clock"), where=db_path)
        finally:
            conn.close()
    title = None
    if not report:
        title = (f"{rec['run']} (calibration): {len(records['robots'])} robots, "
                 f"{records['ticks'] * TICK_S / 60:.1f} {clock} min")
    draw_trial(records, plan, out / "trial.png", truth, windows, clock, title)
    if report:
        draw_collection(records, prediction, out / "collection.png", windows, clock)
        write_text_atomic(out / "report.md", report_markdown(rec, truth is not None, out))
    write_json_atomic(out / "trial.json", rec)
    return rec


def _down_camera(trial) -> dict:
    """The down cameras' frames: all, bare (no tag in the footprint), the bare ones the robots decoded
    all the same (all of them with decode_every_frame, else a seeded sample), and the codes read on
    those (false reads), by robot and in all."""
    per = {r.name: r.down_view.census.to_json() for r in trial.robots}
    total = {k: sum(c[k] for c in per.values()) for k in ("frames", "bare", "bare_decoded", "false_reads")}
    return {**total, "decode_every_frame": trial.o.decode_every_frame, "per_robot": per}


def write_trial_outputs(trial) -> dict:
    """The end of a virtual trial: its record, the nest's export, the report (a calibration run's
    is written after its observations, by host.calibration)."""
    records = nest_records.read_run(trial.db_path, trial.run_name, finished=True)
    o = trial.o
    dist = sim_distribution(o.plan.source) if o.plan.source else None
    model = auto_model(o.profile.name) if o.prediction_model == "auto" else o.prediction_model
    prediction = on_plan = None
    # robots that pass through one another meet no congestion: none is predicted (a paper prediction has none)
    without = ("congestion",) if o.robots_pass_through and model != PAPER_MODEL else ()
    if not o.calibration:  # a calibration run forages for nothing: there is no collection to predict
        prediction = predict(trial.strategy.vector, dist, o.plan, o.robots, o.minutes, o.seed, o.prediction_runs,
                             model=model, without=without)
        on_plan = predict(trial.strategy.vector, dist, o.plan, o.robots, o.minutes, o.seed, o.prediction_runs,
                          on_plan=True, model=model, without=without)
    run = records["run"]
    wall = None if trial.wall_seconds is None else round(trial.wall_seconds, 2)
    extra = {"robots": o.robots, "minutes": o.minutes, "distribution": o.plan.distribution, "seed": o.seed,
             "firmware": o.firmware, "speed": "max" if o.speed is None else o.speed,
             "robot_profile": o.profile.to_json(),
             "robot_constants": {r.name: r.constants.to_json() for r in trial.robots},
             "wall_seconds": wall,
             "clock": {"name": "simulated", "simulated_s": round(records["ticks"] * TICK_S, 3), "wall_s": wall,
                       "started_at": run["started_at"], "stopped_at": run["stopped_at"],
                       "about": "the run's started_at is the wall time the trial began; every later time, "
                                "stopped_at too, is that plus simulated seconds"},
             "strategy_conditions": trial.strategy.conditions, "faults": trial.fault_log,
             "restarts": dict(zip(trial.names, trial.restarts)), "errors": trial.errors,
             "lost": trial.lost or {}, "complete": not trial.lost,
             "down_camera": _down_camera(trial), "durability": o.durability,
             "nest_hop": "tcp" if o.robots_over_tcp else "in-process",
             # the ablation recorded only when on: a trial's record is as it was before the setting
             **({"robots_pass_through": True} if o.robots_pass_through else {}),
             "dashboard": trial.dashboard if trial.server is not None else None}
    return write_report(o.out, records, o.plan, prediction, extra, truth=trial.truth, db_path=trial.db_path,
                        on_plan=on_plan, fence=trial.fence, report=not o.calibration, finished=True)
