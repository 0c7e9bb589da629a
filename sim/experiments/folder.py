"""An experiment's folder as `harvester experiment` first reads it: experiment.json read, written
and checked against the command line, before anything runs.

Kept apart from report.py (which imports every study, so scipy, matplotlib and numba) so that a
refused command line — a folder not empty, a setting that contradicts the experiment being
resumed — is refused in a fraction of a second, before the studies and the executor are loaded.
"""

from __future__ import annotations

import json
from pathlib import Path

from harvester_common.errors import UserError
from harvester_common.storage import write_json_atomic

from .. import __version__
from .settings import PRESETS, Settings, with_overrides

FORMAT = 1
STUDY_NAMES = ("error-tolerance", "flexibility", "scalability")  # report.STUDIES's keys (a test checks)


def read_experiment(root: Path) -> dict:
    path = Path(root) / "experiment.json"
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise UserError(f"{root}: not an experiment's folder (no experiment.json)") from None
    except (OSError, json.JSONDecodeError) as exc:
        raise UserError(f"{path}: damaged ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT or data.get("study") not in STUDY_NAMES:
        raise UserError(f"{path}: not an experiment description of format {FORMAT} "
                        f"(study one of {', '.join(STUDY_NAMES)})")
    return data


def write_experiment(root: Path, data: dict) -> None:
    write_json_atomic(Path(root) / "experiment.json", data)


def new_experiment(study: str, preset: str, overrides: dict, s: Settings) -> dict:
    return {"format": FORMAT, "study": study, "preset": preset, "overrides": overrides,
            "settings": s.to_json(), "harvester_version": __version__, "sessions": []}


def settings_of(data: dict, root: Path | None = None) -> Settings:
    """The experiment's settings; with its folder, its copied input files named under it."""
    s = Settings.from_json(data["settings"])
    if root is None:
        return s
    from .inputs import resolve  # heavy: numba (the worlds' distributions)

    return resolve(s, root)


def start(study: str, out: Path, preset: str | None, overrides: dict, resume: bool) -> tuple[dict, Settings]:
    """The experiment's description and settings for a run in `out`: a new one (`out` empty or
    missing) or, resuming, its own, refusing any setting given that differs from them. Writes nothing."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UserError(f"{out} exists and is not a folder")
    if resume:
        data = read_experiment(out)
        if data["study"] != study:
            raise UserError(f"{out} holds a {data['study']} experiment, not {study}")
        if preset is not None and preset != data["preset"]:
            raise UserError(f"--preset {preset} differs from the experiment's {data['preset']!r}: "
                            "a resumed experiment keeps its own settings")
        saved = data["settings"]
        if "distributions" in overrides:
            from .inputs import translate  # heavy: numba (the worlds' distributions)

            overrides = translate(overrides, data)  # an original file's path stands for its copy
        for key, value in sorted(overrides.items()):
            have = saved.get(key)
            have = tuple(have) if isinstance(have, list) else have
            if have != value:
                raise UserError(f"--{key.replace('_', '-')} {value} differs from the experiment's {have!r}: "
                                "a resumed experiment keeps its own settings")
        return data, settings_of(data, out)
    if out.exists() and any(out.iterdir()):
        raise UserError(f"{out} is not empty: use --resume to continue its experiment, or another --out")
    preset = preset or "paper"
    s = with_overrides(PRESETS[preset], overrides)
    data = new_experiment(study, preset, {k: list(v) if isinstance(v, tuple) else v for k, v in overrides.items()}, s)
    return data, s
