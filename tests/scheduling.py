"""How the suite shares out over pytest-xdist's workers (tools/test.sh runs `-n auto --dist loadgroup`).

Two rules, both hooks of tests/conftest.py:

- A test that reads a module- or class-scoped fixture of its own module (a trial, an evolution,
  a calibration, run once for the module's tests) joins that module's xdist group, so the
  fixture is built on one worker only, once. With a parametrized fixture each parameter is a
  group of its own, so a module's profiles can run on both cores.
- Under xdist the longest work starts first (the longest-processing-time rule): groups and lone
  tests are ordered by the seconds they took the last time (pytest's cache,
  .pytest_cache/v/harvester/durations), or, never yet run, by the `slow` mark. A long test
  started last would otherwise keep one core busy while the other waits.

The order is the controller's to give: it reads the cache and hands the same durations to every
worker, since workers that collected in different orders could not share out the tests.
"""

from __future__ import annotations

import pytest

CACHE_KEY = "harvester/durations"
SLOW_GUESS_S = 30.0  # a test marked slow, never timed here
FAST_GUESS_S = 0.5


def shared_fixture_group(item: pytest.Item) -> str | None:
    """The module (and the parameters of its shared fixtures) whose module- or class-scoped
    fixture this test reads, or None."""
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return None
    module = item.nodeid.split("::")[0]
    shares, params = False, []
    for name in info.names_closure:
        defs = info.name2fixturedefs.get(name) or ()
        if not defs or defs[-1].scope not in ("module", "class") or defs[-1].baseid.split("::")[0] != module:
            continue
        shares = True
        callspec = getattr(item, "callspec", None)
        if callspec is not None and name in callspec.indices:
            params.append(f"{name}={callspec.indices[name]}")
    if not shares:
        return None
    # (no "]" or "@" in the name: xdist reads a node id's group after its last "@" past any "]")
    return module + "".join(f":{p}" for p in sorted(params))


def _durations(config: pytest.Config) -> dict[str, float]:
    workerinput = getattr(config, "workerinput", None)
    if workerinput is not None:
        return workerinput.get(CACHE_KEY) or {}
    cache = getattr(config, "cache", None)
    return (cache.get(CACHE_KEY, {}) if cache is not None else {}) or {}


def _guess(item: pytest.Item, durations: dict[str, float]) -> float:
    if item.nodeid in durations:
        return durations[item.nodeid]
    return SLOW_GUESS_S if item.get_closest_marker("slow") else FAST_GUESS_S


def pytest_configure(config: pytest.Config) -> None:
    # loadgroup would otherwise put the groups with the most tests first, whatever their length
    if getattr(config.option, "dist", "no") == "loadgroup":
        config.option.loadscopereorder = False


@pytest.hookimpl(trylast=True)  # after pytest has grouped the parametrized fixtures' tests
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    groups = {}
    for item in items:
        group = shared_fixture_group(item)
        if group is not None and item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(group))
        groups[item.nodeid] = group
    if not hasattr(config, "workerinput"):
        return  # not under xdist: the collection's order, file by file
    durations = _durations(config)
    units: dict[str, list[pytest.Item]] = {}
    for item in items:
        units.setdefault(groups[item.nodeid] or item.nodeid, []).append(item)
    weight = {key: sum(_guess(item, durations) for item in unit) for key, unit in units.items()}
    order = sorted(units, key=lambda key: -weight[key])  # stable: ties keep the collection's order
    items[:] = [item for key in order for item in units[key]]


@pytest.hookimpl(optionalhook=True)
def pytest_configure_node(node) -> None:
    """xdist's controller: every worker orders by the same durations."""
    node.workerinput[CACHE_KEY] = _durations(node.config)


_timed: dict[str, float] = {}


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    _timed[report.nodeid] = _timed.get(report.nodeid, 0.0) + report.duration


def pytest_sessionfinish(session: pytest.Session) -> None:
    config = session.config
    cache = getattr(config, "cache", None)
    if cache is None or hasattr(config, "workerinput") or not _timed:
        return  # the controller (or a run without xdist) keeps the times
    root = config.rootpath
    durations = {nodeid: s for nodeid, s in _durations(config).items() if (root / nodeid.split("::")[0]).exists()}
    durations.update((nodeid, round(seconds, 2)) for nodeid, seconds in _timed.items())
    cache.set(CACHE_KEY, durations)
