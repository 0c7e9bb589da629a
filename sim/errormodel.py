"""Sensor-error models (spec §3) as data: a robot's error is a set of constants, not code.

Standard deviations are linear in the distance d (cells) from the nest, floored at 0:
σ = slope·d + offset, for localisation (the recorded location of a find) and travel (the cell
reached when going to a remembered or pheromone location); detection probabilities for the
resource under a searching robot and for each neighbour during the density survey.
"""

from __future__ import annotations

import hashlib
import json
import tomllib
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from harvester_common.errors import UserError

from .header import check_name


@dataclass(frozen=True)
class ErrorModel:
    name: str
    localisation_x: tuple[float, float]  # (slope, offset) of σx against d
    localisation_y: tuple[float, float]
    travel_x: tuple[float, float]
    travel_y: tuple[float, float]
    resource_detection: float
    neighbour_detection: float
    # A model read from a file: the file as given and its SHA-256, so a record names the exact
    # model it ran with (a fitted model is usually just "robot"); None for the built-in ones.
    file: str | None = field(default=None, compare=False)
    sha256: str | None = field(default=None, compare=False)

    def as_array(self) -> np.ndarray:
        """The 10 numbers the compiled simulation reads, in a fixed order."""
        return np.array([*self.localisation_x, *self.localisation_y, *self.travel_x,
                         *self.travel_y, self.resource_detection, self.neighbour_detection])

    def to_json(self) -> dict:
        return {k: v for k, v in asdict(self).items() if k not in ("file", "sha256") or v is not None}


NONE = ErrorModel("none", (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), 1.0, 1.0)
IANT = ErrorModel(
    "iant",
    localisation_x=(0.164, -15.3 / 8), localisation_y=(0.166, -16.1 / 8),
    travel_x=(0.045, 9.32 / 8), travel_y=(0.173, -13.9 / 8),
    resource_detection=0.55,
    # Decision: the paper's 0.43; iAnt-Sim declares 0.43 but uses 0.55 (--neighbour-detection 0.55).
    neighbour_detection=0.43,
)
# The paper's own regressions (spec §7): localisation σ = 0.12·d − 16 cm, travel σ = 0.37·d cm,
# d from the beacon in cm. In cells (8 cm) the slopes stay and the offset is −16/8 = −2 cells.
# Decision: the paper prints one σ per kind; it is used as the σ of each axis (an isotropic
# error, x and y independent), the same form as iAnt-Sim's per-axis constants fitted to the same
# robots, so the two models differ only in their numbers. (Reading σ as the radial spread
# instead would be σ/√2 per axis: an error-model file with slopes and offsets divided by √2.)
PAPER = ErrorModel(
    "paper",
    localisation_x=(0.12, -16.0 / 8), localisation_y=(0.12, -16.0 / 8),
    travel_x=(0.37, 0.0), travel_y=(0.37, 0.0),
    resource_detection=0.55,
    neighbour_detection=0.43,
)
BUILTIN = {"none": NONE, "iant": IANT, "paper": PAPER}


def get_error_model(name_or_path: str, neighbour_detection: float | None = None) -> ErrorModel:
    if name_or_path in BUILTIN:
        model = BUILTIN[name_or_path]
    else:
        path = Path(name_or_path)
        if not (path.suffix.lower() in (".toml", ".json") or path.exists()):
            raise UserError(f"unknown error model {name_or_path!r}: use none, iant, paper or a .toml/.json file")
        model = load_error_model(path)
    if neighbour_detection is not None:
        if not 0.0 <= neighbour_detection <= 1.0:
            raise UserError(f"neighbour detection must be a probability in [0, 1], got {neighbour_detection}")
        model = replace(model, neighbour_detection=float(neighbour_detection))
    return model


def load_error_model(path: Path) -> ErrorModel:
    """A file with every field of ErrorModel, e.g. TOML: resource_detection = 0.6,
    localisation_x = [0.1, -1.0], …; a table `fit` (a fitted model's statistics) is not read."""
    try:
        raw = Path(path).read_bytes()
        text = raw.decode("utf-8")
        data = json.loads(text) if path.suffix.lower() == ".json" else tomllib.loads(text)
    except FileNotFoundError:
        raise UserError(f"{path}: no such error-model file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, tomllib.TOMLDecodeError, RecursionError) as exc:
        raise UserError(f"{path}: cannot read error model: {exc}") from None
    if not isinstance(data, dict):
        raise UserError(f"{path}: the top level must be a table/object")
    values = {"name": data.get("name", Path(path).stem)}
    try:  # the name goes into strategy files and the firmware's header
        check_name(values["name"], "field 'name'")
    except ValueError as exc:
        raise UserError(f"{path}: {exc}") from None
    names = [f.name for f in fields(ErrorModel) if f.name not in ("name", "file", "sha256")]
    # "fit": the statistics `harvester errormodel fit` writes beside the model (n, intervals, R²)
    unknown = set(data) - set(names) - {"name", "fit"}
    if unknown:
        raise UserError(f"{path}: unknown field(s) {', '.join(sorted(unknown))}")
    for name in names:
        if name not in data:
            raise UserError(f"{path}: missing field '{name}'")
        v = data[name]
        if name.endswith("detection"):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v <= 1:
                raise UserError(f"{path}: field '{name}' must be a probability in [0, 1]")
            values[name] = float(v)
        else:
            if not (isinstance(v, list) and len(v) == 2
                    and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)):
                raise UserError(f"{path}: field '{name}' must be [slope, offset]")
            values[name] = (float(v[0]), float(v[1]))
    return ErrorModel(**values, file=str(path), sha256=hashlib.sha256(raw).hexdigest())
