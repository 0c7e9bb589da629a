"""The paper's reported numbers (paper.toml) and the helpers that print them beside the measured.

Every value the reports compare against lives in paper.toml with where it comes from; nothing in
the model reads it (the model follows the spec and is never tuned toward these numbers).
"""

from __future__ import annotations

import math
import tomllib
from functools import cache
from pathlib import Path

from .stats import fmt_percent

PATH = Path(__file__).with_name("paper.toml")
HOLDS, FAILS, UNTESTED = "holds", "does not hold", "not tested"


@cache
def values() -> dict:
    return tomllib.loads(PATH.read_text())


def get(*keys: str) -> dict:
    """The entry at keys (e.g. get("error_tolerance", "clustered")); {} if the paper gives none."""
    node = values()
    for k in keys:
        if not isinstance(node, dict) or k not in node:
            return {}
        node = node[k]
    return node if isinstance(node, dict) else {}


def percent(entry: dict) -> str:
    """The entry's value as a percentage, else its p text (e.g. "not significant"), else "–"."""
    if "value" in entry:
        v = 100 * entry["value"]
        return f"{v:.1f}%" if v != round(v) else f"{v:.0f}%"
    return entry.get("p", "–")


def difference(measured: float, entry: dict) -> str:
    """measured − paper in percentage points, or "–" when the paper gives no number."""
    if "value" not in entry or not math.isfinite(measured):
        return "–"
    return f"{100 * (measured - entry['value']):+.1f} pp"


def test_text(entry: dict) -> str:
    if "t" in entry:
        return f"t({entry['df']}) = {entry['t']}, {entry['p']}"
    return entry.get("p", "–")


def sources(entries: list[dict]) -> str:
    """One line naming where the paper column comes from."""
    seen = sorted({e["source"] for e in entries if e.get("source")})
    return ("The paper column: " + "; ".join(seen) + " (all in `sim/experiments/paper.toml`).") if seen else ""


def verdict(ok: bool | None) -> str:
    return UNTESTED if ok is None else (HOLDS if ok else FAILS)


__all__ = ["values", "get", "percent", "difference", "test_text", "sources", "verdict", "fmt_percent"]
