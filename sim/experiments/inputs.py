"""An experiment's own copies of its custom input files (distributions given as .toml/.json).

A new experiment copies every custom distribution file into DIR/inputs/ and records the copies
(relative to DIR) in its settings, with the original path and the SHA-256 of the content in
experiment.json's "inputs"; it then runs, resumes and redraws from the copies, so moving or
editing the original never changes nor breaks it, and the folder can be moved as a whole. On
--resume a --distributions option may still name the original path: it stands for its copy.
The experiments' error models are built in (none, iant), so there is no error file to copy.
"""

from __future__ import annotations

import hashlib
from dataclasses import replace
from pathlib import Path

from harvester_common.storage import write_bytes_atomic

from ..worlds import BUILTIN
from .settings import Settings

INPUTS = "inputs"


def _is_file(name: str) -> bool:
    return name not in BUILTIN


def adopt(root: Path, s: Settings, data: dict) -> Settings:
    """Copies the custom distribution files of s into root/inputs/; rewrites data's settings and
    overrides to name the copies (relative to root); returns s naming the copies (absolute)."""
    root = Path(root)
    names: dict[str, str] = {}  # the given path → its copy, relative to root
    used: set[str] = set()
    inputs = {}
    for d in s.distributions:
        if not _is_file(d) or d in names:
            continue
        src = Path(d)
        content = src.read_bytes()
        stem, suffix, k = src.stem, src.suffix, 1
        rel = f"{INPUTS}/{src.name}"
        while rel in used:  # two files of one name from different folders
            k += 1
            rel = f"{INPUTS}/{stem}-{k}{suffix}"
        used.add(rel)
        write_bytes_atomic(root / rel, content)
        names[d] = rel
        inputs[rel] = {"source": str(src.resolve()), "sha256": hashlib.sha256(content).hexdigest()}
    if not names:
        return s
    rewrite = [names.get(d, d) for d in s.distributions]
    data["settings"]["distributions"] = rewrite
    if "distributions" in data.get("overrides", {}):
        data["overrides"]["distributions"] = rewrite
    data["inputs"] = inputs
    return resolve(replace(s, distributions=tuple(rewrite)), root)


def resolve(s: Settings, root: Path) -> Settings:
    """The settings with every inputs/… copy named by its path under root."""
    if not any(d.startswith(f"{INPUTS}/") for d in s.distributions):
        return s
    return replace(s, distributions=tuple(str(Path(root) / d) if d.startswith(f"{INPUTS}/") else d
                                          for d in s.distributions))


def translate(overrides: dict, data: dict) -> dict:
    """On resume: a --distributions entry naming a copied file's original stands for its copy."""
    if "distributions" not in overrides or not data.get("inputs"):
        return overrides
    by_source = {v["source"]: rel for rel, v in data["inputs"].items()}
    out = []
    for d in overrides["distributions"]:
        src = str(Path(d).resolve()) if _is_file(d) else None
        out.append(by_source.get(src, d) if src else d)
    return {**overrides, "distributions": tuple(out)}
