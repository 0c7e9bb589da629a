"""A virtual field trial on the real firmware: each robot's app drives the unmodified Uno image in
its own simavr harness (--stepped, on the field's clock)."""

from __future__ import annotations

import csv
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from host.field.trial import Trial, TrialOptions
from host.plan.layout import make_plan

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[2]


def _simavr_missing() -> bool:
    return shutil.which("make") is None or subprocess.run(["pkg-config", "--exists", "simavr"]).returncode != 0


@pytest.mark.skipif(_simavr_missing(), reason="simavr not installed (tools/setup.sh test installs it as root)")
def test_two_robots_forage_on_the_real_firmware(tmp_path):
    trial = Trial(TrialOptions(robots=2, plan=make_plan("clustered", 2), seed=2, minutes=0.5, out=tmp_path,
                               firmware="emulated", progress=False, prediction_runs=5))
    rec = trial.run()
    assert rec["errors"] == [] and rec["firmware"] == "emulated"
    header = (ROOT / "firmware" / "include" / "cpfa_params.h").read_text()
    flashed = re.search(r'#define CPFA_PARAMS_HASH "([0-9a-f]{8})"', header).group(1)
    with (tmp_path / "export" / "events.csv").open() as f:
        started = [row for row in csv.DictReader(f) if row["kind"] == "strategy"]
    assert {row["robot"] for row in started} == {"r1", "r2"}
    assert all(f'"firmware_hash": "{flashed}"' in row["data"] for row in started)  # the banner of the real image
    with (tmp_path / "export" / "poses.csv").open() as f:
        poses = list(csv.DictReader(f))
    for name in ("r1", "r2"):
        mine = [p for p in poses if p["robot"] == name]
        assert {"travel", "search"} <= {p["state"] for p in mine}
        moved = max(abs(float(p["x_m"])) + abs(float(p["y_m"]) - float(mine[0]["y_m"])) for p in mine)
        assert moved > 0.2  # the emulated wheels carried it away from its start
    # the robots' true poses came from their harnesses, and kept inside the fence
    assert rec["ground_truth"]["inside_fence"]
    # The harness runs only when the field's clock steps it: the same seed, the same trial, at
    # another speed too.
    again = Trial(TrialOptions(robots=2, plan=make_plan("clustered", 2), seed=2, minutes=0.5, out=tmp_path / "again",
                               firmware="emulated", progress=False, prediction_runs=5, speed=3.0))
    rec2 = again.run()
    with (tmp_path / "again" / "export" / "poses.csv").open() as f:
        poses2 = list(csv.DictReader(f))
    key = lambda p: (p["robot"], p["seq"], p["tick"], p["x_m"], p["y_m"], p["state"])
    assert [key(p) for p in poses] == [key(p) for p in poses2]
    assert rec2["claims"] == rec["claims"]
