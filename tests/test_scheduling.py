"""tests/scheduling.py under pytest-xdist: a module's shared fixture is built once, on one worker,
for all the tests that read it (once per parameter, each parameter's tests together), and the
longest work is handed out first."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent

INNER_CONFTEST = f"""
import sys
sys.path.insert(0, {str(TESTS)!r})
from scheduling import (pytest_collection_modifyitems, pytest_configure, pytest_configure_node,  # noqa: F401
                        pytest_runtest_logreport, pytest_sessionfinish)
"""

INNER_TESTS = """
import os
import pytest

def note(*words):
    with open({log!r}, "a") as f:
        f.write(" ".join(map(str, words)) + " " + str(os.getpid()) + "\\n")

@pytest.fixture(scope="module", params=["a", "b"])
def shared(request):
    note("build", request.param)
    return request.param

@pytest.mark.parametrize("i", range(4))
def test_reads(shared, i):
    note("read", shared)

@pytest.mark.parametrize("i", range(6))
def test_alone(i):
    note("alone", i)

@pytest.mark.slow
def test_long():
    note("long", 0)
"""


def test_a_shared_fixture_is_built_once_per_parameter_on_the_worker_that_runs_its_readers(tmp_path):
    pytest.importorskip("xdist")
    log = tmp_path / "log.txt"
    (tmp_path / "conftest.py").write_text(INNER_CONFTEST)
    (tmp_path / "test_inner.py").write_text(INNER_TESTS.format(log=str(log)))
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-n", "2", "--dist", "loadgroup", "-p",
                           "no:cacheprovider", "-o", "addopts=", "-o", "markers=slow", str(tmp_path / "test_inner.py")],
                          cwd=tmp_path, capture_output=True, text=True, timeout=300,
                          env={k: v for k, v in os.environ.items() if not k.startswith("PYTEST_")})
    assert proc.returncode == 0 and "15 passed" in proc.stdout, proc.stdout[-2000:] + proc.stderr[-2000:]
    lines = [line.split() for line in log.read_text().splitlines()]
    builds = {param: pid for kind, param, pid in lines if kind == "build"}
    assert sorted(builds) == ["a", "b"] and sum(kind == "build" for kind, *_ in lines) == 2
    reads = [(param, pid) for kind, param, pid in lines if kind == "read"]
    assert len(reads) == 8 and all(pid == builds[param] for param, pid in reads)
    # the longest work (by the slow mark, never timed) is the first each worker ran
    first = {}
    for kind, _, pid in lines:
        first.setdefault(pid, kind)
    assert "long" in first.values(), lines
