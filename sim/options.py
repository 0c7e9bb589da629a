"""The command-line options that the simulator's commands share, and the settings they give:
the world's options (evolve, evaluate, render, compare) and the world they build, the executor's
options (every command that runs hours), and the defaults a strategy's own conditions give.

The commands (sim/commands.py, sim/compare.py, sim/sweep.py) call these; nothing here is
private to one of them. A new world option is added in add_world_options and read in
world_from_args, nowhere else.
"""

from __future__ import annotations

import argparse

from harvester_common.units import TICK_S, TICKS_PER_HOUR

GA_DEFAULTS = {"distribution": "clustered", "robots": 6, "error": "iant", "population": 100,
               "generations": 100, "evaluations": 8, "seed": 1}


def add_world_options(p: argparse.ArgumentParser, defaults_from: str | None = None) -> None:
    """The world's options; defaults_from names where a command takes its defaults (a strategy's
    conditions) before the paper's setup."""
    def default(value) -> str:
        return f"(default {value})" if defaults_from is None else f"(default: {defaults_from}, else {value})"

    p.add_argument("--distribution", default=None,
                   help="clustered, powerlaw, random, large, or a .toml/.json file "
                        + default(GA_DEFAULTS["distribution"]))
    p.add_argument("--robots", type=int, default=None, help="swarm size " + default(GA_DEFAULTS["robots"]))
    p.add_argument("--error", default=None,
                   help="sensor-error model: none, iant, paper or a .toml/.json file " + default(GA_DEFAULTS["error"]))
    p.add_argument("--information", choices=["on", "off"], default=None,
                   help="off: no site fidelity and no pheromones (only p_s, p_r, ω matter)")
    p.add_argument("--no-site-fidelity", action="store_true", default=None, help="switch site fidelity off")
    p.add_argument("--no-pheromones", action="store_true", default=None, help="switch pheromones off")
    p.add_argument("--fidelity-draw-without-find", action="store_true", default=None,
                   help="iAnt-Sim's reading: a robot back without a find draws site fidelity with "
                        "c = 0, and a pass blocks pheromone following")
    p.add_argument("--neighbour-detection", type=float, default=None,
                   help="override the error model's neighbour detection (paper 0.43; iAnt-Sim uses 0.55)")
    p.add_argument("--turn", choices=["clip", "wrap"], default=None,
                   help="the random-walk turn N(0, σ): clipped to [−π, π] (default, spec and iAnt-Sim) "
                        "or wrapped (the authors' ARGoS code)")
    p.add_argument("--ticks", type=int, default=None, help=f"ticks of {TICK_S:g} s per run (default {TICKS_PER_HOUR}: an hour)")
    p.add_argument("--fence-cm", type=float, default=None, metavar="CM",
                   help="a circular fence of this radius round the nest, kept as the field's robots keep "
                        "theirs (500 in a field trial): an uninformed traveller stops at it and searches "
                        "there, a search step that would cross it is drawn again, a remembered or pheromone "
                        "target beyond it is travelled to only up to it (default: none, the paper's model)")


def add_executor_options(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, default=None, help="local worker threads (default: all cores)")
    g.add_argument("--dask-scheduler", metavar="ADDR", help="use a running Dask cluster, tcp://HOST:PORT")
    g.add_argument("--dask-local", type=int, metavar="K", help="start a local Dask cluster of K workers")


def world_from_args(args, defaults: dict | None = None):
    from .engine import Switches, WorldConfig
    from .errormodel import get_error_model
    from .worlds import get_distribution

    defaults = {**GA_DEFAULTS, **(defaults or {})}

    def value(name):
        v = getattr(args, name, None)
        return defaults.get(name) if v is None else v

    information = value("information") or "on"
    sf = information == "on" and not value("no_site_fidelity")
    ph = information == "on" and not value("no_pheromones")
    switches = Switches(site_fidelity=sf, pheromones=ph,
                        fidelity_draw_without_find=bool(value("fidelity_draw_without_find")),
                        turn=value("turn") or "clip")
    robots = value("robots")
    ticks = value("ticks")
    kwargs = {} if ticks is None else {"ticks": ticks}
    return WorldConfig(get_distribution(value("distribution")), int(robots),
                       get_error_model(value("error"), value("neighbour_detection")), switches,
                       fence_cm=value("fence_cm"), **kwargs)


def fence_text(world) -> str:
    """The fence in a table's cell: its radius in cm, empty for none."""
    return "" if world.fence_cm is None else f"{world.fence_cm:g}"


def fence_words(world) -> str:
    """The fence in a printed line of conditions: nothing for none."""
    return "" if world.fence_cm is None else f", fence {world.fence_cm:g} cm"


def strategy_defaults(s) -> dict:
    """render draws the conditions a strategy was evolved for unless told otherwise."""
    from .worlds import BUILTIN

    c = s.conditions
    out = {}
    if c.get("distribution") in BUILTIN:
        out["distribution"] = c["distribution"]
    if isinstance(c.get("robots"), int) and c["robots"] > 0:
        out["robots"] = c["robots"]
    if c.get("error") in ("none", "iant", "paper"):
        out["error"] = c["error"]
    return out
