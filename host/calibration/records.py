"""A calibration run's raw observations, from what a real operator has: the robots' reports (the
nest's `note` events of the protocol, host.calibration.rounds), the plan, and the operator's
sheet of what only a person at the floor can see.

The operator's sheet (`operator.csv`), one row per round a robot stopped:

    robot,round,stop_x_cm,stop_y_cm,passed_over
    r1,0,123.5,-40,yes

- stop_x_cm, stop_y_cm: where the robot's centre stood when it stopped after travelling (a mark on
  the floor under it, measured from the beacon: x east, y north), empty when not measured;
- passed_over: yes when the down camera's strip went over the round's tag during the pass that
  followed, no when it did not, empty when not seen.

The four CSVs (columns in sim.errormodel_fit, which reads them), one row per observation:
localisation.csv (the first tag read in each pass, the find: the position the robot recorded
against the plan's, d from the beacon), travel.csv (the operator's stop against the robot's target, d the distance
from the robot's fix to the target; legs the robot reports it had to go round another robot
are left out), resource_detection.csv (each pass the operator saw go over
its tag: read or not), neighbour_detection.csv (each survey: every plan tag on the 8 cells
around the found tag's cell, seen or not — the simulator's neighbourhood).
"""

from __future__ import annotations

import csv
import io
import math
import re
from pathlib import Path

from sim.errormodel_fit import DETECTION_COLUMNS, POSITIONAL_COLUMNS
from harvester_common.errors import UserError
from harvester_common.storage import write_text_atomic

from host.field.plan import CELL_CM, Plan

from .rounds import NOTE

OPERATOR_COLUMNS = ("robot", "round", "stop_x_cm", "stop_y_cm", "passed_over")
ROBOT_NAME = re.compile(r"^[A-Za-z0-9_.:-]{1,64}$")  # the nest's principal names
MAX_ROUND = 1_000_000
MAX_CM = 1000.0  # twice the fence: a measurement beyond is a typing slip
YES, NO = ("yes", "y", "1", "true"), ("no", "n", "0", "false")


# ----------------------------------------------------------------------------- the operator's sheet


def parse_operator_csv(text: str, where: str = "operator.csv") -> dict[tuple[str, int], dict]:
    """(robot, round) → {stop: (x, y) | None, passed_over: bool | None}; a one-line UserError naming
    the line and the column for anything else."""
    try:
        rows = list(csv.reader(io.StringIO(text)))
    except csv.Error as exc:
        raise UserError(f"{where}: not a CSV ({exc})") from None
    if not rows or tuple(h.strip().lower() for h in rows[0]) != OPERATOR_COLUMNS:
        raise UserError(f"{where}: the first line must be {','.join(OPERATOR_COLUMNS)}")
    out: dict[tuple[str, int], dict] = {}
    for line, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        at = f"{where}:{line}"
        if len(row) != len(OPERATOR_COLUMNS):
            raise UserError(f"{at}: expected {len(OPERATOR_COLUMNS)} fields ({','.join(OPERATOR_COLUMNS)}), "
                            f"got {len(row)}")
        robot, rnd, sx, sy, passed = (c.strip() for c in row)
        if not ROBOT_NAME.fullmatch(robot):
            raise UserError(f"{at}: robot must be the robot's name (letters, digits, _.:-), got {robot[:40]!r}")
        if not (rnd.isascii() and rnd.isdigit() and int(rnd) <= MAX_ROUND):
            raise UserError(f"{at}: round must be a whole number 0…{MAX_ROUND}, got {rnd[:40]!r}")
        if (sx == "") != (sy == ""):
            raise UserError(f"{at}: give both stop_x_cm and stop_y_cm, or neither")
        stop = None
        if sx:
            values = []
            for name, text_v in (("stop_x_cm", sx), ("stop_y_cm", sy)):
                try:
                    v = float(text_v)
                except ValueError:
                    raise UserError(f"{at}: {name} must be a number of cm, got {text_v[:40]!r}") from None
                if not math.isfinite(v) or abs(v) > MAX_CM:
                    raise UserError(f"{at}: {name} must lie within {MAX_CM:g} cm of the beacon, got {text_v[:40]!r}")
                values.append(v)
            stop = (values[0], values[1])
        p = passed.lower()
        if p not in YES + NO + ("",):
            raise UserError(f"{at}: passed_over must be yes, no or empty, got {passed[:40]!r}")
        key = (robot, int(rnd))
        if key in out:
            raise UserError(f"{at}: robot {robot} round {rnd} is on the sheet twice")
        out[key] = {"stop": stop, "passed_over": None if p == "" else p in YES}
    return out


def read_operator_csv(path: Path) -> dict[tuple[str, int], dict]:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise UserError(f"{path}: no such operator sheet") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: cannot read the operator sheet ({exc})") from None
    return parse_operator_csv(text, str(path))


def operator_csv_text(rows: list[tuple[str, int, tuple[float, float] | None, bool | None]]) -> str:
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(OPERATOR_COLUMNS)
    for robot, rnd, stop, passed in rows:
        w.writerow([robot, rnd, "" if stop is None else f"{stop[0]:.0f}", "" if stop is None else f"{stop[1]:.0f}",
                    "" if passed is None else ("yes" if passed else "no")])
    return out.getvalue()


# ----------------------------------------------------------------------------- the robots' reports


def _point(value) -> tuple[float, float] | None:
    if (isinstance(value, list) and len(value) >= 2
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value[:2])):
        return float(value[0]), float(value[1])
    return None


def calibration_notes(events: list[tuple[str, str, dict]]) -> dict[tuple[str, int], dict]:
    """(robot, round) → {step: data} of the protocol's notes (malformed ones are skipped: the
    nest stores any note a robot sends)."""
    rounds: dict[tuple[str, int], dict] = {}
    for robot, kind, data in events:
        if kind != "note" or not isinstance(data, dict) or data.get("what") != NOTE:
            continue
        rnd, step = data.get("round"), data.get("step")
        if isinstance(rnd, bool) or not isinstance(rnd, int) or step not in ("stop", "pass", "survey"):
            continue
        rounds.setdefault((robot, rnd), {})[step] = data
    return rounds


def _neighbours(plan: Plan, tag: str) -> list[str]:
    """The plan's tags on the 8 cells around a tag's cell (the simulator's neighbourhood)."""
    by = plan.by_tag()
    t = by[tag]
    reach = 1.5 * CELL_CM
    return [o.tag for o in plan.tags if o.tag != tag and abs(o.x_cm - t.x_cm) < reach and abs(o.y_cm - t.y_cm) < reach]


def observations(events, plan: Plan, sheet: dict[tuple[str, int], dict]) -> dict[str, list[list]]:
    """The four tables' rows."""
    from host.robot.tags import parse_qr_payload

    by = plan.by_tag()
    out = {k: [] for k in (*POSITIONAL_COLUMNS, *DETECTION_COLUMNS)}
    for (robot, rnd), steps in sorted(calibration_notes(events).items()):
        marks = sheet.get((robot, rnd), {})
        stop = steps.get("stop")
        # A leg that met another robot went round it: its end says more of the detour than of the
        # dead reckoning the simulator's travel error stands for (its robots pass through each other).
        if stop is not None and stop.get("tag") in by and marks.get("stop") is not None and stop.get("detours") == 0:
            start, target = _point(stop.get("start")), _point(stop.get("target"))
            if start is not None and target is not None:
                sx, sy = marks["stop"]
                out["travel"].append([robot, rnd, stop["tag"], round(math.dist(start, target), 2),
                                      round(sx - target[0], 2), round(sy - target[1], 2),
                                      target[0], target[1], sx, sy])
        passed = steps.get("pass")
        if passed is None or passed.get("tag") not in by:
            continue
        # The first tag read in a pass is the find: one observation per pass, as the paper's one
        # estimate per find (the other reads of a pass share its pose error, so are not independent).
        reads = passed.get("reads") if isinstance(passed.get("reads"), list) else []
        first = reads[0] if reads and isinstance(reads[0], list) and len(reads[0]) == 3 else None
        at = _point(first[1:]) if first is not None else None
        if at is not None and isinstance(first[0], str) and first[0] in by:
            t = by[first[0]]
            out["localisation"].append([robot, rnd, first[0], round(math.hypot(t.x_cm, t.y_cm), 2),
                                        round(at[0] - t.x_cm, 2), round(at[1] - t.y_cm, 2),
                                        t.x_cm, t.y_cm, at[0], at[1]])
        tag = passed["tag"]
        detected = passed.get("detected") is True
        t = by[tag]
        if marks.get("passed_over") and not passed.get("obstructed"):
            out["resource_detection"].append([robot, rnd, tag, round(math.hypot(t.x_cm, t.y_cm), 2), int(detected)])
        survey = steps.get("survey")
        if survey is not None and survey.get("found") in by and isinstance(survey.get("seen"), list):
            found = survey["found"]
            seen = {s for s in survey["seen"] if isinstance(s, int) and not isinstance(s, bool)}
            for other in _neighbours(plan, found):
                out["neighbour_detection"].append([robot, rnd, found, other, int(parse_qr_payload(other) in seen)])
    return out


def table_text(kind: str, rows: list[list]) -> str:
    columns = {**POSITIONAL_COLUMNS, **DETECTION_COLUMNS}[kind]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    w.writerows(rows)
    return buf.getvalue()


def write_observations(folder: Path, tables: dict[str, list[list]]) -> dict[str, int]:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for kind, rows in tables.items():
        write_text_atomic(folder / f"{kind}.csv", table_text(kind, rows))
    return {k: len(v) for k, v in tables.items()}


# ----------------------------------------------------------------------------- the command


def register(sub) -> None:
    p = sub.add_parser("calibration", help="a calibration run's observations, from the nest and the operator's sheet")
    csub = p.add_subparsers(dest="calibration_command", metavar="COMMAND", required=True)
    e = csub.add_parser("extract", help="write the four observation CSVs of a calibration run (a real trial)")
    e.add_argument("--run", required=True, help="the run's name")
    e.add_argument("--db", type=Path, required=True, help="the nest's database file")
    e.add_argument("--plan", type=Path, required=True, help="the plan.csv the tags were laid from")
    e.add_argument("--operator", type=Path, required=True,
                   help=f"the operator's sheet ({','.join(OPERATOR_COLUMNS)})")
    e.add_argument("-o", "--out", type=Path, required=True, help="the folder for the CSVs (then: errormodel fit OUT)")
    e.set_defaults(func=cmd_extract)


def cmd_extract(args) -> int:
    from host.field.plan import load_plan
    from host.field.report import read_run

    plan = load_plan(args.plan)
    sheet = read_operator_csv(args.operator)
    records = read_run(args.db, args.run)
    tables = observations(records["events"], plan, sheet)
    if not any(tables.values()):
        raise UserError(f"run {args.run!r}: no calibration records (was it run with the calibration rounds?)")
    counts = write_observations(args.out, tables)
    print(", ".join(f"{k} {n}" for k, n in counts.items()) + f" observations in {args.out}")
    return 0
