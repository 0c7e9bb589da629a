"""What a field plan was made from: `plan.json`, written beside `plan.csv` by `harvester field plan`.

plan.csv holds where the tags lie and nothing else; a trial run from it alone cannot tell a
clustered floor from a hand-made one, so it loses the simulator's prediction on fresh layouts of
the plan's distribution. plan.json carries the plan's origin:

- `distribution`: its name, whether it is built in, the file it was read from and that file's
  SHA-256 (a distribution file), and its definition (grid and piles), so the plan's distribution
  is known again even where the file is not;
- `seed`, `floor` (the whole arena, or `radius_cm` of the beacon; the beacon's clearance; how many
  tags the clearance moved), `arena`, `fence_cm`, `tag_size_mm`, the piles as placed;
- `generator`: the harvester version and the placement rule that made it;
- `plan_csv_sha256`: the plan.csv it describes. A plan.csv edited afterwards (a tag moved or
  taken out) no longer matches, and is then taken as a custom plan, with a note.

`trial --plan` and `trial report --plan` read it (`resolve_plan`); a plan.csv without a plan.json
still works, as a custom plan, with a note. plan.json is untrusted input like plan.csv: every
field is checked and a bad one is a one-line error naming it.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from pathlib import Path

from harvester_common import __version__
from harvester_common.errors import UserError
from harvester_common.storage import write_json_atomic

from .layout import CELL_CM, FENCE_CM, FLOOR_HALF_CM, Plan, distribution_source, load_plan

FORMAT = 1
PLACEMENT = "sim.worlds.place_resources (the simulator's generator), seeded by sim.rng from numpy's SeedSequence"
MAX_PLAN_JSON_BYTES = 4_000_000
_SHA256 = re.compile(r"[0-9a-f]{64}")


def sha256_text(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def describe(source: dict) -> str:
    """The distribution in words: 'powerlaw', or 'two-piles (file d.toml, sha256 1a2b3c4d…)'."""
    if source.get("builtin"):
        return source["name"]
    return f"{source['name']} (file {source.get('file')}, sha256 {str(source.get('sha256'))[:12]}…)"


def plan_json(plan: Plan, csv_text: str, paper: str | None = None) -> dict:
    from host.robot.tagsheet import TAG_SIZE_MM  # heavy: the tag sheet's module loads OpenCV

    return {
        "format": FORMAT,
        "generator": {"harvester_version": __version__, "placement": PLACEMENT},
        "distribution": plan.source,
        "seed": plan.seed,
        "floor": {"radius_cm": plan.radius_cm, "clear_cm": plan.clear_cm, "moved": plan.moved,
                  "words": plan.floor_words()},
        "arena": {"width_cm": 2 * FLOOR_HALF_CM, "height_cm": 2 * FLOOR_HALF_CM, "cell_cm": CELL_CM,
                  "beacon": "at (0, 0), on the nest's cell; x east, y north"},
        "fence_cm": FENCE_CM,
        "tag_size_mm": TAG_SIZE_MM,
        "paper": paper,
        "tags": len(plan),
        "beyond_fence": plan.beyond(),
        "piles": plan.piles,
        "plan_csv_sha256": sha256_text(csv_text),
    }


def write_plan_json(plan: Plan, csv_text: str, path: Path, paper: str | None = None) -> Path:
    write_json_atomic(path, plan_json(plan, csv_text, paper))
    return path


# ----------------------------------------------------------------------------- reading it back

def _bad(path: Path, what: str) -> UserError:
    return UserError(f"{path}: {what}")


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _int(v, lo: int = 0) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= lo


def read_plan_json(path: Path, n_tags: int, csv_sha256: str | None = None) -> dict | None:
    """plan.json, checked field by field (a one-line error naming the field); None when it
    describes another plan.csv than the one whose SHA-256 is csv_sha256."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise _bad(path, f"cannot read ({exc.strerror or exc})") from None
    if len(raw) > MAX_PLAN_JSON_BYTES:
        raise _bad(path, f"larger than a plan's origin can be ({MAX_PLAN_JSON_BYTES} bytes)")
    try:
        data = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise _bad(path, f"not valid JSON ({str(exc)[:80]})") from None
    if not isinstance(data, dict):
        raise _bad(path, "the top level must be an object")
    if data.get("format") != FORMAT:
        raise _bad(path, f"field 'format' must be {FORMAT} (a plan.json of this harvester)")
    if not (isinstance(data.get("plan_csv_sha256"), str) and _SHA256.fullmatch(data["plan_csv_sha256"])):
        raise _bad(path, "field 'plan_csv_sha256' must be 64 hex digits")
    if csv_sha256 is not None and data["plan_csv_sha256"] != csv_sha256:
        return None
    d = data.get("distribution")
    if not isinstance(d, dict):
        raise _bad(path, "field 'distribution' must be an object")
    if not isinstance(d.get("name"), str) or not isinstance(d.get("builtin"), bool):
        raise _bad(path, "field 'distribution' needs 'name' (a string) and 'builtin' (true or false)")
    if not d["builtin"]:
        if not isinstance(d.get("file"), str) or not (isinstance(d.get("sha256"), str)
                                                      and _SHA256.fullmatch(d["sha256"])):
            raise _bad(path, "field 'distribution': a distribution file needs 'file' and its 'sha256' (64 hex digits)")
    grid, piles = d.get("grid"), d.get("piles")
    if not (isinstance(grid, list) and len(grid) == 2 and all(_int(g, 1) for g in grid)):
        raise _bad(path, "field 'distribution.grid' must be [width, height]")
    if not (isinstance(piles, list) and piles and all(isinstance(p, list) and len(p) == 2
                                                      and all(_int(v, 1) for v in p) for p in piles)):
        raise _bad(path, "field 'distribution.piles' must be [[size, count], …]")
    seed = data.get("seed")
    if seed is not None and not (_int(seed) and seed < 2**63):
        raise _bad(path, "field 'seed' must be a non-negative integer or null")
    floor = data.get("floor")
    if not isinstance(floor, dict):
        raise _bad(path, "field 'floor' must be an object")
    for key, ok in (("radius_cm", lambda v: _number(v) and 0 < v <= FENCE_CM),
                    ("clear_cm", lambda v: _number(v) and v > 0), ("moved", lambda v: _int(v) and v <= n_tags)):
        if floor.get(key) is not None and not ok(floor[key]):
            raise _bad(path, f"field 'floor.{key}' is out of range: {str(floor[key])[:40]}")
    groups = data.get("piles")
    if groups is not None:
        if not (isinstance(groups, list) and all(isinstance(g, list) and g and all(_int(i) for i in g)
                                                 for g in groups)):
            raise _bad(path, "field 'piles' must be lists of tag indices, or null")
        flat = sorted(i for g in groups for i in g)
        if flat != list(range(n_tags)):
            raise _bad(path, f"field 'piles' must hold each of the plan's {n_tags} tags exactly once")
    return data


def sim_distribution(source: dict, where: str = "plan.json"):
    """The simulator's Distribution of a plan's source, checked by the simulator's own reader."""
    from sim.worlds import BUILTIN, distribution_from_dict  # heavy (numba): sim.worlds compiles its generator

    if source.get("builtin"):
        dist = BUILTIN.get(source["name"])
        if dist is None:
            raise UserError(f"{where}: no built-in distribution {source['name']!r}")
        if [dist.width, dist.height] != source["grid"] or [list(p) for p in dist.piles] != source["piles"]:
            raise UserError(f"{where}: distribution {source['name']!r} is not the built-in one of that name")
        return dist
    return distribution_from_dict({"name": source["name"], "grid": source["grid"], "piles": source["piles"]},
                                  source=where)


def _same(a, b) -> bool:
    return (a.name, a.width, a.height, tuple(map(tuple, a.piles))) == (b.name, b.width, b.height,
                                                                       tuple(map(tuple, b.piles)))


def resolve_plan(csv_path: Path, distribution: str | None = None) -> tuple[Plan, object | None, list[str]]:
    """A plan.csv with what it was made from: (the plan, the simulator's Distribution for the
    prediction on fresh layouts or None for a custom plan, notes for the operator).

    With plan.json beside it (and describing this very plan.csv) the plan carries its
    distribution, seed and piles; a --distribution that is not the plan's is refused. Without
    one, --distribution names the plan's distribution; without either it is custom."""
    from sim.worlds import get_distribution  # heavy (numba): sim.worlds compiles its generator

    csv_path = Path(csv_path)
    plan = load_plan(csv_path)
    origin_path = csv_path.with_name("plan.json")
    notes: list[str] = []
    origin, why = None, f"no plan.json beside {csv_path}"
    if origin_path.is_file():
        origin = read_plan_json(origin_path, len(plan), sha256_text(csv_path.read_text(encoding="utf-8")))
        if origin is None:
            why = f"{csv_path} is not the plan {origin_path} describes (edited since it was made?)"
    given = None if distribution is None else get_distribution(distribution)
    if origin is not None:
        source = origin["distribution"]
        dist = sim_distribution(source, str(origin_path))
        if given is not None and not _same(given, dist):
            raise UserError(f"--distribution {distribution} is not this plan's: {origin_path} says it was made "
                            f"from {describe(source)}")
        plan.distribution, plan.seed, plan.source = dist.name, origin["seed"], source
        floor = origin["floor"]
        plan.radius_cm, plan.clear_cm, plan.moved = floor.get("radius_cm"), floor.get("clear_cm"), floor.get("moved")
        plan.piles = origin["piles"]
        return plan, dist, notes
    if given is not None:
        plan.distribution = given.name
        plan.source = distribution_source(distribution, given)
        notes.append(f"{why}: taken as a plan of {given.name} (--distribution)")
        return plan, given, notes
    notes.append(f"{why}: a custom plan, predicted on its own layout only (--distribution D names its "
                 "distribution, for the prediction on fresh layouts of D)")
    return plan, None, notes
