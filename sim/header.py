"""Writes cpfa_params.h, the evolved strategy as the firmware compiles it in.

Format (version CPFA_PARAMS_FORMAT = 1), documented in the README:
- an include guard HARVESTER_CPFA_PARAMS_H;
- every parameter as `#define CPFA_<NAME> <value>f`, each inside its own `#ifndef`, so a
  `-D` on the compiler's command line still wins;
- the conditions it was evolved for (CPFA_EVOLVED_*), its fitness and seed;
- CPFA_PARAMS_HASH (8 hex digits as a string) and CPFA_PARAMS_HASH_U32: SHA-256 of the
  parameters' canonical text (see params.canonical_text), which the firmware reports.
"""

from __future__ import annotations

from . import __version__
from .params import PARAMETERS, canonical_text, parameter_hash

FORMAT_VERSION = 1


def _c_float(v: float) -> str:
    """A C float literal with 9 significant digits (413 → 413.0f, 1e-05 → 1e-05f)."""
    text = f"{float(v):.9g}"
    if not any(ch in text for ch in ".en"):
        text += ".0"
    return text + "f"


def _c_string(text: str) -> str:
    return '"' + str(text).replace("\\", "\\\\").replace('"', '\\"') + '"'


def render_header(vector, conditions: dict, fitness: float | None = None, seed: int | None = None) -> str:
    h = parameter_hash(vector)
    lines = [
        f"/* cpfa_params.h: a CPFA strategy for the iAnt firmware, written by harvester {__version__}.",
        f" * Parameters (canonical text hashed by CPFA_PARAMS_HASH): {canonical_text(vector)}",
        " * Regenerate with: harvester header STRATEGY.json -o firmware/include/cpfa_params.h */",
        "#ifndef HARVESTER_CPFA_PARAMS_H",
        "#define HARVESTER_CPFA_PARAMS_H",
        "",
        f"#define CPFA_PARAMS_FORMAT {FORMAT_VERSION}",
        "",
    ]
    for p, v in zip(PARAMETERS, vector):
        lines += [f"#ifndef {p.c_macro}",
                  f"#define {p.c_macro} {_c_float(v)} /* {p.symbol}: {p.doc} [{p.unit}] */",
                  "#endif"]
    lines.append("")
    fields = [("DISTRIBUTION", _c_string(conditions.get("distribution", "unknown"))),
              ("ROBOTS", str(int(conditions.get("robots", 0)))),
              ("ERROR", _c_string(conditions.get("error", "unknown"))),
              ("INFORMATION", _c_string(conditions.get("information", "on"))),
              ("FITNESS", _c_float(fitness if fitness is not None else 0.0)),
              ("SEED", str(int(seed if seed is not None else 0)))]
    for key, value in fields:
        lines.append(f"#define CPFA_EVOLVED_{key} {value}")
    lines += ["",
              f'#define CPFA_PARAMS_HASH "{h}"',
              f"#define CPFA_PARAMS_HASH_U32 0x{h}UL",
              "",
              "#endif /* HARVESTER_CPFA_PARAMS_H */",
              ""]
    return "\n".join(lines)
