"""The strategy header carries values only: a strategy file cannot put code into the firmware.

A `conditions.distribution` of "\\n#define HEARTBEAT_DEFAULT_MS 10000\\n" used to become a real
#define in cpfa_params.h (text fields escaped \\ and " but not newlines); the banner's hash
still matched the parameters while the heartbeat was 10 s."""
from __future__ import annotations

import importlib.util
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from harvester_common.errors import UserError
from harvester_common.params import PARAMETERS
from sim.header import DEFINES, HeaderValues, header_hash, render_header
from sim.strategy import load_strategy

ROOT = Path(__file__).resolve().parents[2]
FIRMWARE = ROOT / "firmware"
PIO = ROOT / "tools" / "platformio" / "pio"
DEFAULT = json.loads((FIRMWARE / "default_strategy.json").read_text())
VECTOR = np.array([DEFAULT["parameters"][p.name] for p in PARAMETERS])
INJECTION = "clustered\"\n#define HEARTBEAT_DEFAULT_MS 10000\n#define X \""


def _check_script():
    spec = importlib.util.spec_from_file_location("check_params", FIRMWARE / "scripts" / "check_params.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


CHECK = _check_script()


def _defines(text: str) -> list[str]:
    return re.findall(r"^\s*#\s*define\s+(\S+)", text, re.M)


def test_a_newline_in_a_condition_is_refused_not_escaped(tmp_path):
    with pytest.raises(ValueError, match="conditions.distribution"):
        render_header(VECTOR, {**DEFAULT["conditions"], "distribution": INJECTION}, 927.0, 1)
    bad = tmp_path / "s.json"
    bad.write_text(json.dumps({**DEFAULT, "conditions": {**DEFAULT["conditions"], "distribution": INJECTION}}))
    with pytest.raises(UserError, match="conditions.distribution"):
        load_strategy(bad)
    proc = subprocess.run([sys.executable, "-m", "sim.cli", "header", str(bad), "-o", str(tmp_path / "h.h")],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and not (tmp_path / "h.h").exists()


@pytest.mark.parametrize("field,value,match", [
    ("robots", "six", "conditions.robots"), ("robots", 6.5, "conditions.robots"),
    ("robots", True, "conditions.robots"), ("robots", -1, "conditions.robots"),
    ("error", "iant */ int x; /*", "conditions.error"), ("information", "maybe", "information"),
    ("distribution", "", "distribution"), ("distribution", ["a"], "distribution")])
def test_every_condition_is_checked(field, value, match):
    with pytest.raises(ValueError, match=match):
        HeaderValues.of(VECTOR, {**DEFAULT["conditions"], field: value}, 927.0, 1)


@pytest.mark.parametrize("fitness,seed,match", [
    (float("nan"), 1, "fitness"), (float("inf"), 1, "fitness"), (-1.0, 1, "fitness"), ("927", 1, "fitness"),
    (927.0, "x", "seed"), (927.0, 1.5, "seed"), (927.0, -1, "seed"), (927.0, 2**64, "seed")])
def test_fitness_and_seed_are_checked(fitness, seed, match):
    with pytest.raises(ValueError, match=match):
        HeaderValues.of(VECTOR, DEFAULT["conditions"], fitness, seed)


def test_the_hash_covers_every_value_the_header_carries():
    base = header_hash(VECTOR, DEFAULT["conditions"], 927.0, 1)
    changed = [header_hash(VECTOR, {**DEFAULT["conditions"], "distribution": "powerlaw"}, 927.0, 1),
               header_hash(VECTOR, {**DEFAULT["conditions"], "robots": 7}, 927.0, 1),
               header_hash(VECTOR, {**DEFAULT["conditions"], "error": "none"}, 927.0, 1),
               header_hash(VECTOR, {**DEFAULT["conditions"], "information": "off"}, 927.0, 1),
               header_hash(VECTOR, DEFAULT["conditions"], 926.0, 1),
               header_hash(VECTOR, DEFAULT["conditions"], 927.0, 2),
               header_hash(VECTOR * 0.5, DEFAULT["conditions"], 927.0, 1)]
    assert len({base, *changed}) == 8
    # conditions that do not reach the header do not change it
    assert header_hash(VECTOR, {**DEFAULT["conditions"], "population": 3}, 927.0, 1) == base


def test_the_committed_header_carries_the_whole_hash_and_the_strategy_file_its_parameters():
    header = (FIRMWARE / "include" / "cpfa_params.h").read_text()
    s = load_strategy(FIRMWARE / "default_strategy.json")
    assert f'#define CPFA_PARAMS_HASH "{s.header_hash}"' in header and s.header_hash == "9e420e84"
    assert DEFAULT["hash"] == s.hash == "f89b7b8a"  # the 7 parameters' identity, as before
    text = re.search(r"Canonical text hashed by CPFA_PARAMS_HASH: (\S+)", header)[1]
    assert text == HeaderValues.of(s.vector, s.conditions, s.fitness, s.seed).text()
    assert CHECK.problems(header) == []


def test_the_build_check_knows_the_writers_names():
    assert set(CHECK.DEFINES) == set(DEFINES)


@pytest.mark.parametrize("extra", [
    "#define HEARTBEAT_DEFAULT_MS 10000", "#undef CPFA_PARAMS_FORMAT", "#include <stdlib.h>",
    "int x = 1;", "#define CPFA_EVOLVED_ROBOTS 6", "#ifndef HEARTBEAT_DEFAULT_MS",
    "/* open comment", "#define CPFA_PARAMS_FORMAT \\\n 2"])
def test_the_build_check_refuses_anything_but_values(extra):
    header = (FIRMWARE / "include" / "cpfa_params.h").read_text()
    bad = header.replace("#endif /* HARVESTER_CPFA_PARAMS_H */", extra + "\n#endif /* HARVESTER_CPFA_PARAMS_H */")
    assert CHECK.problems(bad), extra


def test_the_build_check_refuses_a_bad_value():
    header = (FIRMWARE / "include" / "cpfa_params.h").read_text()
    assert CHECK.problems(header.replace('"clustered"', '"clus" "tered"'))
    assert CHECK.problems(header.replace("CPFA_EVOLVED_SEED 1", "CPFA_EVOLVED_SEED (1 + f())"))


_conditions = st.fixed_dictionaries({}, optional={
    "distribution": st.one_of(st.text(), st.sampled_from(["clustered", "two-piles", "a\nb"])),
    "robots": st.one_of(st.integers(-5, 200_000), st.floats(), st.text(max_size=5), st.booleans()),
    "error": st.one_of(st.text(), st.just("iant")),
    "information": st.one_of(st.sampled_from(["on", "off"]), st.text(max_size=5)),
    "notes": st.text()})


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(conditions=_conditions,
       fitness=st.one_of(st.none(), st.floats(), st.integers(-10, 10**10), st.text(max_size=4)),
       seed=st.one_of(st.none(), st.integers(-10, 2**70), st.floats(), st.text(max_size=4)))
def test_any_strategy_text_gives_a_header_of_known_defines_or_a_clear_refusal(conditions, fitness, seed):
    try:
        text = render_header(VECTOR, conditions, fitness, seed)
    except ValueError as exc:
        assert str(exc) and "\n" not in str(exc)
        return
    assert set(_defines(text)) == set(DEFINES)
    assert CHECK.problems(text) == []
    assert text.count("#define") == len(DEFINES)


@settings(max_examples=200, deadline=None)
@given(st.recursive(st.one_of(st.none(), st.booleans(), st.floats(), st.integers(), st.text()),
                    lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=8), c, max_size=3),
                    max_leaves=20))
def test_any_json_as_a_strategy_file_loads_or_is_refused_in_one_line(tmp_path_factory, junk):
    path = tmp_path_factory.mktemp("s") / "s.json"
    doc = dict(DEFAULT)
    doc[["conditions", "fitness", "seed", "parameters"][len(repr(junk)) % 4]] = junk
    path.write_text(json.dumps(doc))
    try:
        s = load_strategy(path)
    except UserError as exc:
        assert "\n" not in str(exc)
        return
    assert CHECK.problems(render_header(s.vector, s.conditions, s.fitness, s.seed)) == []


def test_a_deeply_nested_strategy_is_refused(tmp_path):
    path = tmp_path / "deep.json"
    path.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(UserError, match="nested too deeply"):
        load_strategy(path)


def _need_pio():
    if shutil.which("avr-gcc") is None or not (ROOT / ".pio-core").is_dir():
        pytest.skip("the offline firmware toolchain is not set up (run tools/setup.sh test)")


def test_the_firmware_build_refuses_a_header_with_a_foreign_define(tmp_path):
    _need_pio()
    shutil.copy(ROOT / "platformio.ini", tmp_path / "platformio.ini")
    shutil.copytree(FIRMWARE, tmp_path / "firmware", ignore=shutil.ignore_patterns("test", "__pycache__"))
    header = tmp_path / "firmware" / "include" / "cpfa_params.h"
    header.write_text(header.read_text().replace(
        '#define CPFA_EVOLVED_DISTRIBUTION "clustered"',
        '#define CPFA_EVOLVED_DISTRIBUTION "clustered"\n#define HEARTBEAT_DEFAULT_MS 10000'))
    proc = subprocess.run([str(PIO), "run", "-e", "uno"], cwd=tmp_path, capture_output=True, text=True,
                          timeout=600)
    out = proc.stdout + proc.stderr
    assert proc.returncode != 0, out[-3000:]
    assert "HEARTBEAT_DEFAULT_MS" in out and "values only" in out
    assert not (tmp_path / ".pio" / "build" / "uno" / "firmware.elf").exists()


@pytest.mark.parametrize("seed", [0, 2**31 - 1, 2**31, 2**63 + 5, 2**64 - 1])
def test_a_64_bit_seed_is_a_valid_unsigned_literal(tmp_path, seed):
    text = render_header(VECTOR, DEFAULT["conditions"], 927.0, seed)
    assert CHECK.problems(text) == []
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler to check the header with")
    (tmp_path / "cpfa_params.h").write_text(text)
    src = tmp_path / "use.c"
    src.write_text('#include "cpfa_params.h"\n#include <stdio.h>\n'
                   'int main(void){printf("%llu\\n", (unsigned long long)CPFA_EVOLVED_SEED); return 0;}\n')
    subprocess.run([cc, "-Wall", "-Wextra", "-Werror", "-I", str(tmp_path), str(src), "-o", str(tmp_path / "use")],
                   check=True)
    assert subprocess.run([str(tmp_path / "use")], capture_output=True, text=True).stdout.strip() == str(seed)
