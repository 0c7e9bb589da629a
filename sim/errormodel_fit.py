"""`harvester errormodel fit`: a robot's error model from calibration observations (paper §3.4).

The observations are the four CSVs a calibration trial writes (host.calibration.records), in a
trial's `calibration/` folder or in any folder given directly:
- localisation.csv, travel.csv: a positional error (x, y in cm) and a distance d (cm: from the
  beacon for localisation, travelled for travel);
- resource_detection.csv, neighbour_detection.csv: detected 1/0 per trial.

How σ(d) is estimated: for a zero-mean normal error of sd σ, E|e| = σ·√(2/π), so |e|·√(π/2)
is an unbiased observation of σ(d) and an ordinary least-squares line through those values
estimates σ(d) = slope·d + offset, per axis (scipy.stats.linregress: slope, offset, R², the
two-sided p of the slope, standard errors → 95 % intervals with Student's t on n − 2 degrees of
freedom). This uses every observation on its own, where binned standard deviations (the other
common reading of the paper's "regression of the sd on the distance") depend on the bins;
the figure draws binned sds too, as a check. Detection rates are k/n with Wilson score 95 %
intervals (scipy.stats.binomtest(...).proportion_ci(method="wilson")).

The output is the simulator's `--error FILE` format (sim.errormodel: per-axis [slope, offset] in
cells of 8 cm against d in cells; detection probabilities), plus a [fit] table the simulator
does not read: n, intervals, R² and p of every field.
"""

from __future__ import annotations

import csv
import io
import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errormodel import IANT, PAPER, ErrorModel, load_error_model
from harvester_common.errors import UserError
from harvester_common.storage import write_text_atomic
from harvester_common.units import CELL_CM

POSITIONAL_COLUMNS = {
    "localisation": ("robot", "round", "tag", "distance_cm", "error_x_cm", "error_y_cm",
                     "true_x_cm", "true_y_cm", "recorded_x_cm", "recorded_y_cm"),
    "travel": ("robot", "round", "tag", "distance_cm", "error_x_cm", "error_y_cm",
               "target_x_cm", "target_y_cm", "stop_x_cm", "stop_y_cm"),
}
DETECTION_COLUMNS = {
    "resource_detection": ("robot", "round", "tag", "distance_cm", "detected"),
    "neighbour_detection": ("robot", "round", "tag", "neighbour", "detected"),
}
KINDS = tuple(POSITIONAL_COLUMNS) + tuple(DETECTION_COLUMNS)
MIN_POSITIONAL = 10  # a line through fewer points says little; the paper used 120
MIN_DETECTION = 10
MAX_DISTANCE_CM = 2000.0
MAX_ERROR_CM = 2000.0
SQRT_PI_2 = math.sqrt(math.pi / 2.0)
FIGURE_POINTS = 5000  # observations drawn as points in the figure; the fit and the bins use all


# ----------------------------------------------------------------------------- reading


def observation_folder(path: Path) -> Path:
    """A trial folder's calibration/ folder, or a folder holding the CSVs itself."""
    path = Path(path)
    if not path.is_dir():
        raise UserError(f"{path}: no such folder")
    for folder in (path / "calibration", path):
        if any((folder / f"{k}.csv").is_file() for k in KINDS):
            return folder
    raise UserError(f"{path}: no calibration records (run `harvester trial --virtual --calibration`, or "
                    "`harvester calibration extract` for a real run)")


def _number(text: str, where: str, column: str, lo: float, hi: float) -> float:
    try:
        v = float(text)
    except ValueError:
        raise UserError(f"{where}: {column} must be a number, got {text[:40]!r}") from None
    if not math.isfinite(v) or not lo <= v <= hi:
        raise UserError(f"{where}: {column} must lie in [{lo:g}, {hi:g}], got {text[:40]!r}")
    return v


def read_observations(path: Path, kind: str) -> list[dict]:
    """One CSV of a kind, checked column by column; rows as dicts of the numbers the fit needs."""
    columns = read_columns(path, kind)
    names = list(columns)
    return [dict(zip(names, values)) for values in zip(*(columns[n].tolist() for n in names))]


def read_columns(path: Path, kind: str) -> dict[str, np.ndarray]:
    """The numbers the fit needs of one CSV, as arrays (distance_cm, error_x_cm, error_y_cm; or
    detected), every value checked. A million rows take seconds: the values are converted and
    checked a column at a time, and only a file with a bad value is read again row by row, to
    name its line."""
    columns = {**POSITIONAL_COLUMNS, **DETECTION_COLUMNS}[kind]
    wanted = ("distance_cm", "error_x_cm", "error_y_cm") if kind in POSITIONAL_COLUMNS else ("detected",)
    empty = {n: np.zeros(0, dtype=bool if n == "detected" else float) for n in wanted}
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        return empty
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: cannot read ({exc})") from None
    index = [columns.index(n) for n in wanted]
    cells: list[list[str]] = [[] for _ in wanted]
    try:
        rows = csv.reader(io.StringIO(text))
        header = next(rows, None)
        if header is None:
            return empty
        if tuple(h.strip() for h in header) != columns:
            raise UserError(f"{path}: the columns must be {','.join(columns)}")
        width = len(columns)
        for row in rows:
            if len(row) != width:
                if not row or all(not c.strip() for c in row):
                    continue
                return _read_checked(path, kind, text)  # names the line with the wrong field count
            for out, i in zip(cells, index):
                out.append(row[i])
    except csv.Error as exc:
        raise UserError(f"{path}: not a CSV ({exc})") from None
    out = {}
    try:
        for name, values in zip(wanted, cells):
            if name == "detected":
                a = np.char.strip(np.array(values, dtype=str)) if values else np.zeros(0, dtype=str)
                if not np.isin(a, ("0", "1")).all():
                    raise ValueError
                out[name] = a == "1"
            else:
                a = np.array([float(v) for v in values], dtype=float)
                lo, hi = (0.0, MAX_DISTANCE_CM) if name == "distance_cm" else (-MAX_ERROR_CM, MAX_ERROR_CM)
                if not (np.isfinite(a) & (a >= lo) & (a <= hi)).all():
                    raise ValueError
                out[name] = a
    except ValueError:
        return _read_checked(path, kind, text)
    return out


def _read_checked(path: Path, kind: str, text: str) -> dict[str, np.ndarray]:
    """Row by row, for the message that names the first bad line (read_columns found one)."""
    columns = {**POSITIONAL_COLUMNS, **DETECTION_COLUMNS}[kind]
    rows = list(csv.reader(io.StringIO(text)))
    for line, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        where = f"{path}:{line}"
        if len(row) != len(columns):
            raise UserError(f"{where}: expected {len(columns)} fields, got {len(row)}")
        cells = dict(zip(columns, (c.strip() for c in row)))
        if kind in POSITIONAL_COLUMNS:
            _number(cells["distance_cm"], where, "distance_cm", 0.0, MAX_DISTANCE_CM)
            _number(cells["error_x_cm"], where, "error_x_cm", -MAX_ERROR_CM, MAX_ERROR_CM)
            _number(cells["error_y_cm"], where, "error_y_cm", -MAX_ERROR_CM, MAX_ERROR_CM)
        elif cells["detected"] not in ("0", "1"):
            raise UserError(f"{where}: detected must be 1 or 0, got {cells['detected'][:40]!r}")
    raise UserError(f"{path}: a value cannot be read")  # not reached: read_columns saw a bad one


# ----------------------------------------------------------------------------- fitting


@dataclass(frozen=True)
class LineFit:
    """σ = slope·d + offset, d and σ in cm (the file holds cells: slope as is, offset / 8)."""
    n: int
    slope: float
    offset: float
    slope_ci: tuple[float, float]
    offset_ci: tuple[float, float]
    r2: float
    p: float


@dataclass(frozen=True)
class RateFit:
    n: int
    detected: int
    rate: float
    ci: tuple[float, float]


def fit_sigma_line(distance_cm: np.ndarray, error_cm: np.ndarray) -> LineFit:
    from scipy import stats

    d = np.asarray(distance_cm, dtype=float)
    s = np.abs(np.asarray(error_cm, dtype=float)) * SQRT_PI_2
    n = len(d)
    if n < 3 or np.ptp(d) == 0:
        raise ValueError("a line needs at least 3 observations at more than one distance")
    if np.ptp(s) == 0:
        # Every |error| the same (a robot that never erred: all zero): the line is exact, its
        # intervals have no width, and no slope is evidenced (linregress gives NaN for all three).
        v = float(s[0])
        return LineFit(n, 0.0, v, (0.0, 0.0), (v, v), 1.0, 1.0)
    r = stats.linregress(d, s)
    t = stats.t.ppf(0.975, n - 2)
    return LineFit(n, float(r.slope), float(r.intercept),
                   (float(r.slope - t * r.stderr), float(r.slope + t * r.stderr)),
                   (float(r.intercept - t * r.intercept_stderr), float(r.intercept + t * r.intercept_stderr)),
                   float(r.rvalue ** 2), float(r.pvalue))


def fit_rate(detected: np.ndarray) -> RateFit:
    from scipy import stats

    k, n = int(np.sum(detected)), len(detected)
    ci = stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    return RateFit(n, k, k / n, (float(ci.low), float(ci.high)))


@dataclass
class Fit:
    lines: dict[str, LineFit]  # localisation_x, localisation_y, travel_x, travel_y
    rates: dict[str, RateFit]  # resource_detection, neighbour_detection
    observations: dict[str, dict[str, np.ndarray]]  # per kind, its columns (read_columns)
    sources: list[str]

    def model(self, name: str) -> ErrorModel:
        cells = {k: (round(v.slope, 6), round(v.offset / CELL_CM, 6)) for k, v in self.lines.items()}
        return ErrorModel(name, resource_detection=round(self.rates["resource_detection"].rate, 6),
                          neighbour_detection=round(self.rates["neighbour_detection"].rate, 6), **cells)


def fit_folders(paths: list[Path]) -> Fit:
    parts: dict[str, list[dict[str, np.ndarray]]] = {k: [] for k in KINDS}
    sources = []
    for path in paths:
        folder = observation_folder(path)
        sources.append(str(path))
        for kind in KINDS:
            parts[kind].append(read_columns(folder / f"{kind}.csv", kind))
    observations = {k: {n: np.concatenate([p[n] for p in ps]) for n in ps[0]} for k, ps in parts.items()}
    lines, rates = {}, {}
    for kind in POSITIONAL_COLUMNS:
        obs = observations[kind]
        d = obs["distance_cm"]
        if len(d) < MIN_POSITIONAL:
            raise UserError(f"{kind}: {len(d)} observation(s) in {', '.join(sources)}; the fit needs at least "
                            f"{MIN_POSITIONAL} (the paper used 120): run a longer calibration")
        if np.ptp(d) == 0:
            raise UserError(f"{kind}: every observation lies at the same distance; the fit needs several")
        for axis in ("x", "y"):
            line = fit_sigma_line(d, obs[f"error_{axis}_cm"])
            if line.slope_ci[1] < 0:
                raise UserError(f"{kind}_{axis}: σ falls with distance (slope {line.slope:.4g}, 95 % interval "
                                f"[{line.slope_ci[0]:.4g}, {line.slope_ci[1]:.4g}]): an error that shrinks as the "
                                "robot goes further is not a robot's; check the observations' distances")
            lines[f"{kind}_{axis}"] = line
    for kind in DETECTION_COLUMNS:
        detected = observations[kind]["detected"]
        if len(detected) < MIN_DETECTION:
            raise UserError(f"{kind}: {len(detected)} observation(s) in {', '.join(sources)}; the fit needs at "
                            f"least {MIN_DETECTION} (the paper used 60): run a longer calibration")
        rates[kind] = fit_rate(detected)
    for name, line in lines.items():
        values = (line.slope, line.offset, *line.slope_ci, *line.offset_ci, line.r2, line.p)
        if not all(math.isfinite(v) for v in values):
            raise UserError(f"{name}: the fit gives no finite statistics from these observations")
    return Fit(lines, rates, observations, sources)


def warnings(fit: Fit) -> list[str]:
    """What the fit accepts but a reader should know: a negative slope within its interval of 0."""
    return [f"{k}: the fitted slope is negative ({v.slope:.4g}, 95 % interval [{v.slope_ci[0]:.4g}, "
            f"{v.slope_ci[1]:.4g}]), so σ is taken as falling with distance; the interval holds 0"
            for k, v in fit.lines.items() if v.slope < 0]


# ----------------------------------------------------------------------------- writing


def _f(v: float) -> str:
    return repr(float(round(v, 6)))


def toml_text(fit: Fit, name: str) -> str:
    m = fit.model(name)
    out = [f"# A robot's error model, fitted by `harvester errormodel fit` from {len(fit.sources)} calibration "
           "folder(s).",
           "# sigma = slope * d + offset in cells of 8 cm against d in cells (floored at 0 by the simulator);",
           "# the [fit] table holds the statistics; the simulator reads only the fields above it.",
           f'name = "{name}"']
    for k in fit.lines:
        slope, offset = getattr(m, k)
        out.append(f"{k} = [{_f(slope)}, {_f(offset)}]")
    for k in fit.rates:
        out.append(f"{k} = {_f(getattr(m, k))}")
    out += ["", "[fit]",
            'sigma_method = "OLS of |error| * sqrt(pi/2) on distance (scipy.stats.linregress), per axis"',
            'rate_interval = "Wilson score, 95 % (scipy.stats.binomtest)"',
            'units = "cm (slopes are unitless; the model above holds offsets in cells)"',
            "sources = [" + ", ".join('"' + re.sub(r'["\\\x00-\x1f]', "_", s) + '"' for s in fit.sources) + "]",
            "warnings = [" + ", ".join('"' + re.sub(r'["\\\x00-\x1f]', "_", w) + '"' for w in warnings(fit)) + "]"]
    for k, v in fit.lines.items():
        out += ["", f"[fit.{k}]", f"n = {v.n}", f"slope = {_f(v.slope)}",
                f"slope_ci95 = [{_f(v.slope_ci[0])}, {_f(v.slope_ci[1])}]", f"offset_cm = {_f(v.offset)}",
                f"offset_cm_ci95 = [{_f(v.offset_ci[0])}, {_f(v.offset_ci[1])}]",
                f"r2 = {_f(v.r2)}", f"p = {v.p:.6g}"]
    for k, v in fit.rates.items():
        out += ["", f"[fit.{k}]", f"n = {v.n}", f"detected = {v.detected}", f"rate = {_f(v.rate)}",
                f"ci95 = [{_f(v.ci[0])}, {_f(v.ci[1])}]"]
    return "\n".join(out) + "\n"


def draw_fit(fit: Fit, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.8), gridspec_kw={"width_ratios": [1, 1, 0.7]})
    pick = np.random.default_rng(0)  # which observations are drawn as points: the same each time
    paper = {"localisation": (PAPER.localisation_x[0], PAPER.localisation_x[1] * CELL_CM, "0.12·d − 16 cm"),
             "travel": (PAPER.travel_x[0], PAPER.travel_x[1] * CELL_CM, "0.37·d cm")}
    for ax, kind in zip(axes, POSITIONAL_COLUMNS):
        obs = fit.observations[kind]
        d = obs["distance_cm"]
        dd = np.linspace(0, max(d.max(), 100.0), 50)
        # Drawing a million points takes minutes and shows no more than a few thousand do.
        shown = np.sort(pick.choice(len(d), FIGURE_POINTS, replace=False)) if len(d) > FIGURE_POINTS else slice(None)
        for axis, colour in (("x", "tab:blue"), ("y", "tab:orange")):
            err = obs[f"error_{axis}_cm"]
            s = np.abs(err) * SQRT_PI_2
            ax.scatter(d[shown], s[shown], s=7, alpha=0.35, color=colour,
                       label=f"|error {axis}|·√(π/2)" + (f" ({FIGURE_POINTS} of {len(d)} drawn)"
                                                          if len(d) > FIGURE_POINTS else ""))
            line = fit.lines[f"{kind}_{axis}"]
            ax.plot(dd, np.maximum(0, line.slope * dd + line.offset), color=colour, lw=2,
                    label=f"fit σ{axis} = {line.slope:.3f}·d {line.offset:+.1f} cm (R² {line.r2:.2f}, n {line.n})")
            edges = np.quantile(d, np.linspace(0, 1, 7))
            mids, sds = [], []
            for lo, hi in zip(edges[:-1], edges[1:]):
                sel = (d >= lo) & (d <= hi)
                if sel.sum() >= 3:
                    e = err[sel]
                    mids.append(d[sel].mean())
                    sds.append(math.sqrt(np.mean(e ** 2)))
            ax.plot(mids, sds, "D", color=colour, mec="k", ms=6, label=f"binned rms error {axis}")
            iant = getattr(IANT, f"{kind}_{axis}")
            ax.plot(dd, np.maximum(0, iant[0] * dd + iant[1] * CELL_CM), ls=":", color=colour, lw=1.5,
                    label=f"iAnt-Sim σ{axis}")
        a, b, text = paper[kind]
        ax.plot(dd, np.maximum(0, a * dd + b), "k--", lw=1.5, label=f"paper: {text}")
        ax.set_xlabel("distance from the beacon (cm)" if kind == "localisation" else "distance travelled (cm)")
        ax.set_ylabel("σ of the positional error (cm)")
        ax.set_title(f"{kind} error")
        ax.set_ylim(bottom=0)
        ax.legend(fontsize=7)
    ax = axes[2]
    names = list(fit.rates)
    for i, k in enumerate(names):
        r = fit.rates[k]
        ax.errorbar(i, r.rate, yerr=[[r.rate - r.ci[0]], [r.ci[1] - r.rate]], fmt="o", color="tab:green",
                    capsize=6, label="fit, Wilson 95 %" if i == 0 else None)
        ax.annotate(f"{r.detected}/{r.n}", (i, r.rate), xytext=(8, 0), textcoords="offset points", fontsize=8)
        ax.plot([i - 0.25, i + 0.25], [getattr(PAPER, k)] * 2, "k--", label="paper (and iAnt-Sim)" if i == 0 else None)
    ax.set_xticks(range(len(names)), [n.replace("_", "\n") for n in names])
    ax.set_xlim(-0.6, len(names) - 0.4)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("detection rate")
    ax.set_title("detection")
    ax.legend(fontsize=7, loc="lower left")
    fig.suptitle("the robot's error model: observations, fit, the paper's and iAnt-Sim's lines")
    fig.tight_layout()
    tmp = path.with_name(path.name + ".tmp")
    fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)
    tmp.replace(path)


def model_name(out: Path) -> str:
    stem = Path(out).stem
    return stem if re.fullmatch(r"[A-Za-z0-9_.-]{1,32}", stem) else "fitted"


def summary(fit: Fit, name: str) -> str:
    m = fit.model(name)
    lines = [f"{'field':<20} {'fitted':>28} {'iant':>22}  n     R²     p          95% CI (slope | rate)"]
    for k, v in fit.lines.items():
        s, o = getattr(m, k)
        i = getattr(IANT, k)
        lines.append(f"{k:<20} {f'[{s:.4f}, {o:+.3f}]':>28} {f'[{i[0]:.4f}, {i[1]:+.3f}]':>22}  "
                     f"{v.n:<5} {v.r2:.3f}  {v.p:<10.3g} [{v.slope_ci[0]:.4f}, {v.slope_ci[1]:.4f}]")
    for k, v in fit.rates.items():
        lines.append(f"{k:<20} {v.rate:>28.3f} {getattr(IANT, k):>22.3f}  {v.n:<5} {'':5}  {'':10} "
                     f"[{v.ci[0]:.3f}, {v.ci[1]:.3f}]")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- the command


def register(sub) -> None:
    p = sub.add_parser("errormodel", help="a robot's error model: fit it from calibration trials")
    esub = p.add_subparsers(dest="errormodel_command", metavar="COMMAND", required=True)
    f = esub.add_parser("fit", help="fit the --error FILE model from calibration folders (robot.toml, robot.png)",
                        description="Fits the localisation and travel sigma against distance (slope, offset, R², p, "
                                    "95 % CIs) and the detection rates (Wilson 95 % intervals) from the "
                                    "observations of one or more calibration trials, and writes the simulator's "
                                    "--error FILE format and a figure.")
    f.add_argument("folders", nargs="+", type=Path, metavar="TRIAL_DIR",
                   help="a calibration trial's folder (its calibration/ CSVs), or a folder of those CSVs")
    f.add_argument("-o", "--out", type=Path, required=True, help="the model file to write (.toml)")
    f.add_argument("--figure", type=Path, help="the figure (default: the model file with .png)")
    f.set_defaults(func=cmd_fit)


def cmd_fit(args) -> int:
    out = Path(args.out)
    if out.suffix.lower() != ".toml":
        raise UserError(f"-o {out}: the model file is TOML (.toml)")
    figure = Path(args.figure) if args.figure else out.with_suffix(".png")
    if figure.resolve() == out.resolve():
        raise UserError(f"--figure {figure}: the same file as the model (-o): give the figure its own .png")
    for target in (out, figure):
        if target.is_dir():
            raise UserError(f"{target}: is a folder")
        if not target.parent.is_dir():
            raise UserError(f"{target.parent}: no such folder")
    fit = fit_folders(args.folders)
    name = model_name(out)
    text = toml_text(fit, name)
    tmp_check = out.with_name(out.name + ".check.toml")
    write_text_atomic(tmp_check, text)
    try:
        load_error_model(tmp_check)  # what the simulator reads, checked before it is written
    finally:
        tmp_check.unlink(missing_ok=True)
    draw_fit(fit, figure)
    write_text_atomic(out, text)
    print(summary(fit, name))
    for w in warnings(fit):
        print(f"warning: {w}", file=sys.stderr)
    print(f"wrote {out} and {figure}")
    return 0
