"""A calibration run's raw observations, from what a real operator has: the robots' reports (the
nest's `note` events of the protocol, host.calibration.rounds), the plan, and the operator's
sheet of what only a person at the floor can see.

The operator's sheet (`operator.csv`), one row per round of a robot:

    robot,round,stop_x_cm,stop_y_cm,placed_tag,tag_centred,survey_x_cm,survey_y_cm
    r1,0,123.5,-40,T017,yes,160,-52

- stop_x_cm, stop_y_cm: where the robot's centre stood when it stopped after travelling (a mark on
  the floor under it, measured from the beacon: x east, y north), empty when not measured;
- placed_tag: the tag the operator set the robot down before for the detection trial, empty for
  none; tag_centred: yes when that tag lay wholly under the down camera when the robot stopped
  aligning, no when not, empty when not seen;
- survey_x_cm, survey_y_cm: where the robot's centre stood during its survey, empty when none.

The four CSVs (columns in sim.errormodel_fit, which reads them), one row per observation:
- travel.csv: each leg with a measured stop, the mark against the robot's target; d the distance
  from the robot's fix to the target (legs the robot reports it had to go round another robot are
  left out: their end says more of the detour than of the dead reckoning);
- localisation.csv: each fix at a marked stop within the fence, the robot's fix against the mark;
  d the mark's distance from the beacon (every round: nothing is left out for a tag that was not
  read; a stop beyond the fence, where travel error took the robot, is no place a find lies);
- resource_detection.csv: each detection trial whose tag the operator saw centred: read or not;
- neighbour_detection.csv: each survey, every plan tag in the survey's footprint (the ring its down
  camera sweeps round the robot's centre, SURVEY_RING_CM), but the found tag: seen or not.
"""

from __future__ import annotations

import csv
import io
import math
import re
from pathlib import Path

from harvester_common.errors import UserError
from harvester_common.storage import write_text_atomic
from harvester_common.units import FENCE_CM
from host.nest.records import read_run
from host.plan.layout import Plan, load_plan
from host.robot.body import RobotGeometry
from host.robot.commands import add_app_mode
from host.robot.tags import parse_qr_payload
from sim.errormodel_fit import DETECTION_COLUMNS, POSITIONAL_COLUMNS

from .rounds import NOTE, calibrate_app

OPERATOR_COLUMNS = ("robot", "round", "stop_x_cm", "stop_y_cm", "placed_tag", "tag_centred", "survey_x_cm",
                    "survey_y_cm")
ROBOT_NAME = re.compile(r"[A-Za-z0-9_.:-]{1,64}")  # the nest's principal names (matched whole)
MAX_ROUND = 1_000_000
MAX_CM = 1500.0  # half the trial run's 30 m: travel error takes a robot far past the fence; beyond is a typing slip
YES, NO = ("yes", "y", "1", "true"), ("no", "n", "0", "false")


def survey_ring_cm(geometry: RobotGeometry = RobotGeometry(), width: int = 640, height: int = 480) -> tuple[float, float]:
    """The distances from the robot's centre at which a tag passes wholly through the down camera's
    view at some heading of a full turn (the view's centre circles at down_offset_cm)."""
    half_h = height / 2 / geometry.down_px_per_cm - 1.5
    return geometry.down_offset_cm - half_h, geometry.down_offset_cm + half_h


SURVEY_RING_CM = survey_ring_cm()


# ----------------------------------------------------------------------------- the operator's sheet


def _point_cells(at: str, names: tuple[str, str], cells: tuple[str, str]) -> tuple[float, float] | None:
    sx, sy = cells
    if (sx == "") != (sy == ""):
        raise UserError(f"{at}: give both {names[0]} and {names[1]}, or neither")
    if not sx:
        return None
    values = []
    for name, text_v in zip(names, cells):
        try:
            v = float(text_v)
        except ValueError:
            raise UserError(f"{at}: {name} must be a number of cm, got {text_v[:40]!r}") from None
        if not math.isfinite(v) or abs(v) > MAX_CM:
            raise UserError(f"{at}: {name} must lie within {MAX_CM:g} cm of the beacon, got {text_v[:40]!r}")
        values.append(v)
    return values[0], values[1]


def parse_operator_csv(text: str, where: str = "operator.csv") -> dict[tuple[str, int], dict]:
    """(robot, round) → {stop, placed_tag, tag_centred, survey}; a one-line UserError naming the line
    and the column for anything else."""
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
        robot, rnd, sx, sy, placed, centred, ux, uy = (c.strip() for c in row)
        if not ROBOT_NAME.fullmatch(robot):
            raise UserError(f"{at}: robot must be the robot's name (letters, digits, _.:-), got {robot[:40]!r}")
        if not (rnd.isascii() and rnd.isdigit() and int(rnd) <= MAX_ROUND):
            raise UserError(f"{at}: round must be a whole number 0…{MAX_ROUND}, got {rnd[:40]!r}")
        stop = _point_cells(at, ("stop_x_cm", "stop_y_cm"), (sx, sy))
        survey = _point_cells(at, ("survey_x_cm", "survey_y_cm"), (ux, uy))
        if placed and parse_qr_payload(placed) is None:
            raise UserError(f"{at}: placed_tag must be a tag's code (T000 …), got {placed[:40]!r}")
        c = centred.lower()
        if c not in YES + NO + ("",):
            raise UserError(f"{at}: tag_centred must be yes, no or empty, got {centred[:40]!r}")
        if c and not placed:
            raise UserError(f"{at}: tag_centred needs the placed_tag it speaks of")
        key = (robot, int(rnd))
        if key in out:
            raise UserError(f"{at}: robot {robot} round {rnd} is on the sheet twice")
        out[key] = {"stop": stop, "placed_tag": placed or None, "tag_centred": None if c == "" else c in YES,
                    "survey": survey}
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


def operator_csv_text(rows: list[dict]) -> str:
    """The sheet from rows of {robot, round, stop, placed_tag, tag_centred, survey} (None: empty)."""
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(OPERATOR_COLUMNS)

    def cm(p, i):
        return "" if p is None else f"{p[i]:.1f}"  # to the millimetre, as a tape measure reads

    for r in rows:
        c = r.get("tag_centred")
        w.writerow([r["robot"], r["round"], cm(r.get("stop"), 0), cm(r.get("stop"), 1), r.get("placed_tag") or "",
                    "" if c is None else ("yes" if c else "no"), cm(r.get("survey"), 0), cm(r.get("survey"), 1)])
    return out.getvalue()


# ----------------------------------------------------------------------------- the robots' reports


def as_point(value) -> tuple[float, float] | None:
    if (isinstance(value, list) and len(value) >= 2
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value[:2])):
        return float(value[0]), float(value[1])
    return None


STEPS = ("stop", "fix", "detection", "survey")


def calibration_notes(events: list[tuple[str, str, dict]]) -> dict[tuple[str, int], dict]:
    """(robot, round) → {step: data} of the protocol's notes (malformed ones are skipped: the
    nest stores any note a robot sends)."""
    rounds: dict[tuple[str, int], dict] = {}
    for robot, kind, data in events:
        if kind != "note" or not isinstance(data, dict) or data.get("what") != NOTE:
            continue
        rnd, step = data.get("round"), data.get("step")
        if isinstance(rnd, bool) or not isinstance(rnd, int) or step not in STEPS:
            continue
        rounds.setdefault((robot, rnd), {})[step] = data
    return rounds


def footprint(plan: Plan, centre: tuple[float, float], leave_out: set[str]) -> list[str]:
    """The plan's tags in the survey's footprint round a robot's centre, but those left out."""
    lo, hi = SURVEY_RING_CM
    return [t.tag for t in plan.tags
            if t.tag not in leave_out and lo <= math.hypot(t.x_cm - centre[0], t.y_cm - centre[1]) <= hi]


def observations(events, plan: Plan, sheet: dict[tuple[str, int], dict]) -> dict[str, list[list]]:
    """The four tables' rows."""
    by = plan.by_tag()
    out = {k: [] for k in (*POSITIONAL_COLUMNS, *DETECTION_COLUMNS)}
    for (robot, rnd), steps in sorted(calibration_notes(events).items()):
        marks = sheet.get((robot, rnd), {})
        stop, fix, mark = steps.get("stop"), steps.get("fix"), marks.get("stop")
        tag = stop.get("tag") if stop is not None and isinstance(stop.get("tag"), str) else ""
        if stop is not None and mark is not None and stop.get("detours") == 0:
            start, target = as_point(stop.get("start")), as_point(stop.get("target"))
            if start is not None and target is not None:
                out["travel"].append([robot, rnd, tag, round(math.dist(start, target), 2),
                                      round(mark[0] - target[0], 2), round(mark[1] - target[1], 2),
                                      target[0], target[1], mark[0], mark[1]])
        # The paper's finds lay within the fence: a stop beyond it (travel error) is no find's place.
        if fix is not None and fix.get("fixed") is True and mark is not None and math.hypot(*mark) <= FENCE_CM:
            at = as_point(fix.get("estimate"))
            if at is not None:
                out["localisation"].append([robot, rnd, tag, round(math.hypot(*mark), 2),
                                            round(at[0] - mark[0], 2), round(at[1] - mark[1], 2),
                                            mark[0], mark[1], at[0], at[1]])
        detection, placed = steps.get("detection"), marks.get("placed_tag")
        if detection is not None and placed in by and marks.get("tag_centred") is True:
            t = by[placed]
            out["resource_detection"].append([robot, rnd, placed, round(math.hypot(t.x_cm, t.y_cm), 2),
                                              int(detection.get("read") == placed)])
        survey, centre = steps.get("survey"), marks.get("survey")
        if survey is not None and centre is not None and isinstance(survey.get("seen"), list):
            found = survey.get("found") if survey.get("found") in by else None
            seen = {s for s in survey["seen"] if isinstance(s, int) and not isinstance(s, bool)}
            for other in footprint(plan, centre, {found} if found else set()):
                out["neighbour_detection"].append([robot, rnd, found or "", other, int(parse_qr_payload(other) in seen)])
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


class RobotRounds:
    """`harvester robot --calibration-plan PLAN.csv`: the rounds (host.calibration.rounds) on a real
    robot's app instead of foraging (host.robot.commands.add_app_mode)."""

    @staticmethod
    def add_arguments(p) -> None:
        p.add_argument("--calibration-plan", type=Path, metavar="PLAN.csv",
                       help="calibration rounds over the tags of this plan instead of foraging (README: calibration)")
        p.add_argument("--hold-seconds", type=float, default=20.0,
                       help="with --calibration-plan: how long the robot holds still at each stop for the operator "
                            "to mark it (default 20)")

    @staticmethod
    def run(app, args, seed: int) -> int | None:
        if args.calibration_plan is None:
            return None
        if not (math.isfinite(args.hold_seconds) and 0 <= args.hold_seconds <= 600):
            raise UserError("--hold-seconds must be 0…600")
        done = calibrate_app(app, load_plan(args.calibration_plan), seed, args.hold_seconds,
                             rounds=args.trips, minutes=args.minutes)
        print(f"done: {done} calibration rounds; {len(app.client.outbox)} records still queued")
        return 0


def register(sub) -> None:
    if "robot" in sub.choices:  # the robot's app runs the rounds too (host.cli registers the robot first)
        add_app_mode(sub.choices["robot"], RobotRounds)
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
    plan = load_plan(args.plan)
    sheet = read_operator_csv(args.operator)
    records = read_run(args.db, args.run)
    tables = observations(records["events"], plan, sheet)
    if not any(tables.values()):
        raise UserError(f"run {args.run!r}: no calibration records (was it run with the calibration rounds?)")
    counts = write_observations(args.out, tables)
    print(", ".join(f"{k} {n}" for k, n in counts.items()) + f" observations in {args.out}")
    return 0
