"""An evolution run in a folder: configuration, checkpoint, generations.csv, the best strategy.

    DIR/config.json       the GA settings and the world evolved for (resume reads them back)
    DIR/checkpoint.json   the GA's whole state after the last finished generation
    DIR/generations.csv   generation, best and mean fitness
    DIR/strategy.json     the best swarm of the final generation, with its conditions
    DIR/cpfa_params.h     the same, as the firmware's header

The loop asks the GA (sim.ga, which knows nothing of the simulator) for a population, has the
engine evaluate it, and tells the GA the fitness.
"""

from __future__ import annotations

import time
from concurrent.futures import Executor
from dataclasses import asdict
from pathlib import Path

import numpy as np

from harvester_common.errors import UserError
from harvester_common.storage import write_json_atomic, write_text_atomic

from . import __version__, engine, ga
from .engine import Switches, WorldConfig
from .errormodel import ErrorModel
from .field_effects import FieldEffects
from .header import render_header
from .progress import bar
from .strategy import Strategy
from .worlds import Distribution, check_fits


def world_to_json(world: WorldConfig) -> dict:
    return world.describe()


def world_from_json(data: dict) -> WorldConfig:
    d = Distribution(data["distribution"], int(data["grid"][0]), int(data["grid"][1]),
                     tuple((int(s), int(c)) for s, c in data["piles"]))
    check_fits(d, "config.json")
    em = data["error_model"]
    error = ErrorModel(em["name"], tuple(em["localisation_x"]), tuple(em["localisation_y"]),
                       tuple(em["travel_x"]), tuple(em["travel_y"]), float(em["resource_detection"]),
                       float(em["neighbour_detection"]))
    fence = data.get("fence_cm")  # absent in a run from before the setting existed: no fence
    # absent when off, and in a run from before the settings existed
    effects = FieldEffects.from_json(data.get("field_effects"))
    return WorldConfig(d, int(data["robots"]), error, Switches(**data["switches"]), int(data["ticks"]),
                       None if fence is None else float(fence), effects)


def load_config(path: Path):
    """The GA settings and world of config.json (written before the first generation)."""
    import json
    try:
        data = json.loads(Path(path).read_text())
        return ga.config_from_json(data["ga"]), world_from_json(data["world"])
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: cannot read ({exc})") from None
    except (json.JSONDecodeError, KeyError, TypeError, ValueError, RecursionError) as exc:
        raise UserError(f"{path}: damaged ({exc}): start over with --force") from None


def conditions(world: WorldConfig) -> dict:
    c = {"distribution": world.distribution.name, "robots": world.robots,
         "error": world.error.name, "information": world.switches.information}
    fe = world.field_effects
    if fe.on:  # only when on: a strategy evolved without them reads as before they existed
        c.update({"field_effects": fe.text, "field_preset": fe.preset, **({"field_reading": fe.reading}
                                                                           if fe.reading else {})})
    return c


def prepare_dir(out: Path, resume: bool, force: bool) -> None:
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UserError(f"{out} exists and is not a folder")
    if resume:
        if not (out / "checkpoint.json").exists() and not (out / "config.json").exists():
            raise UserError(f"{out}: nothing to resume (no checkpoint.json)")
        return
    if out.exists() and any(out.iterdir()) and not force:
        raise UserError(f"{out} is not empty: use --resume to continue its run or --force to start over")
    out.mkdir(parents=True, exist_ok=True)
    for name in ("checkpoint.json", "generations.csv", "strategy.json", "cpfa_params.h", "config.json"):
        (out / name).unlink(missing_ok=True)


def write_generations(out: Path, state: ga.GAState, cfg: ga.GAConfig | None = None,
                      world: WorldConfig | None = None) -> None:
    """generation, best, mean; with cfg and world also the best's hash, the conditions and the
    root seed on every row (a checkpoint older than the hashes leaves those cells empty)."""
    if cfg is None or world is None:
        lines = ["generation,best,mean"] + [f"{g},{b:.6g},{m:.6g}" for g, b, m in state.history]
    else:
        c = conditions(world)
        tail = f"{c['distribution']},{c['robots']},{c['error']},{c['information']},{world.ticks},{cfg.seed}"
        head = "generation,best,mean,best_hash,distribution,robots,error,information,ticks,seed"
        if world.field_effects.on:  # a column only then: a run without them writes what it wrote before
            head += ",field_effects"
            tail += f",{world.field_effects.text}"
        hashes = [""] * (len(state.history) - len(state.best_hashes)) + list(state.best_hashes)
        lines = [head] + [f"{g},{b:.6g},{m:.6g},{h},{tail}" for (g, b, m), h in zip(state.history, hashes)]
    write_text_atomic(out / "generations.csv", "\n".join(lines) + "\n")


def write_results(out: Path, cfg: ga.GAConfig, world: WorldConfig, state: ga.GAState) -> Strategy:
    vector, fitness = ga.best(state)
    s = Strategy(vector, {**conditions(world), "evaluations_per_generation": cfg.evaluations,
                          "population": cfg.population, "generations": cfg.generations,
                          "ticks": world.ticks},
                 fitness, cfg.seed, __version__)
    write_json_atomic(out / "strategy.json", s.to_json())
    write_text_atomic(out / "cpfa_params.h", render_header(s.vector, s.conditions, s.fitness, s.seed))
    return s


def generation_fitness(world: WorldConfig, cfg: ga.GAConfig, generation: int, population: np.ndarray,
                       executor: Executor | None, progress=None) -> np.ndarray:
    """Each swarm's fitness: resources collected in its `cfg.evaluations` hours, on the
    generation's layouts, with seeds from the root seed (purpose, generation, swarm, layout)."""
    batch = engine.generation_batch(population, cfg.seed, generation, cfg.evaluations, cfg.shared_layouts)
    counts, _ = engine.evaluate(world, batch, executor, progress=progress)
    return counts.reshape(population.shape[0], cfg.evaluations).sum(axis=1).astype(np.float64)


def run(cfg: ga.GAConfig, world: WorldConfig, out: Path, executor: Executor | None,
        resume: bool = False, force: bool = False, stop_after: int | None = None,
        show_progress: bool = True, callbacks=()) -> Strategy | None:
    """Runs (or continues) an evolution in `out`. stop_after: return after that many
    generations of this call (used to test resuming). callbacks: each is called as
    callback(state) after every generation is checkpointed (logging, plots, notebooks); they
    observe and do not change the run. Returns the strategy when finished."""
    out = Path(out)
    prepare_dir(out, resume, force)
    if resume and not (out / "checkpoint.json").exists():
        # Killed before its first checkpoint: nothing was done, so it starts over with the
        # settings it was started with.
        cfg, world = load_config(out / "config.json")
        state = ga.initial_state(cfg)
    elif resume:
        cfg, world_json, state = ga.load_checkpoint(out / "checkpoint.json")
        world = world_from_json(world_json)
    else:
        state = ga.initial_state(cfg)
        write_json_atomic(out / "config.json", {"harvester_version": __version__, "ga": asdict(cfg),
                                                "world": world_to_json(world)})
    per_gen = cfg.population * cfg.evaluations
    progress = bar(cfg.generations * per_gen, f"evolve {world.distribution.name}") if show_progress else None
    if progress is not None:
        progress.update(state.generation * per_gen)
    optimiser = ga.GeneticAlgorithm(cfg, state)
    ran = 0
    try:
        while not optimiser.stop():
            if stop_after is not None and ran >= stop_after:
                return None
            started = time.perf_counter()
            fitness = generation_fitness(world, cfg, optimiser.generation, optimiser.ask(), executor,
                                         progress.update if progress is not None else None)
            optimiser.tell(fitness, time.perf_counter() - started)
            state = optimiser.state
            ga.save_checkpoint(out / "checkpoint.json", cfg, world_to_json(world), state)
            write_generations(out, state, cfg, world)
            for callback in callbacks:
                callback(state)
            if progress is not None:
                _, b, m = state.history[-1]
                progress.set_postfix(best=f"{b:.0f}", mean=f"{m:.1f}")
            ran += 1
    finally:
        if progress is not None:
            progress.close()
    # again here: a run killed between its last checkpoint and this file resumes straight to
    # the end without passing through the loop
    write_generations(out, state, cfg, world)
    return write_results(out, cfg, world, state)
