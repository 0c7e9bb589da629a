"""A virtual trial's own files beside the nest's database: what only the trial knows.

- truth.csv: the ground truth, each robot's true pose every TRUTH_EVERY_S simulated seconds
  (t_s since the trial's start, x_cm and y_cm from the beacon, y north, facing_deg a compass
  bearing: degrees clockwise from north, where the chassis really faces);
- trial.json's faults (each begin and end, at simulated seconds) and its run name;
- plan.csv: the floor it ran on (host.plan.layout).

A real run has neither: its record is the nest's database alone.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass
from pathlib import Path

from harvester_common.errors import UserError
from harvester_common.storage import write_text_atomic

TRUTH_COLUMNS = ("t_s", "robot", "x_cm", "y_cm", "facing_deg")
MAX_TRUTH_ROWS = 10_000_000  # a day of 64 robots sampled each second is 5.5 million


@dataclass(frozen=True)
class TruePose:
    t_s: float
    robot: str
    x_cm: float
    y_cm: float
    facing_deg: float


def truth_text(truth: dict[str, list[tuple[float, float, float]]], facing: dict[str, list[float]]) -> str:
    """truth.csv of the trial's samples, in time order (robot by robot within an instant)."""
    rows = sorted(((t, name, x, y, f) for name, pts in truth.items()
                   for (t, x, y), f in zip(pts, facing.get(name, ()))), key=lambda r: r[0])
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(TRUTH_COLUMNS)
    for t, name, x, y, f in rows:
        w.writerow((f"{t:g}", name, f"{x:g}", f"{y:g}", f"{f:g}"))
    return out.getvalue()


def write_truth(path: Path, truth: dict, facing: dict) -> Path:
    write_text_atomic(path, truth_text(truth, facing))
    return Path(path)


def read_truth(path: Path) -> list[TruePose]:
    """The true poses of truth.csv, in time order; a file a trial did not write is refused with
    its line named."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: cannot read the ground truth ({exc})") from None
    rows = csv.reader(io.StringIO(text, newline=""))
    try:
        header = next(rows, None)
        if header is None or tuple(header) != TRUTH_COLUMNS:
            raise UserError(f"{path}: the ground truth's first line is {','.join(TRUTH_COLUMNS)}")
        out: list[TruePose] = []
        for line, row in enumerate(rows, start=2):
            if len(row) != len(TRUTH_COLUMNS):
                raise UserError(f"{path}:{line}: expected {len(TRUTH_COLUMNS)} fields, got {len(row)}")
            try:
                t, x, y, f = (float(row[i]) for i in (0, 2, 3, 4))
            except ValueError:
                raise UserError(f"{path}:{line}: t_s, x_cm, y_cm and facing_deg must be numbers") from None
            if not all(math.isfinite(v) for v in (t, x, y, f)) or t < 0:
                raise UserError(f"{path}:{line}: the numbers must be finite, t_s not negative")
            if not row[1] or len(row[1]) > 64:
                raise UserError(f"{path}:{line}: a robot's name is 1-64 characters")
            if out and t < out[-1].t_s:
                raise UserError(f"{path}:{line}: the samples go back in time")
            out.append(TruePose(t, row[1], x, y, f))
            if len(out) > MAX_TRUTH_ROWS:
                raise UserError(f"{path}: more than {MAX_TRUTH_ROWS} samples")
    except csv.Error as exc:
        raise UserError(f"{path}: not a CSV file ({exc})") from None
    return out


@dataclass(frozen=True)
class TrialFaults:
    run: str | None  # the nest's run the trial was
    faults: list[dict]  # {"kind", "phase", "t", "robot"}, t in simulated seconds since the start


def read_trial(path: Path) -> TrialFaults:
    """The run name and the faults of a trial.json; a file that is not one is refused."""
    path = Path(path)
    try:
        rec = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise UserError(f"{path}: cannot read the trial's record ({exc})") from None
    if not isinstance(rec, dict):
        raise UserError(f"{path}: not a trial's record (a JSON object)")
    run = rec.get("run")
    if run is not None and not isinstance(run, str):
        raise UserError(f"{path}: run must be a name")
    faults = rec.get("faults") or []
    if not isinstance(faults, list):
        raise UserError(f"{path}: faults must be a list")
    out = []
    for i, f in enumerate(faults):
        ok = (isinstance(f, dict) and isinstance(f.get("kind"), str) and isinstance(f.get("phase"), str)
              and isinstance(f.get("t"), (int, float)) and not isinstance(f.get("t"), bool)
              and math.isfinite(f["t"]) and f["t"] >= 0 and isinstance(f.get("robot"), (str, type(None))))
        if not ok:
            raise UserError(f"{path}: faults[{i}] is not a fault (kind, phase, t ≥ 0, robot)")
        out.append({"kind": f["kind"], "phase": f["phase"], "t": float(f["t"]), "robot": f["robot"]})
    return TrialFaults(run, sorted(out, key=lambda f: f["t"]))
