"""The simulator's subcommands: evolve, evaluate, header, plot, render (their shared options and the
settings they give are sim/options.py's)."""

from __future__ import annotations

import argparse
import csv
import io
from pathlib import Path

from harvester_common.errors import UserError
from harvester_common.params import PARAMETERS

from .options import (FIELD_OPTIONS, GA_DEFAULTS, add_executor_options, add_world_options, error_columns, fence_text,
                      fence_words, field_cells, field_given, field_resumed, strategy_defaults, world_from_args)

PARAMETER_HELP = "CPFA parameters: " + "; ".join(f"{p.name} ({p.symbol}): {p.doc}" for p in PARAMETERS)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evolve", help="evolve a CPFA strategy with the GA",
                       description="Evolve the 7 CPFA parameters with the GA of Hecker & Moses "
                                   "(2015). " + PARAMETER_HELP, epilog="Defaults are the paper's setup.")
    add_world_options(p)
    p.add_argument("--population", type=int, default=None, help="swarms per generation (default 100)")
    p.add_argument("--generations", type=int, default=None, help="generations (default 100)")
    p.add_argument("--evaluations", type=int, default=None,
                   help="layouts per swarm per generation; fitness is their total (default 8)")
    p.add_argument("--seed", type=int, default=None, help="the root seed of the whole run (default 1)")
    p.add_argument("--tournament-size", type=int, default=None, help="default 2")
    p.add_argument("--crossover-rate", type=float, default=None, help="default 1.0")
    p.add_argument("--mutation-rate", type=float, default=None, help="per gene, default 0.1")
    p.add_argument("--mutation-sd", type=float, default=None, help="default 0.05")
    p.add_argument("--elitism", type=int, default=None, help="default 1")
    p.add_argument("--no-probability-cap", action="store_true", default=None,
                   help="iAnt-Sim's reading: do not cap p_s and p_r at 1")
    p.add_argument("--layouts", choices=["shared", "per-swarm"], default=None,
                   help="shared (default): every swarm of a generation on the same layouts")
    p.add_argument("--out", type=Path, required=True, help="the run's folder")
    p.add_argument("--resume", action="store_true", help="continue the run in --out")
    p.add_argument("--force", action="store_true", help="start over in a non-empty --out")
    add_executor_options(p)
    p.set_defaults(func=cmd_evolve)

    p = sub.add_parser("evaluate", help="measure a strategy on fresh layouts",
                       description="Runs a strategy for --runs hours on fresh layouts and prints "
                                   "the mean and standard deviation of resources collected. The world "
                                   "defaults to the conditions the strategy was evolved for.")
    p.add_argument("strategy", type=Path, help="strategy.json")
    add_world_options(p, "the strategy's conditions")
    p.add_argument("--runs", type=int, default=100, help="hours, each on a new layout (default 100)")
    p.add_argument("--seed", type=int, default=1, help="root seed (default 1)")
    p.add_argument("--csv", type=Path, help="write one row per run to this file")
    add_executor_options(p)
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("header", help="write the C header of a strategy for the firmware")
    p.add_argument("strategy", type=Path, help="strategy.json written by `harvester evolve`")
    p.add_argument("-o", "--output", type=Path, required=True, help="where to write cpfa_params.h")
    p.set_defaults(func=cmd_header)

    p = sub.add_parser("plot", help="plot a run's fitness curve, or redraw an experiment's figures")
    p.add_argument("run", type=Path, help="a run folder (with generations.csv) or an experiment's report folder")
    p.add_argument("-o", "--output", type=Path, help="PNG to write (a run; default RUN/fitness.png), or the folder for an experiment's figures (default: the report folder)")
    p.set_defaults(func=cmd_plot)

    p = sub.add_parser("render", help="draw one simulated hour of a strategy",
                       description="Draws resources left and collected, robot tracks, pheromone "
                                   "waypoints and the nest after one simulated hour. The world "
                                   "defaults to the conditions the strategy was evolved for.")
    p.add_argument("strategy", type=Path, help="strategy.json")
    add_world_options(p, "the strategy's conditions")
    p.add_argument("--seed", type=int, default=1, help="seed of the layout and the run (default 1)")
    p.add_argument("-o", "--output", type=Path, required=True, help="PNG to write")
    p.add_argument("--gif", type=Path, help="also write an animation of the hour")
    p.add_argument("--frames", type=int, default=60, help="frames of the animation (default 60)")
    p.set_defaults(func=cmd_render)


def cmd_evolve(args) -> int:
    from . import evolution, ga
    from .executors import open_executor

    ga_keys = {"population", "generations", "evaluations", "seed", "tournament_size",
               "crossover_rate", "mutation_rate", "mutation_sd", "elitism"}
    if args.resume:
        if args.force:
            raise UserError("--resume and --force contradict each other")
        _check_resume_options(args, ga_keys)
        cfg, world = None, None
    else:
        world = world_from_args(args, GA_DEFAULTS)
        settings = {k: getattr(args, k) for k in ga_keys if getattr(args, k) is not None}
        settings = {**{k: v for k, v in GA_DEFAULTS.items() if k in ga_keys}, **settings}
        if args.no_probability_cap:
            settings["cap_probabilities"] = False
        if args.layouts:
            settings["shared_layouts"] = args.layouts == "shared"
        cfg = ga.GAConfig(**settings)
        from harvester_common.bounds import check_work

        check_work(f"evolve ({cfg.population} swarms × {cfg.evaluations} layouts × {cfg.generations} generations)",
                   cfg.population * cfg.evaluations * (cfg.generations + 1) * world.robots * world.ticks)
    with open_executor(args.workers, args.dask_scheduler, args.dask_local) as executor:
        strategy = evolution.run(cfg, world, args.out, executor, resume=args.resume, force=args.force)
    print(f"best fitness {strategy.fitness:g} (hash {strategy.hash}); wrote {args.out}/strategy.json, "
          f"{args.out}/cpfa_params.h, {args.out}/generations.csv")
    return 0


def _resumed_value(saved: dict, key: str):
    """The run's own value of a command-line option, in the option's terms (None: not recorded)."""
    world, switches = saved.get("world", {}), saved.get("world", {}).get("switches", {})
    if key in saved.get("ga", {}):
        return saved["ga"][key]
    if key == "turn":  # a run from before the setting existed clipped its turns
        return switches.get("turn", "clip") if switches else None
    if key == "fidelity_draw_without_find":
        return switches.get(key)
    if key in ("no_site_fidelity", "no_pheromones"):
        on = switches.get(key[3:])
        return None if on is None else not on
    if key == "neighbour_detection":
        return world.get("error_model", {}).get(key)
    if key == "no_probability_cap":
        cap = saved.get("ga", {}).get("cap_probabilities")
        return None if cap is None else not cap
    if key == "layouts":
        shared = saved.get("ga", {}).get("shared_layouts")
        return None if shared is None else ("shared" if shared else "per-swarm")
    if key == "fence_cm":  # a run without a fence (or from before the setting existed) has none
        return "none" if world.get(key) is None else world[key]
    if key in FIELD_OPTIONS:  # a run without them (or from before they existed) has none
        return field_resumed(world, key)
    return world.get(key)


def _same_error_file(saved: dict, given: str) -> bool:
    """--error FILE on a resume names the run's own model when the file's content is the one the
    run read (the record keeps the model's name, its file and that file's SHA-256)."""
    import hashlib

    recorded = saved.get("world", {}).get("error_model", {}).get("sha256")
    if not recorded or given in ("none", "iant", "paper"):
        return False
    try:
        return hashlib.sha256(Path(given).read_bytes()).hexdigest() == recorded
    except OSError:
        return False


def _check_resume_options(args, ga_keys) -> None:
    """With --resume the run's own settings apply; refuse options that would contradict them."""
    from .resume import json_object, read_saved

    saved = read_saved(args.out, "config.json", json_object)
    given = {k for k in ga_keys | set(GA_DEFAULTS) | {"information", "ticks", "neighbour_detection", "turn",
                                                      "fidelity_draw_without_find", "no_site_fidelity",
                                                      "no_pheromones", "no_probability_cap", "layouts",
                                                      "fence_cm", *FIELD_OPTIONS}
             if getattr(args, k, None) is not None}
    for key in sorted(given):
        have = _resumed_value(saved, key)
        if key == "error" and _same_error_file(saved, args.error):
            continue
        if have is not None and have != (field_given(key, getattr(args, key)) if key in FIELD_OPTIONS
                                         else getattr(args, key)):
            raise UserError(f"--{key.replace('_', '-')} {getattr(args, key)} differs from the run's "
                            f"{have!r}: a resumed run keeps its own settings")


def cmd_evaluate(args) -> int:
    from .engine import evaluate_strategy
    from harvester_common.storage import write_text_atomic

    from .executors import open_executor
    from .progress import bar
    from .strategy import load_strategy

    if args.runs < 1:
        raise UserError("--runs must be at least 1")
    s = load_strategy(args.strategy)
    world = world_from_args(args, strategy_defaults(s))  # the strategy's own conditions, as render
    from harvester_common.bounds import check_work

    check_work(f"evaluate ({args.runs} runs)", args.runs * world.robots * world.ticks)
    with open_executor(args.workers, args.dask_scheduler, args.dask_local) as executor, \
            bar(args.runs, "evaluate") as progress:
        counts, stats = evaluate_strategy(s.vector, world, args.runs, args.seed, executor, progress.update)
    if args.csv:
        from .kernel import STAT_NAMES

        buf = io.StringIO()
        w = csv.writer(buf)
        # tidy and self-describing: every row carries the strategy, the world and the seeds
        w.writerow(["run", *STAT_NAMES, "strategy_hash", "distribution", "robots", "error", "error_file",
                    "error_sha256", "information", "ticks", "fence_cm", "field_effects", "field_reading", "seed"])
        conditions = [s.hash, world.distribution.name, world.robots, *error_columns(world.error),
                      world.switches.information, world.ticks, fence_text(world), *field_cells(world), args.seed]
        for i, row in enumerate(stats):
            w.writerow([i, *row.tolist(), *conditions])
        write_text_atomic(args.csv, buf.getvalue())
    sd = counts.std(ddof=1) if len(counts) > 1 else 0.0
    print(f"{world.distribution.name}, {world.robots} robots, error {world.error.name}, "
          f"information {world.switches.information}{fence_words(world)}: {len(counts)} runs, "
          f"collected mean {counts.mean():.2f} sd {sd:.2f}")
    return 0


def cmd_header(args) -> int:
    from harvester_common.storage import write_text_atomic

    from .header import render_header
    from .strategy import load_strategy

    s = load_strategy(args.strategy)
    write_text_atomic(args.output, render_header(s.vector, s.conditions, s.fitness, s.seed))
    print(f"wrote {args.output} (header hash {s.header_hash}, parameters {s.hash})")
    return 0


def cmd_plot(args) -> int:
    from .pictures import plot_fitness

    if Path(args.run).exists() and not Path(args.run).is_dir():
        raise UserError(f"{args.run} is not a run folder (one written by evolve, or an experiment's report)")
    if (Path(args.run) / "experiment.json").is_file():
        from .experiments.report import replot  # an experiment's report folder

        for path in replot(Path(args.run), args.output):
            print(f"wrote {path}")
        return 0
    output = Path(args.run) / "fitness.png" if args.output is None else args.output
    plot_fitness(args.run, output)
    print(f"wrote {output}")
    return 0


MAX_FRAMES = 1000  # an animation of the hour, not a film: 100,000,000 frames never finished
MAX_RENDER_ROBOTS = 1024


def cmd_render(args) -> int:
    from .pictures import render_hour
    from .strategy import load_strategy

    s = load_strategy(args.strategy)
    world = world_from_args(args, strategy_defaults(s))
    if not 2 <= args.frames <= MAX_FRAMES:
        raise UserError(f"--frames must be between 2 and {MAX_FRAMES} (the hour has 7,200 ticks)")
    if world.robots > MAX_RENDER_ROBOTS:
        raise UserError(f"render draws at most {MAX_RENDER_ROBOTS} robots' tracks (the largest swarm "
                        f"studied is 768); {world.robots} asked")
    collected = render_hour(s.vector, world, args.seed, args.output, args.gif, args.frames)
    print(f"wrote {args.output}" + (f" and {args.gif}" if args.gif else "") + f" ({collected} collected)")
    return 0
