"""Named baseline strategies that can stand in for a strategy file (compare, sweep, the API).

`argos-example` is the parameter set of the example configuration of the authors' ARGoS CPFA
simulator (BCLab-UNM/CPFA-ARGoS, experiments/CPFAExample.xml), converted to this project's
units. How that simulator reads each value (source/CPFA/CPFA_loop_functions.cpp,
CPFA_controller.cpp, source/Base/Pheromone.cpp) decides the conversion:

| ARGoS attribute | ARGoS value, unit | ours | why |
|---|---|---|---|
| ProbabilityOfSwitchingToSearching | 0.504 per 0.5 s | 0.504 per tick | drawn every half second (8 of its 16 ticks a second), and our tick is 0.5 s |
| ProbabilityOfReturningToNest | 0.001 per search step | 0.001 per step | drawn each time a search step's target is reached |
| UninformedSearchVariation | 7.0 degrees | 7π/180 = 0.12217 rad | read as CDegrees and converted with ToRadians |
| RateOfInformedSearchDecay | 0.28 per search step | 0.28 per step | its t counts search steps (SearchTime++) |
| RateOfSiteFidelity, RateOfLayingPheromone | 4.27, 3.75 | the same | Poisson rates of the density count, no unit |
| RateOfPheromoneDecay | 0.03 per second | 0.015 per tick | strength·e^(−λ·Δt) with Δt in seconds; a tick is 0.5 s |

Its search step (SearchStepSize 0.08 m) is one of our 8 cm cells, so "per step" means the same
in both. The values are those of one version of that file (commit 3bf373eb); other versions of
the repository carry other example values.

`random-walk` is the CPFA with information use off (no site fidelity, no pheromones): robots
leave the nest, switch to a correlated random walk with p_s, give up with p_r, return with a
find and go out uninformed again. It shares argos-example's p_s, p_r and ω, so comparing the two
measures what information use adds to the same search; its other four genes are 0 and unused.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from harvester_common.errors import UserError
from harvester_common.params import as_vector
from harvester_common.units import TICK_S

from .strategy import Strategy

ARGOS_EXAMPLE_RAW = {  # the attributes of CPFAExample.xml, in ARGoS's units
    "ProbabilityOfSwitchingToSearching": 0.504,
    "ProbabilityOfReturningToNest": 0.001,
    "UninformedSearchVariation": 7.0,  # degrees
    "RateOfInformedSearchDecay": 0.28,
    "RateOfSiteFidelity": 4.27,
    "RateOfLayingPheromone": 3.75,
    "RateOfPheromoneDecay": 0.03,  # per second
}


def argos_to_ours(raw: dict) -> dict:
    """ARGoS CPFA attributes (degrees, per second) → this project's parameters (rad, per tick)."""
    return {
        "probability_switch_to_search": raw["ProbabilityOfSwitchingToSearching"],
        "probability_return_to_nest": raw["ProbabilityOfReturningToNest"],
        "uninformed_search_variation": math.radians(raw["UninformedSearchVariation"]),
        "rate_informed_search_decay": raw["RateOfInformedSearchDecay"],
        "rate_site_fidelity": raw["RateOfSiteFidelity"],
        "rate_laying_pheromone": raw["RateOfLayingPheromone"],
        "rate_pheromone_decay": raw["RateOfPheromoneDecay"] * TICK_S  # per second → per tick of ours,
    }


@dataclass(frozen=True)
class Baseline:
    name: str
    parameters: dict
    information: str  # "on" or "off": the baseline's own information use
    doc: str

    def strategy(self) -> Strategy:
        return Strategy(as_vector(self.parameters), {"baseline": self.name, "information": self.information})


_ARGOS = argos_to_ours(ARGOS_EXAMPLE_RAW)
BASELINES: dict[str, Baseline] = {
    "argos-example": Baseline("argos-example", _ARGOS, "on",
                              "the example parameters of the authors' ARGoS CPFA, in our units"),
    "random-walk": Baseline("random-walk", {**_ARGOS, "rate_informed_search_decay": 0.0,
                                            "rate_site_fidelity": 0.0, "rate_laying_pheromone": 0.0,
                                            "rate_pheromone_decay": 0.0}, "off",
                            "information off: argos-example's p_s, p_r and ω, no site fidelity, no pheromones"),
}


def get_baseline(name: str) -> Baseline | None:
    return BASELINES.get(name)


def resolve_strategy(name_or_path) -> tuple[str, Strategy, str | None]:
    """(label, strategy, forced information or None) for a baseline name or a strategy file."""
    from pathlib import Path

    from .strategy import load_strategy

    b = get_baseline(str(name_or_path))
    if b is not None:
        return b.name, b.strategy(), b.information
    from .strategy import NAMED_STRATEGIES

    if str(name_or_path) in NAMED_STRATEGIES:
        return str(name_or_path), load_strategy(name_or_path), None
    path = Path(name_or_path)
    if not path.exists() and path.suffix.lower() != ".json":
        raise UserError(f"{name_or_path}: no such strategy file nor baseline "
                        f"(baselines: {', '.join(BASELINES)}; the default strategy: default)")
    return str(name_or_path), load_strategy(path), None


def vector_of(name: str) -> np.ndarray:
    b = BASELINES[name]
    return as_vector(b.parameters)
