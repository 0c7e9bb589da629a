"""Markdown tables shared by the studies."""

from __future__ import annotations

import math

from harvester_common.params import PARAMETERS

from .stats import Summary, fmt_mean_sd, summary


def markdown(header: list[str], rows: list[list]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def parameter_digits(values: list[float]) -> int:
    """Enough decimals to show small rates (λ_pd ≈ 0.01) and large ones alike."""
    finite = [abs(v) for v in values if math.isfinite(v) and v != 0]
    if not finite:
        return 2
    return max(2, min(5, 2 - int(math.floor(math.log10(min(finite))))))


def parameter_table(strategies: list[dict], groups: list[tuple[str, dict]]) -> str:
    """Each parameter's mean ± sd over the repeats of every group (label, selection)."""
    header = ["parameter", "symbol"] + [label for label, _ in groups]
    rows = []
    for p in PARAMETERS:
        cells = []
        for _, where in groups:
            vals = [r[p.name] for r in strategies if all(r.get(k) == v for k, v in where.items())]
            s = summary(vals)
            cells.append(fmt_mean_sd(s, parameter_digits([s.mean])) if s.n else "n/a")
        rows.append([f"`{p.name}`", p.symbol, *cells])
    return markdown(header, rows)


def group_summary(rows: list[dict], value: str = "collected", **where) -> Summary:
    return summary([r[value] for r in rows if all(r.get(k) == v for k, v in where.items())])


def strategy_means(rows: list[dict], value: str = "collected", **where) -> list[float]:
    """The mean over runs of every strategy (one value per unit), in record order."""
    by_unit: dict[str, list[float]] = {}
    for r in rows:
        if all(r.get(k) == v for k, v in where.items()):
            by_unit.setdefault(r["unit"], []).append(r[value])
    return [sum(v) / len(v) for v in by_unit.values()]


def _matches(row: dict, where: dict) -> bool:
    return all(row.get(k) == v for k, v in where.items())


def best_repeat(strategies: list[dict], **evolved) -> int | None:
    """The repeat whose final strategy has the highest final GA fitness among the evolutions of
    one condition (ties: the lowest repeat); None if there is none. This is the paper's
    selection: "the single best of those 10 strategies"."""
    rows = [r for r in strategies if _matches(r, evolved)]
    if not rows:
        return None
    return max(rows, key=lambda r: (r["fitness"], -r["repeat"]))["repeat"]


def best_hours(recs, value: str = "collected", measured: dict | None = None, **evolved) -> list[float]:
    """Every measured hour of the condition's best strategy (best_repeat), optionally only those
    in the world `measured` (e.g. {"distribution": "random"}). `evolved` names the evolution's
    conditions as the strategies record them (distribution, error, robots, information, part)."""
    r = best_repeat(recs.strategies, **evolved)
    if r is None:
        return []
    where = {("part" if k == "part" else f"evolved_{k}"): v for k, v in evolved.items()}
    where |= dict(measured or {}) | {"repeat": r}
    return [row[value] for row in recs.evaluations if _matches(row, where)]
