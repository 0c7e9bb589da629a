"""Frames per second of the robot's two vision pipelines at 640 × 480 on one core.

    .venv/bin/python bench/robot_vision.py [--rounds 7] [--frames 40] [--readme]

Frames are rendered first (floors with 1–3 tags under varied light; beacon scenes with lamps
and floor glints), then each pipeline runs over them `rounds` times, pinned to one CPU core
with OpenCV's own threads off. Prints the median frames/s over the rounds (and the range).
--readme also writes the table into host/robot/README.md (between its robot-vision markers):
the one place the project states these figures, so no other page can disagree with them.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from host.robot.beacon import BeaconDetector, virtual_calibration  # noqa: E402
from host.robot.render import (BeaconScene, Light, Lighting, PlacedTag, beacon_frame,  # noqa: E402
                               floor_frame)
from harvester_common.storage import write_text_atomic  # noqa: E402
from host.robot.tags import make_detector  # noqa: E402

README = Path(__file__).resolve().parents[1] / "host" / "robot" / "README.md"
BEGIN, END = "<!-- robot-vision:begin -->", "<!-- robot-vision:end -->"
COMMAND = ".venv/bin/python bench/robot_vision.py --readme"


def floor_frames(n: int, family: str, rng: np.random.Generator) -> tuple[list[np.ndarray], int]:
    frames, placed = [], 0
    for _ in range(n):
        # Up to three tags in separate slots, so none covers another.
        slots = [(160, 150), (480, 150), (320, 340)][:int(rng.integers(1, 4))]
        tags = [PlacedTag(int(rng.integers(0, 256)), (x + rng.uniform(-30, 30), y + rng.uniform(-30, 30)),
                          rng.uniform(70, 120), rng.uniform(0, 360), family) for x, y in slots]
        light = Lighting(gain=rng.uniform(0.6, 1.1), gradient=rng.uniform(0, 0.3),
                         blur_sigma=rng.uniform(0, 1.0), noise_sd=rng.uniform(0, 6))
        frames.append(floor_frame(tags, rng, lighting=light))
        placed += len(tags)
    return frames, placed


def beacon_frames(n: int, rng: np.random.Generator) -> list[np.ndarray]:
    frames = []
    for _ in range(n):
        lights = (Light((rng.uniform(20, 620), rng.uniform(20, 200)), (3, 3)),
                  Light((rng.uniform(40, 600), rng.uniform(280, 460)), (30, 10)))
        frames.append(beacon_frame(BeaconScene(rng.uniform(100, 500), rng.uniform(-25, 25), lights=lights), rng))
    return frames


def measure(run, frames, rounds: int) -> list[float]:
    run(frames[0])  # warm-up: lazy initialisation is not a frame's cost
    rates = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        for f in frames:
            run(f)
        rates.append(len(frames) / (time.perf_counter() - t0))
    return rates


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--core", type=int, default=None, help="CPU to pin to (default: the first allowed)")
    parser.add_argument("--readme", action="store_true", help="write the table into host/robot/README.md")
    args = parser.parse_args(argv)
    core = args.core if args.core is not None else min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {core})
    cv2.setNumThreads(1)
    rng = np.random.default_rng(2015)
    qr, qr_tags = floor_frames(args.frames, "qr", rng)
    april, april_tags = floor_frames(args.frames, "apriltag", rng)
    scenes = beacon_frames(args.frames, rng)
    beacon = BeaconDetector(virtual_calibration())
    pipelines = [
        ("tags (zxing-cpp, default)", make_detector("zxing").detect, qr, qr_tags),
        ("tags (OpenCV QR)", make_detector("opencv").detect, qr, qr_tags),
        ("tags (AprilTag 36h11)", make_detector("apriltag").detect, april, april_tags),
        ("beacon", beacon.detect, scenes, len(scenes)),
    ]
    load = os.getloadavg()[0]
    print(f"640x480, {args.frames} frames x {args.rounds} rounds, pinned to CPU {core}, "
          f"OpenCV {cv2.__version__}; {os.cpu_count()} cores, load average {load:.1f}")
    results = []
    for name, run, frames, expected in pipelines:
        rates = measure(run, frames, args.rounds)
        # What the pipeline found, so a fast but blind detector cannot pass unnoticed.
        found = sum(len(r) if isinstance(r, list) else r is not None for r in map(run, frames))
        results.append((name, statistics.median(rates), min(rates), max(rates), found, expected))
        print(f"  {name:28s} median {statistics.median(rates):7.1f} frames/s "
              f"(range {min(rates):.1f}-{max(rates):.1f}); found {found} of {expected}")
    if args.readme:
        context = (f"{args.frames} frames × {args.rounds} rounds, one core, OpenCV {cv2.__version__}; "
                   f"{os.cpu_count()} cores, load average {load:.1f}")
        write_text_atomic(README, with_table(README.read_text(), table(results, context)))
        print(f"wrote the table into {README}")
    return 0


def table(results, context: str) -> str:
    """The README's table of frames/s: one row per pipeline, and how it was measured."""
    rows = [f"Frames per second at 640×480, measured by `{COMMAND}` ({context}): the median",
            "and the range over the rounds, and what each pipeline found of what was placed (a fast but",
            "blind detector would show here).",
            "",
            "| pipeline | frames/s | range | found |",
            "|---|---|---|---|"]
    rows += [f"| {name} | {median:.0f} | {lo:.0f}–{hi:.0f} | {found} of {expected} |"
             for name, median, lo, hi, found, expected in results]
    return "\n".join(rows)


def with_table(text: str, block: str) -> str:
    """text with what lies between the markers replaced by block."""
    from harvester_common.errors import UserError
    from harvester_common.storage import with_marked_block

    try:
        return with_marked_block(text, "robot-vision", block)
    except UserError as exc:
        raise SystemExit(f"{README}: {exc}") from None


if __name__ == "__main__":
    sys.exit(main())
