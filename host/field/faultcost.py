"""What a trial's faults cost: each fault's window, its shading on the report's figures, and its
row in the report's table.

A fault's cost is measured against a fault-free trial of the same seed when one was run beside
this one (a sibling folder of --out with the same seed, plan, strategy, robots, minutes, firmware
and robot profile, and no fault): the same seed gives the same trial up to the fault's start, so
the difference from then on is the fault's (with more than one fault, the later ones' share the
earlier ones' differences). Without one, the cost is the rate: tags a minute of the robot the
fault took (or of the swarm, for a nest or beacon fault) before the fault and during it.

Every time here is on the trial's clock: simulated seconds for a virtual trial.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from harvester_common.units import TICK_S


ROBOT_FAULTS = ("kill-app", "unplug")
COLOURS = {"kill-app": "#e41a1c", "unplug": "#984ea3", "hide-beacon": "#e6ab02", "kill-nest": "#a65628"}
WHAT = {"kill-app": "the robot's app killed, then started again",
        "unplug": "the robot's cable pulled, then plugged back",
        "hide-beacon": "the beacon dark",
        "kill-nest": "the nest server down, then started again"}
# what must agree for another trial to be this one without its faults
SAME = ("seed", "robots", "minutes", "firmware", "strategy", "plan_sha256", "distribution", "tags_in_plan")


def windows(fault_log: list[dict], end_s: float) -> list[dict]:
    """The faults' windows [start_s, end_s) from the trial's fault log (begin and end entries)."""
    begun: dict[tuple, list[float]] = {}
    out = []
    for e in fault_log:
        key = (e["kind"], e.get("robot"))
        if e["phase"] == "begin":
            begun.setdefault(key, []).append(float(e["t"]))
        elif begun.get(key):
            out.append({"kind": e["kind"], "robot": e.get("robot"), "start_s": begun[key].pop(0),
                        "end_s": float(e["t"]), "at_trial_end": bool(e.get("at_trial_end"))})
    for (kind, robot), starts in begun.items():
        out += [{"kind": kind, "robot": robot, "start_s": t, "end_s": float(end_s), "at_trial_end": True}
                for t in starts]
    return sorted(out, key=lambda w: (w["start_s"], w["kind"]))


def label(w: dict) -> str:
    who = f" {w['robot']}" if w.get("robot") else ""
    return f"{w['kind']}{who}, {w['start_s']:g}–{w['end_s']:g} s"


def fault_free_sibling(out: Path, rec: dict) -> tuple[Path, dict] | None:
    """A fault-free trial of the same seed run beside this one (a sibling folder of out), if any."""
    out = Path(out).resolve()
    try:
        siblings = sorted(p for p in out.parent.iterdir() if p.is_dir() and p.resolve() != out)
    except OSError:
        return None
    for folder in siblings:
        path = folder / "trial.json"
        try:
            other = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if not isinstance(other, dict) or other.get("faults") or other.get("calibration"):
            continue
        if all(other.get(k) == rec.get(k) for k in SAME) and other.get("robot_profile") == rec.get("robot_profile"):
            return folder, other
    return None


def _claims(claims: list[dict], lo: float, hi: float, robot: str | None) -> int:
    return sum(lo <= c["tick"] * TICK_S < hi and (robot is None or c["robot"] == robot) for c in claims)


def _per_minute(n: int, seconds: float) -> float | None:
    return round(n / (seconds / 60.0), 2) if seconds > 0 else None


def costs(rec: dict, ws: list[dict], end_s: float, baseline: tuple[Path, dict] | None) -> list[dict]:
    """A row per fault: its window, robot, and what it cost (against the fault-free trial, or the
    rate before and during it)."""
    rows = []
    for w in ws:
        robot = w["robot"] if w["kind"] in ROBOT_FAULTS else None
        start, stop = w["start_s"], w["end_s"]
        row = {**w, "what": WHAT.get(w["kind"], w["kind"]), "whose": robot or "the swarm"}
        mine = rec["claims"]
        row["during"] = _claims(mine, start, stop, robot)
        row["from_start"] = _claims(mine, start, end_s + 1.0, robot)
        if baseline is not None:
            folder, other = baseline
            row["baseline"] = folder.name
            row["baseline_during"] = _claims(other["claims"], start, stop, robot)
            row["baseline_from_start"] = _claims(other["claims"], start, end_s + 1.0, robot)
            row["cost_tags"] = row["baseline_from_start"] - row["from_start"]
        else:
            before = _claims(mine, 0.0, start, robot)
            row["rate_before_per_min"] = _per_minute(before, start)
            row["rate_during_per_min"] = _per_minute(row["during"], stop - start)
        rows.append(row)
    return rows


def markdown(rows: list[dict], restarts: dict | None, clock: str) -> list[str]:
    if not rows:
        return []
    lines = [f"## Faults ({len(rows)})", "",
             f"Each fault's window on the trial's clock ({clock} seconds), shaded in both figures.", ""]
    base = next((r["baseline"] for r in rows if "baseline" in r), None)
    if base is not None:
        lines += [f"What it cost: tags against `{base}`, the same trial (same seed, plan, strategy and robots) "
                  "run without faults beside this one — identical up to the fault's start, so the difference "
                  "from then on is the fault's (a later fault's row shares an earlier one's).", "",
                  "| fault | window (s) | whose | tags during it: here / fault-free | from its start to the end: "
                  "here / fault-free | tags it cost (fault-free − here) |", "|---|---|---|---|---|---|"]
        for r in rows:
            end = f"{r['end_s']:g}" + (" (the trial's end)" if r["at_trial_end"] else "")
            lines.append(f"| {r['kind']}: {r['what']} | {r['start_s']:g}–{end} | {r['whose']} | "
                         f"{r['during']} / {r['baseline_during']} | {r['from_start']} / {r['baseline_from_start']} | "
                         f"{r['cost_tags']} |")
    else:
        lines += ["What it cost: no fault-free trial of the same seed was run beside this one (a sibling folder "
                  "of --out), so the table gives the rate of the robot the fault took (or of the swarm) before "
                  "the fault and during it.", "",
                  "| fault | window (s) | whose | tags/min before | tags/min during | tags during it |",
                  "|---|---|---|---|---|---|"]
        for r in rows:
            end = f"{r['end_s']:g}" + (" (the trial's end)" if r["at_trial_end"] else "")
            before = "–" if r["rate_before_per_min"] is None else f"{r['rate_before_per_min']:.2f}"
            during = "–" if r["rate_during_per_min"] is None else f"{r['rate_during_per_min']:.2f}"
            lines.append(f"| {r['kind']}: {r['what']} | {r['start_s']:g}–{end} | {r['whose']} | {before} | "
                         f"{during} | {r['during']} |")
    if restarts and any(restarts.values()):
        lines += ["", "Restarts of a robot's app: " + ", ".join(f"{k} {v}" for k, v in restarts.items() if v) + "."]
    return lines + [""]


def shade_timeline(ax, ws: list[dict], seconds_per_unit: float = 60.0) -> None:
    """Each fault's window as a band on a time axis (in minutes)."""
    for w in ws:
        ax.axvspan(w["start_s"] / seconds_per_unit, w["end_s"] / seconds_per_unit, color=COLOURS.get(w["kind"], "0.5"),
                   alpha=0.18, lw=0, label=f"fault: {label(w)}")


def shade_tracks(ax, ws: list[dict], poses: list[tuple]) -> list:
    """Each fault's window on the map: the reported track of the robot it took (every robot's,
    for the nest or the beacon) during it, under a broad band of its colour; × where a robot's
    reports stopped and began again. Returns legend handles."""
    from matplotlib.lines import Line2D  # heavy: matplotlib, when the figure is drawn

    handles = []
    for w in ws:
        colour = COLOURS.get(w["kind"], "0.5")
        robot = w["robot"] if w["kind"] in ROBOT_FAULTS else None
        start, stop = w["start_s"], w["end_s"]
        tracks: dict[str, list] = {}
        edges: dict[str, list] = {}
        for name, tick, x, y in poses:
            if robot is not None and name != robot:
                continue
            t = tick * TICK_S
            if start <= t <= stop:
                tracks.setdefault(name, []).append((x, y))
            edges.setdefault(name, []).append((t, x, y))
        for pts in tracks.values():
            if len(pts) > 1:
                a = np.asarray(pts)
                ax.plot(a[:, 0], a[:, 1], color=colour, lw=5, alpha=0.35, solid_capstyle="round", zorder=1)
        if robot is not None:  # where its reports stopped and began again
            seen = edges.get(robot, [])
            last = [p for p in seen if p[0] <= start][-1:]
            first = [p for p in seen if p[0] >= stop][:1]
            for _, x, y in last + first:
                ax.scatter([x], [y], marker="x", s=40, color=colour, lw=1.5, zorder=7)
        handles.append(Line2D([], [], color=colour, lw=5, alpha=0.5, label=f"fault: {label(w)}"))
    return handles
