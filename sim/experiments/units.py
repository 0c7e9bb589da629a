"""Units of work: one evolution, or one strategy measured on fresh layouts.

An experiment is a list of units built before anything runs. Each unit has its own folder
`DIR/units/<key>/` and its own seed, derived from the experiment's root seed and the unit's key
(which names the study, the condition and the repeat), so units never share random streams and
a unit's result does not depend on which other units ran, nor in which session.

A unit is finished when its `done.json` exists; it is written atomically, after everything
else, so a unit interrupted at any point is either redone (an evaluation) or continued from its
last checkpointed generation (an evolution) on --resume.
"""

from __future__ import annotations

import hashlib
import json
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from harvester_common.errors import UserError
from harvester_common.storage import write_json_atomic, write_text_atomic

from .. import dispersal, evolution
from ..engine import WorldConfig, evaluate_strategy, seeds
from ..kernel import STAT_NAMES  # the kernel's per-run statistics, in column order
from ..progress import bar
from ..strategy import load_strategy
from .settings import Settings

DONE = "done.json"
RECORDS = "records.jsonl"



def unit_seed(root: int, key: str) -> int:
    """A 64-bit seed for one unit: the root's SeedSequence spawned by the words of the key."""
    words = np.frombuffer(hashlib.sha256(key.encode()).digest()[:16], dtype="<u4")
    state = seeds(root, *words.tolist()).generate_state(2, np.uint32)
    return int(state[0]) | (int(state[1]) << 32)


@dataclass(frozen=True, eq=False)
class Evolution:
    study: str
    key: str  # its folder under DIR/units/
    labels: dict  # the conditions evolved for: distribution, error, robots, information, repeat, …
    world: WorldConfig

    def seed(self, s: Settings) -> int:
        return unit_seed(s.seed, f"{self.study}/{self.key}")


@dataclass(frozen=True, eq=False)
class Evaluation:
    study: str
    key: str
    labels: dict  # evolved_* conditions of the strategy and the repeat
    source: str  # the key of the evolution whose strategy is measured
    world: WorldConfig
    runs: int
    dispersal: bool = False  # also record how far from the nest the hours searched and found

    def seed(self, s: Settings) -> int:
        return unit_seed(s.seed, f"{self.study}/{self.key}")


Unit = Evolution | Evaluation


def folder(root: Path, unit: Unit) -> Path:
    return Path(root) / "units" / unit.key


def is_done(root: Path, unit: Unit) -> bool:
    return (folder(root, unit) / DONE).is_file()


def check_plan(plan: list[Unit]) -> None:
    keys = [u.key for u in plan]
    for k in keys:
        if not re.fullmatch(r"[A-Za-z0-9_.+-]+(/[A-Za-z0-9_.+-]+)*", k) or ".." in k:
            raise UserError(f"unit {k!r}: a distribution's name may hold only letters, digits and . _ + - "
                            "(it names the unit's folder)")
    if len(set(keys)) != len(keys):
        dup = sorted({k for k in keys if keys.count(k) > 1})
        raise UserError(f"two conditions share a unit folder ({', '.join(dup)}): are two "
                        "distributions given the same name?")
    known = set()
    for u in plan:
        if isinstance(u, Evaluation) and u.source not in known:
            raise ValueError(f"{u.key}: its strategy {u.source} is not planned before it")
        known.add(u.key)


def run_evolution(root: Path, unit: Evolution, s: Settings, executor) -> dict:
    out = folder(root, unit)
    if (out / "checkpoint.json").is_file():  # interrupted: continue from the last generation
        strategy = evolution.run(None, None, out, executor, resume=True)
    else:  # new, or stopped before its first generation finished
        strategy = evolution.run(s.ga(unit.seed(s)), unit.world, out, executor, force=True)
    state = json.loads((out / "checkpoint.json").read_text())["state"]
    done = {"seconds": round(float(sum(state.get("seconds", []))), 3), "hash": strategy.hash,
            "fitness": strategy.fitness}
    write_json_atomic(out / DONE, done)
    return done


def run_evaluation(root: Path, unit: Evaluation, s: Settings, executor) -> dict:
    out = folder(root, unit)
    strategy = load_strategy(Path(root) / "units" / unit.source / "strategy.json")
    started = time.perf_counter()
    with bar(unit.runs, f"evaluate {unit.world.distribution.name} × {unit.world.robots}") as progress:
        measure = dispersal.evaluate_strategy if unit.dispersal else evaluate_strategy
        counts, stats = measure(strategy.vector, unit.world, unit.runs, unit.seed(s), executor, progress.update)
    seconds = time.perf_counter() - started
    w = unit.world
    lines = []
    for i in range(unit.runs):
        rec = {"unit": unit.key, **unit.labels, "run": i, "strategy": strategy.hash,
               "distribution": w.distribution.name, "error": w.error.name, "robots": w.robots,
               "information": w.switches.information, "ticks": w.ticks,
               "collected": int(counts[i]), "per_robot": float(counts[i]) / w.robots}
        rec.update({name: int(v) for name, v in zip(STAT_NAMES, stats[i]) if name != "collected"})
        if unit.dispersal:
            rec.update(dispersal.record_fields(stats[i]))
        lines.append(json.dumps(rec))
    write_text_atomic(out / RECORDS, "\n".join(lines) + "\n")
    done = {"seconds": round(seconds, 3), "runs": unit.runs}
    write_json_atomic(out / DONE, done)
    return done


@dataclass
class RunSummary:
    ran: list = field(default_factory=list)  # keys of units run in this session
    skipped: list = field(default_factory=list)  # keys already done
    seconds: float = 0.0  # wall time of this session's units


def run_units(root: Path, plan: list[Unit], s: Settings, executor, stop_after: int | None = None,
              log: Callable[[str], None] = print, summary: RunSummary | None = None) -> RunSummary:
    """Runs every unit not yet done, in plan order, filling `summary` as it goes (so an
    interrupted session still tells what it did). stop_after: return after that many units of
    this call (used to test resuming)."""
    check_plan(plan)
    summary = summary if summary is not None else RunSummary()
    total = len(plan)
    for i, unit in enumerate(plan, 1):
        if is_done(root, unit):
            summary.skipped.append(unit.key)
            continue
        if stop_after is not None and len(summary.ran) >= stop_after:
            break
        started = time.perf_counter()
        if isinstance(unit, Evolution):
            done = run_evolution(root, unit, s, executor)
            what = f"best fitness {done['fitness']:g}"
        else:
            done = run_evaluation(root, unit, s, executor)
            what = f"{unit.runs} hours"
        elapsed = time.perf_counter() - started
        summary.ran.append(unit.key)
        summary.seconds += elapsed
        log(f"[{i}/{total}] {unit.key}: {what} ({elapsed:.1f} s)")
    return summary


def unit_seconds(root: Path, plan: list[Unit]) -> dict[str, float]:
    """Compute time recorded by finished units, per kind (evolution, evaluation)."""
    out = {"evolution": 0.0, "evaluation": 0.0}
    for u in plan:
        path = folder(root, u) / DONE
        if path.is_file():
            kind = "evolution" if isinstance(u, Evolution) else "evaluation"
            out[kind] += float(json.loads(path.read_text()).get("seconds", 0.0))
    return out
