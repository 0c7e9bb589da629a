"""The one registry of the seven CPFA parameters.

The GA's bounds and initial sampling, the C header for the firmware, the CLI help and the
README's parameter table are all generated from PARAMETERS, so a parameter is described once.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Parameter:
    name: str  # python/JSON name
    symbol: str  # as in the paper
    lower: float
    upper: float  # math.inf when unbounded above
    initial: str  # "uniform(a, b)" or "exponential(rate)"
    unit: str
    doc: str

    @property
    def c_macro(self) -> str:
        """Its name in C (cpfa_params.h, the firmware's PARAMS table)."""
        return "CPFA_" + self.name.upper()

    @property
    def cli_option(self) -> str:
        """Its name on the command line (sweep's --set takes the name itself)."""
        return "--" + self.name.replace("_", "-")

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        kind, args = self.initial.split("(", 1)
        values = [float(eval_number(a)) for a in args.rstrip(")").split(",")]
        if kind == "uniform":
            return rng.uniform(values[0], values[1], n)
        if kind == "exponential":
            return rng.exponential(1.0 / values[0], n)
        raise ValueError(f"unknown initial distribution {self.initial!r}")


def eval_number(text: str) -> float:
    """Reads '4*pi', '20', '0.5': the only expressions the registry uses."""
    text = text.strip()
    if text.endswith("*pi"):
        return float(text[:-3]) * math.pi
    if text == "pi":
        return math.pi
    return float(text)


PARAMETERS: tuple[Parameter, ...] = (
    Parameter("probability_switch_to_search", "p_s", 0.0, 1.0, "uniform(0, 1)", "1/tick",
              "per-tick probability that an uninformed traveller starts searching"),
    Parameter("probability_return_to_nest", "p_r", 0.0, 1.0, "uniform(0, 1)", "1/step",
              "per-step probability of giving up a search and returning to the nest"),
    Parameter("uninformed_search_variation", "ω", 0.0, math.inf, "uniform(0, 4*pi)", "rad",
              "standard deviation of the turning angle of an uninformed random walk"),
    Parameter("rate_informed_search_decay", "λ_id", 0.0, math.inf, "exponential(5)", "1/step",
              "how fast an informed search relaxes from 4π turning towards ω"),
    Parameter("rate_site_fidelity", "λ_sf", 0.0, math.inf, "uniform(0, 20)", "-",
              "Poisson rate of returning to the last find's site, given its density c"),
    Parameter("rate_laying_pheromone", "λ_lp", 0.0, math.inf, "uniform(0, 20)", "-",
              "Poisson rate of laying a pheromone waypoint at a find, given its density c"),
    Parameter("rate_pheromone_decay", "λ_pd", 0.0, math.inf, "exponential(10)", "1/tick",
              "exponential decay rate of a pheromone waypoint's strength"),
)

NAMES: tuple[str, ...] = tuple(p.name for p in PARAMETERS)
BY_NAME = {p.name: p for p in PARAMETERS}
LOWER = np.array([p.lower for p in PARAMETERS])
UPPER = np.array([p.upper for p in PARAMETERS])


def sample_population(rng: np.random.Generator, n: int) -> np.ndarray:
    """An (n, 7) array drawn from every parameter's initial distribution."""
    return np.column_stack([p.sample(rng, n) for p in PARAMETERS])


def as_vector(values: dict[str, float]) -> np.ndarray:
    """Dict → vector in registry order; names the missing, unknown or bad parameter."""
    unknown = set(values) - set(NAMES)
    if unknown:
        shown = ", ".join(n if n.isascii() and n.isprintable() else repr(n) for n in sorted(map(str, unknown)))
        raise ValueError(f"unknown CPFA parameter(s): {shown[:200]}")
    out = np.empty(len(PARAMETERS))
    for i, p in enumerate(PARAMETERS):
        if p.name not in values:
            raise ValueError(f"missing CPFA parameter {p.name!r} ({p.symbol})")
        v = values[p.name]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"CPFA parameter {p.name!r} must be a finite number, got {v!r}")
        if not p.lower <= v <= p.upper:
            raise ValueError(f"CPFA parameter {p.name!r} = {v} is outside [{p.lower}, {p.upper}]")
        out[i] = float(v)
    return out


def as_dict(vector) -> dict[str, float]:
    return {name: float(v) for name, v in zip(NAMES, vector)}


def canonical_text(vector) -> str:
    """The text the parameter hash is taken of: values to 9 significant digits, in order."""
    return ",".join(f"{float(v):.9g}" for v in vector)


def parameter_hash(vector) -> str:
    """8 hex digits (32 bits) of SHA-256 of canonical_text: what the firmware reports."""
    return hashlib.sha256(canonical_text(vector).encode()).hexdigest()[:8]


def markdown_table() -> str:
    rows = ["| name | symbol | bounds | initial sample | unit | meaning |",
            "|---|---|---|---|---|---|"]
    for p in PARAMETERS:
        upper = "∞" if math.isinf(p.upper) else f"{p.upper:g}"
        rows.append(f"| `{p.name}` | {p.symbol} | [{p.lower:g}, {upper}] | {p.initial} "
                    f"| {p.unit} | {p.doc} |")
    return "\n".join(rows)
