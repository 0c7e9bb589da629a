"""The Uno firmware image and the simavr robot harness, each built once for the sources it comes from.

A virtual field trial on the real firmware (`--firmware emulated`), the emulator tests and the
benchmarks need both. PlatformIO takes seconds even when nothing changed, and two builds into the
same `.pio/` at once (the tests on two cores, two trials side by side) can leave a broken image.
So every build of the repository's tree holds one lock (build/.build.lock), and the image is
rebuilt only when the hash of what it is built from (firmware/, platformio.ini,
tools/platformio/ and the AVR compiler) differs from the one written beside it after its last
build. HARVESTER_FIRMWARE_ELF names a prebuilt image instead.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import subprocess
from pathlib import Path
from typing import Iterator

from harvester_common.errors import UserError
from harvester_common.firmware import SOURCE_ROOT
from harvester_common.storage import write_text_atomic

ROOT = SOURCE_ROOT  # the repository (harvester_common.firmware finds it)
BUILD = ROOT / "build" / "emulator"
HARNESS_SOURCE = ROOT / "tests" / "emulator" / "harness"
PIO = ROOT / "tools" / "platformio" / "pio"
ELF = ROOT / ".pio" / "build" / "uno" / "firmware.elf"
STAMP = ELF.with_name("firmware.elf.sources")  # the source hash of the image beside it
LOCK = ROOT / "build" / ".build.lock"
_INPUTS = ("firmware", "platformio.ini", "tools/platformio")


@contextlib.contextmanager
def build_lock() -> Iterator[None]:
    """Held around every build into the repository's tree (PlatformIO's .pio/, build/)."""
    from filelock import FileLock  # heavy: only where something is built

    LOCK.parent.mkdir(parents=True, exist_ok=True)
    with FileLock(LOCK):
        yield


def source_hash() -> str:
    """A hash of every file the Uno image is built from, and of the AVR compiler's binary."""
    h = hashlib.sha256()
    for name in _INPUTS:
        top = ROOT / name
        files = [top] if top.is_file() else sorted(p for p in top.rglob("*") if p.is_file())
        for path in files:
            if "__pycache__" in path.parts or path.suffix == ".pyc":
                continue
            h.update(str(path.relative_to(ROOT)).encode() + b"\0" + path.read_bytes() + b"\0")
    compiler = shutil.which("avr-gcc")
    if compiler:
        st = os.stat(compiler)
        h.update(f"{compiler} {st.st_size} {st.st_mtime_ns}".encode())
    return h.hexdigest()[:32]


def firmware_elf() -> Path:
    """The Uno image (`tools/platformio/pio run -e uno`), built only when its sources changed."""
    prebuilt = os.environ.get("HARVESTER_FIRMWARE_ELF")
    if prebuilt:
        return Path(prebuilt)
    digest = source_hash()

    def fresh() -> bool:
        return ELF.is_file() and STAMP.is_file() and STAMP.read_text() == digest

    if fresh():  # the stamp is written after a whole build, so a match means a whole image
        return ELF
    with build_lock():
        if not fresh():  # another process may have built it while this one waited
            STAMP.unlink(missing_ok=True)
            proc = subprocess.run([str(PIO), "run", "-e", "uno"], cwd=ROOT, capture_output=True, text=True)
            if proc.returncode != 0:
                raise UserError(f"the firmware did not build (tools/platformio/pio run -e uno): "
                                f"{(proc.stdout + proc.stderr).strip()[-300:]}")
            write_text_atomic(STAMP, digest)
    return ELF


def harness() -> Path:
    """The simavr robot harness (tests/emulator/harness), compiled when make finds it out of date."""
    with build_lock():
        proc = subprocess.run(["make", "-s", "-C", str(HARNESS_SOURCE), f"OUT={BUILD}"], capture_output=True,
                              text=True)
    if proc.returncode != 0:
        raise UserError("the simavr harness did not build (tools/setup.sh test installs simavr): "
                        f"{(proc.stdout + proc.stderr).strip()[-300:]}")
    return BUILD / "robot_sim"
