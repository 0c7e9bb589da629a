"""The field's effects, measured in the virtual field: what the simulator's field settings
(sim/field_effects.py, `--field-effects`) take their values from.

    .venv/bin/python bench/field_effects.py [--robots 1,3,6] [--distributions clustered,powerlaw,random]
        [--seeds 1,2] [--minutes 10] [--profile iant-2015] [--out runs/field-effects]
        [--write results/field-effects/iant-2015/measured.json]

Runs short virtual trials (`harvester trial --virtual`: stand-in firmware, the profile's robots, the
plan of each distribution and seed) and times, on the trial's own clock, what the robots' bodies do
(host.robot.body.RobotBody, host.robot.controller.Controller), by wrapping their methods for the
run; nothing of the trial changes (the wrappers only read the clock and the true poses):

- every search step (from one look down to the next within a search, without an avoidance between):
  its time and the turn it began with; every straight drive that nothing stopped (its speed); the
  turn to a leg's heading before it; every survey;
- the fix where a robot stands after each search, every return to the nest (its time less its
  driving and its avoidances, the estimated distance it ends at, the fixes that failed);
- every avoidance manoeuvre: its time, what the ranger saw (another robot or the beacon, from
  the true poses) and the true distance from the beacon; with the trial's ground truth (true
  positions every second) the robots' pair-seconds within the nest's zone and outside it, so the
  rate of meetings per pair-second of exposure is measured where they happen;
- each find's survey: the true distance from the robot's centre to the tag it found, and of
  each tag it saw.

Only inputs come out (times, speeds, rates, distances); what the robots collected is printed for
reference and never used. The values go to --write (JSON) with every trial's own figures.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from harvester_common.units import CELL_CM, TICK_S  # noqa: E402
from host.field.profile import load_profile  # noqa: E402
from host.field.trial import Trial, TrialOptions  # noqa: E402
from host.plan.layout import make_plan  # noqa: E402
from host.robot import body as body_module  # noqa: E402
from host.robot import controller as controller_module  # noqa: E402
from host.robot.body import NEST_CM, RobotGeometry  # noqa: E402
from host.robot.virtual import World  # noqa: E402

ZONE_CM = 150.0  # the nest's zone: where the field's meetings crowd (the 1.5 m)
# The search's reads against the local density of untaken tags: the cells within this many cells of
# the camera's cell (a check of the reads per visit that a read ahead of its visit cannot bias)
DENSITY_CELLS = 3
DENSITY_DISC = tuple((di, dj) for di in range(-DENSITY_CELLS, DENSITY_CELLS + 1)
                     for dj in range(-DENSITY_CELLS, DENSITY_CELLS + 1) if di * di + dj * dj <= DENSITY_CELLS ** 2)


class Recorder:
    """What the wrapped methods saw, per robot, on the trial's clock."""

    def __init__(self, trial: Trial):
        self.trial = trial
        self.bodies = {r.name: r.body for r in trial.robots} if trial.robots else {}
        self.rows: dict[str, list] = {k: [] for k in ("look", "search", "avoid", "survey", "fix", "return",
                                                      "drive", "leg", "enter", "visit")}
        self.apps: dict = {}  # the robots' apps' bodies (host.robot.body.RobotBody) seen so far
        self._cells: dict | None = None
        self.drive_s: dict[str, float] = {}  # seconds spent in drive() so far, per robot
        self.avoid_s: dict[str, float] = {}

    def now(self) -> float:
        return self.trial.clock.now

    def gone(self) -> set[str]:
        """The tags some robot has read (and so claimed, or learnt were claimed): the grid's collected."""
        return set().union(*(a.known_tags for a in self.apps.values())) if self.apps else set()

    def camera_cell(self, name: str, ahead_cm: float) -> tuple[int, int]:
        """The grid cell (CELL_CM, centred on the beacon) that holds the down camera's centre now,
        by the true pose."""
        b = self.true_body(name)
        h = math.radians(b.facing)
        return round((b.x + ahead_cm * math.sin(h)) / CELL_CM), round((b.y + ahead_cm * math.cos(h)) / CELL_CM)

    @property
    def cells(self) -> dict:
        """The plan's tags by their grid cell."""
        if self._cells is None:
            self._cells = {(round(x / CELL_CM), round(y / CELL_CM)): k for k, (x, y, _) in self.trial.field.tags.items()}
        return self._cells

    def cell_tag(self, cell: tuple[int, int]):
        """The tag on that cell, None when it holds none."""
        return self.cells.get(cell)

    def tags_near(self, cell: tuple[int, int], gone: set[str]) -> int:
        """Untaken tags on the cells within DENSITY_CELLS of the cell."""
        i, j = cell
        near = (self.cells.get((i + di, j + dj)) for di, dj in DENSITY_DISC)
        return sum(1 for k in near if k is not None and str(k) not in gone)

    def true_body(self, name: str):
        if not self.bodies:
            self.bodies = {r.name: r.body for r in self.trial.robots}
        return self.bodies[name]


def _name(body) -> str:
    return str(body.link.port).split("://", 1)[-1]


@contextlib.contextmanager
def instrument(rec: Recorder):
    """Wraps the body's and the controller's methods for the trial's run; restores them after."""
    B, C = body_module.RobotBody, controller_module.Controller
    saved = {(B, n): getattr(B, n) for n in ("search_look", "avoid", "survey", "return_to_nest", "drive",
                                             "drive_within_fence", "enter")}
    saved.update({(C, n): getattr(C, n) for n in ("_fix_where_it_stands", "_search")})
    orig = {n: f for (_, n), f in saved.items()}

    def search_look(self):
        name, t0, h0 = _name(self), rec.now(), self.pose.heading
        rec.apps[name] = self
        gone = rec.gone()
        cell = rec.camera_cell(name, self.geometry.down_offset_cm)
        visited = rec.cell_tag(cell)  # the untaken tag of the camera's cell
        visited = None if visited is None or str(visited) in gone else visited
        nearby = rec.tags_near(cell, gone)  # untaken tags within DENSITY_CELLS
        out = orig["search_look"](self)
        rec.rows["look"].append((name, t0, rec.now(), h0, self.pose.heading, out.aligned))
        read = {str(t.tag_id) for t in out.tags} - gone
        rec.rows["visit"].append((name, t0, visited is not None, visited is not None and str(visited) in read,
                                  len(read), nearby))
        return out

    def avoid(self):
        name, t0 = _name(self), rec.now()
        b = rec.true_body(name)
        field = rec.trial.field
        radius = self.geometry.robot_radius_cm
        beacon = World.ranger(field, b, radius)
        anything = field.ranger(b, radius)
        cause = "robot" if anything < beacon - 0.5 else "beacon"
        d_true = math.hypot(b.x, b.y)
        state = self.state
        orig["avoid"](self)
        dt = rec.now() - t0
        rec.avoid_s[name] = rec.avoid_s.get(name, 0.0) + dt
        rec.rows["avoid"].append((name, t0, rec.now(), cause, d_true, state))

    def survey(self, found_key):
        name, t0 = _name(self), rec.now()
        b = rec.true_body(name)
        cx, cy, facing = b.x, b.y, b.facing
        tags = rec.trial.field.tags
        found = tags.get(int(found_key)) if str(found_key).isdigit() else None
        out = orig["survey"](self, found_key)
        seen = [math.hypot(tags[int(k)][0] - cx, tags[int(k)][1] - cy) for k in out if str(k).isdigit() and int(k) in tags]
        ahead = side = None
        if found is not None:
            h = math.radians(facing)
            dx, dy = found[0] - cx, found[1] - cy
            ahead, side = dx * math.sin(h) + dy * math.cos(h), dx * math.cos(h) - dy * math.sin(h)
        rec.rows["survey"].append((name, t0, rec.now(), ahead, side, seen))
        return out

    def return_to_nest(self):
        name, t0 = _name(self), rec.now()
        d0 = self.pose.distance_to_nest
        drive0, avoid0 = rec.drive_s.get(name, 0.0), rec.avoid_s.get(name, 0.0)
        fixes0, fails0 = len(self.record.fixes), self.record.localisation_failures
        orig["return_to_nest"](self)
        rec.rows["return"].append((name, t0, rec.now(), d0, self.pose.distance_to_nest,
                                   rec.drive_s.get(name, 0.0) - drive0, rec.avoid_s.get(name, 0.0) - avoid0,
                                   len(self.record.fixes) - fixes0, self.record.localisation_failures - fails0))

    def drive(self, cm):
        name, t0 = _name(self), rec.now()
        out = orig["drive"](self, cm)
        dt = rec.now() - t0
        rec.drive_s[name] = rec.drive_s.get(name, 0.0) + dt
        rec.rows["drive"].append((name, t0, rec.now(), out[0], out[1]))
        return out

    def drive_within_fence(self, cm):
        name, t0, p0 = _name(self), rec.now(), self.pose
        avoid0 = rec.avoid_s.get(name, 0.0)
        out = orig["drive_within_fence"](self, cm)
        rec.rows["leg"].append((name, t0, rec.now(), math.hypot(self.pose.x - p0.x, self.pose.y - p0.y),
                                rec.avoid_s.get(name, 0.0) > avoid0))
        return out

    def enter(self, state):
        rec.rows["enter"].append((_name(self), rec.now(), state))
        return orig["enter"](self, state)

    def fix(self, find):
        name, t0 = _name(self.body), rec.now()
        fixes0, fails0 = len(self.body.record.fixes), self.body.record.localisation_failures
        out = orig["_fix_where_it_stands"](self, find)
        rec.rows["fix"].append((name, t0, rec.now(), len(self.body.record.fixes) - fixes0,
                                self.body.record.localisation_failures - fails0, find is not None))
        return out

    def search(self, informed):
        rec.rows["search"].append((_name(self.body), rec.now(), informed))
        return orig["_search"](self, informed)

    new = {"search_look": search_look, "avoid": avoid, "survey": survey, "return_to_nest": return_to_nest,
           "drive": drive, "drive_within_fence": drive_within_fence, "enter": enter,
           "_fix_where_it_stands": fix, "_search": search}
    for (cls, n) in saved:
        setattr(cls, n, new[n])
    try:
        yield rec
    finally:
        for (cls, n), f in saved.items():
            setattr(cls, n, f)


def _wrap_deg(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


def steps(rec: Recorder) -> list[tuple[float, float]]:
    """(seconds, |turn| rad) of every search step with a look before it in the same search and no
    avoidance between."""
    out = []
    by: dict[str, list] = {}
    for row in rec.rows["look"]:
        by.setdefault(row[0], []).append(("look", row))
    for row in rec.rows["search"]:
        by.setdefault(row[0], []).append(("search", (row[0], row[1], row[1])))
    for row in rec.rows["avoid"]:
        by.setdefault(row[0], []).append(("avoid", row))
    for row in rec.rows["enter"]:
        if row[2] != "search":  # a state other than the search's own breaks the chain
            by.setdefault(row[0], []).append(("enter", (row[0], row[1], row[1])))
    for name, items in by.items():
        items.sort(key=lambda it: (it[1][1], 0 if it[0] == "look" else 1))
        last = None
        for kind, row in items:
            if kind == "look":
                if last is not None:
                    out.append((row[2] - last[2], abs(math.radians(_wrap_deg(row[3] - last[4])))))
                last = row
            else:
                last = None
    return out


def exposure(trial: Trial, zone_cm: float) -> tuple[float, float, float, float]:
    """From the true positions every second: pair-seconds within the zone (a robot in it, per
    other robot in it), pair-seconds outside (a robot outside it, per other robot anywhere),
    robot-seconds in the zone and outside."""
    names = list(trial.truth)
    series = [trial.truth[n] for n in names]
    k = min(len(s) for s in series) if series else 0
    in_pairs = out_pairs = in_s = out_s = 0.0
    for i in range(1, k):
        dt = series[0][i][0] - series[0][i - 1][0]
        inside = [math.hypot(s[i][1], s[i][2]) <= zone_cm for s in series]
        n_in = sum(inside)
        for flag in inside:
            if flag:
                in_pairs += (n_in - 1) * dt
                in_s += dt
            else:
                out_pairs += (len(series) - 1) * dt
                out_s += dt
    return in_pairs, out_pairs, in_s, out_s


def summarise(trial: Trial, rec: Recorder, minutes: float, zone_cm: float) -> dict:
    n = trial.o.robots
    st = steps(rec)
    drives = [(r[3], r[2] - r[1]) for r in rec.rows["drive"] if not r[4] and r[3] >= 4.0 and r[2] > r[1]]
    legs = rec.rows["leg"]
    # the turn to a leg's heading: from the travel state's start to the leg's drive
    depart = []
    by_enter: dict[str, list] = {}
    for name, t, state in rec.rows["enter"]:
        by_enter.setdefault(name, []).append((t, state))
    for name, t0, t1, dist, blocked in legs:
        starts = [t for t, s in by_enter.get(name, []) if s == "travel" and t <= t0]
        if starts:
            depart.append(t0 - starts[-1])
    surveys = rec.rows["survey"]
    returns = rec.rows["return"]
    fixes = rec.rows["fix"]
    avoids = rec.rows["avoid"]
    in_pairs, out_pairs, in_s, out_s = exposure(trial, zone_cm)
    robot_avoids = [a for a in avoids if a[3] == "robot"]
    return {
        "robots": n, "distribution": trial.o.plan.distribution, "seed": trial.o.seed, "minutes": minutes,
        "steps": {"n": len(st), "seconds": [round(s, 4) for s, _ in st], "turn_rad": [round(a, 4) for _, a in st]},
        "drives": {"n": len(drives), "cm": round(sum(c for c, _ in drives), 2), "s": round(sum(s for _, s in drives), 3)},
        "depart_turn_s": [round(x, 4) for x in depart],
        "survey_s": [round(r[2] - r[1], 4) for r in surveys],
        "find_ahead_cm": [round(r[3], 2) for r in surveys if r[3] is not None],
        "find_side_cm": [round(r[4], 2) for r in surveys if r[4] is not None],
        "survey_seen_cm": [round(d, 2) for r in surveys for d in r[5]],
        "fix_s": [round(r[2] - r[1], 4) for r in fixes],
        "fix_failed": sum(r[4] for r in fixes),
        "returns": [{"s": round(r[2] - r[1], 4), "d0_cm": round(r[3], 1), "end_cm": round(r[4], 1),
                     "drive_s": round(r[5], 4), "avoid_s": round(r[6], 4), "fixes": r[7], "failed": r[8]}
                    for r in returns],
        "avoids": [{"s": round(a[2] - a[1], 4), "cause": a[3], "d_cm": round(a[4], 1), "state": a[5]} for a in avoids],
        "avoid_robot_s": round(sum(a[2] - a[1] for a in robot_avoids), 3),
        "exposure": {"zone_cm": zone_cm, "in_zone_pair_s": round(in_pairs, 1), "outside_pair_s": round(out_pairs, 1),
                     "in_zone_robot_s": round(in_s, 1), "outside_robot_s": round(out_s, 1)},
        "search_visits": {"looks": len(rec.rows["visit"]), "visits": sum(v[2] for v in rec.rows["visit"]),
                          "visited_read": sum(v[3] for v in rec.rows["visit"]),
                          "read": sum(v[4] for v in rec.rows["visit"]),
                          "nearby": sum(v[5] for v in rec.rows["visit"]), "disc_cells": len(DENSITY_DISC)},
        "robot_seconds": round(n * minutes * 60.0, 1),
        "collected": None,  # filled in by the caller, for reference only
    }


def _ols(x, y) -> tuple[float, float]:
    x, y = np.asarray(x, float), np.asarray(y, float)
    slope, intercept = np.polyfit(x, y, 1)
    return float(intercept), float(slope)


def _mean(v) -> float:
    v = list(v)
    return statistics.fmean(v) if v else float("nan")


def _ci_mean(v) -> list[float]:
    v = np.asarray(v, float)
    if v.size == 0:
        return [float("nan"), float("nan")]
    half = 1.96 * v.std(ddof=1) / math.sqrt(len(v)) if len(v) > 1 else float("nan")
    return [round(float(v.mean() - half), 4), round(float(v.mean() + half), 4)]


def search_reads(trials: list[dict], p_calibrated: float | None) -> tuple[dict, dict]:
    """The search's reads: new tags read per resource visit (a search look whose camera cell held an
    untaken tag, by the ground truth), the grid's own finds / resource_visits, with the visits as
    the exposure of a Poisson count (exact 95 % interval); beside the calibration's detection."""
    from scipy.stats import chi2

    rows = [t["search_visits"] for t in trials if "search_visits" in t]
    visits = sum(r["visits"] for r in rows)
    read = sum(r["read"] for r in rows)
    if not visits or p_calibrated is None:
        return {"search_reads_per_visit": 0.0, "search_cell_reads_per_visit": 0.0,
                "search_calibrated_detection": 0.0}, {"visits": visits}
    low = chi2.ppf(0.025, 2 * read) / 2.0 if read else 0.0
    high = chi2.ppf(0.975, 2 * read + 2) / 2.0
    evidence = {"looks": sum(r["looks"] for r in rows), "visits": visits, "read": read,
                "visited_read": sum(r["visited_read"] for r in rows),
                "reads_per_visit": round(read / visits, 4),
                "ci95": [round(float(low) / visits, 4), round(float(high) / visits, 4)],
                "visited_tag_read_share": round(sum(r["visited_read"] for r in rows) / visits, 4),
                "calibrated_detection": p_calibrated,
                "note": "read: the new tags a search look read, its camera cell's own or another in its window"}
    nearby = sum(r.get("nearby", 0) for r in rows)
    if nearby:  # the same rate against the local density (untaken tags a cell round the camera's cell)
        cells = rows[0]["disc_cells"]
        evidence["reads_per_local_density"] = round(read / (nearby / cells), 4)
        evidence["density_disc_cells"] = cells
    return {"search_reads_per_visit": round(read / visits, 4),
            "search_cell_reads_per_visit": round(sum(r["visited_read"] for r in rows) / visits, 4),
            "search_calibrated_detection": round(p_calibrated, 6)}, evidence


def aggregate(trials: list[dict], zone_cm: float, p_calibrated: float | None = None) -> dict:
    """The settings' values (ticks of 0.5 s, cells of 8 cm) from every trial's figures; p_calibrated:
    the resource detection of the profile's fitted error model (what `search_looks` multiplies)."""
    sec = [s for t in trials for s in t["steps"]["seconds"]]
    turn = [a for t in trials for a in t["steps"]["turn_rad"]]
    base_s, per_rad_s = _ols(turn, sec)
    cm = sum(t["drives"]["cm"] for t in trials)
    drive_s = sum(t["drives"]["s"] for t in trials)
    depart = [x for t in trials for x in t["depart_turn_s"]]
    survey = [x for t in trials for x in t["survey_s"]]
    fix = [x for t in trials for x in t["fix_s"]]
    rets = [r for t in trials for r in t["returns"]]
    ends = [r["end_cm"] for r in rets]
    speed = cm / drive_s  # cm/s, of the drives nothing stopped
    stop_cm = _mean(ends)
    # a return's time beyond its straight drive to the stop short of the beacon (its faces, its fixes,
    # the rounds that drove closer again), of the returns no avoidance disturbed (congestion's share)
    clean = [r for r in rets if r["avoid_s"] == 0.0]
    nest = [r["s"] - max(0.0, r["d0_cm"] - stop_cm) / speed for r in clean]
    ahead = [x for t in trials for x in t["find_ahead_cm"]]
    side = [x for t in trials for x in t["find_side_cm"]]
    seen = [x for t in trials for x in t["survey_seen_cm"]]
    avoids = [a for t in trials for a in t["avoids"]]
    by_robot = [a for a in avoids if a["cause"] == "robot"]
    in_zone = [a for a in by_robot if a["d_cm"] <= zone_cm]
    out_zone = [a for a in by_robot if a["d_cm"] > zone_cm]
    in_pairs = sum(t["exposure"]["in_zone_pair_s"] for t in trials)
    out_pairs = sum(t["exposure"]["outside_pair_s"] for t in trials)
    beacon = [a for a in avoids if a["cause"] == "beacon"]
    trips = sum(len(t["returns"]) for t in trials)
    ring = _ring_cm()
    tick = TICK_S
    search_values, search_evidence = search_reads(trials, p_calibrated)
    values = {
        "motion": {
            "travel_cells_per_tick": round(cm / drive_s * tick / CELL_CM, 5),
            "depart_turn_ticks": round(_mean(depart) / tick, 4),
            "step_base_ticks": round(base_s / tick, 4),
            "step_ticks_per_rad": round(per_rad_s / tick, 4),
            "survey_ticks": round(_mean(survey) / tick, 4),
        },
        "localisation": {
            "fix_ticks": round(_mean(fix) / tick, 4),
            "nest_ticks": round(_mean(nest) / tick, 4),
            "nest_stop_cells": round(_mean(ends) / CELL_CM, 4),
            "beacon_avoid_ticks": round(sum(a["s"] for a in beacon) / trips / tick, 4) if trips else 0.0,
        },
        "congestion": {
            "zone_cells": round(zone_cm / CELL_CM, 4),
            "zone_rate_per_pair_tick": round(len(in_zone) / in_pairs * tick, 7) if in_pairs else 0.0,
            "outside_rate_per_pair_tick": round(len(out_zone) / out_pairs * tick, 8) if out_pairs else 0.0,
            "avoid_ticks": round(_mean(a["s"] for a in by_robot) / tick, 4) if by_robot else 0.0,
        },
        "footprint": {
            "camera_ahead_cells": round(_mean(ahead) / CELL_CM, 4),
            "camera_ahead_sd_cells": round(float(np.std(ahead, ddof=1)) / CELL_CM, 4),
            "camera_side_sd_cells": round(float(np.sqrt(np.mean(np.square(side)))) / CELL_CM, 4),
            "ring_inner_cells": round(ring[0] / CELL_CM, 4),
            "ring_outer_cells": round(ring[1] / CELL_CM, 4),
        },
        "search": search_values,
    }
    evidence = {
        "search_step_s": {"n": len(sec), "mean": round(_mean(sec), 4), "ci95": _ci_mean(sec),
                          "ols_base_s": round(base_s, 4), "ols_s_per_rad": round(per_rad_s, 4),
                          "mean_turn_rad": round(_mean(turn), 4),
                          "by_robots": {str(n): round(_mean(s for t in trials if t["robots"] == n
                                                                      for s in t["steps"]["seconds"]), 4)
                                        for n in sorted({t["robots"] for t in trials})}},
        "search_reads": search_evidence,
        "drive_speed_cm_s": {"drives": sum(t["drives"]["n"] for t in trials), "value": round(cm / drive_s, 4)},
        "depart_turn_s": {"n": len(depart), "mean": round(_mean(depart), 4), "ci95": _ci_mean(depart)},
        "survey_s": {"n": len(survey), "mean": round(_mean(survey), 4), "ci95": _ci_mean(survey)},
        "fix_s": {"n": len(fix), "mean": round(_mean(fix), 4), "ci95": _ci_mean(fix),
                  "failed": sum(t["fix_failed"] for t in trials)},
        "return": {"n": len(rets), "undisturbed": len(clean), "nest_s_mean": round(_mean(nest), 4), "ci95": _ci_mean(nest),
                   "s_mean": round(_mean(r["s"] for r in rets), 4), "d0_cm_mean": round(_mean(r["d0_cm"] for r in rets), 2),
                   "end_cm_mean": round(_mean(ends), 2), "failed_fixes": sum(r["failed"] for r in rets),
                   "fixes": sum(r["fixes"] for r in rets)},
        "find_ahead_cm": {"n": len(ahead), "mean": round(_mean(ahead), 3), "ci95": _ci_mean(ahead),
                          "sd": round(float(np.std(ahead, ddof=1)), 3)},
        "find_side_cm": {"n": len(side), "mean": round(_mean(side), 3), "rms": round(float(np.sqrt(np.mean(np.square(side)))), 3)},
        "survey_seen_cm": {"n": len(seen), "min": round(min(seen), 2) if seen else None,
                           "max": round(max(seen), 2) if seen else None, "geometry_ring_cm": [round(r, 3) for r in ring]},
        "avoidances": {"all": len(avoids), "by_robot": len(by_robot), "by_beacon": len(beacon),
                       "by_robot_within_zone": len(in_zone), "by_robot_outside": len(out_zone),
                       "share_within_150cm": round(sum(a["d_cm"] <= 150.0 for a in avoids) / len(avoids), 4) if avoids else None,
                       "mean_s": round(_mean(a["s"] for a in avoids), 4) if avoids else None,
                       "beacon_per_trip": round(len(beacon) / trips, 5) if trips else None,
                       "in_zone_pair_s": round(in_pairs, 1), "outside_pair_s": round(out_pairs, 1),
                       "per_10_min_6_robots": _per_10_min(trials, 6),
                       "share_of_robot_time_6_robots": _share(trials, 6)},
    }
    return {"values": values, "evidence": evidence}


def _trial_summary(t: dict) -> dict:
    """One trial's counts, for the record (its raw lists stay in its folder's effects.json)."""
    avoids = t["avoids"]
    return {"robots": t["robots"], "distribution": t["distribution"], "seed": t["seed"], "minutes": t["minutes"],
            "steps": t["steps"]["n"], "surveys": len(t["survey_s"]), "returns": len(t["returns"]),
            "avoidances": {"robot": sum(a["cause"] == "robot" for a in avoids),
                           "beacon": sum(a["cause"] == "beacon" for a in avoids),
                           "within_150cm": sum(a["d_cm"] <= 150.0 for a in avoids),
                           "share_of_robot_time": round(sum(a["s"] for a in avoids) / t["robot_seconds"], 4)},
            "exposure": t["exposure"], "collected": t["collected"], "wall_s": t.get("wall_s")}


def _ring_cm() -> tuple[float, float]:
    from host.calibration.records import survey_ring_cm

    return survey_ring_cm(RobotGeometry())


def _per_10_min(trials, n) -> list[float]:
    return [round(len(t["avoids"]) / t["minutes"] * 10.0, 1) for t in trials if t["robots"] == n]


def _share(trials, n) -> list[float]:
    return [round(sum(a["s"] for a in t["avoids"]) / t["robot_seconds"], 4) for t in trials if t["robots"] == n]


def calibrated_detection(profile: str) -> float | None:
    """The resource detection of the error model fitted from the profile's calibration, if fitted."""
    from sim.errormodel import get_error_model
    from sim.field_effects import fitted_path

    path = fitted_path(profile)
    return float(get_error_model(str(path)).resource_detection) if path.is_file() else None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", default="1,3,6")
    ap.add_argument("--distributions", default="clustered,powerlaw,random")
    ap.add_argument("--seeds", default="1,2")
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--profile", default="iant-2015")
    ap.add_argument("--out", type=Path, default=Path("runs/field-effects"))
    ap.add_argument("--reuse", action="store_true", help="take a trial already measured in --out (its effects.json) "
                                                           "instead of running it again")
    ap.add_argument("--note", help="a line kept with the values (how the machine was loaded, …)")
    ap.add_argument("--write", type=Path, help="the measured values (JSON), e.g. results/field-effects/iant-2015/measured.json")
    args = ap.parse_args()
    logging.basicConfig(level=logging.CRITICAL)
    profile = load_profile(args.profile)
    trials = []
    t_start, cpu_start, loads = time.time(), time.process_time(), []
    for robots in (int(r) for r in args.robots.split(",")):
        for dist in args.distributions.split(","):
            for seed in (int(s) for s in args.seeds.split(",")):
                out = args.out / f"{dist}-{robots}-{seed}"
                saved = out / "effects.json"
                if args.reuse and saved.is_file():  # a trial measured by an earlier call with the same options
                    row = json.loads(saved.read_text())
                    if row.get("minutes") == args.minutes and row.get("profile") == profile.name:
                        trials.append(row)
                        if row.get("load_average") is not None:
                            loads.append(row["load_average"])
                        continue
                if out.exists():
                    import shutil

                    shutil.rmtree(out)
                trial = Trial(TrialOptions(robots=robots, plan=make_plan(dist, seed), seed=seed, minutes=args.minutes,
                                           out=out, progress=False, prediction_runs=1, profile=profile))
                rec = Recorder(trial)
                t0 = time.perf_counter()
                with instrument(rec):
                    result = trial.run()
                row = summarise(trial, rec, args.minutes, ZONE_CM)
                row["collected"] = result["collected"]
                row["profile"] = profile.name
                row["wall_s"] = round(time.perf_counter() - t0, 1)
                row["load_average"] = round(os.getloadavg()[0], 1)
                trials.append(row)
                saved.write_text(json.dumps(row))
                loads.append(row["load_average"])
                a = row["avoids"]
                print(f"{dist} {robots} robots seed {seed}: {time.perf_counter() - t0:.0f} s; {row['steps']['n']} steps "
                      f"(mean {_mean(row['steps']['seconds']) if row['steps']['n'] else float('nan'):.3f} s), "
                      f"{len(a)} avoidances ({sum(x['cause'] == 'robot' for x in a)} of a robot), "
                      f"{len(row['returns'])} returns; collected {row['collected']}", file=sys.stderr, flush=True)
    summary = aggregate(trials, ZONE_CM, calibrated_detection(args.profile))
    summary["measured"] = {
        "command": "bench/field_effects.py " + " ".join(f"--{k} {v}" for k, v in (
            ("robots", args.robots), ("distributions", args.distributions), ("seeds", args.seeds),
            ("minutes", f"{args.minutes:g}"), ("profile", args.profile))),
        "profile": profile.name, "firmware": "standin", "nest_cm": NEST_CM,
        "wall_s_this_call": round(time.time() - t_start, 1), "cpu_s_this_call": round(time.process_time() - cpu_start, 1),
        "trials_wall_s": round(sum(t.get("wall_s", 0.0) for t in trials), 1),
        # at each trial's end (None: not recorded)
        "load_average": [round(min(loads), 1), round(max(loads), 1)] if loads else None,
        **({"note": args.note} if args.note else {}),
    }
    summary["trials"] = [_trial_summary(t) for t in trials]
    print(json.dumps({"values": summary["values"], "evidence": summary["evidence"]}, indent=1))
    if args.write:
        from harvester_common.storage import write_json_atomic

        args.write.parent.mkdir(parents=True, exist_ok=True)
        write_json_atomic(args.write, summary)
        print(f"wrote {args.write}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
