"""The firmware's commands, read from the one table both sides use: firmware/protocol/commands.csv
(and the PARAMS reply's keys, firmware/protocol/params_keys.csv).

This is the table's one reader: firmware/protocol/gen_commands.py generates the firmware's
dispatch tables (firmware/include/commands.h) with it, and the host's encoder, the link and the
stand-in firmware read it here (host.robot.command_table), so a command, an argument range or a
PARAMS key is written once and both sides parse it the same way.

commands.csv, one row per command:
- `args`: `;`-separated `NAME KIND INTERVAL`, KIND `integer` or `decimal`, INTERVAL `[LO,HI]`
  (both bounds inclusive) or `[LO,HI)` (HI excluded); a bound is a number or a board.h macro,
  optionally negated (`-MOTOR_PWM_MAX`), read from board.h;
- `motion`: `yes` for a command that replies OK at once and ends with `!DONE`/`!STOPPED`;
- `compass`: `yes` if it needs a magnetometer (`ERR 9 NO_COMPASS` without one); a command that
  needs one and is not a motion reads it at once (`ERR 10 SENSOR_FAILED`);
- `reply`, `done_fields`, `stopped_fields`: the values after `OK`, and the fields of the closing
  events after `SEQ CMD` (`!STOPPED` first has `reason=R`), in order: `KEY=TYPE` or a bare TYPE
  for a positional value; `KEY?=TYPE` is a field sent only in some cases (a heading with a
  compass, a range on an obstacle); `{param_keys}=TYPE` stands for every key of params_keys.csv;
- `stop_reasons`: the reasons a `!STOPPED` of the command can carry.
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from . import board, firmware_path

PROTOCOL_DIR = firmware_path("protocol")
COMMAND_TABLE = PROTOCOL_DIR / "commands.csv"
PARAMS_KEYS_TABLE = PROTOCOL_DIR / "params_keys.csv"

NUMBER = re.compile(r"^-?[0-9]+(\.[0-9]+)?$")  # the protocol's numbers: no exponent, no '+'
MAX_NUMBER_CHARS = 9
# What each field type looks like on the wire (QUOTED: the value inside its quotes).
FIELD_FORMS = {
    "INT": r"-?[0-9]+",
    "DEG": r"(?:[0-9]|[1-9][0-9]|[12][0-9][0-9]|3[0-5][0-9])\.[0-9]",  # 0.0 … 359.9
    "DEC1": r"-?[0-9]+\.[0-9]",
    "HEX8": r"[0-9a-f]{8}",
    "SCI": r"-?[0-9]\.[0-9]{6}e[-+][0-9]{2}",
    "WORD": r"[A-Za-z0-9_]+",
    "TEXT": r"[!-~]+",
    "QUOTED": r"[ !#-)+-~]*",  # printable, never '"' or '*'
}
_ARG = re.compile(r"^([A-Z]+) (integer|decimal) \[([^,\]]+),([^,\])]+)([\])])$")
_BOUND = re.compile(r"^(-?)([A-Z][A-Z0-9_]*|[0-9]+(?:\.[0-9]+)?)$")
_NAME = re.compile(r"^[A-Z][A-Z]*$")
_FIELD = re.compile(r"^(?:([a-z_]+|\{param_keys\})(\?)?=)?([A-Z0-9]+)$")
_REASON = re.compile(r"^[a-z]+$")


class TableError(ValueError):
    """A row of the command table that does not say what it must."""


@dataclass(frozen=True)
class Arg:
    name: str
    integer: bool
    lo: float  # always included
    hi: float
    hi_inclusive: bool  # the one convention, in the CSV, this module and the generated header
    written: tuple[str, str] = ("", "")  # the bounds as the table writes them (board.h macros kept)

    def parse(self, text: str) -> tuple[float | None, str | None]:
        """(value, None), or (None, the error name the firmware replies)."""
        if not NUMBER.fullmatch(text) or len(text) > MAX_NUMBER_CHARS or (self.integer and "." in text):
            return None, "BAD_ARGUMENT"
        v = float(text)
        if v < self.lo or v > self.hi or (not self.hi_inclusive and v >= self.hi):
            return None, "OUT_OF_RANGE"
        return v, None

    @property
    def interval(self) -> str:
        return f"[{self.lo:g}, {self.hi:g}{']' if self.hi_inclusive else ')'}"


@dataclass(frozen=True)
class Field:
    key: str | None  # None: a positional value
    kind: str
    optional: bool = False

    def matches(self, text: str) -> bool:
        return _field_form(self.kind).fullmatch(text) is not None


@dataclass(frozen=True)
class Command:
    name: str
    args: tuple[Arg, ...]
    motion: bool
    compass: bool
    reply: tuple[Field, ...]
    done_fields: tuple[Field, ...]
    stop_reasons: tuple[str, ...]
    stopped_fields: tuple[Field, ...]

    def parse_args(self, words) -> tuple[list[float] | None, str | None]:
        """The firmware's checks in its order: count, then each argument's form and range."""
        if len(words) != len(self.args):
            return None, "BAD_ARGUMENT"
        values = []
        for arg, word in zip(self.args, words):
            v, err = arg.parse(word)
            if err:
                return None, err
            values.append(v)
        return values, None

    def reply_problem(self, words) -> str | None:
        """Why an OK reply's values are not what the table says this command replies, or None."""
        return fields_problem(self.reply, words)

    def event_problem(self, event: str, words) -> str | None:
        """The same for its !DONE or !STOPPED event (words after SEQ CMD)."""
        return fields_problem(self.done_fields if event == "DONE" else self.stopped_fields, words)

    @property
    def reads_compass_now(self) -> bool:
        return self.compass and not self.motion


@lru_cache(maxsize=None)
def _field_form(kind: str) -> re.Pattern:
    return re.compile(FIELD_FORMS[kind])


@lru_cache(maxsize=256)
def _positional_and_keyed(fields: tuple[Field, ...]) -> tuple[tuple[Field, ...], tuple[Field, ...]]:
    return tuple(f for f in fields if f.key is None), tuple(f for f in fields if f.key is not None)


def fields_problem(fields: tuple[Field, ...], words) -> str | None:
    """Checks values against their table forms: positional ones in order, KEY=VALUE ones by key
    (an optional one may be absent; a key the table does not name is left for a newer firmware).
    A NaN, an infinity or an exponent where the table says DEG never reaches the app."""
    if not fields:  # nothing to check (PING's reply, every second exchange of a motion)
        return None
    words = list(words)
    positional, keyed = _positional_and_keyed(fields)
    if len(words) < len(positional):
        return f"{len(positional)} value(s) expected, {len(words)} given"
    for f, w in zip(positional, words):
        if not f.matches(w):
            return f"{w[:20]!r} is not of the form {f.kind}"
    given = read_fields(words[len(positional):])
    for f in keyed:
        if f.key not in given:
            if not f.optional:
                return f"{f.key}= is missing"
        elif not f.matches(given[f.key]):
            return f"{f.key}={given[f.key][:20]!r} is not of the form {f.kind}"
    return None


def read_fields(words: list[str]) -> dict[str, str]:
    """key=value words; a quoted value (PARAMS' distribution="power law") may hold spaces."""
    out: dict[str, str] = {}
    key = None
    for w in words:
        if key is not None:
            out[key] += " " + w
            if w.endswith('"'):
                out[key] = out[key][1:-1]
                key = None
            continue
        if "=" in w:
            k, v = w.split("=", 1)
            if v.startswith('"') and not (len(v) >= 2 and v.endswith('"')):
                out[k], key = v, k
            else:
                out[k] = v[1:-1] if len(v) >= 2 and v.startswith('"') and v.endswith('"') else v
    return out


def _bound(text: str, row: str) -> float:
    m = _BOUND.fullmatch(text.strip())
    if not m:
        raise TableError(f"{row}: bound {text!r} is neither a number nor a board.h macro")
    sign, body = m.groups()
    try:
        v = float(board.value(body)) if body[0].isalpha() else float(body)
    except KeyError as exc:
        raise TableError(f"{row}: {exc.args[0]}") from None
    return -v if sign else v


def _args(text: str, row: str) -> tuple[Arg, ...]:
    out = []
    for spec in filter(None, (s.strip() for s in text.split(";"))):
        m = _ARG.fullmatch(spec)
        if not m:
            raise TableError(f"{row}: argument {spec!r} is not 'NAME integer|decimal [LO,HI]' or '[LO,HI)'")
        name, kind, lo, hi, close = m.groups()
        arg = Arg(name, kind == "integer", _bound(lo, row), _bound(hi, row), close == "]", (lo.strip(), hi.strip()))
        if arg.lo > arg.hi:
            raise TableError(f"{row}: argument {name} has an empty range {arg.interval}")
        out.append(arg)
    return tuple(out)


def _fields(text: str, row: str, keys: tuple[str, ...]) -> tuple[Field, ...]:
    out = []
    for word in text.split():
        m = _FIELD.fullmatch(word)
        if not m or m.group(3) not in FIELD_FORMS:
            raise TableError(f"{row}: field {word!r} is not KEY=TYPE, KEY?=TYPE or TYPE "
                             f"(TYPE one of {', '.join(FIELD_FORMS)})")
        key, optional, kind = m.groups()
        if key == "{param_keys}":
            out += [Field(k, kind) for k in keys]
        else:
            out.append(Field(key, kind, bool(optional)))
    return tuple(out)


def _yes_no(text: str, column: str, row: str) -> bool:
    if text not in ("yes", "no"):
        raise TableError(f"{row}: {column} is 'yes' or 'no', not {text!r}")
    return text == "yes"


def read_params_keys(path: Path = PARAMS_KEYS_TABLE) -> dict[str, str]:
    """PARAMS reply key → the parameter registry's name (harvester_common/params.py), in reply order."""
    with path.open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    keys = {}
    for row in rows:
        key, name = row.get("key") or "", row.get("parameter") or ""
        if not re.fullmatch(r"[a-z][a-z0-9_]*", key) or not re.fullmatch(r"[a-z][a-z_]*", name):
            raise TableError(f"{path.name}: bad row {row!r}")
        if key in keys or name in keys.values():
            raise TableError(f"{path.name}: key or parameter twice in row {row!r}")
        keys[key] = name
    return keys


def read_table(path: Path = COMMAND_TABLE, params_keys: dict[str, str] | None = None) -> dict[str, Command]:
    """Command name → Command, in the table's order (the firmware's enum order)."""
    keys = tuple(read_params_keys() if params_keys is None else params_keys)
    with path.open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    table: dict[str, Command] = {}
    for n, row in enumerate(rows, start=2):
        where = f"{path.name}:{n}"
        if None in row or any(v is None for v in row.values()):
            raise TableError(f"{where}: expected {len(rows[0]) if rows else 8} columns")
        name = row["name"]
        if not _NAME.fullmatch(name) or name in table:
            raise TableError(f"{where}: command name {name!r} is not an upper-case word, or appears twice")
        motion = _yes_no(row["motion"], "motion", where)
        reasons = tuple(row["stop_reasons"].split())
        if any(not _REASON.fullmatch(r) for r in reasons) or (motion != bool(reasons)):
            raise TableError(f"{where}: a motion, and only a motion, lists the reasons it can stop")
        table[name] = Command(name, _args(row["args"], where), motion, _yes_no(row["compass"], "compass", where),
                              _fields(row["reply"], where, keys), _fields(row["done_fields"], where, keys),
                              reasons, _fields(row["stopped_fields"], where, keys))
    return table


@lru_cache(maxsize=1)
def commands() -> dict[str, Command]:
    return read_table()


@lru_cache(maxsize=1)
def params_keys() -> dict[str, str]:
    return read_params_keys()


def motion_commands() -> frozenset[str]:
    return frozenset(name for name, c in commands().items() if c.motion)
