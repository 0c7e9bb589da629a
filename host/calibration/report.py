"""A virtual calibration run's report (report.md, robot.toml, robot.png): its rounds, the
observations of each kind and their fit beside the ground truth's (host.calibration.virtual
writes the observations first)."""

from __future__ import annotations

from pathlib import Path

from harvester_common.errors import UserError
from harvester_common.storage import write_text_atomic
from sim.errormodel import IANT, load_error_model
from sim.errormodel_fit import draw_fit, fit_folders, fit_sigma_line, read_columns, toml_text, warnings


def calibration_report(out: Path, rec: dict, plan_words: str, clock_words: str) -> dict:
    """A calibration run's report.md: its rounds, the observations of each kind, and the fit of
    them (robot.toml, robot.png, as `harvester errormodel fit` writes them) beside the ground
    truth the virtual field knows; what the fit could not do, said instead. Returns the fit's
    record (also in trial.json: calibration.fit). plan_words, clock_words: the trial's own
    sentences on its plan and its clock (host.field.report's, as its report says them)."""
    out = Path(out)
    cal = rec["calibration"]
    fit, why = None, None
    try:
        fit = fit_folders([out])
    except UserError as exc:
        why = str(exc)
    info: dict = {"error": why}
    if fit is not None:
        text = toml_text(fit, "robot")
        check = out / "robot.check.toml"
        write_text_atomic(check, text)
        try:
            load_error_model(check)  # what the simulator reads, checked before it is kept
        finally:
            check.unlink(missing_ok=True)
        write_text_atomic(out / "robot.toml", text)
        draw_fit(fit, out / "robot.png")
        info = {"model": "robot.toml", "figure": "robot.png", "warnings": warnings(fit),
                "lines": {k: {"n": v.n, "slope": round(v.slope, 4), "slope_ci95": [round(c, 4) for c in v.slope_ci],
                              "offset_cm": round(v.offset, 2), "offset_ci95": [round(c, 2) for c in v.offset_ci]}
                          for k, v in fit.lines.items()},
                "rates": {k: {"n": v.n, "rate": round(v.rate, 3), "ci95": [round(c, 3) for c in v.ci]}
                          for k, v in fit.rates.items()}}
    truth_lines = {}
    for kind in ("localisation", "travel"):
        path = out / "calibration" / "truth" / f"{kind}.csv"
        try:
            cols = read_columns(path, kind)
            for axis in ("x", "y"):
                truth_lines[f"{kind}_{axis}"] = fit_sigma_line(cols["distance_cm"], cols[f"error_{axis}_cm"])
        except (UserError, ValueError):
            continue
    clock = (rec.get("clock") or {}).get("name", "simulated")
    lines = [f"# Calibration run {rec['run']}", "",
             f"A calibration in the virtual field (harvester trial --virtual --calibration): {rec['robots']} robots "
             f"with the robot profile `{(rec.get('robot_profile') or {}).get('name', '?')}`, "
             f"{cal['rounds']} rounds in {(rec.get('clock') or {}).get('simulated_s', 0) / 60:.4g} {clock} minutes "
             f"(it ends when every robot has done its rounds, or at {rec['minutes']:g} minutes), on "
             f"{plan_words}. "
             "Its robots claim no tag: they travel, take fixes, read tags and survey for the operator "
             "(README: Measuring a robot's error).", "", clock_words, "",
             "## Observations", "", "| kind | observations | the paper's |", "|---|---|---|"]
    paper = {"travel": 120, "localisation": 120, "resource_detection": 60, "neighbour_detection": 60}
    for kind, n in cal["observations"].items():
        lines.append(f"| {kind} | {n} | {paper.get(kind, '–')} |")
    lines += ["", "Files: `calibration/` (the operator's sheet `operator.csv`, one CSV per kind, and `truth/`, the "
                  "ground truth's own tables), `trial.json`, `export/`, `nest.db`.", ""]
    lines += ["## The fit", ""]
    if fit is None:
        lines += [f"No fit: {why}", ""]
    else:
        lines += ["σ(d) per axis by least squares of |error|·√(π/2) on d, 95 % intervals; rates with Wilson 95 % "
                  "intervals (as `harvester errormodel fit`, which wrote `robot.toml` here: `--error "
                  f"{out / 'robot.toml'}` runs the simulator with it). Truth: the same fit of the exact true "
                  "positions, and for the rates the read probability the cameras really had.", "",
                  "| quantity | n | fitted (95 % CI) | truth | `iant` |", "|---|---|---|---|---|"]
        for k, v in fit.lines.items():
            t = truth_lines.get(k)
            truth = "–" if t is None else f"{t.slope:.3f}; {t.offset:+.1f} cm"
            i = getattr(IANT, k)
            lines.append(f"| `{k}` | {v.n} | slope {v.slope:.3f} [{v.slope_ci[0]:.3f}, {v.slope_ci[1]:.3f}]; "
                         f"offset {v.offset:+.1f} [{v.offset_ci[0]:+.1f}, {v.offset_ci[1]:+.1f}] cm | {truth} | "
                         f"{i[0]:.3f}; {i[1] * 8:+.1f} cm |")
        true_rates = cal.get("true_rates") or {}
        for k, v in fit.rates.items():
            p = (true_rates.get(k) or {}).get("p")
            lines.append(f"| `{k}` | {v.n} | {v.rate:.3f} [{v.ci[0]:.3f}, {v.ci[1]:.3f}] | "
                         f"{'–' if p is None else f'{p:.3f}'} | {getattr(IANT, k):.3f} |")
        lines += [""] + [f"Warning: {w}" for w in warnings(fit)] + ["", "![the fit](robot.png)", ""]
    lines += ["![the robots' tracks](trial.png)", ""]
    write_text_atomic(out / "report.md", "\n".join(lines))
    return info
