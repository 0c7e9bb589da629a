"""An experiment keeps its own copies of its custom distribution files and resumes from them."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from in_process import harvester_here
from sim.experiments.commands import run_experiment

TINY = {"population": 4, "generations": 1, "evaluations": 1, "repeats": 1, "runs": 2}
PILES = 'name = "two-piles"\ngrid = [60, 60]\npiles = [[30, 2], [1, 20]]\n'


def harvester(*args, cwd=None):
    return harvester_here(*args, cwd=cwd)  # the command line in this process (tests/in_process.py)


def records(root: Path) -> dict[str, bytes]:
    return {n: (root / "records" / f"{n}.jsonl").read_bytes() for n in ("evaluations", "generations", "strategies")}


@pytest.mark.slow
def test_a_moved_distribution_file_does_not_break_resume(tmp_path):
    src = tmp_path / "mine" / "two-piles.toml"
    src.parent.mkdir()
    src.write_text(PILES)
    kw = {"preset": "quick", "overrides": {**TINY, "distributions": ("random", str(src))}, "log": lambda *a: None}
    whole = tmp_path / "whole"
    run_experiment("flexibility", whole, **kw)
    cut = tmp_path / "cut"
    assert run_experiment("flexibility", cut, stop_after=1, **kw) is None
    copy = cut / "inputs" / "two-piles.toml"
    assert copy.read_text() == PILES
    data = json.loads((cut / "experiment.json").read_text())
    assert data["settings"]["distributions"] == ["random", "inputs/two-piles.toml"]
    assert data["inputs"]["inputs/two-piles.toml"]["source"] == str(src.resolve())
    # the original moves away and the folder itself moves: the copy carries the experiment on
    src.rename(tmp_path / "elsewhere.toml")
    moved = tmp_path / "moved"
    shutil.move(cut, moved)
    p = harvester("experiment", "flexibility", "--out", moved, "--resume", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert records(moved) == records(whole)
    (moved / "flexibility.png").unlink(missing_ok=True)
    p = harvester("plot", moved, cwd="/")  # redrawn from anywhere, from the copies
    assert p.returncode == 0, p.stderr


def test_resume_accepts_the_original_path_for_its_copy(tmp_path):
    src = tmp_path / "two-piles.toml"
    src.write_text(PILES)
    kw = {"preset": "quick", "overrides": {**TINY, "distributions": ("random", str(src))}, "log": lambda *a: None}
    root = tmp_path / "x"
    assert run_experiment("flexibility", root, stop_after=1, **kw) is None
    assert run_experiment("flexibility", root, resume=True, **kw) is not None
    src.write_text(PILES.replace("[1, 20]", "[1, 21]"))  # editing the original changes nothing
    before = records(root)
    assert run_experiment("flexibility", root, resume=True, **kw) is not None
    assert records(root) == before
