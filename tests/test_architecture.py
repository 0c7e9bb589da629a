"""The seams between the parts, read from the source with `ast` (nothing is imported or run).

What is checked, exactly:
- imports: every `import` and `from … import` statement anywhere in a module (inside functions
  too), relative ones resolved against the module's package. `importlib.import_module("…")`
  strings are not imports here (sim/cli.py names its command modules that way: it is the CLI).
  * no module of sim/, host/ or harvester_common/ imports sim.commands, but sim/cli.py (the CLI
    that registers it); so the library is free of its CLI's private helpers;
  * harvester_common/ imports nothing of sim/ or host/;
  * the firmware's Python (firmware/protocol/*.py, firmware/scripts/*.py) imports nothing of host/;
  * the nest (host/nest/) imports nothing of sim/ but sim.strategy (start-run reads a strategy file):
    its rules, picture and version are harvester_common's;
  * calibration imports nothing of the field (its plans are host/plan/'s, below both); the field
    imports of calibration only host.calibration.virtual, in host/field/trial.py; no chain of
    imports runs from a module of one into the other and back to it; host/robot/ imports neither;
  * host/'s packages and the floors below (tools/imports.py host_graph: a module stands for its
    package; host/cli.py and a package's __main__.py, the entry points, for themselves) have no
    circle, and every arrow runs down the floors tools/imports.py HOST_FLOORS states;
  * an import inside a function of host/ carries a `# heavy` comment (on its line, or above the
    run of imports it is in): a heavy optional module, loaded where it is used.
- SQL: no source of host/ (but host/nest/), sim/, bench/ or tools/ holds `FROM`, `JOIN`, `INTO`,
  `UPDATE` or `TABLE` (in capitals) before the name of a table the nest's migrations create
  (host/nest/db.py): a run's record is read through host/nest/records.py.
- units: a "binding" of a value to a name is an assignment (`NAME = v`, `NAME: T = v`, an
  attribute target counts by its attribute), a parameter's default (`def f(fence_cm=500.0)`), a
  keyword argument (`Settings(fence_cm=500.0)`), a string key of a dict literal
  (`{"width_m": 10.0}`) or an argparse option's default (`add_argument("--tick-seconds",
  default=0.5)`), where v is a number literal, a call whose first argument is one
  (`Field(0.5, gt=0)`), or a tuple of them. A fact is found where a binding's name matches the
  fact's pattern and its value is the fact's: the cell (a name with "cell", 8 cm or 0.08 m), the
  tick ("tick", 0.5 s, or "ticks_per_hour", 7200), the fence ("fence", 500 cm), the arena ("arena",
  "width_m", "height_m", 10 m), the beacon's radius ("beacon" and "radius", 8.9 cm), the robot's
  ("body_radius", "robot_radius" or "chassis", 12 cm) and the speed ("speed" or "cm_per_s", 16.3).
  Each must be found in harvester_common/units.py and in no other module of sim/, host/,
  harvester_common/, firmware/, bench/ or tools/. Literals under other names (a help text's
  "0.5 s", `ranger / 8.0`) are not seen: the check is of named constants, not of every number.
"""
from __future__ import annotations

import ast
import re
import sys
from functools import lru_cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # tools/ is the project's, not an installed package
from tools.imports import (HOST_FLOORS, CycleError, arrows_up, circles, floors, host_graph, import_graph, imported,  # noqa: E402
                           importers, imports_of, inside, modules, reach)
LIBRARY = ("sim", "host", "harvester_common")
UNITS = "harvester_common/units.py"


@pytest.mark.parametrize("source", ["def f():\n    from ..commands import world_from_args",
                                    "import sim.commands", "from sim import commands", "from sim.commands import GA_DEFAULTS"])
def test_the_import_reader_sees_every_form(source):
    """The checks below would fail on an import of a forbidden module in any of its forms."""
    assert "sim.commands" in imports_of(source, "sim.experiments")
    assert "sim.experiments.x" in imports_of("from . import x", "sim.experiments")


def test_no_library_module_imports_the_clis_command_module():
    allowed = {"sim/cli.py", "sim/commands.py"}
    found = [p for p in importers("sim.commands", modules(*LIBRARY)) if p not in allowed]
    assert found == []


def test_the_shared_package_imports_neither_side():
    paths = modules("harvester_common")
    assert importers("sim", paths) == [] and importers("host", paths) == []


def test_the_firmware_generators_import_no_host():
    paths = modules("firmware")
    assert paths and importers("host", paths) == []


def test_the_nest_takes_its_rules_picture_and_version_from_the_shared_package():
    paths = modules("host/nest")
    from_sim = {m for p in paths for m in imported(p) if m == "sim" or m.startswith("sim.")}
    assert from_sim <= {"sim.strategy", "sim.strategy.load_strategy"}, from_sim


# ----------------------------------------------------------------------------- field and calibration

CALIBRATION, FIELD = "host.calibration", "host.field"
CALIBRATION_TAKES: set[str] = set()  # nothing of the field: plans are host/plan/'s, below both
FIELD_CALLS = {"host.calibration.virtual"}  # the trial's one entry point (VirtualCalibration)


def test_the_import_graph_reads_imports_inside_functions():
    graph = import_graph("host")
    assert "host.plan.origin" in graph["host.field.commands"]  # inside cmd_trial, as the command runs
    assert "host.calibration.virtual" in graph["host.field.trial"]


def test_calibration_and_the_field_meet_at_one_seam_each_way():
    """Calibration takes nothing of the field (its plans from host/plan/, its records from
    host/nest/records.py); the field calls calibration through the trial's one entry point."""
    graph = import_graph("host")
    takes = {m for name, deps in graph.items() if inside(name, CALIBRATION) for m in deps if inside(m, FIELD)}
    calls = {(name, m) for name, deps in graph.items() if inside(name, FIELD) for m in deps if inside(m, CALIBRATION)}
    assert takes == CALIBRATION_TAKES
    assert {m for _, m in calls} == FIELD_CALLS and {name for name, _ in calls} == {"host.field.trial"}


def circles_between(graph: dict[str, set[str]], one: str, other: str) -> list[str]:
    """'a → b → a' for each module a of one package and b of the other that import each other,
    directly or through any chain of imports."""
    out = []
    for name in sorted(graph):
        for own, far in ((one, other), (other, one)):
            if inside(name, own):
                out += [f"{name} → {m} → {name}" for m in sorted(reach(graph, name))
                        if inside(m, far) and name in reach(graph, m)]
    return out


def test_calibration_and_the_field_do_not_import_each_other_both_ways():
    """No import chain runs from a module of one into the other and back to where it began (the
    trial reaches host.calibration.virtual, which reaches host.plan and host.nest, which reach
    neither the trial nor calibration)."""
    assert circles_between(import_graph("host"), CALIBRATION, FIELD) == []


def test_the_circle_check_finds_the_circle_there_was():
    """Before: the trial imported calibration, whose extraction read the field's report, which the trial imports."""
    graph = {"host.field.trial": {"host.calibration.virtual", "host.field.report"},
             "host.calibration.virtual": {"host.field.report", "host.field.plan"}, "host.field.report": set()}
    assert circles_between(graph, CALIBRATION, FIELD) == []  # a chain one way only is no circle
    graph["host.field.report"] = {"host.calibration.records"}
    graph["host.calibration.records"] = {"host.field.plan"}
    graph["host.field.plan"] = {"host.calibration.virtual"}
    assert "host.calibration.virtual → host.field.plan → host.calibration.virtual" in circles_between(
        graph, CALIBRATION, FIELD)


def test_the_robot_app_imports_neither_calibration_nor_the_field():
    """`harvester robot --calibration-plan` is calibration's, registered by it (host.robot.commands.add_app_mode)."""
    graph = import_graph("host")
    robot = {m for name, deps in graph.items() if inside(name, "host.robot") for m in deps}
    assert {m for m in robot if inside(m, CALIBRATION) or inside(m, FIELD)} == set()


# ----------------------------------------------------------------------------- host's floors

def test_hosts_parts_import_down_their_floors_without_a_circle():
    """host/'s packages and the floors below them, as the README states them (tools/imports.py
    HOST_FLOORS; tools/import_drawing.py draws them): no circle, and every arrow runs down."""
    graph = host_graph()
    assert set(graph) == {name for names in HOST_FLOORS for name in names}  # every part has its floor
    assert circles(graph) == []
    assert arrows_up(graph) == []
    assert floors(graph)[:3] == [["harvester_common"], ["sim"], ["host.nest"]]


def test_the_floor_checks_find_a_circle_and_an_arrow_up():
    graph = {"host.field": {"host.plan": 8, "host.nest": 15}, "host.plan": {"host.robot": 5},
             "host.robot": {"host.nest": 6}, "host.nest": {}}
    assert circles(graph) == [] and arrows_up(graph) == []
    assert floors(graph) == [["host.nest"], ["host.robot"], ["host.plan"], ["host.field"]]
    graph["host.nest"] = {"host.plan": 1}  # the nest's export reading plans itself, as it did
    assert circles(graph) == [["host.nest", "host.plan", "host.robot"]]
    assert arrows_up(graph) == ["host.nest → host.plan"]
    with pytest.raises(CycleError):
        floors(graph)
    assert arrows_up({"host.field": {"host.calibration": 1}, "host.calibration": {"host.field": 1}}) == [
        "host.calibration → host.field"]


def test_the_entry_points_stand_above_the_parts():
    """host/cli.py and python -m host.nest hand the nest the plan's reader; the nest itself imports no plan."""
    graph = host_graph()
    assert "host.plan" in graph["host.cli"] and "host.plan" in graph["host.nest.__main__"]
    assert "host.plan" not in graph["host.nest"]


# ----------------------------------------------------------------------------- imports at the top

# An import inside a function is a heavy optional module loaded on purpose, where it is used: a
# `# heavy` comment says so on its line or above the run of imports it belongs to. The one other:
# the tolerance experiment writes its report, which reads the experiment's settings.
LAZY_NOT_HEAVY = {("host/field/tolerance.py", "host.field.tolerance_report")}
_BETWEEN = re.compile(r"\s*(?:$|#|import |from |try:|matplotlib\.use\(|[\w., ]+\)?$)")


def unmarked_lazy_imports(source: str, package: str) -> list[tuple[int, str]]:
    """(line, module) of each import inside a function that no `# heavy` comment explains."""
    lines = source.splitlines()
    out = []
    for fn in ast.walk(ast.parse(source)):
        if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        for node in ast.walk(fn):
            if not isinstance(node, (ast.Import, ast.ImportFrom)):
                continue
            k = node.lineno - 1
            marked = "# heavy" in lines[k]
            while not marked and k > fn.lineno and _BETWEEN.match(lines[k - 1]):
                k -= 1
                marked = "# heavy" in lines[k]
            if not marked:
                names = sorted(imports_of(ast.unparse(node), package))
                out.append((node.lineno, names[0]))
    return sorted(set(out))


def test_the_lazy_import_reader_wants_a_reason():
    source = ("def f():\n    import csv\n\n"
              "def g():\n    # heavy: matplotlib, when drawn\n    import matplotlib\n\n    matplotlib.use('Agg')\n"
              "    import matplotlib.pyplot as plt\n\n"
              "def h():\n    x = 1\n    from .scene import summary\n")
    assert unmarked_lazy_imports(source, "host.nest") == [(2, "csv"), (13, "host.nest.scene")]


def test_hosts_imports_are_at_the_top_but_the_heavy_ones():
    found = []
    for path in modules("host"):
        name = str(path.relative_to(ROOT))
        package = ".".join(path.relative_to(ROOT).with_suffix("").parts[:-1])
        found += [f"{name}:{line} {module}" for line, module in
                  unmarked_lazy_imports(path.read_text(encoding="utf-8"), package)
                  if (name, module) not in LAZY_NOT_HEAVY]
    assert found == []


# ----------------------------------------------------------------------------- the nest's tables

NEST_DB = "host/nest/db.py"
SQL_SCANNED = ("host", "sim", "bench", "tools")  # but host/nest/, the tables' owner


def nest_tables() -> set[str]:
    """The tables the nest's migrations create (read from db.py's text)."""
    return set(re.findall(r"CREATE TABLE (\w+)", (ROOT / NEST_DB).read_text(encoding="utf-8")))


def sql_over(source: str, tables: set[str]) -> list[str]:
    """Each `FROM|JOIN|INTO|UPDATE|TABLE <table>` of SQL (its keywords in capitals, as the project
    writes SQL) over one of the tables, as 'line N: the words'."""
    pattern = re.compile(r"\b(?:FROM|JOIN|INTO|UPDATE|TABLE)\s+[\"'`\[]?(?:%s)\b" % "|".join(sorted(tables)))
    return [f"line {source.count(chr(10), 0, m.start()) + 1}: {m.group(0)}" for m in pattern.finditer(source)]


@pytest.mark.parametrize("source", ['c.execute("SELECT x FROM poses WHERE robot = ?")',
                                    'sql = ("SELECT robot, kind"\n       " FROM events ORDER BY id")',
                                    'c.executemany("INSERT INTO claims (tag) VALUES (?)")',
                                    'c.execute("UPDATE runs SET notes = ?")', "SELECT name FROM principals"])
def test_the_sql_reader_sees_a_query_of_a_nest_table(source):
    assert sql_over(source, nest_tables())


def test_the_sql_reader_leaves_words_and_other_tables_alone():
    tables = nest_tables()
    assert {"runs", "poses", "events", "claims", "pheromones", "principals"} <= tables
    assert sql_over("# read from poses, the events and the runs\nSELECT kind FROM outbox", tables) == []


def test_no_sql_over_the_nests_tables_outside_the_nest():
    """A run's record is read through host/nest/records.py (and written by the nest), never by SQL
    of another part's own."""
    tables = nest_tables()
    paths = [p for p in modules(*SQL_SCANNED) if not p.is_relative_to(ROOT / "host" / "nest")]
    found = {str(p.relative_to(ROOT)): hits for p in paths if (hits := sql_over(p.read_text(encoding="utf-8"), tables))}
    assert found == {}


# ----------------------------------------------------------------------------- units

# fact: (the names' pattern, its values, its name in harvester_common.units)
FACTS = {
    "cell": (r"cell", {8.0, 0.08}, "CELL_CM"),
    "tick": (r"tick", {0.5}, "TICK_S"),
    "ticks per hour": (r"ticks_per_hour", {7200}, "TICKS_PER_HOUR"),
    "fence": (r"fence", {500.0}, "FENCE_CM"),
    "arena": (r"arena|width_m|height_m", {10.0}, "ARENA_M"),
    "beacon radius": (r"beacon.*radius", {8.9}, "BEACON_RADIUS_CM"),
    "robot radius": (r"body_radius|robot_radius|chassis", {12.0}, "ROBOT_RADIUS_CM"),
    "speed": (r"speed|cm_per_s", {16.3}, "SPEED_CM_S"),
}
DERIVED = {"ticks per hour", "arena"}  # computed in units.py from the others: a literal nowhere


def _number(node) -> float | None:
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        v = _number(node.operand)
        return None if v is None else -v
    if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
        return float(node.value)
    return None


def _values(node) -> list[float]:
    """The number literals a bound value is made of: a literal, Call(literal, …), a tuple of them."""
    if isinstance(node, ast.Call) and node.args:
        node = node.args[0]
    if isinstance(node, (ast.Tuple, ast.List)):
        return [v for e in node.elts if (v := _number(e)) is not None]
    v = _number(node)
    return [] if v is None else [v]


@lru_cache(maxsize=None)
def bindings(source: str) -> list[tuple[str, float]]:
    """(name, number) for every binding of a number literal to a name (the module docstring's list)."""
    out: list[tuple[str, float]] = []

    def bind(name, value) -> None:
        out.extend((name, v) for v in _values(value))

    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for t in targets:
                for leaf in ast.walk(t):
                    if isinstance(leaf, (ast.Name, ast.Attribute)) and node.value is not None:
                        bind(leaf.id if isinstance(leaf, ast.Name) else leaf.attr, node.value)
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            a = node.args
            positional = a.posonlyargs + a.args
            for arg, default in zip(positional[len(positional) - len(a.defaults):], a.defaults):
                bind(arg.arg, default)
            for arg, default in zip(a.kwonlyargs, a.kw_defaults):
                if default is not None:
                    bind(arg.arg, default)
        elif isinstance(node, ast.Call):
            for kw in node.keywords:
                if kw.arg:
                    bind(kw.arg, kw.value)
            func = node.func
            if (isinstance(func, ast.Attribute) and func.attr == "add_argument" and node.args
                    and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)):
                option = node.args[0].value.lstrip("-").replace("-", "_")
                for kw in node.keywords:
                    if kw.arg == "default":
                        bind(option, kw.value)
        elif isinstance(node, ast.Dict):
            for k, v in zip(node.keys, node.values):
                if isinstance(k, ast.Constant) and isinstance(k.value, str):
                    bind(k.value, v)
    return out


def found(fact: str, source: str) -> bool:
    pattern, values, _ = FACTS[fact]
    return any(re.search(pattern, name.lower()) and v in values for name, v in bindings(source))


@pytest.mark.parametrize("fact, source", [
    ("cell", "CELL_CM = 8.0"), ("cell", "CELL_M = 0.08"), ("tick", "class S:\n    tick_seconds: float = Field(0.5, gt=0)"),
    ("tick", "def f(tick_s=0.5): pass"), ("fence", "Settings(fence_cm=500)"),
    ("arena", 'DEFAULT = {"width_m": 10.0}'), ("arena", 'p.add_argument("--arena", default=(10.0, 10.0))'),
    ("tick", 'p.add_argument("--tick-seconds", type=float, default=0.5)'), ("beacon radius", "BEACON_RADIUS_CM = 8.9"),
    ("robot radius", "BODY_RADIUS_CM = 12.0"), ("speed", "SPEED_CM_S = 16.3"), ("ticks per hour", "TICKS_PER_HOUR = 7200"),
])
def test_the_unit_reader_finds_a_constant_written_again(fact, source):
    assert found(fact, source)


def test_the_unit_reader_leaves_other_numbers_alone():
    assert not found("cell", "x = ranger / 8.0\nMARGIN_CELLS = 2.0") and not found("fence", "MIN_FENCE = 1.5")
    assert not found("robot radius", "robot_radius_cm: float = 10.0")  # the sensors' reach, another fact


@pytest.mark.parametrize("fact", sorted(FACTS))
def test_each_unit_is_written_in_one_module(fact):
    from harvester_common import units

    paths = modules(*LIBRARY, "firmware", "bench", "tools")
    where = sorted(str(p.relative_to(ROOT)) for p in paths if found(fact, p.read_text(encoding="utf-8")))
    assert where == ([] if fact in DERIVED else [UNITS])
    _, values, name = FACTS[fact]
    assert getattr(units, name) in values


# ----------------------------------------------------------------------------- the drawing

def test_the_drawing_is_written_whole_and_says_what_it_drew(tmp_path, capsys):
    from tools import import_drawing

    out = tmp_path / "imports.png"
    assert import_drawing.main(["-o", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    graph = host_graph()
    assert f"{len(graph)} parts, {sum(map(len, graph.values()))} arrows, 0 circles, 0 arrows" in capsys.readouterr().out
    assert import_drawing.main(["-o", str(tmp_path / "no" / "such.png")]) == 2
    err = capsys.readouterr().err.strip()
    assert "no such folder" in err and "\n" not in err
