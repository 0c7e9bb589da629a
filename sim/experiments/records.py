"""The flat records of an experiment, gathered from its units in plan order.

    DIR/records/evaluations.jsonl  one line per measured hour: the strategy's evolved_* conditions,
                                   repeat, the world it ran in, collected, per_robot, kernel stats
    DIR/records/generations.jsonl  one line per evolution and generation: conditions, best, mean
    DIR/records/strategies.jsonl   one line per evolution: conditions, the 7 parameters, fitness

Every table and figure of a report is computed from these three files alone. They hold no wall
times, so an interrupted and resumed experiment writes them byte for byte as an uninterrupted one.
"""

from __future__ import annotations

import gzip
import json
from dataclasses import dataclass
from pathlib import Path

from harvester_common.errors import UserError
from harvester_common.storage import write_text_atomic

from ..pictures import read_generations
from .units import RECORDS, Evaluation, Evolution, Unit, folder

FILES = ("evaluations", "generations", "strategies")


@dataclass
class Records:
    evaluations: list[dict]
    generations: list[dict]
    strategies: list[dict]

    def select(self, kind: str, **where) -> list[dict]:
        return [r for r in getattr(self, kind) if all(r.get(k) == v for k, v in where.items())]


def _jsonl(rows: list[dict]) -> str:
    return "".join(json.dumps(r) + "\n" for r in rows)


def gather(root: Path, plan: list[Unit]) -> Records:
    """Reads every finished unit's output and writes DIR/records/*.jsonl."""
    evaluations, generations, strategies = [], [], []
    for u in plan:
        out = folder(root, u)
        if isinstance(u, Evolution):
            s = json.loads((out / "strategy.json").read_text())
            strategies.append({"unit": u.key, **u.labels, **s["parameters"], "fitness": s["fitness"],
                               "hash": s["hash"], "seed": s["seed"]})
            for g, best, mean in read_generations(out).tolist():
                generations.append({"unit": u.key, **u.labels, "generation": int(g), "best": best,
                                    "mean": mean})
        elif isinstance(u, Evaluation):
            evaluations.extend(json.loads(line) for line in (out / RECORDS).read_text().splitlines() if line)
    recs = Records(evaluations, generations, strategies)
    for name in FILES:
        write_text_atomic(Path(root) / "records" / f"{name}.jsonl", _jsonl(getattr(recs, name)))
    return recs


def load(root: Path) -> Records:
    """The three record files of DIR/records/, each as .jsonl or gzip-compressed .jsonl.gz (how
    committed results keep them small)."""
    parts = {}
    for name in FILES:
        path = Path(root) / "records" / f"{name}.jsonl"
        packed = path.with_name(path.name + ".gz")
        try:
            text = path.read_text() if path.is_file() or not packed.is_file() else gzip.decompress(
                packed.read_bytes()).decode()
        except FileNotFoundError:
            raise UserError(f"{path}: missing (has the experiment finished? run it again with --resume)") from None
        except (OSError, EOFError, UnicodeDecodeError) as exc:
            raise UserError(f"{packed}: damaged ({exc})") from None
        try:
            parts[name] = [json.loads(line) for line in text.splitlines() if line.strip()]
        except json.JSONDecodeError as exc:
            raise UserError(f"{path}: damaged ({exc})") from None
    return Records(**parts)
