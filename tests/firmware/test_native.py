"""The firmware's own checks, run by the project's test suite: its desktop unit tests
(`pio test -e native`, googletest), the Uno build against its budgets, and the generated files
(error-code header, default strategy header) being up to date with their sources."""
from __future__ import annotations

import configparser
import contextlib
import csv
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from host.field.firmware_build import build_lock

ROOT = Path(__file__).resolve().parents[2]
PIO = ROOT / "tools" / "platformio" / "pio"
FIRMWARE = ROOT / "firmware"


def _need(*programs: str) -> None:
    missing = [p for p in programs if shutil.which(p) is None]
    if missing:
        pytest.skip(f"{', '.join(missing)} not installed (run tools/setup.sh test)")
    if not (ROOT / ".pio-core").is_dir():
        pytest.skip("PlatformIO stand-ins not registered (run tools/setup.sh test)")


def _pio(*args: str, cwd: Path = ROOT, timeout: float = 600) -> subprocess.CompletedProcess:
    # the repository's .pio/ takes one build at a time (the emulator's tests build there too)
    with build_lock() if cwd == ROOT else contextlib.nullcontext():
        return subprocess.run([str(PIO), *args], cwd=cwd, capture_output=True, text=True,
                              timeout=timeout)


def _budgets() -> tuple[int, int]:
    ini = configparser.ConfigParser(inline_comment_prefixes=(";",))
    ini.read(ROOT / "platformio.ini")
    return int(ini["env:uno"]["custom_flash_budget"]), int(ini["env:uno"]["custom_ram_budget"])


@pytest.mark.slow
def test_desktop_unit_tests_pass():
    _need("g++")
    if not Path("/usr/include/gtest/gtest.h").exists():
        pytest.skip("googletest not installed (apt-get install libgtest-dev)")
    proc = _pio("test", "-e", "native")
    out = proc.stdout + proc.stderr
    summary = re.search(r"(\d+) test cases: (?:(\d+) failed, )?(\d+) succeeded", out)
    assert proc.returncode == 0, out[-6000:]
    assert summary, out[-3000:]
    total, failed, passed = int(summary[1]), int(summary[2] or 0), int(summary[3])
    print(f"pio test -e native: {passed} of {total} googletest cases passed")
    assert failed == 0 and passed == total and total >= 40
    # firmware/README.md states the count: it must be the one pio reports
    stated = re.findall(r"(\d+) googletest cases", (FIRMWARE / "README.md").read_text())
    assert stated == [str(total)], f"firmware/README.md states {stated} googletest cases, pio ran {total}"


@pytest.mark.slow
def test_a_failing_desktop_test_fails_the_run(tmp_path):
    """`pio test` must exit non-zero on a failing test, or CI would not notice one."""
    _need("g++")
    if not Path("/usr/include/gtest/gtest.h").exists():
        pytest.skip("googletest not installed (apt-get install libgtest-dev)")
    shutil.copy(ROOT / "platformio.ini", tmp_path / "platformio.ini")
    shutil.copytree(FIRMWARE, tmp_path / "firmware",
                    ignore=shutil.ignore_patterns("test_*", "__pycache__"))
    shutil.copy(FIRMWARE / "test" / "test_custom_runner.py", tmp_path / "firmware" / "test")
    (tmp_path / "firmware" / "test" / "test_fails").mkdir()
    (tmp_path / "firmware" / "test" / "test_fails" / "test_fails.cpp").write_text(
        "#include <gtest/gtest.h>\n#include \"crc8.h\"\n"
        "TEST(Deliberate, WrongCheckValue) { EXPECT_EQ(0x00, crc8(\"123456789\", 9)); }\n")
    proc = _pio("test", "-e", "native", cwd=tmp_path)
    assert proc.returncode != 0, proc.stdout[-3000:]
    assert "Deliberate.WrongCheckValue" in proc.stdout


def test_uno_image_within_budgets():
    _need("avr-gcc", "avr-size")
    proc = _pio("run", "-e", "uno")
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-6000:]
    assert "Budget: flash" in proc.stdout  # the build prints the budgets itself
    elf = ROOT / ".pio" / "build" / "uno" / "firmware.elf"
    sizes = subprocess.run(["avr-size", "-A", "-d", str(elf)], capture_output=True, text=True,
                           check=True).stdout
    sec = {m[1]: int(m[2]) for m in re.finditer(r"^(\.\w+)\s+(\d+)", sizes, re.M)}
    flash = sec.get(".text", 0) + sec.get(".data", 0)
    ram = sec.get(".data", 0) + sec.get(".bss", 0) + sec.get(".noinit", 0)
    flash_max, ram_max = _budgets()
    print(f"Uno image: flash {flash} B of {flash_max}, static RAM {ram} B of {ram_max}")
    assert (flash_max, ram_max) == (24 * 1024, 1200)
    assert flash <= flash_max
    assert ram <= ram_max


def test_error_code_header_is_generated_from_the_table():
    proc = subprocess.run([sys.executable, str(FIRMWARE / "protocol" / "gen_error_codes.py"),
                           "--check"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    header = (FIRMWARE / "include" / "error_codes.h").read_text()
    with open(FIRMWARE / "protocol" / "error_codes.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert rows
    for row in rows:
        assert f"#define ERR_{row['name']} {row['code']} " in header
    # and the protocol document lists the same codes
    readme = (FIRMWARE / "README.md").read_text()
    documented = dict(re.findall(r"^\| (\d+) \| ([A-Z_]+) \|", readme, re.M))
    assert documented == {row["code"]: row["name"] for row in rows}


def test_command_header_is_generated_from_the_table():
    proc = subprocess.run([sys.executable, str(FIRMWARE / "protocol" / "gen_commands.py"), "--check"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    header = (FIRMWARE / "include" / "commands.h").read_text()
    with open(FIRMWARE / "protocol" / "commands.csv", newline="") as f:
        names = [row["name"] for row in csv.DictReader(f)]
    assert "enum Command : uint8_t {\n  " + ", ".join(f"CMD_{n}" for n in names) + ", CMD_COUNT\n};" in header
    # the firmware counts the commands it handles: a row added to the table fails its build
    robot = (FIRMWARE / "lib" / "robot" / "robot.cpp").read_text()
    assert re.search(r"static_assert\(CMD_COUNT == (\d+),", robot)[1] == str(len(names))
    # and the protocol document lists the same commands
    readme = (FIRMWARE / "README.md").read_text()
    section = readme.split("### Commands", 1)[1].split("###", 1)[0]
    assert sorted(re.findall(r"^\| `([A-Z]+)` \|", section, re.M)) == sorted(names)


def test_committed_strategy_header_is_the_default_strategy(tmp_path):
    harvester = Path(sys.executable).parent / "harvester"
    if not harvester.exists():
        pytest.skip("harvester CLI not installed in this environment")
    out = tmp_path / "cpfa_params.h"
    subprocess.run([str(harvester), "header", str(FIRMWARE / "default_strategy.json"), "-o",
                    str(out)], check=True, capture_output=True, text=True,
                   env={**os.environ, "CI": "1"})
    assert out.read_text() == (FIRMWARE / "include" / "cpfa_params.h").read_text()
