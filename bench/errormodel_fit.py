"""What `harvester errormodel fit` costs on a million observations of each positional kind: the
CPU time and wall time of each fit (median of --runs), with the load average.

    .venv/bin/python bench/errormodel_fit.py [--n 1000000] [--runs 3]

The observations are synthetic (σ = 0.1·d + 2 cm per axis, d uniform over 30–470 cm, seed 7), the
same rows under each positional kind's header and 1,000 rows of each detection kind, as
tests/simulation/test_errormodel_fit_hostile.py writes them; the test checks that every row is
counted and the slope recovered, this bench how long it takes (timings stay out of the tests).
Each fit runs in this process, as `harvester errormodel fit FOLDER -o robot.toml`.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sim.cli import main  # noqa: E402
from sim.errormodel_fit import DETECTION_COLUMNS, POSITIONAL_COLUMNS  # noqa: E402


def write_observations(folder: Path, n: int) -> None:
    """n rows of each positional kind and 1,000 of each detection kind (the test's rows)."""
    rng = np.random.default_rng(7)
    d = rng.uniform(30, 470, n)
    e = rng.normal(0, 0.1 * d + 2.0)
    rows = np.column_stack([d.round(2), e.round(3), e[::-1].round(3)])
    body = "\n".join(f"r1,{i},T001,{a},{b},{c},0,0,0,0" for i, (a, b, c) in enumerate(rows.tolist()))
    for kind, columns in POSITIONAL_COLUMNS.items():
        (folder / f"{kind}.csv").write_text(",".join(columns) + "\n" + body + "\n")
    detections = "\n".join(f"r1,{i},T001,1,{i % 2}" for i in range(1000))
    for kind, columns in DETECTION_COLUMNS.items():
        (folder / f"{kind}.csv").write_text(",".join(columns) + "\n" + detections + "\n")


def main_bench() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=1_000_000, help="rows of each positional kind")
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "observations"
        folder.mkdir()
        write_observations(folder, args.n)
        load0 = os.getloadavg()[0]
        cpu, wall = [], []
        for run in range(args.runs):
            c0, w0 = time.process_time(), time.monotonic()
            if main(["errormodel", "fit", str(folder), "-o", str(Path(tmp) / "robot.toml")]) != 0:
                print("the fit failed", file=sys.stderr)
                return 1
            cpu.append(time.process_time() - c0)
            wall.append(time.monotonic() - w0)
            print(f"run {run + 1}: CPU {cpu[-1]:.1f} s, wall {wall[-1]:.1f} s", flush=True)
    print(f"{args.n:,} observations of each positional kind: a median CPU {statistics.median(cpu):.1f} s, "
          f"wall {statistics.median(wall):.1f} s over {args.runs} fits (load average {load0:.1f}→"
          f"{os.getloadavg()[0]:.1f}, {os.cpu_count()} cores)")
    return 0


if __name__ == "__main__":
    sys.exit(main_bench())
