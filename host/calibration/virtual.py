"""The virtual field's operator: it watches each calibrating robot's true body (the ground truth
only a virtual trial has), does what a person at the floor does — marks where the robot stands
(to the centimetre, as a tape measure gives it), sets it down before a tag for a detection trial
(by hand: a couple of cm and a few degrees off), notes whether the tag lay under its camera — and
then runs the same extraction a real run gets (host.calibration.records) on that sheet and the
nest's records (host.nest.records). VirtualCalibration is what a virtual trial (host.field.trial)
calls: the operator, each robot's rounds and the files at the end.

It also writes the ground truth's own tables (`calibration/truth/`): travel and localisation from
the exact true positions, and for the detection rates the read probability the robot's camera
really had at each trial (its profile at where the tag truly lay), never the robot's reports. A fit
of those is the field's truth, to hold the protocol's fit against.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from harvester_common.storage import write_json_atomic, write_text_atomic
from harvester_common.units import CELL_CM, FENCE_CM
from host.nest.records import read_run
from host.robot.body import SURVEY_STEP_DEG, SURVEY_STEPS

from .records import (SURVEY_RING_CM, as_point, calibration_notes, footprint, observations, operator_csv_text,
                      read_operator_csv, table_text, write_observations)
from .report import calibration_report
from .rounds import PLACE_CM, calibrate_app

HAND_CM, HAND_DEG = 2.0, 5.0  # how far off a person sets a robot down (uniform, either way)


class VirtualOperator:
    def __init__(self, plan, seed: int):
        self.plan = plan
        self.rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(4,)))
        self.seen: dict[tuple[str, int], dict] = {}  # (robot, round) → step → what the operator saw
        # a detection trial is set at a tag of a pile, so the survey after it has neighbours to see
        self._pile_tags = [t for t in plan.tags if any(o is not t and math.hypot(o.x_cm - t.x_cm, o.y_cm - t.y_cm)
                                                       < 1.5 * CELL_CM for o in plan.tags)]

    def witness(self, name: str, robot):
        """The callback of one robot's rounds (host.calibration.rounds.Calibration's witness)."""
        body, view = robot.body, robot.down_view

        def see(step: str, rnd: int, found: str | None = None) -> None:
            s = self.seen.setdefault((name, rnd), {})
            if step == "stop":
                s["stop"] = (body.x, body.y)
            elif step == "place":
                s["placed_tag"] = self._place(body, robot.geometry)
            elif step == "aligned" and s.get("placed_tag") is not None:
                tag_id = self.plan.by_tag()[s["placed_tag"]].tag_id
                s["tag_centred"] = tag_id in {t for t, *_ in view.in_patch()}
                if s["tag_centred"]:  # the trial read it if its encounter's draw fell below its best look's
                    s["p_read"] = view.encounter_best(tag_id) if hasattr(view, "encounter_best") else 1.0
            elif step == "survey":
                s["survey"] = (body.x, body.y)
                s["p_survey"] = self._survey_probabilities(view, body, found)
        return see

    def _place(self, body, geometry) -> str:
        """Sets the body down facing the plan's nearest tag, its down camera PLACE_CM short of it."""
        tags = self._pile_tags or self.plan.tags
        t = min(tags, key=lambda t: math.hypot(t.x_cm - body.x, t.y_cm - body.y))
        facing = math.degrees(math.atan2(t.x_cm - body.x, t.y_cm - body.y)) + self.rng.uniform(-HAND_DEG, HAND_DEG)
        h = math.radians(facing)
        back = PLACE_CM + geometry.down_offset_cm
        side = self.rng.uniform(-HAND_CM, HAND_CM)
        body.x = t.x_cm - back * math.sin(h) + side * math.cos(h)
        body.y = t.y_cm - back * math.cos(h) - side * math.sin(h)
        body.heading = (facing + getattr(body, "compass_error", 0.0)) % 360.0  # it faces `facing`
        return t.tag

    def _survey_probabilities(self, view, body, found: str | None) -> dict[str, float]:
        """Each footprint tag's read probability at its best look of the survey: the survey's 36
        looks come after turns of 10° each, ending where it began, so the operator knows where the
        view lay at each (the tag must lie wholly in it to be read)."""
        centre = (body.x, body.y)
        tags = footprint(self.plan, centre, {found} if found else set())
        g = view.g
        limit_w, limit_h = view.half_w - 1.5, view.half_h - 1.5
        best = dict.fromkeys(tags, 0.0)
        by = self.plan.by_tag()
        for k in range(1, SURVEY_STEPS + 1):
            h = math.radians(body.facing + k * SURVEY_STEP_DEG)
            cx, cy = body.x + g.down_offset_cm * math.sin(h), body.y + g.down_offset_cm * math.cos(h)
            for tag in tags:
                t = by[tag]
                dx, dy = t.x_cm - cx, t.y_cm - cy
                forward, right = dx * math.sin(h) + dy * math.cos(h), dx * math.cos(h) - dy * math.sin(h)
                if abs(right) < limit_w and abs(forward) < limit_h:
                    p = view.read_probability(right, forward) if hasattr(view, "read_probability") else 1.0
                    best[tag] = max(best[tag], p)
        return best

    def sheet(self) -> list[dict]:
        rows = []
        for (robot, rnd), s in sorted(self.seen.items()):
            rows.append({"robot": robot, "round": rnd, "stop": s.get("stop"), "placed_tag": s.get("placed_tag"),
                         "tag_centred": s.get("tag_centred") if s.get("placed_tag") else None,
                         "survey": s.get("survey")})
        return rows

    def truth_tables(self, events) -> dict[str, list[list]]:
        """Travel and localisation from the exact true positions (no tape-measure rounding)."""
        tables = {"travel": [], "localisation": []}
        for key, steps in sorted(calibration_notes(events).items()):
            s = self.seen.get(key, {})
            stop, fix = steps.get("stop"), steps.get("fix")
            tag = stop.get("tag", "") if stop is not None else ""
            if stop is not None and "stop" in s and stop.get("detours") == 0:
                start, target = as_point(stop.get("start")), as_point(stop.get("target"))
                if start is not None and target is not None:
                    ex, ey = s["stop"]
                    tables["travel"].append([key[0], key[1], tag, round(math.dist(start, target), 3),
                                             round(ex - target[0], 3), round(ey - target[1], 3),
                                             target[0], target[1], round(ex, 3), round(ey, 3)])
            if fix is not None and fix.get("fixed") is True and "stop" in s and math.hypot(*s["stop"]) <= FENCE_CM:
                at = as_point(fix.get("estimate"))
                if at is not None:
                    tx, ty = s["stop"]
                    tables["localisation"].append([key[0], key[1], tag, round(math.hypot(tx, ty), 3),
                                                   round(at[0] - tx, 3), round(at[1] - ty, 3),
                                                   round(tx, 3), round(ty, 3), at[0], at[1]])
        return tables

    def expected_rates(self) -> dict[str, dict]:
        """The detection rates the cameras really had: the mean read probability over the trials."""
        trials = [s["p_read"] for s in self.seen.values() if s.get("tag_centred") and "p_read" in s]
        neighbours = [p for s in self.seen.values() if s.get("survey") for p in s.get("p_survey", {}).values()]
        return {"resource_detection": {"n": len(trials), "p": float(np.mean(trials)) if trials else None},
                "neighbour_detection": {"n": len(neighbours), "p": float(np.mean(neighbours)) if neighbours else None}}


def write_calibration(out: Path, db_path: Path, run_name: str, operator: VirtualOperator, plan,
                      profile: dict) -> dict:
    """The operator's sheet, the observations and the ground truth's, in OUT/calibration/; the
    run's record read from its finished nest database (host.nest.records)."""
    folder = Path(out) / "calibration"
    folder.mkdir(parents=True, exist_ok=True)
    events = read_run(db_path, run_name, finished=True)["events"]
    notes = calibration_notes(events)
    write_text_atomic(folder / "plan.csv", plan.csv_text())  # for `harvester calibration extract`
    sheet_path = folder / "operator.csv"
    write_text_atomic(sheet_path, operator_csv_text(operator.sheet()))
    sheet = read_operator_csv(sheet_path)  # the sheet as a real operator's is read
    counts = write_observations(folder, observations(events, plan, sheet))
    rates = operator.expected_rates()
    (folder / "truth").mkdir(exist_ok=True)
    for kind, rows in operator.truth_tables(events).items():
        write_text_atomic(folder / "truth" / f"{kind}.csv", table_text(kind, rows))
    write_json_atomic(folder / "truth" / "rates.json", rates)
    return {"rounds": len(notes), "observations": counts, "folder": str(folder),
            "profile": profile, "true_rates": rates,
            "survey_ring_cm": list(SURVEY_RING_CM)}


class VirtualCalibration:
    """A virtual trial's calibration, the trial's one entry point into calibration: the operator
    who watches the floor, each robot's rounds (the protocol a real robot runs, with the operator
    as its witness), and at the end the sheet, the observations, their fit and the report.

    plan: a host.plan.layout.Plan; rounds per robot (None: until `minutes`); hold_s: a robot's
    pause at each stop."""

    def __init__(self, plan, seed: int, hold_s: float, rounds: int | None, minutes: float):
        self.plan = plan
        self.hold_s = hold_s
        self.rounds = rounds
        self.minutes = minutes
        self.operator = VirtualOperator(plan, seed)

    def run_robot(self, app, name: str, robot, seed: int) -> int:
        """One robot's rounds on its opened app (host.robot.app.RobotApp); returns the rounds done."""
        return calibrate_app(app, self.plan, seed, self.hold_s, rounds=self.rounds, minutes=self.minutes,
                             witness=self.operator.witness(name, robot))

    def finish(self, out: Path, db_path: Path, run_name: str, profile: dict, rec: dict, plan_words: str,
               clock_words: str) -> dict:
        """After the trial's record (rec, trial.json's): the calibration's files and report.md;
        returns trial.json's `calibration` (with the fit's record as `fit`)."""
        cal = write_calibration(out, db_path, run_name, self.operator, self.plan, profile)
        cal["fit"] = calibration_report(out, {**rec, "calibration": cal}, plan_words, clock_words)
        return cal
