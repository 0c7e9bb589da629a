"""Resuming from what a run saved in its folder: the one reading of a saved JSON file
(evolve's config.json, a sweep's plan.json), with the same one-line refusals for a folder that
holds nothing to resume and for a file that is damaged."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable

from harvester_common.errors import UserError


def read_saved(out: Path, name: str, parse: Callable[[Any], Any] | None = None):
    """OUT/NAME read back as JSON, then through parse (KeyError, TypeError or ValueError from it
    mean the file is damaged). A missing file: nothing to resume."""
    path = Path(out) / name
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise UserError(f"{out}: nothing to resume (no {name})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: damaged ({exc})") from None
    if parse is None:
        return data
    try:
        return parse(data)
    except (KeyError, TypeError, ValueError) as exc:
        raise UserError(f"{path}: damaged ({exc})") from None


def json_object(data):
    """parse for a file that must hold one JSON object."""
    if not isinstance(data, dict):
        raise TypeError("not a JSON object")
    return data
