"""The API's request bodies, validated by pydantic: ids, finite numbers, sizes.

Coordinates are checked against the run's arena by the store (the arena belongs to the run).
"""

from __future__ import annotations

import json
import math
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from harvester_common.params import NAMES
from harvester_common.units import ARENA_M, TICK_S

from .principals import NAME_PATTERN

Name = Annotated[str, Field(pattern=NAME_PATTERN, description="1-64 of [A-Za-z0-9_.-]")]
RequestId = Annotated[str, Field(pattern=r"^[A-Za-z0-9_.:-]{1,64}$",
                                 description="chosen by the robot; a retry repeats it")]
TagId = Annotated[str, Field(pattern=r"^[A-Za-z0-9_.:-]{1,64}$", description="the QR code's text")]
Metres = Annotated[float, Field(allow_inf_nan=False, ge=-1e4, le=1e4)]
Seq = Annotated[int, Field(ge=0, le=2**62)]
MAX_AGE_S = 366 * 86400.0  # older than any run: a robot's clock gone wrong, not a late record
Age = Annotated[float, Field(
    allow_inf_nan=False, ge=0, le=MAX_AGE_S,
    description="seconds the record waited on the robot before this request, by the robot's own clock "
                "(its outbox). The nest takes it as made at its arrival minus this age: made at or before "
                "the run's stop, it is stored even after the stop; made after it, or before the run began, "
                "it is refused (409). Absent or null: made on arrival")]

STATES = ("at_nest", "travel", "search", "survey", "return", "avoid", "idle")
EVENT_KINDS = ("find", "deliver", "pheromone_laid", "pheromone_followed", "site_fidelity",
               "uninformed", "obstacle", "note", "error", "strategy")
MAX_RECORDS = 1000
MAX_EVENT_DATA = 4096


MAX_DEPTH = 32  # nesting of a body's JSON (event data is the only free-form part)


def _safe(value, depth: int = 0) -> bool:
    """unsafe_value's question without naming where: True when nothing is unsafe (the common case,
    answered without building a field's name for every value)."""
    if depth > MAX_DEPTH:
        return False
    if isinstance(value, str):
        try:
            value.encode("utf-8")
        except UnicodeEncodeError:
            return False
        return True
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, dict):
        return all((not isinstance(k, str) or _safe(k, depth + 1)) and _safe(v, depth + 1) for k, v in value.items())
    if isinstance(value, (list, tuple)):
        return all(_safe(v, depth + 1) for v in value)
    return True


def unsafe_value(value, where: str = "", depth: int = 0) -> str | None:
    """Where a request's raw JSON holds what no field may: a non-finite number (NaN, ±Infinity,
    1e999 read as infinity), a lone surrogate in any text or key, too deep a nesting."""
    if depth == 0 and _safe(value):
        return None
    if depth > MAX_DEPTH:
        return f"{where or 'body'}: nested more than {MAX_DEPTH} deep"
    if isinstance(value, float) and not math.isfinite(value):
        return f"{where or 'body'}: numbers must be finite (NaN, Infinity and 1e999 are not)"
    if isinstance(value, str):
        try:
            value.encode("utf-8")
        except UnicodeEncodeError:
            return f"{where or 'body'}: text must be valid Unicode (a lone surrogate is not)"
    if isinstance(value, dict):
        for k, v in value.items():
            name = f"{where}.{k}" if where else str(k)
            found = unsafe_value(k, name, depth + 1) if isinstance(k, str) else None
            found = found or unsafe_value(v, name, depth + 1)
            if found:
                return found.encode("utf-8", "backslashreplace").decode()
    if isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            found = unsafe_value(v, f"{where}[{i}]", depth + 1)
            if found:
                return found
    return None


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")

    @model_validator(mode="before")
    @classmethod
    def _safe_values(cls, data):
        # Checked before any field, so every model refuses these with a 422 naming the field
        # (they used to reach the database or the error reply, which gave a 500).
        found = unsafe_value(data)
        if found:
            raise ValueError(found)
        return data


class StrictTypes(Strict):
    """What robots write: a JSON number where a number is due (not "0", nor true read as 1),
    a whole number where one is due (a float 1.0 for a seq is refused too)."""
    model_config = ConfigDict(extra="forbid", strict=True)


class NewPrincipal(Strict):
    name: Name


class Arena(Strict):
    width_m: float = Field(ARENA_M, gt=0, le=2000, allow_inf_nan=False)
    height_m: float = Field(ARENA_M, gt=0, le=2000, allow_inf_nan=False)


class NewRun(Strict):
    name: Name
    distribution: str = Field("unspecified", pattern=r"^[a-z0-9_]{1,32}$",
                              description="clustered, powerlaw, random, large, or your own name")
    parameters: dict[str, float] | None = Field(
        None, description="the 7 CPFA parameters the robots run, or null for their own")
    rate_pheromone_decay: float | None = Field(None, ge=0, le=1e3, allow_inf_nan=False,
                                               description="λ_pd per tick, when parameters is null")
    arena: Arena = Field(default_factory=Arena)
    tick_seconds: float = Field(TICK_S, gt=0, le=3600, allow_inf_nan=False)
    seed: int = Field(0, ge=0, le=2**63 - 1)
    notes: str = Field("", max_length=2000)

    @field_validator("parameters")
    @classmethod
    def _known_parameters(cls, v):
        if v is not None:
            unknown = set(v) - set(NAMES)
            missing = set(NAMES) - set(v)
            if unknown or missing:
                raise ValueError(f"need exactly the 7 CPFA parameters {', '.join(NAMES)}"
                                 + (f"; unknown: {', '.join(sorted(unknown))}" if unknown else "")
                                 + (f"; missing: {', '.join(sorted(missing))}" if missing else ""))
        return v


class Claim(StrictTypes):
    tag: TagId
    request_id: RequestId
    x: Metres
    y: Metres
    age_s: Age | None = None


class NewPheromone(StrictTypes):
    x: Metres
    y: Metres
    count: int = Field(ge=1, le=255, description="c: 1 + the neighbouring tags seen at the find")
    request_id: RequestId
    age_s: Age | None = None


class Empty(Strict):
    pass


class Pose(StrictTypes):
    seq: Seq
    t: float | None = Field(None, allow_inf_nan=False, description="the robot's own clock, seconds")
    x: Metres
    y: Metres
    heading_deg: float = Field(ge=0, le=360, allow_inf_nan=False, description="compass, 0 = north; 360 is 0")
    state: Literal[STATES]  # type: ignore[valid-type]
    age_s: Age | None = None

    @field_validator("heading_deg")
    @classmethod
    def _wrap(cls, v):
        return 0.0 if v == 360 else v  # a rounded 359.999 is still north


class Event(StrictTypes):
    seq: Seq
    t: float | None = Field(None, allow_inf_nan=False)
    kind: Literal[EVENT_KINDS]  # type: ignore[valid-type]
    data: dict = Field(default_factory=dict)
    age_s: Age | None = None

    @field_validator("data")
    @classmethod
    def _small(cls, v):
        if len(json.dumps(v)) > MAX_EVENT_DATA:
            raise ValueError(f"data is over {MAX_EVENT_DATA} bytes of JSON")
        return v


class Telemetry(StrictTypes):
    poses: list[Pose] = Field(default_factory=list, max_length=MAX_RECORDS)
    events: list[Event] = Field(default_factory=list, max_length=MAX_RECORDS)


# ---- replies (documented in the OpenAPI schema; the robot app's contract) ----

class Error(BaseModel):
    detail: str


class Health(BaseModel):
    status: Literal["ok"]
    version: str
    schema_version: int


class WhoAmI(BaseModel):
    name: str
    role: Literal["robot", "operator", "viewer"]


class NewToken(BaseModel):
    name: str
    role: Literal["robot"]
    token: str = Field(description="shown only in this reply; the server keeps its SHA-256")


class PrincipalInfo(BaseModel):
    name: str
    role: str
    created_at: str


class RunInfo(BaseModel):
    name: str
    distribution: str
    parameters: dict[str, float] | None
    parameter_hash: str | None = Field(description="8 hex digits of the 7 parameters' canonical text "
                                       "(harvester_common.params.parameter_hash); the firmware's banner reports the "
                                       "hash of its whole header, conditions included")
    rate_pheromone_decay: float
    arena: Arena
    tick_seconds: float
    seed: int
    notes: str
    status: Literal["running", "stopped"]
    started_at: str
    stopped_at: str | None
    tick: float = Field(description="the run clock now (frozen once stopped)")


class ClaimAnswer(BaseModel):
    tag: str
    granted: bool
    robot: str = Field(description="who read the tag (this robot when granted)")
    tick: float = Field(description="when it was read (made, for a claim sent with age_s)")


class ClaimRefusal(ClaimAnswer):
    detail: str


class Waypoint(BaseModel):
    id: int
    robot: str
    x: float
    y: float
    count: int
    laid_tick: float
    strength: float = Field(description="e^(−λ_pd·age) now")


class PheromoneChoice(BaseModel):
    tick: float
    waypoint: Waypoint | None


class PheromoneList(BaseModel):
    tick: float
    waypoints: list[Waypoint]


class RejectedRecord(BaseModel):
    kind: Literal["pose", "event"]
    index: int = Field(description="its place in the batch's list")
    seq: int
    status: int = Field(422, description="422: outside the arena; 409: made after the run's stop or before "
                                         "its start")
    detail: str


class TelemetryAnswer(BaseModel):
    poses_stored: int
    poses_duplicate: int = Field(description="already stored (a retry): ignored")
    events_stored: int
    events_duplicate: int
    tick: float
    rejected: list[RejectedRecord] = Field(
        default_factory=list, description="records not stored (a pose outside the arena, a record made after the "
                                              "run's stop); the rest are")


class ClaimedTag(BaseModel):
    id: int
    tag: str
    robot: str
    x: float
    y: float
    tick: float


class RobotStatus(BaseModel):
    name: str
    state: str
    x: float
    y: float
    heading_deg: float
    tick: float
    claims: int
    pheromones: int
    track: list[tuple[float, float]]


class RunState(BaseModel):
    run: RunInfo
    tick: float
    robots: list[RobotStatus]
    tags: list[ClaimedTag]
    pheromones: list[Waypoint]
    collected: list[tuple[float, int]] = Field(description="[tick, tags read so far] at each read")
    last_pose_id: int = Field(description="pass as after_pose to /stream to continue from here")
