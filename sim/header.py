"""Writes cpfa_params.h, the evolved strategy as the firmware compiles it in.

Format (version CPFA_PARAMS_FORMAT = 1), documented in the README:
- an include guard HARVESTER_CPFA_PARAMS_H;
- every parameter as `#define CPFA_<NAME> <value>f`, each inside its own `#ifndef`, so a
  `-D` on the compiler's command line still wins;
- the conditions it was evolved for (CPFA_EVOLVED_*), its fitness and seed;
- CPFA_PARAMS_HASH (8 hex digits as a string) and CPFA_PARAMS_HASH_U32: SHA-256 of the
  header's canonical text (see header_text): every value the header carries, which the
  firmware reports.

The header carries values only. Strategy files travel between labs, so every value that reaches
C is checked here (names from a safe character set, numbers finite and within bounds, integers
as integers) and anything else is refused with a ValueError: nothing is ever escaped into code.
DEFINES is the whole set of names a header may define; the firmware build refuses any other
(firmware/scripts/check_params.py).
"""

from __future__ import annotations

import hashlib
import math
import re
from dataclasses import dataclass

from harvester_common.params import PARAMETERS, as_vector, canonical_text

from . import __version__

FORMAT_VERSION = 1

# A name in the header: what `--distribution`/`--error` names and custom files' `name` look like.
NAME_PATTERN = r"[A-Za-z0-9][A-Za-z0-9_.+-]{0,63}"
_NAME = re.compile(NAME_PATTERN)
INFORMATION = ("on", "off")
MAX_ROBOTS = 100_000  # the simulator's own bound (engine.WorldConfig)
MAX_SEED = 2**64 - 1  # root seeds are 64-bit (an experiment's units); PARAMS shows the low 32 bits
MAX_FITNESS = 1e9  # resources collected; a float32 holds it to 7 digits

DEFINES: tuple[str, ...] = (
    "HARVESTER_CPFA_PARAMS_H", "CPFA_PARAMS_FORMAT", *(p.c_macro for p in PARAMETERS),
    "CPFA_EVOLVED_DISTRIBUTION", "CPFA_EVOLVED_ROBOTS", "CPFA_EVOLVED_ERROR",
    "CPFA_EVOLVED_INFORMATION", "CPFA_EVOLVED_FITNESS", "CPFA_EVOLVED_SEED",
    "CPFA_PARAMS_HASH", "CPFA_PARAMS_HASH_U32")


def check_name(value, field: str) -> str:
    if not isinstance(value, str) or _NAME.fullmatch(value) is None:
        raise ValueError(f"{field} may hold only letters, digits and . _ + - (1-64 of them, the first a "
                         f"letter or digit), got {_shown(value)}")
    return value


def _int(value, field: str, lower: int, upper: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lower <= value <= upper:
        raise ValueError(f"{field} must be an integer in [{lower}, {upper}], got {_shown(value)}")
    return value


def _shown(value) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


@dataclass(frozen=True)
class HeaderValues:
    """Everything a header carries, checked."""
    parameters: tuple[float, ...]
    distribution: str
    robots: int
    error: str
    information: str
    fitness: float
    seed: int

    @classmethod
    def of(cls, vector, conditions: dict | None, fitness=None, seed=None) -> "HeaderValues":
        """Checks every value; a ValueError names the first bad one."""
        params = as_vector(dict(zip([p.name for p in PARAMETERS], [float(v) for v in vector])))
        conditions = {} if conditions is None else conditions
        if not isinstance(conditions, dict):
            raise ValueError("conditions must be an object")
        distribution = check_name(conditions.get("distribution", "unknown"), "conditions.distribution")
        error = check_name(conditions.get("error", "unknown"), "conditions.error")
        robots = _int(conditions.get("robots", 0), "conditions.robots", 0, MAX_ROBOTS)
        information = conditions.get("information", "on")
        if information not in INFORMATION:
            raise ValueError(f"conditions.information must be on or off, got {_shown(information)}")
        fitness = 0.0 if fitness is None else fitness
        if (isinstance(fitness, bool) or not isinstance(fitness, (int, float))
                or not math.isfinite(fitness) or not 0 <= fitness <= MAX_FITNESS):
            raise ValueError(f"fitness must be a finite number in [0, {MAX_FITNESS:g}], got {_shown(fitness)}")
        seed = _int(0 if seed is None else seed, "seed", 0, MAX_SEED)
        return cls(tuple(float(v) for v in params), distribution, robots, error, information,
                   float(fitness), seed)

    def text(self) -> str:
        """The canonical text the hash is taken of: the 7 parameters
        (harvester_common.params.canonical_text), then every other value in the order of the
        header, numbers to 9 significant digits."""
        return (canonical_text(self.parameters)
                + f";distribution={self.distribution};robots={self.robots};error={self.error}"
                  f";information={self.information};fitness={self.fitness:.9g};seed={self.seed}")

    def hash(self) -> str:
        """8 hex digits (32 bits) of SHA-256 of text(): what the firmware's banner reports."""
        return hashlib.sha256(self.text().encode()).hexdigest()[:8]


def header_hash(vector, conditions: dict | None, fitness=None, seed=None) -> str:
    return HeaderValues.of(vector, conditions, fitness, seed).hash()


def _c_float(v: float) -> str:
    """A C float literal with 9 significant digits (413 → 413.0f, 1e-05 → 1e-05f)."""
    text = f"{float(v):.9g}"
    if not any(ch in text for ch in ".en"):
        text += ".0"
    return text + "f"


def render_header(vector, conditions: dict, fitness: float | None = None, seed: int | None = None) -> str:
    """The header's text; a ValueError when any value is not one a header may carry."""
    v = HeaderValues.of(vector, conditions, fitness, seed)
    h = v.hash()
    lines = [
        f"/* cpfa_params.h: a CPFA strategy for the iAnt firmware, written by harvester {__version__}.",
        f" * Canonical text hashed by CPFA_PARAMS_HASH: {v.text()}",
        " * Regenerate with: harvester header STRATEGY.json -o firmware/include/cpfa_params.h */",
        "#ifndef HARVESTER_CPFA_PARAMS_H",
        "#define HARVESTER_CPFA_PARAMS_H",
        "",
        f"#define CPFA_PARAMS_FORMAT {FORMAT_VERSION}",
        "",
    ]
    for p, x in zip(PARAMETERS, v.parameters):
        lines += [f"#ifndef {p.c_macro}",
                  f"#define {p.c_macro} {_c_float(x)} /* {p.symbol}: {p.doc} [{p.unit}] */",
                  "#endif"]
    lines.append("")
    # The names are checked against NAME_PATTERN, so quoting them needs no escapes.
    fields = [("DISTRIBUTION", f'"{v.distribution}"'),
              ("ROBOTS", str(v.robots)),
              ("ERROR", f'"{v.error}"'),
              ("INFORMATION", f'"{v.information}"'),
              ("FITNESS", _c_float(v.fitness)),
              ("SEED", str(v.seed) if v.seed <= 2**31 - 1 else f"{v.seed}ULL")]
    for key, value in fields:
        lines.append(f"#define CPFA_EVOLVED_{key} {value}")
    lines += ["",
              f'#define CPFA_PARAMS_HASH "{h}"',
              f"#define CPFA_PARAMS_HASH_U32 0x{h}UL",
              "",
              "#endif /* HARVESTER_CPFA_PARAMS_H */",
              ""]
    return "\n".join(lines)
