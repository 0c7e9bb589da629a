"""The field's effects as named world settings of the simulator: off by default (the paper's model).

The virtual field (host/field) differs from the grid in ways the grid can take as settings, each
with the field's own measured values (`bench/field_effects.py` measures them by running virtual
trials; `results/field-effects/PROFILE/measured.json` holds them, a named preset):

- `congestion`: robots take up space. The field's robots meet most near the beacon, where every
  trip begins and ends, and each meeting costs an avoidance manoeuvre (rotate until clear, drive
  30 cm). The grid keeps, in O(1) a tick, how many robots are within the nest's zone (the
  measured radius) and, per robot, the part of its last step, survey, return or wait spent there;
  at its next event it meets the others a Poisson number of times, at the field's rate per
  pair-tick of that exposure (another for the pair-ticks outside the zone, against every other
  robot), and each meeting delays it by the field's mean avoidance. A leg out of the nest meets
  the robots in the zone as it leaves, at the same rates, and a meeting ends it there, as a
  field robot's leg ends (host.robot.body: drive_within_fence avoids and returns; the robot
  searches where it stands, informed or not). One robot meets nobody and draws nothing: its hour
  is the hour without congestion.
- `motion`: continuous motion. A search step costs the field's base time plus its time per radian
  of the step's turn (the grid's: floor(|dθ|/(π/4 + 0.001)) + 2 ticks); straight travel goes at the
  field's speed along the Euclidean line (the grid's is one cell a tick on each axis, Chebyshev),
  each leg from the nest beginning with the field's turn to its heading; a survey takes the field's
  time (the grid's: 9 ticks).
- `localisation`: the fix at the beacon. After every search the robot localises where it stands
  (`fix_ticks`), its return ends the field's distance short of the beacon (`nest_stop_cells`), and
  at the nest it localises again, with the rounds that drive closer (`nest_ticks`: a return's time
  beyond its straight drive, of the returns nothing disturbed) and its meetings with the beacon
  itself, which a robot alone has too (`beacon_avoid_ticks` a trip).
- `search`: the search's reads. A field robot passing tags while it searches reads more of them
  than the calibration's detection trial (one aligned attempt at a tag, the paper's protocol)
  implies: the camera's window (about 1.6 × 1.2 cells, 12 cm ahead, sweeping an arc as the robot
  turns) reaches beyond the cell under its centre, and the robot aligns on a square it sees at the
  window's edge. The field measures, with its ground truth, at every search look: whether the cell
  under the camera's centre holds an untaken tag (the grid's resource visit), whether that tag was
  read (`search_cell_reads_per_visit`: the cell's own rate), and how many new tags the look read
  in all (`search_reads_per_visit`), beside the calibration's detection
  (`search_calibrated_detection`). In the grid a search step then reads its own cell at
  q0 = min(1, cell · s) and each of the two cells beside its step (heading ± 90°) at
  min(1, (reads − cell) · s / 2), s = p / calibrated, p the error model's detection (the fitted
  model's own p gives the field's rates; a better detector reads more). A tag read beside is found
  where it lies, the robot aligning onto it as the field's does.
- `footprint`: the survey's footprint. The down camera looks `camera_ahead_cells` ahead of the
  robot's centre, so at a find the robot stands that far behind the tag (give or take where in the
  view the tag lay), and the survey (a full turn in place) counts the cells of the ring its camera
  sweeps round the robot's centre (the field's geometry), not the 8 neighbours of the found cell:
  each cell with the chance that it lies in that ring, times the neighbour detection.

Fractional costs accumulate per robot (kernel: the robot's carry), so a mean of 1.3 ticks costs
1.3 ticks on average. The values are inputs measured in the field, never set from a collection.

A **field reading** (`--field-reading PROFILE`) is every effect on with PROFILE's measured values
together with the error model fitted from PROFILE's calibration
(`results/field-effects/PROFILE/PROFILE-fitted.toml`, `harvester errormodel fit`).
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import MISSING, dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from harvester_common.errors import UserError

EFFECTS = ("congestion", "motion", "localisation", "footprint", "search")
# What "all" meant in the records written before the `search` effect was measured (their values have
# no `search` group): such a record reads back as these four (FieldEffects.from_json).
EFFECTS_BEFORE_SEARCH = ("congestion", "motion", "localisation", "footprint")
PRESETS_DIR = Path(__file__).resolve().parents[1] / "results" / "field-effects"
DEFAULT_PRESET = "iant-2015"
MEASURED_FILE = "measured.json"
FITTED_SUFFIX = "-fitted.toml"  # PROFILE-fitted.toml: the model `harvester errormodel fit` wrote (named by its file)

# The kernel's array (sim.kernel.simulate's fx): the four switches, then the values, then the
# footprint's cells for each of FOOT_DIRS headings (a count, then FOOT_MAX (dx, dy, chance)).
FX_CONGESTION, FX_MOTION, FX_LOCALISATION, FX_FOOTPRINT = 0, 1, 2, 3
FX_TRAVEL, FX_DEPART, FX_STEP_BASE, FX_STEP_PER_RAD, FX_SURVEY = 4, 5, 6, 7, 8
FX_FIX, FX_NEST, FX_NEST_STOP = 9, 10, 11
FX_ZONE, FX_ZONE_RATE, FX_OUTSIDE_RATE, FX_AVOID = 12, 13, 14, 15
FX_FOOT = 16
FOOT_MAX = 40
FOOT_STRIDE = 1 + 3 * FOOT_MAX
FOOT_LEAST = 0.005  # a cell in the ring less often than this is left out
FOOT_DIRS = 32  # the robot's heading at a find, to 11.25°: the ring's cells depend on it
# the search effect, after the footprint's cells (so the earlier indices stay as they were)
FX_SEARCH = FX_FOOT + FOOT_DIRS * FOOT_STRIDE
FX_SEARCH_READS, FX_SEARCH_CELL, FX_SEARCH_CALIBRATED = FX_SEARCH + 1, FX_SEARCH + 2, FX_SEARCH + 3
N_FX = FX_SEARCH_CALIBRATED + 1


@dataclass(frozen=True)
class FieldValues:
    """The measured numbers, in the grid's units (ticks of 0.5 s, cells of 8 cm)."""
    # motion
    travel_cells_per_tick: float
    depart_turn_ticks: float
    step_base_ticks: float
    step_ticks_per_rad: float
    survey_ticks: float
    # localisation
    fix_ticks: float
    nest_ticks: float
    nest_stop_cells: float
    beacon_avoid_ticks: float  # per trip: the robot alone meets the beacon
    # congestion
    zone_cells: float
    zone_rate_per_pair_tick: float
    outside_rate_per_pair_tick: float
    avoid_ticks: float
    # footprint
    camera_ahead_cells: float
    camera_ahead_sd_cells: float
    camera_side_sd_cells: float
    ring_inner_cells: float
    ring_outer_cells: float
    # search (0: not measured, the error model's rate as it is; a record from before the effect has none)
    search_reads_per_visit: float = 0.0
    search_cell_reads_per_visit: float = 0.0  # 0: not measured apart (every read on the step's own cell)
    search_calibrated_detection: float = 0.0

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0 or v > 1e4:
                raise UserError(f"field effects: {f.name} must be a number in [0, 10000], got {repr(v)[:40]}")
            object.__setattr__(self, f.name, float(v))
        if self.travel_cells_per_tick <= 0:
            raise UserError("field effects: travel_cells_per_tick must be positive")
        if self.step_base_ticks <= 0:
            raise UserError("field effects: step_base_ticks must be positive (a search step takes time)")
        if self.search_cell_reads_per_visit > min(1.0, self.search_reads_per_visit or 1.0):
            raise UserError("field effects: search_cell_reads_per_visit is a share of the visits and of the reads")
        if self.search_calibrated_detection > 1.0:
            raise UserError("field effects: search_calibrated_detection is a probability (at most 1)")
        if self.ring_outer_cells < self.ring_inner_cells:
            raise UserError("field effects: ring_outer_cells must not be below ring_inner_cells")
        if max(len(footprint_cells(self, d)) for d in range(FOOT_DIRS // 8 + 1)) > FOOT_MAX:
            raise UserError(f"field effects: the survey's ring spans more than {FOOT_MAX} cells")

    @classmethod
    def from_json(cls, data, source: str) -> "FieldValues":
        """The `values` block of a measured.json: {effect: {name: value}} (or one flat table)."""
        if not isinstance(data, dict):
            raise UserError(f"{source}: 'values' must be an object")
        flat = {}
        for k, v in data.items():
            if isinstance(v, dict):
                flat.update(v)
            else:
                flat[k] = v
        names = {f.name for f in fields(cls)}
        optional = {f.name for f in fields(cls) if f.default is not MISSING}  # measured later: absent in older records
        missing = sorted(names - set(flat) - optional)
        unknown = sorted(map(str, set(flat) - names))
        if missing or unknown:
            raise UserError(f"{source}: field effects' values: "
                            + (f"missing {', '.join(missing)}" if missing else "")
                            + ("; " if missing and unknown else "")
                            + (f"unknown {', '.join(repr(k)[:40] for k in unknown[:5])}" if unknown else ""))
        return cls(**{k: flat[k] for k in names if k in flat})

    def by_effect(self) -> dict:
        """The values grouped by the effect that uses them."""
        names = [f.name for f in fields(self)]
        groups = {"motion": names[0:5], "localisation": names[5:9], "congestion": names[9:13],
                  "footprint": names[13:18], "search": names[18:21]}
        return {e: {n: getattr(self, n) for n in groups[e]} for e in EFFECTS}


QUADRATURE = 15  # points a side of the grid over where the found tag lay in the camera's view


def footprint_centres(v: FieldValues, direction: int) -> tuple[list[tuple[float, float]], int]:
    """Where the robot's centre may stand relative to its find, heading direction·2π/FOOT_DIRS (the
    QUADRATURE² grid of normal quantiles footprint_cells weighs alike), and how many cells out from
    the find any of them puts a cell of the ring."""
    from statistics import NormalDist

    z = [NormalDist().inv_cdf((k + 0.5) / QUADRATURE) for k in range(QUADRATURE)]
    a = direction * 2.0 * math.pi / FOOT_DIRS
    ux, uy = math.cos(a), math.sin(a)
    centres = [(-(v.camera_ahead_cells + v.camera_ahead_sd_cells * za) * ux + v.camera_side_sd_cells * zs * uy,
                -(v.camera_ahead_cells + v.camera_ahead_sd_cells * za) * uy - v.camera_side_sd_cells * zs * ux)
               for za in z for zs in z]
    reach = int(math.ceil(v.ring_outer_cells + v.camera_ahead_cells + 3 * v.camera_ahead_sd_cells
                          + 3 * v.camera_side_sd_cells)) + 1
    return centres, reach


@functools.lru_cache(maxsize=64)
def footprint_cells(v: FieldValues, direction: int) -> tuple[tuple[int, int, float], ...]:
    """The survey's cells round a find at (0, 0) by a robot heading direction·2π/FOOT_DIRS, each
    with the chance that its centre lies in the ring (inner…outer) round the robot's centre.
    The robot stands behind the tag it found: `camera_ahead_cells` ahead of the robot and to its
    side as the field measured them (normal, by their sd), so a cell's chance is the share of
    those places, on a fixed grid of normal quantiles, that put it in the ring. The find's own
    cell is left out (it is collected); in a fixed order (by chance, then offset)."""
    centres, reach = footprint_centres(v, direction)
    inner, outer = v.ring_inner_cells, v.ring_outer_cells
    # The centres' bounding box gives each cell its nearest and farthest centre within a hair; a cell
    # whose range is clear of both edges of the ring (by far more than hypot's last bit) is wholly in
    # or out, and only a cell across an edge is counted centre by centre: the same count, in a tenth
    # of the time.
    x_lo, x_hi = min(c[0] for c in centres), max(c[0] for c in centres)
    y_lo, y_hi = min(c[1] for c in centres), max(c[1] for c in centres)
    hair = 1e-9 * (1.0 + outer)
    out = []
    for dx in range(-reach, reach + 1):
        for dy in range(-reach, reach + 1):
            if not (dx or dy):
                continue
            near = math.hypot(max(x_lo - dx, 0.0, dx - x_hi), max(y_lo - dy, 0.0, dy - y_hi))
            far = math.hypot(max(abs(dx - x_lo), abs(dx - x_hi)), max(abs(dy - y_lo), abs(dy - y_hi)))
            if far < inner - hair or near > outer + hair:
                continue  # no centre puts it in the ring (w = 0)
            if near > inner + hair and far < outer - hair:
                inside = len(centres)
            else:
                inside = sum(inner <= math.hypot(dx - cx, dy - cy) <= outer for cx, cy in centres)
            w = inside / len(centres)
            if w >= FOOT_LEAST:
                out.append((-round(w, 9), dx, dy))
    return tuple((dx, dy, -w) for w, dx, dy in sorted(out))


def parse_effects(text) -> tuple[str, ...]:
    """none | all | names joined by ',' or '+' (congestion, motion, localisation, footprint, search), in
    EFFECTS order."""
    if text is None:
        return ()
    if isinstance(text, (tuple, list)):
        items = [str(x) for x in text]
    else:
        items = [x.strip() for x in str(text).replace("+", ",").split(",")]
    if items in (["none"], [""], []):
        return ()
    if items == ["all"]:
        return EFFECTS
    unknown = [x for x in items if x not in EFFECTS]
    if unknown:
        raise UserError(f"field effect {unknown[0][:40]!r}: use none, all, or some of {', '.join(EFFECTS)} "
                        "(joined by , or +)")
    if len(set(items)) != len(items):
        raise UserError(f"field effects {text!r}: an effect is named twice")
    return tuple(e for e in EFFECTS if e in items)


def effects_text(effects: tuple[str, ...]) -> str:
    """The canonical name of a set of effects: none, all, or names joined by +."""
    if not effects:
        return "none"
    return "all" if tuple(effects) == EFFECTS else "+".join(effects)


@dataclass(frozen=True)
class FieldEffects:
    """Which of the field's effects are on, with the values they take (a preset's)."""
    effects: tuple[str, ...] = ()
    preset: str | None = None  # the preset's name or file the values came from
    values: FieldValues | None = None
    reading: str | None = None  # the profile of a field reading (every effect and its fitted error model)
    measured: dict = field(default_factory=dict, compare=False, hash=False, repr=False)  # the preset's provenance

    def __post_init__(self):
        object.__setattr__(self, "effects", parse_effects(self.effects))
        if self.effects and self.values is None:
            raise UserError("field effects: values are needed when an effect is on")

    @property
    def on(self) -> bool:
        return bool(self.effects)

    @property
    def text(self) -> str:
        return effects_text(self.effects)

    def has(self, effect: str) -> bool:
        return effect in self.effects

    def without(self, *names: str) -> "FieldEffects":
        """The same values with the named effects off (an ablation: what each one costs)."""
        drop = parse_effects(list(names)) if names else ()
        return replace(self, effects=tuple(e for e in self.effects if e not in drop))

    def as_array(self) -> np.ndarray:
        """The kernel's fx array (all zeros when every effect is off); a fresh copy."""
        return _fx_array(self.effects, self.values).copy()

    def to_json(self) -> dict | None:
        """What config.json and strategy.json record (None when every effect is off)."""
        if not self.on:
            return None
        return {"effects": self.text, "preset": self.preset, "reading": self.reading,
                "values": self.values.by_effect()}

    @classmethod
    def from_json(cls, data) -> "FieldEffects":
        """A config's record back (None or absent: off, as in a run from before the setting)."""
        if data is None:
            return cls()
        if not isinstance(data, dict):
            raise ValueError("field_effects must be an object")
        # the values the run used, as recorded (not the preset's now: it may have been measured again)
        raw = data.get("values")
        values = FieldValues.from_json(raw, "field_effects")
        effects = parse_effects(data.get("effects"))
        if isinstance(raw, dict) and "search" not in raw and "search_reads_per_visit" not in raw:
            # recorded before the search effect: its "all" was the four effects of that time
            effects = tuple(e for e in effects if e in EFFECTS_BEFORE_SEARCH)
        return cls(effects, data.get("preset"), values, data.get("reading"))

    def describe_words(self) -> str:
        """In a printed line of conditions: nothing when off."""
        if not self.on:
            return ""
        if self.reading:
            return f", field reading {self.reading}"
        return f", field effects {self.text}"


@functools.lru_cache(maxsize=64)
def _fx_array(effects: tuple[str, ...], v: FieldValues | None) -> np.ndarray:
    """The kernel's fx array of a set of effects and their values (cached: the footprint's cells)."""
    fx = np.zeros(N_FX)
    if not effects:
        return fx
    fx[FX_CONGESTION] = "congestion" in effects
    fx[FX_MOTION] = "motion" in effects
    fx[FX_LOCALISATION] = "localisation" in effects
    fx[FX_FOOTPRINT] = "footprint" in effects
    fx[FX_SEARCH] = "search" in effects
    fx[FX_SEARCH_READS] = v.search_reads_per_visit
    fx[FX_SEARCH_CELL] = v.search_cell_reads_per_visit
    fx[FX_SEARCH_CALIBRATED] = v.search_calibrated_detection
    fx[FX_TRAVEL] = v.travel_cells_per_tick
    fx[FX_DEPART] = v.depart_turn_ticks
    fx[FX_STEP_BASE] = v.step_base_ticks
    fx[FX_STEP_PER_RAD] = v.step_ticks_per_rad
    fx[FX_SURVEY] = v.survey_ticks
    fx[FX_FIX] = v.fix_ticks
    fx[FX_NEST] = v.nest_ticks + v.beacon_avoid_ticks  # both at the nest, every trip
    fx[FX_NEST_STOP] = v.nest_stop_cells
    fx[FX_ZONE] = v.zone_cells
    fx[FX_ZONE_RATE] = v.zone_rate_per_pair_tick
    fx[FX_OUTSIDE_RATE] = v.outside_rate_per_pair_tick
    fx[FX_AVOID] = v.avoid_ticks
    for d in range(FOOT_DIRS):
        cells = footprint_cells(v, d)
        base = FX_FOOT + d * FOOT_STRIDE
        fx[base] = len(cells)
        for i, (dx, dy, w) in enumerate(cells):
            fx[base + 1 + 3 * i] = dx
            fx[base + 2 + 3 * i] = dy
            fx[base + 3 + 3 * i] = w
    return fx


def preset_path(name: str) -> Path:
    """A preset by name (results/field-effects/NAME/measured.json) or a measured.json file."""
    text = str(name)
    if text.endswith(".json") or "/" in text:
        return Path(text)
    return PRESETS_DIR / text / MEASURED_FILE


def named_presets() -> list[str]:
    return sorted(p.parent.name for p in PRESETS_DIR.glob(f"*/{MEASURED_FILE}"))


def readings() -> list[str]:
    """The profiles with a field reading: measured effects and a fitted error model."""
    return [p for p in named_presets() if fitted_path(p).is_file()]


def fitted_path(profile: str) -> Path:
    """The error model fitted from a profile's calibration."""
    return PRESETS_DIR / profile / f"{profile}{FITTED_SUFFIX}"


_PRESET_CACHE: dict[str, tuple[tuple, "FieldEffects"]] = {}


def load_preset(name: str | None = None) -> FieldEffects:
    """A preset's measured values, every effect off (make_field_effects switches them on)."""
    name = DEFAULT_PRESET if name is None else str(name)
    path = preset_path(name)
    try:
        info = path.stat()
        stamp = (info.st_mtime_ns, info.st_size)
    except OSError:
        known = ", ".join(named_presets()) or "none measured"
        raise UserError(f"field-effects preset {name[:80]!r}: no such preset ({known}) or measured.json file") from None
    cached = _PRESET_CACHE.get(str(path))
    if cached is not None and cached[0] == stamp:
        return cached[1]
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise UserError(f"{path}: cannot read the field effects' values ({exc})") from None
    if not isinstance(data, dict) or "values" not in data:
        raise UserError(f"{path}: a measured.json holds an object with 'values' (bench/field_effects.py --write)")
    values = FieldValues.from_json(data["values"], str(path))
    preset = name if path == PRESETS_DIR / name / MEASURED_FILE else str(path)
    out = FieldEffects((), preset, values, None, data.get("measured") or {})
    _PRESET_CACHE[str(path)] = (stamp, out)
    return out


def make_field_effects(effects, preset: str | None = None) -> FieldEffects:
    """The effects named (none, all, or a list) with a preset's values."""
    chosen = parse_effects(effects)
    if not chosen:
        return FieldEffects()
    base = load_preset(preset)
    return FieldEffects(chosen, base.preset, base.values, None, base.measured)


def field_reading(profile: str):
    """(FieldEffects with every effect, the error model fitted from the profile's calibration)."""
    from .errormodel import get_error_model

    text = str(profile)
    if "/" in text or text not in readings():
        raise UserError(f"field reading {text[:60]!r}: no measured profile of that name (measured: "
                        f"{', '.join(readings()) or 'none'}; results/field-effects/PROFILE/ holds measured.json "
                        f"and PROFILE{FITTED_SUFFIX})")
    base = load_preset(text)
    effects = FieldEffects(EFFECTS, base.preset, base.values, text, base.measured)
    return effects, get_error_model(str(fitted_path(text)))
