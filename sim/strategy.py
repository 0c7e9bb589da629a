"""A strategy file: the 7 parameters, the conditions evolved for, fitness, seed, version."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from harvester_common.errors import UserError
from harvester_common.params import as_dict, as_vector, parameter_hash

from . import __version__
from .header import HeaderValues


@dataclass
class Strategy:
    vector: np.ndarray
    conditions: dict = field(default_factory=dict)
    fitness: float | None = None
    seed: int | None = None
    version: str = __version__

    @property
    def hash(self) -> str:
        """The 7 parameters' hash: the strategy's identity in strategy.json, the GA and the nest."""
        return parameter_hash(self.vector)

    @property
    def parameters(self) -> dict[str, float]:
        """The 7 parameters by their registry names: the form the robot and the nest keep."""
        return as_dict(self.vector)

    @property
    def header_hash(self) -> str:
        """The hash of everything its header carries: what the firmware's banner reports."""
        return HeaderValues.of(self.vector, self.conditions, self.fitness, self.seed).hash()

    def to_json(self) -> dict:
        return {"parameters": self.parameters, "hash": self.hash,
                "conditions": self.conditions, "fitness": self.fitness,
                "seed": self.seed, "harvester_version": self.version}


# The strategy the firmware carries by default (its committed header is made from it): loadable by
# its name from any folder, as `load_strategy("default")` or `harvester evaluate default`, not only
# as firmware/default_strategy.json from the repository's root.
DEFAULT_STRATEGY = Path(__file__).resolve().parents[1] / "firmware" / "default_strategy.json"
NAMED_STRATEGIES = {"default": DEFAULT_STRATEGY}


def load_strategy(path: Path | str) -> Strategy:
    """A strategy.json, or a named strategy ("default": firmware/default_strategy.json); a name
    wins over a file of that name in the current folder, so it means the same from anywhere."""
    path = NAMED_STRATEGIES.get(str(path), Path(path))
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise UserError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: cannot read: {exc}") from None
    except json.JSONDecodeError as exc:
        raise UserError(f"{path}: not valid JSON ({exc})") from None
    except RecursionError:
        raise UserError(f"{path}: JSON nested too deeply to be a strategy") from None
    if not isinstance(data, dict) or not isinstance(data.get("parameters"), dict):
        raise UserError(f"{path}: a strategy needs a 'parameters' object with the 7 CPFA parameters")
    try:
        vector = as_vector(data["parameters"])
    except ValueError as exc:
        raise UserError(f"{path}: parameters: {exc}") from None
    conditions = data.get("conditions") or {}
    if not isinstance(conditions, dict):
        raise UserError(f"{path}: 'conditions' must be an object")
    fitness = data.get("fitness")
    seed = data.get("seed")
    try:  # every value its header would carry, so no command meets a bad one later
        values = HeaderValues.of(vector, conditions, fitness, seed)
    except ValueError as exc:
        raise UserError(f"{path}: {exc}") from None
    version = data.get("harvester_version", "?")
    return Strategy(vector, conditions, None if fitness is None else values.fitness,
                    None if seed is None else values.seed, version if isinstance(version, str) else "?")
