"""host/nest/README.md's example of starting a run shows the defaults the API and
`nest start-run` really use."""

import argparse
import json
from pathlib import Path

from host.nest import commands
from host.nest.models import NewRun

README = Path(__file__).resolve().parents[2] / "host" / "nest" / "README.md"


def documented_new_run() -> dict:
    text = README.read_text()
    after = text.split("- `POST /api/v1/runs` (operator) starts a run", 1)[1]
    return json.loads(after.split("```json", 1)[1].split("```", 1)[0])


def start_run_defaults() -> dict:
    parser = argparse.ArgumentParser()
    commands.register(parser.add_subparsers(dest="command"))
    return vars(parser.parse_args(["nest", "start-run", "x"]))


def test_the_documented_run_shows_the_apis_defaults():
    shown = documented_new_run()
    defaults = NewRun(name="x", rate_pheromone_decay=0.1).model_dump()
    for field in ("arena", "tick_seconds", "seed", "notes"):  # "the rest as shown"
        assert shown[field] == defaults[field], field
    assert defaults["distribution"] == "unspecified" and '`distribution` defaults to `"unspecified"`' in README.read_text()


def test_start_run_defaults_to_the_apis_seed_and_arena():
    cli = start_run_defaults()
    api = NewRun(name="x", rate_pheromone_decay=0.1)
    assert cli["seed"] == api.seed == documented_new_run()["seed"]
    assert list(cli["arena"]) == [api.arena.width_m, api.arena.height_m] and cli["tick_seconds"] == api.tick_seconds
