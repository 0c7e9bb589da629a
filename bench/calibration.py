"""The calibration protocol against known answers: for each robot profile, the full protocol (6
virtual robots × 20 rounds with a clear leg: the paper's 120 measurements per kind of positional
error) in the virtual field, its fit beside the field's ground truth and the paper's figures.

    .venv/bin/python bench/calibration.py [--profiles ideal iant-2015 doubled] [--seed 1] [--robots 6]
                                          [--rounds 20] [--out runs/bench-calibration] [--readme]

For each profile it prints, per quantity: the protocol's fit with its 95 % interval and n (what a
lab measures: the robots' reports and the operator's sheet), the truth (the same fit of the exact
true positions; for the rates, the mean read probability the cameras really had at each trial), the
paper's figure and whether it lies in the fit's interval (judged on both axes pooled, since the
paper gives one figure per kind). The travel line also has the slope the profile sets for one
drive by its formula, a known answer independent of the protocol; then the wall and CPU time and the load
average. `doubled` is iant-2015 with every motion and fix error twice and the read probabilities'
shortfall twice. Per-axis σ throughout (README: the virtual iAnt). --readme writes the table into
README.md between its calibration-bench markers.
"""
from __future__ import annotations

import argparse
import json
import logging
import math
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from host.field.profile import load_profile  # noqa: E402
from host.field.trial import Trial, TrialOptions  # noqa: E402
from host.plan.layout import fenced_plan  # noqa: E402
from sim.errormodel import PAPER  # noqa: E402
from sim.errormodel_fit import fit_folders, fit_sigma_line, read_observations  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TARGET_WALL_S = 15 * 60.0  # the full protocol on 6 robots, 2 cores
PAPER_CM = {"localisation": (PAPER.localisation_x[0], PAPER.localisation_x[1] * 8.0),
            "travel": (PAPER.travel_x[0], None)}  # the paper's travel intercept is not legible
PAPER_RATE = {"resource_detection": PAPER.resource_detection, "neighbour_detection": PAPER.neighbour_detection}


def profile_named(name: str):
    if name == "doubled":
        return load_profile("iant-2015").scaled(motion=2.0, sensing=2.0)
    return load_profile(name)


def truth_line(folder: Path, kind: str, axis: str):
    obs = read_observations(folder / "calibration" / "truth" / f"{kind}.csv", kind)
    return fit_sigma_line(np.array([o["distance_cm"] for o in obs]), np.array([o[f"error_{axis}_cm"] for o in obs]))


def configured_travel_slope(profile) -> float:
    """The per-axis σ/d of one drive that the profile sets, by its formula: the radial part is the
    scale's (robot and drive), the tangential the heading's (drive bias and noise, the compass' error
    the robot faced the target by), for small angles; independent of the protocol and its fit."""
    radial = math.hypot(profile.wheel_scale_sd, profile.wheel_slip_sd)
    heading = math.radians(math.sqrt(profile.drive_bias_sd_deg ** 2 + profile.drive_noise_sd_deg ** 2
                                     + profile.compass_bias_sd_deg ** 2 + profile.compass_noise_sd_deg ** 2))
    return math.sqrt((radial ** 2 + heading ** 2 + profile.wheel_scale_mean ** 2) / 2.0)


def pooled_line(folder: Path, kind: str):
    """σ against d from both axes' errors together (each is a draw of the per-axis σ)."""
    obs = read_observations(folder / f"{kind}.csv", kind)
    d = np.array([o["distance_cm"] for o in obs])
    return fit_sigma_line(np.r_[d, d], np.r_[[o["error_x_cm"] for o in obs], [o["error_y_cm"] for o in obs]])


def calibrate(name: str, seed: int, robots: int, rounds: int, out: Path) -> dict:
    shutil.rmtree(out, ignore_errors=True)
    load0, cpu0, wall0 = os.getloadavg()[0], time.process_time(), time.monotonic()
    rec = Trial(TrialOptions(robots=robots, plan=fenced_plan("powerlaw", seed), seed=seed, minutes=240.0, out=out,
                             progress=sys.stderr.isatty(), prediction_runs=1, profile=profile_named(name),
                             calibration=True, calibration_rounds=rounds)).run()
    wall, cpu = time.monotonic() - wall0, time.process_time() - cpu0
    fit = fit_folders([out])
    rates = json.loads((out / "calibration" / "truth" / "rates.json").read_text())
    rows = []
    for key, line in fit.lines.items():
        kind, axis = key.rsplit("_", 1)
        truth = truth_line(out, kind, axis)
        paper_slope, paper_offset = PAPER_CM[kind]
        rows.append({"field": key, "n": line.n, "slope": line.slope, "slope_ci": line.slope_ci, "offset": line.offset,
                     "offset_ci": line.offset_ci, "truth_slope": truth.slope, "truth_offset": truth.offset,
                     "paper_slope": paper_slope, "paper_offset": paper_offset})
    for kind in PAPER_CM:  # both axes pooled: the paper gives one figure per kind (per axis, README)
        line, truth = pooled_line(out / "calibration", kind), pooled_line(out / "calibration" / "truth", kind)
        paper_slope, paper_offset = PAPER_CM[kind]
        if kind == "travel":
            configured = configured_travel_slope(profile_named(name))
        else:
            configured = None
        rows.append({"field": f"{kind} (x, y pooled)", "n": line.n, "slope": line.slope, "slope_ci": line.slope_ci,
                     "configured_slope": configured,
                     "offset": line.offset, "offset_ci": line.offset_ci, "truth_slope": truth.slope,
                     "truth_offset": truth.offset, "paper_slope": paper_slope, "paper_offset": paper_offset,
                     "paper_judged": True})
    for key, r in fit.rates.items():
        rows.append({"field": key, "n": r.n, "rate": r.rate, "ci": r.ci, "truth_rate": rates[key]["p"],
                     "paper_rate": PAPER_RATE[key], "paper_judged": True})
    return {"profile": name, "seed": seed, "rows": rows, "wall_s": wall, "cpu_s": cpu,
            "rounds": rec["calibration"]["rounds"], "load": (load0 + os.getloadavg()[0]) / 2,
            "minutes": rec.get("ticks_minutes")}


def _inside(v, ci) -> str:
    return "yes" if v is not None and ci[0] <= v <= ci[1] else "no"


def table(results: list[dict]) -> str:
    out = ["| profile | quantity | n | fitted (95 % CI) | truth | truth in CI | paper | paper in CI |",
           "|---|---|---|---|---|---|---|---|"]
    for res in results:
        for r in res["rows"]:
            if "slope" in r:
                fitted = (f"slope {r['slope']:.3f} [{r['slope_ci'][0]:.3f}, {r['slope_ci'][1]:.3f}]; "
                          f"offset {r['offset']:+.1f} [{r['offset_ci'][0]:+.1f}, {r['offset_ci'][1]:+.1f}] cm")
                truth = f"{r['truth_slope']:.3f}; {r['truth_offset']:+.1f} cm"
                inside = f"{_inside(r['truth_slope'], r['slope_ci'])}; {_inside(r['truth_offset'], r['offset_ci'])}"
                if r.get("configured_slope") is not None:
                    truth += f" (the profile's own drive: {r['configured_slope']:.3f})"
                    inside += f" ({_inside(r['configured_slope'], r['slope_ci'])})"
                paper = f"{r['paper_slope']:.2f}; " + ("not legible" if r["paper_offset"] is None
                                                         else f"{r['paper_offset']:+.0f} cm")
                paper_in = (_inside(r["paper_slope"], r["slope_ci"]) + "; " + (
                    "–" if r["paper_offset"] is None else _inside(r["paper_offset"], r["offset_ci"]))
                    if r.get("paper_judged") else "(pooled below)")
            else:
                fitted = f"{r['rate']:.3f} [{r['ci'][0]:.3f}, {r['ci'][1]:.3f}]"
                truth, inside = f"{r['truth_rate']:.3f}", _inside(r["truth_rate"], r["ci"])
                paper, paper_in = f"{r['paper_rate']:.2f}", _inside(r["paper_rate"], r["ci"])
            out.append(f"| `{res['profile']}` | `{r['field']}` | {r['n']} | {fitted} | {truth} | {inside} | "
                       f"{paper} | {paper_in} |")
    out.append("")
    out.append("| profile | seed | rounds | wall (s) | CPU (s) | load average |")
    out.append("|---|---|---|---|---|---|")
    for res in results:
        out.append(f"| `{res['profile']}` | {res['seed']} | {res['rounds']} | {res['wall_s']:.0f} | "
                   f"{res['cpu_s']:.0f} | {res['load']:.1f} |")
    return "\n".join(out)


def write_readme(text: str) -> None:
    from harvester_common.errors import UserError
    from harvester_common.storage import replace_marked_block

    try:
        replace_marked_block(ROOT / "README.md", "calibration-bench", text)
    except UserError as exc:
        raise SystemExit(str(exc)) from None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--profiles", nargs="+", default=["ideal", "iant-2015", "doubled"])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--robots", type=int, default=6)
    ap.add_argument("--rounds", type=int, default=20)
    ap.add_argument("--out", type=Path, default=Path("runs/bench-calibration"))
    ap.add_argument("--readme", action="store_true")
    args = ap.parse_args()
    logging.basicConfig(level=logging.CRITICAL)
    results = []
    for name in args.profiles:
        res = calibrate(name, args.seed, args.robots, args.rounds, args.out / f"{name}-{args.seed}")
        results.append(res)
        print(f"{name}: {res['rounds']} rounds, {res['wall_s']:.0f} s wall, {res['cpu_s']:.0f} s CPU, "
              f"load average {res['load']:.1f}", flush=True)
    text = table(results)
    print()
    print(text)
    slow = [r for r in results if r["wall_s"] > TARGET_WALL_S]
    print(f"\nfull protocol under {TARGET_WALL_S / 60:.0f} minutes of wall time: "
          + ("met" if not slow else "NOT met for " + ", ".join(r["profile"] for r in slow)))
    if args.readme:
        write_readme(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
