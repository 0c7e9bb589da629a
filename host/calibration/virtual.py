"""The virtual field's operator: it watches each calibrating robot's true body (the ground truth
only a virtual trial has), fills in the operator's sheet as a person with a tape measure would
(stops to the centimetre; whether the camera's strip went over the tag), and then runs the same
extraction a real run gets (host.calibration.records) on that sheet and the nest's records.

It also writes the ground truth's own observations (`calibration/truth/`): travel from the
robot's true start to the exact true stop, localisation as the robot's estimated pose against
its true pose at each read; detection as on the sheet. A fit of those is the field's truth, to
hold the protocol's fit against.
"""

from __future__ import annotations

import math
from pathlib import Path

from harvester_common.storage import write_text_atomic

from host.robot.body import RobotGeometry

from .records import observations, operator_csv_text, read_operator_csv, table_text, write_observations

_CAMERA = RobotGeometry()
HALF_WIDTH_CM = 640 / 2 / _CAMERA.down_px_per_cm - 1.5  # the strip the down camera reads whole tags in
HALF_DEPTH_CM = 480 / 2 / _CAMERA.down_px_per_cm - 1.5


class VirtualOperator:
    def __init__(self):
        self.seen: dict[tuple[str, int], dict] = {}  # (robot, round) → step → true (x, y, heading)
        self.reads: dict[tuple[str, int], list] = {}  # (robot, round) → [(tag, estimate, truth)]

    def witness(self, name: str, body):
        def see(step: str, rnd: int, tag: str | None = None, estimate=None) -> None:
            truth = (body.x, body.y, body.heading)
            if step == "read":
                self.reads.setdefault((name, rnd), []).append((tag, (estimate.x, estimate.y), truth))
            else:
                self.seen.setdefault((name, rnd), {})[step] = truth
        return see

    def passed_over(self, key: tuple[str, int], tag_xy: tuple[float, float]) -> bool | None:
        """Whether the down camera's strip went over the tag between the pass's start and end."""
        s = self.seen.get(key, {})
        if "pass_start" not in s or "pass_end" not in s:
            return None
        (x0, y0, h0), (x1, y1, h1) = s["pass_start"], s["pass_end"]
        off = _CAMERA.down_offset_cm
        c0 = (x0 + off * math.sin(math.radians(h0)), y0 + off * math.cos(math.radians(h0)))
        c1 = (x1 + off * math.sin(math.radians(h1)), y1 + off * math.cos(math.radians(h1)))
        length = math.dist(c0, c1)
        if length < 1.0:
            return False
        ux, uy = (c1[0] - c0[0]) / length, (c1[1] - c0[1]) / length
        dx, dy = tag_xy[0] - c0[0], tag_xy[1] - c0[1]
        along, lateral = dx * ux + dy * uy, abs(dx * uy - dy * ux)
        return lateral < HALF_WIDTH_CM and -HALF_DEPTH_CM < along < length + HALF_DEPTH_CM

    def sheet(self, notes: dict, plan) -> list:
        by = plan.by_tag()
        rows = []
        for key in sorted(set(self.seen) & set(notes)):
            s = self.seen[key]
            stop = s["stop"][:2] if "stop" in s else None
            tag = (notes[key].get("pass") or notes[key].get("stop") or {}).get("tag")
            passed = self.passed_over(key, (by[tag].x_cm, by[tag].y_cm)) if tag in by else None
            rows.append((key[0], key[1], stop, passed))
        return rows

    def truth_tables(self, events, plan, sheet: dict) -> dict[str, list[list]]:
        from .records import _point, calibration_notes

        tables = observations(events, plan, sheet)  # detection as on the sheet
        by = plan.by_tag()
        travel, localisation = [], []
        for key, steps in sorted(calibration_notes(events).items()):
            s = self.seen.get(key, {})
            stop = steps.get("stop")
            if stop is not None and "start" in s and "stop" in s and stop.get("tag") in by and stop.get("detours") == 0:
                target = _point(stop.get("target"))
                if target is not None:
                    (sx, sy, _), (ex, ey, _) = s["start"], s["stop"]
                    travel.append([key[0], key[1], stop["tag"], round(math.dist((sx, sy), target), 3),
                                   round(ex - target[0], 3), round(ey - target[1], 3),
                                   target[0], target[1], round(ex, 3), round(ey, 3)])
            for tag, est, truth in self.reads.get(key, [])[:1]:  # the find, as on the sheet's side
                if tag in by:
                    t = by[tag]
                    localisation.append([key[0], key[1], tag, round(math.hypot(t.x_cm, t.y_cm), 2),
                                         round(est[0] - truth[0], 3), round(est[1] - truth[1], 3),
                                         round(truth[0], 3), round(truth[1], 3), round(est[0], 3), round(est[1], 3)])
        tables["travel"], tables["localisation"] = travel, localisation
        return tables


def write_calibration(trial) -> dict:
    """The operator's sheet, the observations and the ground truth's, in TRIAL/calibration/."""
    from host.field.report import read_run

    from .records import calibration_notes

    folder = Path(trial.out) / "calibration"
    folder.mkdir(parents=True, exist_ok=True)
    events = read_run(trial.db_path, trial.run_name)["events"]
    notes = calibration_notes(events)
    op = trial.operator
    write_text_atomic(folder / "plan.csv", trial.o.plan.csv_text())  # for `harvester calibration extract`
    sheet_path = folder / "operator.csv"
    write_text_atomic(sheet_path, operator_csv_text(op.sheet(notes, trial.o.plan)))
    sheet = read_operator_csv(sheet_path)  # the sheet as a real operator's is read
    counts = write_observations(folder, observations(events, trial.o.plan, sheet))
    truth = op.truth_tables(events, trial.o.plan, sheet)
    (folder / "truth").mkdir(exist_ok=True)
    for kind, rows in truth.items():
        write_text_atomic(folder / "truth" / f"{kind}.csv", table_text(kind, rows))
    rounds = len(notes)
    return {"rounds": rounds, "observations": counts, "folder": str(folder),
            "noise": trial.o.noise.to_json()}
