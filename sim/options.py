"""The command-line options that the simulator's commands share, and the settings they give:
the world's options (evolve, evaluate, render, compare) and the world they build, the executor's
options (every command that runs hours), and the defaults a strategy's own conditions give.

The commands (sim/commands.py, sim/compare.py, sim/sweep.py) call these; nothing here is
private to one of them. A new world option is added in add_world_options and read in
world_from_args, nowhere else.
"""

from __future__ import annotations

import argparse

from harvester_common.errors import UserError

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
    add_field_options(p)


# The field's effects (sim.field_effects): the options, how they give the world's field effects
# and error model, and how a resumed run's record reads them.
FIELD_OPTIONS = ("field_effects", "field_preset", "field_reading")


def add_field_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--field-effects", metavar="LIST", default=None,
                   help="the field's effects, each measured in the virtual field: none (default, the paper's "
                        "model), all, or some of congestion (robots meet near the nest, each meeting an "
                        "avoidance), motion (the field's step time, turning, speed and survey time), "
                        "localisation (the fix after every search and at the nest), footprint (the survey "
                        "counts the ring round the robot, not the found cell's neighbours) and search (a searching "
                        "robot reads the tags it passes as often as the field's do, its cell's and those beside "
                        "its step), joined by , or +")
    p.add_argument("--field-preset", metavar="NAME|FILE", default=None,
                   help="where the field effects' values come from: a measured profile (default iant-2015: "
                        "results/field-effects/iant-2015/measured.json) or a measured.json")
    p.add_argument("--field-reading", metavar="PROFILE", default=None,
                   help="the field reading: every field effect with PROFILE's measured values and the error model "
                        "fitted from PROFILE's calibration (iant-2015; none: off); not with --error, "
                        "--neighbour-detection, --field-effects or --field-preset")


def field_world(args, value):
    """(field effects, error model) from the options, value(name) giving an option or its default."""
    from .errormodel import get_error_model
    from .field_effects import field_reading, make_field_effects

    reading = value("field_reading")
    explicit = [f"--{k.replace('_', '-')}" for k in ("error", "neighbour_detection", "field_effects", "field_preset")
                if getattr(args, k, None) is not None]
    if reading not in (None, "none") and explicit:
        if getattr(args, "field_reading", None) is not None:
            raise UserError(f"--field-reading sets the field effects and the error model: give it without "
                            f"{', '.join(explicit)}")
        reading = None  # a strategy's own reading gives way to what the command line says
    if reading not in (None, "none"):
        return field_reading(reading)
    return (make_field_effects(value("field_effects"), value("field_preset")),
            get_error_model(value("error"), value("neighbour_detection")))


def field_resumed(world: dict, key: str):
    """A resumed run's own field setting, as the option names it."""
    from .field_effects import DEFAULT_PRESET

    fe = world.get("field_effects") or {}
    if key == "field_effects":
        return fe.get("effects", "none")
    if key == "field_preset":
        return fe.get("preset") or DEFAULT_PRESET
    return fe.get("reading") or "none"


def field_given(key: str, text):
    from .field_effects import DEFAULT_PRESET, effects_text, parse_effects

    if key == "field_effects":
        return effects_text(parse_effects(text))
    return text if text is not None else (DEFAULT_PRESET if key == "field_preset" else "none")


def add_executor_options(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, default=None, help="local worker threads (default: all cores)")
    g.add_argument("--dask-scheduler", metavar="ADDR", help="use a running Dask cluster, tcp://HOST:PORT")
    g.add_argument("--dask-local", type=int, metavar="K", help="start a local Dask cluster of K workers")


def world_from_args(args, defaults: dict | None = None):
    from .engine import Switches, WorldConfig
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
    effects, error = field_world(args, value)
    return WorldConfig(get_distribution(value("distribution")), int(robots), error, switches,
                       fence_cm=value("fence_cm"), field_effects=effects, **kwargs)


def error_columns(error) -> list:
    """A table's error-model columns: its name, and for a model read from a file that file and its
    SHA-256 (empty for the built-in models), so a row names the exact model it ran with."""
    return [error.name, error.file or "", error.sha256 or ""]


def fence_text(world) -> str:
    """The fence in a table's cell: its radius in cm, empty for none."""
    return "" if world.fence_cm is None else f"{world.fence_cm:g}"


def fence_words(world) -> str:
    """The fence and the field's effects in a printed line of conditions: nothing for none."""
    return ("" if world.fence_cm is None else f", fence {world.fence_cm:g} cm") + world.field_effects.describe_words()


def field_cells(world) -> list[str]:
    """The field's effects in a table's cells: their name (none, all, a+b) and the reading's profile."""
    return [world.field_effects.text, world.field_effects.reading or ""]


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
    for key in FIELD_OPTIONS:  # the field's effects it was evolved with, checked when the world is made
        if isinstance(c.get(key), str):
            out[key] = c[key]
    return out
