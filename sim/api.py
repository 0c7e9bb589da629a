"""harvester's public Python API: the simulator for researchers, in a few functions.

    from sim import api
    s = api.load_strategy("default")         # firmware/default_strategy.json; or api.baseline("random-walk")
    w = api.world("powerlaw", robots=6, error="iant")
    runs = api.evaluate(s, w, runs=20, seed=1)                   # a pandas DataFrame, a row per hour
    c = api.compare([s, "random-walk"], w, runs=20, seed=1)      # paired: the same layouts and seeds
    table = api.sweep(s, {"probability_return_to_nest": [0.0, 0.05, 0.1]}, w, runs=5, out="runs/sw")
    best, history = api.evolve(w, population=20, generations=5, callbacks=[print])
    hour = api.trace_hour(s, w, seed=1)                          # every event of one hour
    api.render_hour(s, w, seed=1, png="hour.png")
    recs = api.read_experiment("runs/paper-flexibility")         # its records as DataFrames

Everything takes explicit seeds and never touches global random state; the same call gives the
same numbers on any executor. docs/api.md is this module's manual, with examples that the tests
run. The command-line tool is built on the same functions.
"""

from __future__ import annotations

import contextlib
import json
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Mapping

import numpy as np
import pandas as pd

from harvester_common.errors import UserError
from harvester_common.params import NAMES, PARAMETERS
from harvester_common.trace import TRACE_EVENTS

from . import compare as _compare
from . import sweep as _sweep
from .baselines import BASELINES, resolve_strategy
from .engine import Switches, WorldConfig, evaluate_strategy
from .errormodel import get_error_model
from .kernel import STAT_NAMES, TICKS_PER_HOUR
from .strategy import Strategy
from .worlds import get_distribution

__all__ = ["Strategy", "WorldConfig", "UserError", "PARAMETERS", "NAMES", "STAT_NAMES", "BASELINES",
           "load_strategy", "baseline", "strategy", "world", "executor", "evaluate", "compare", "sweep",
           "evolve", "GenerationReport", "trace_hour", "render_hour", "experiment", "read_experiment", "read_sweep",
           "compare_table", "Hour"]


def load_strategy(path) -> Strategy:
    """A strategy.json (as `harvester evolve` writes it), a baseline's name, or "default": the
    strategy the firmware carries (firmware/default_strategy.json), found from any folder."""
    return _resolve(path)[1]


def baseline(name: str) -> Strategy:
    """A named baseline: 'random-walk' (information off) or 'argos-example'."""
    if name not in BASELINES:
        raise UserError(f"unknown baseline {name!r}: use one of {', '.join(BASELINES)}")
    return BASELINES[name].strategy()


def strategy(**parameters: float) -> Strategy:
    """A strategy from the 7 CPFA parameters by name (every one must be given)."""
    from harvester_common.params import as_vector

    try:
        return Strategy(as_vector(parameters))
    except ValueError as exc:
        raise UserError(str(exc)) from None


def _resolve(s) -> tuple[str, Strategy, str | None]:
    """(label, strategy, the information a baseline forces or None). A (label, strategy) pair
    names a strategy in a comparison."""
    if isinstance(s, tuple) and len(s) == 2 and isinstance(s[0], str):
        _, st, info = _resolve(s[1])
        return s[0], st, info
    if isinstance(s, Strategy):
        info = s.conditions.get("information") if "baseline" in s.conditions else None
        return s.conditions.get("baseline", s.hash), s, info
    return resolve_strategy(s)


def world(distribution: str = "clustered", robots: int = 6, error: str = "iant", information: str = "on",
          ticks: int = TICKS_PER_HOUR, neighbour_detection: float | None = None,
          site_fidelity: bool | None = None, pheromones: bool | None = None,
          fidelity_draw_without_find: bool = False, fence_cm: float | None = None,
          field_effects: str = "none", field_preset: str | None = None,
          field_reading: str | None = None) -> WorldConfig:
    """A world: a distribution (built-in name or .toml/.json file), the swarm size, an error model
    (none, iant or a file), information use (on/off; site_fidelity and pheromones switch one
    alone), the hour's length in ticks of 0.5 s, a circular fence of fence_cm round the nest
    (None: none, the paper's model; 500 is the field's), and the field's effects (sim.field_effects:
    "none", "all" or names joined by + or ,; their values from field_preset, default iant-2015), or
    a field reading (a measured profile: every effect and the error model fitted from its
    calibration, in place of `error`)."""
    if information not in ("on", "off"):
        raise UserError(f"information must be 'on' or 'off', got {information!r}")
    on = information == "on"
    switches = Switches(site_fidelity=on if site_fidelity is None else bool(site_fidelity) and on,
                        pheromones=on if pheromones is None else bool(pheromones) and on,
                        fidelity_draw_without_find=fidelity_draw_without_find)
    from .field_effects import field_reading as _reading, make_field_effects

    if field_reading not in (None, "none"):
        effects, model = _reading(field_reading)
    else:
        effects, model = make_field_effects(field_effects, field_preset), get_error_model(error, neighbour_detection)
    return WorldConfig(get_distribution(distribution), int(robots), model, switches, int(ticks), fence_cm, effects)


@contextlib.contextmanager
def executor(workers: int | None = None, dask_scheduler: str | None = None, dask_local: int | None = None):
    """Where runs go: `workers` local threads (default all cores), a running Dask cluster, or a
    local Dask cluster of `dask_local` processes. Use as `with api.executor(2) as ex: …`."""
    from .executors import open_executor

    with open_executor(workers, dask_scheduler, dask_local) as ex:
        yield ex


@contextlib.contextmanager
def _maybe_executor(ex, workers):
    if ex is not None:
        yield ex
    elif workers is not None:
        with executor(workers) as made:
            yield made
    else:
        yield None  # in this thread


def _for_strategy(w: WorldConfig, information: str | None) -> WorldConfig:
    from dataclasses import replace

    return replace(w, switches=Switches.information_off()) if information == "off" else w


def evaluate(s, w: WorldConfig, runs: int = 100, seed: int = 1, executor=None,
             workers: int | None = None) -> pd.DataFrame:
    """`runs` hours of a strategy (a Strategy, a file or a baseline name) on fresh layouts: a
    DataFrame with a row per run — run, every kernel statistic, strategy_hash, the conditions,
    the seed — exactly what `harvester evaluate --csv` writes."""
    if runs < 1:
        raise UserError("runs must be at least 1")
    label, st, info = _resolve(s)
    w = _for_strategy(w, info)
    with _maybe_executor(executor, workers) as ex:
        _, stats = evaluate_strategy(st.vector, w, runs, seed, ex)
    frame = pd.DataFrame(stats, columns=list(STAT_NAMES))
    frame.insert(0, "run", np.arange(runs))
    frame["strategy_hash"] = st.hash
    frame["distribution"] = w.distribution.name
    frame["robots"] = w.robots
    frame["error"] = w.error.name
    frame["error_file"] = w.error.file or ""
    frame["error_sha256"] = w.error.sha256 or ""
    frame["information"] = w.switches.information
    frame["ticks"] = w.ticks
    frame["fence_cm"] = np.nan if w.fence_cm is None else w.fence_cm
    frame["field_effects"] = w.field_effects.text
    frame["field_reading"] = w.field_effects.reading or np.nan  # as evaluate --csv reads back: empty for none
    frame["seed"] = seed
    return frame


def compare(strategies: Iterable, w: WorldConfig, runs: int = 100, seed: int = 1, executor=None,
            workers: int | None = None, figure=None) -> _compare.Comparison:
    """Every strategy (Strategy objects, files or baseline names) on the same layouts and seeds;
    the first is the reference. The result has .means (mean and 95 % CI per strategy),
    .differences (paired difference, CI, t, p, Cohen's d_z), .counts and .stats per label;
    str(api.compare_table(result)) is what `harvester compare` prints. figure: a PNG to draw."""
    entries = []
    for s in strategies:
        label, st, info = _resolve(s)
        entries.append(_compare.Entry(str(label), st.vector, st.hash, _for_strategy(w, info)))
    with _maybe_executor(executor, workers) as ex:
        c = _compare.compare(entries, runs, seed, ex)
    if figure is not None:
        _compare.plot(c, Path(figure))
    return c


def compare_table(c: _compare.Comparison) -> str:
    """The text `harvester compare` prints for a comparison."""
    return _compare.report(c)


def sweep(s, settings: Mapping[str, Iterable], w: WorldConfig | None = None, runs: int = 10, seed: int = 1,
          out=None, sample: int | None = None, ranges: Mapping[str, tuple] | None = None, executor=None,
          workers: int | None = None, resume: bool = False) -> pd.DataFrame:
    """A grid over `settings` ({name: values}, CPFA parameters or world settings: distribution,
    robots, error, information, ticks, neighbour_detection, field_effects, field_reading) — or, with `sample=N`, N points drawn
    from those value lists and from `ranges` ({name: (low, high)}) — each point measured for `runs`
    hours on the same layouts and seeds. The world `w` gives the settings not swept (default:
    the strategy's own conditions). Writes the sweep's folder `out` (a temporary one if None;
    `resume=True` continues an interrupted one) and returns its table as a DataFrame."""
    label, st, info = _resolve(s)
    axes = []
    for name, values in settings.items():
        values = list(values)
        if not values:
            raise UserError(f"sweep setting {name}: empty range (no values given)")
        text = ",".join(str(v) for v in values)
        axes.append(_sweep.parse_axis(f"{name}={text}", sample is not None))
    for name, (low, high) in (ranges or {}).items():
        if sample is None:
            raise UserError("ranges need sample=N")
        axes.append(_sweep.parse_axis(f"{name}={low!r}:{high!r}", True))
    if w is None:
        fixed = _sweep._base_fixed(st, info)
    else:
        if w.switches.information not in ("on", "off") or w.switches.fidelity_draw_without_find:
            raise UserError("sweep: the world's switches must be information on or off (sweep "
                            "'information' for both)")
        if w.fence_cm is not None:
            raise UserError("sweep: the fence is not a sweep setting; evaluate or compare a fenced world")
        fe = w.field_effects
        fixed = {"distribution": _distribution_arg(w), "robots": w.robots,
                 "error": w.error.name if fe.reading else _error_arg(w),
                 "information": info or w.switches.information, "ticks": w.ticks,
                 "neighbour_detection": None if fe.reading else w.error.neighbour_detection,
                 "field_effects": "none" if fe.reading else fe.text, "field_reading": fe.reading or "none"}
        if fe.on and not fe.reading:
            fixed["field_preset"] = fe.preset
    plan = _sweep.make_plan((str(label), st), axes, fixed, runs, seed, sample)
    with contextlib.ExitStack() as stack:
        folder = Path(out) if out is not None else Path(stack.enter_context(tempfile.TemporaryDirectory()))
        ex = stack.enter_context(_maybe_executor(executor, workers))
        path = _sweep.run(plan, folder, ex, resume=resume, force=out is None)
        return pd.read_csv(path)


def _distribution_arg(w: WorldConfig) -> str:
    from .worlds import BUILTIN

    d = w.distribution
    if BUILTIN.get(d.name) == d:
        return d.name
    raise UserError("sweep: a world with a custom distribution cannot be re-read by name; sweep "
                    "'distribution' over its file instead")


def _error_arg(w: WorldConfig) -> str:
    from dataclasses import replace

    from .errormodel import BUILTIN

    base = BUILTIN.get(w.error.name)
    if base is not None and replace(base, neighbour_detection=w.error.neighbour_detection) == w.error:
        return w.error.name
    raise UserError("sweep: a world with a custom error model cannot be re-read by name; sweep "
                    "'error' over its file instead")


@dataclass(frozen=True)
class GenerationReport:
    """What an evolve callback is given after every generation."""
    generation: int  # 0 = the initial population
    best: float  # fitness: resources collected in the generation's `evaluations` hours
    mean: float
    best_parameters: dict
    best_hash: str
    seconds: float  # wall time of the generation


def evolve(w: WorldConfig, population: int = 100, generations: int = 100, evaluations: int = 8, seed: int = 1,
           callbacks: Iterable[Callable[[GenerationReport], object]] = (), out=None, resume: bool = False,
           executor=None, workers: int | None = None, **ga_settings) -> tuple[Strategy, pd.DataFrame]:
    """The paper's GA (tournament_size, crossover_rate, mutation_rate, mutation_sd, elitism,
    cap_probabilities, shared_layouts in ga_settings). Every callback is called with a
    GenerationReport after each generation. With `out` the run is a folder as `harvester evolve`
    writes it (checkpointed every generation; `resume=True` continues it); without, a temporary
    one. Returns the best strategy and the fitness history (generation, best, mean, best_hash)."""
    from harvester_common.params import as_dict

    from . import evolution, ga

    cfg = ga.GAConfig(population=population, generations=generations, evaluations=evaluations, seed=seed,
                      **ga_settings)

    def report(state) -> None:
        vector, _ = ga.best(state)
        g, b, m = state.history[-1]
        r = GenerationReport(int(g), float(b), float(m), as_dict(vector), state.best_hashes[-1],
                             float(state.seconds[-1]))
        for cb in callbacks:
            cb(r)

    with contextlib.ExitStack() as stack:
        folder = Path(out) if out is not None else Path(stack.enter_context(tempfile.TemporaryDirectory()))
        ex = stack.enter_context(_maybe_executor(executor, workers))
        best = evolution.run(None if resume else cfg, None if resume else w, folder, ex, resume=resume,
                             force=out is None, show_progress=False, callbacks=[report])
        history = pd.read_csv(folder / "generations.csv")
    return best, history


@dataclass
class Hour:
    """One traced hour: its events (tick, robot, x, y, event; robot −1 for a pheromone laid),
    the kernel's statistics, and the grid before and after (indexed [x, y], 1 = a resource)."""
    events: pd.DataFrame
    stats: dict
    initial: np.ndarray
    final: np.ndarray

    @property
    def collected(self) -> int:
        return int(self.stats["collected"])


def trace_hour(s, w: WorldConfig, seed: int = 1) -> Hour:
    """One hour with every event of every robot (the hour `harvester render` draws)."""
    from .pictures import simulate_traced

    _, st, info = _resolve(s)
    w = _for_strategy(w, info)
    grid0, grid, trace, stats = simulate_traced(st.vector, w, seed)
    events = pd.DataFrame(trace, columns=["tick", "robot", "x", "y", "event"])
    events["event"] = pd.Categorical.from_codes(events["event"], TRACE_EVENTS)
    return Hour(events, dict(zip(STAT_NAMES, stats.tolist())), grid0, grid)


def render_hour(s, w: WorldConfig, seed: int = 1, png="hour.png", gif=None, frames: int = 60) -> int:
    """Draws one hour (as `harvester render`) to png (and an animation to gif); returns the
    resources collected."""
    from .pictures import render_hour as _render

    if frames < 2:
        raise UserError("frames must be at least 2")
    _, st, info = _resolve(s)
    return _render(st.vector, _for_strategy(w, info), seed, Path(png), None if gif is None else Path(gif), frames)


def experiment(study: str, out, preset: str = "paper", resume: bool = False, executor=None,
               workers: int | None = None, log: Callable[[str], object] | None = None, **settings) -> Path:
    """Runs one of the paper's studies ('error-tolerance', 'flexibility', 'scalability') into its
    report folder, as `harvester experiment` does; settings override the preset (population,
    generations, evaluations, repeats, runs, distributions, robots, …). Returns report.md."""
    from .experiments.commands import run_experiment

    overrides = {k: tuple(v) if isinstance(v, list) else v for k, v in settings.items()}
    with _maybe_executor(executor, workers) as ex:
        return run_experiment(study, Path(out), None if resume else preset, overrides, resume, ex,
                              "Python API", log=log or (lambda *a: None))


def read_experiment(folder) -> dict[str, pd.DataFrame]:
    """An experiment's records (`harvester experiment … --out DIR`) as DataFrames:
    'evaluations' (a row per measured hour), 'generations' (per evolution and generation) and
    'strategies' (per evolution), plus 'settings' as a one-row frame."""
    from .experiments import records, report

    root = Path(folder)
    data = report.read_experiment(root)
    recs = records.load(root)
    out = {name: pd.DataFrame(getattr(recs, name)) for name in records.FILES}
    out["settings"] = pd.DataFrame([{k: json.dumps(v) if isinstance(v, list) else v
                                     for k, v in data["settings"].items()}])
    return out


def read_sweep(folder) -> pd.DataFrame:
    """A finished sweep's table (DIR/runs.csv) as a DataFrame."""
    path = Path(folder) / "runs.csv"
    if not path.is_file():
        raise UserError(f"{folder}: no runs.csv (has the sweep finished? run it again with --resume)")
    return pd.read_csv(path)
