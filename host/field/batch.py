"""Many virtual field trials at once: a batch of trials, each a unit of work on the project's
executor (sim.executors: local worker threads, or a Dask cluster), each in its own folder.

A trial runs in its own Python process, started by the unit that carries it: a trial is Python
code (the apps, the stand-ins, the nest) holding the GIL, so two trials in one process share one
core; in two processes they use two. The process also keeps each trial on its own simulated
clock with nothing shared (its nest server, its ports, its logging), and lets a batch that is
killed take its trials with it: a trial's process reads its stdin, a pipe from the unit, and
ends when that pipe closes. The process is forked from one that has imported the trial's code
(host.field.zygote, one per process that runs units), which saves each trial about 2.5 s of CPU;
where that cannot be, it is a fresh interpreter (`python -m host.field.batch PARTIAL`).

A batch's folder (OUT):

    OUT/batch.json          the batch's conditions (the command line's), checked on a re-run
    OUT/seed-3/             a finished trial: trial.json, report.md, nest.db, … as `harvester
                            trial` writes them, and spec.json (what was asked), unit.json (wall
                            time, status), console.log (the trial process' output)
    OUT/.partial/seed-4/    a trial under way, or one that failed (its unit.json says why)
    OUT/trials.csv          the tidy table: one row per trial of the batch (and trials.parquet
                            when pyarrow is installed)

A trial is written in OUT/.partial/NAME and renamed to OUT/NAME once trial.json and unit.json
are on disk, so a folder OUT/NAME is a finished trial, whatever was killed when. A re-run with the
same arguments skips every finished trial (checked against its spec.json and trial.json) and
runs the rest afresh; a re-run whose arguments contradict a finished trial's (or the batch's)
is refused in one line naming the difference. --speed and the executor may differ: they do not
change a trial's result.
"""

from __future__ import annotations

import contextlib
import csv
import fcntl
import hashlib
import io
import json
import logging
import math
import os
import re
import shutil
import socket
import subprocess
import sys
import threading
import time
from concurrent.futures import as_completed
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from harvester_common.bounds import MAX_SEED, MAX_TRIALS
from harvester_common.errors import UserError
from harvester_common.storage import write_bytes_atomic, write_json_atomic, write_text_atomic
from host.plan.choice import check_distribution, plan_for
from host.plan.layout import load_plan
from sim.strategy import load_strategy

from . import zygote
from .profile import load_profile

BATCH_FORMAT = 1
PARTIAL = ".partial"
TABLE = "trials.csv"
MAX_SEEDS_TEXT = 10_000  # characters of --seeds: a list longer than this is not typed by hand
NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,99}")
CHILD_GONE = 70  # a trial's exit status when its batch went away (its stdin closed)
# The identity's keys, in the order a difference is reported, with the option that sets each.
IDENTITY_OPTIONS = {
    "seed": "--seed", "robots": "--robots", "minutes": "--minutes", "layout": "--distribution/--plan",
    "strategy": "--strategy", "robot_profile": "--robot-profile", "robot_profile_settings": "--robot-profile",
    "firmware": "--firmware", "prediction_runs": "--prediction-runs", "faults": "--fault",
    "calibration": "--calibration", "calibration_rounds": "--calibration-rounds", "hold_seconds": "--hold-seconds",
    "robots_pass_through": "--robots-pass-through",
}
COLUMNS = ("trial", "seed", "strategy", "robot_profile", "robots", "distribution", "plan", "minutes", "speed",
           "firmware", "faults", "collected", "prediction_mean", "prediction_sd", "prediction_runs", "ratio",
           "prediction_on_plan_mean", "prediction_on_plan_sd", "ratio_on_plan", "lost", "wall_s", "trial_wall_s",
           "status", "resumed", "error")


# ----------------------------------------------------------------------------- --seeds and --repeat

def parse_seeds(text: str) -> list[int]:
    """--seeds: A:B (A to B, both included), single seeds, or a comma-separated mix: 1:10, 3,
    1:5,9,20:22. Seeds are distinct, 0…MAX_SEED, at most MAX_TRIALS of them; the count is
    known before any list is built, so 1:10**18 is refused at once."""
    text = str(text)
    if len(text) > MAX_SEEDS_TEXT:
        raise UserError(f"--seeds: {len(text)} characters; write ranges (A:B) instead of a list that long")
    shown = text if len(text) <= 40 else text[:37] + "..."
    how = "write A:B (both included), single seeds, or a comma-separated mix, e.g. 1:10 or 1:5,9"
    parts = [p.strip() for p in text.split(",")]
    ranges: list[tuple[int, int]] = []
    total = 0
    for part in parts:
        bits = part.split(":")
        if len(bits) > 2 or not all(re.fullmatch(r"[0-9]{1,19}", b) for b in bits):
            raise UserError(f"--seeds {shown!r}: {how}")
        lo, hi = int(bits[0]), int(bits[-1])
        for v in (lo, hi):
            if v > MAX_SEED:
                raise UserError(f"--seeds {shown!r}: seed {v} is out of range (at most {MAX_SEED})")
        if hi < lo:
            raise UserError(f"--seeds {shown!r}: the range {lo}:{hi} runs down; write {hi}:{lo}")
        total += hi - lo + 1
        if total > MAX_TRIALS:
            raise UserError(f"--seeds {shown!r}: more than {MAX_TRIALS} trials; a batch takes at most {MAX_TRIALS}")
        ranges.append((lo, hi))
    seen: set[int] = set()
    seeds: list[int] = []
    for lo, hi in ranges:
        for s in range(lo, hi + 1):
            if s in seen:
                raise UserError(f"--seeds {shown!r}: seed {s} is given twice")
            seen.add(s)
            seeds.append(s)
    return seeds


def repeat_seeds(first: int, n: int) -> list[int]:
    """--repeat N: N trials on the seeds first, first + 1, …, first + N − 1 (the result depends on
    the seed only, so N trials of one seed would be one trial N times)."""
    if not 1 <= n <= MAX_TRIALS:
        raise UserError(f"--repeat must be 1…{MAX_TRIALS}, got {n}")
    if first + n - 1 > MAX_SEED:
        raise UserError(f"--repeat {n} from --seed {first}: the last seed passes {MAX_SEED}")
    return list(range(first, first + n))


# ----------------------------------------------------------------------------- one trial's spec

@dataclass(frozen=True)
class TrialSpec:
    """One trial of a batch: what `harvester trial --virtual` takes (no --port: each trial's
    nest takes a free one). A batch may mix them (other strategies, profiles, floors)."""
    seed: int
    robots: int = 6
    minutes: float = 60.0
    distribution: str | None = None  # a name or a distribution file; the plan is made from the seed
    plan: str | None = None  # a plan.csv instead (the same floor for every seed)
    strategy: str | None = None  # strategy.json (None: firmware/default_strategy.json)
    robot_profile: str | None = None  # a profile's name or file (None: the firmware's default)
    firmware: str = "standin"
    speed: float | None = None  # simulated seconds per wall second; None: as fast as it goes
    prediction_runs: int = 100
    faults: tuple[str, ...] = ()
    calibration: bool = False
    calibration_rounds: int = 20
    hold_seconds: float = 0.0
    robots_pass_through: bool = False  # the ablation of the field's congestion (trial --robots-pass-through)
    # How the trial's commits are made and its requests carried (trial --durability, --robots-over-tcp):
    # they change the time a trial takes, never its result, so they are not part of its identity.
    # A batch's trials commit without fsync ("crash"): a batch recovers from a power cut by running an
    # unfinished trial again from its seed, so no commit inside a trial needs to outlive the machine;
    # a finished trial's folder is fsynced whole before it takes its name (run_unit). "power-loss" is
    # the robots' own fsyncs, as on real robots, and only costs time (two trials' fsyncs share a disk).
    durability: str = "crash"
    robots_over_tcp: bool = False
    name: str | None = None  # the trial's folder in the batch's (default seed-SEED)

    @property
    def folder(self) -> str:
        return self.name or f"seed-{self.seed}"

    def resolved(self) -> "TrialSpec":
        """The same spec with its files as absolute paths (a worker may start elsewhere)."""
        from sim.worlds import BUILTIN  # heavy: numba, sim.worlds compiles its generator

        def absolute(p):
            return None if p is None else str(Path(p).expanduser().resolve())

        dist = None if self.distribution is None else os.fspath(self.distribution)
        if dist is not None and dist not in BUILTIN:
            dist = absolute(dist)
        profile = None if self.robot_profile is None else os.fspath(self.robot_profile)
        if profile is not None and (profile.endswith(".toml") or "/" in profile):
            profile = absolute(profile)
        return replace(self, distribution=dist, plan=absolute(self.plan), strategy=absolute(self.strategy),
                       robot_profile=profile, faults=tuple(self.faults))

    def to_json(self) -> dict:
        d = asdict(self)
        d["faults"] = list(self.faults)
        return d

    @classmethod
    def from_json(cls, d: dict) -> "TrialSpec":
        d = dict(d)
        d["faults"] = tuple(d.get("faults") or ())
        return cls(**d)

    def check_types(self) -> None:
        """A spec made in Python holds values of the types the command line gives."""
        def bad(what):
            raise UserError(f"{self.folder}: {what}")

        for name in ("seed", "robots", "prediction_runs", "calibration_rounds"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool):
                bad(f"{name} must be an integer, got {v!r}")
        for name in ("minutes", "hold_seconds") + (("speed",) if self.speed is not None else ()):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                bad(f"{name} must be a finite number, got {v!r}")
        for name in ("distribution", "plan", "strategy", "robot_profile"):
            v = getattr(self, name)
            if v is not None and not isinstance(v, (str, os.PathLike)):
                bad(f"{name} must be text or a path, got {v!r}")
        if self.name is not None and not isinstance(self.name, str):
            bad(f"name must be text, got {self.name!r}")
        if self.distribution is not None and self.plan is not None:
            bad("give a distribution or a plan, not both")
        if not isinstance(self.faults, (tuple, list)) or not all(isinstance(f, str) for f in self.faults):
            bad("faults must be a list of texts such as 'kill-app@120+30:2'")
        if not isinstance(self.calibration, bool):
            bad("calibration must be True or False")
        if not isinstance(self.robots_pass_through, bool):
            bad("robots_pass_through must be True or False")
        if not isinstance(self.durability, str):
            bad(f"durability must be text, got {self.durability!r}")
        if not isinstance(self.robots_over_tcp, bool):
            bad("robots_over_tcp must be True or False")

    def options(self, out: Path, plan=None):
        """The trial's TrialOptions (the plan made here unless given), checked."""
        from .trial import Fault, TrialOptions  # heavy: the trial runs the simulator (numba), httpx, the link

        faults = [Fault.parse(f, self.robots) for f in self.faults]
        profile = load_profile(self.robot_profile) if self.robot_profile is not None else None
        if plan is None:
            plan = plan_for(self.plan, self.distribution, self.seed, self.calibration)
        o = TrialOptions(robots=self.robots, plan=plan, seed=self.seed, minutes=self.minutes, out=Path(out),
                         speed=self.speed, strategy_path=None if self.strategy is None else Path(self.strategy),
                         faults=faults, progress=False, prediction_runs=self.prediction_runs, port=0,
                         firmware=self.firmware, profile=profile, calibration=self.calibration,
                         hold_s=self.hold_seconds, calibration_rounds=self.calibration_rounds,
                         robots_pass_through=self.robots_pass_through, durability=self.durability,
                         robots_over_tcp=self.robots_over_tcp)
        o.check()
        return o


def _sha(path: str) -> str:
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]
    except OSError as exc:
        raise UserError(f"{path}: cannot read ({exc.strerror or exc})") from None


def identity(spec: TrialSpec) -> dict:
    """What decides a trial's result, with each file by its content: two trials with the same
    identity are the same trial (the result depends on these, never on --speed or the machine)."""
    # heavy: numba (sim.worlds compiles its generator; the trial runs the simulator)
    from sim.worlds import BUILTIN

    from .trial import DEFAULT_STRATEGY

    if not 1 <= spec.prediction_runs <= 10_000:
        raise UserError("--prediction-runs must be 1…10000")
    o = spec.options(Path("."), plan=object())  # every option checked; the plan is made by the trial
    if spec.plan is not None:
        load_plan(spec.plan)
        layout = f"plan {Path(spec.plan).name} ({_sha(spec.plan)})"
    else:
        dist = spec.distribution or "clustered"
        check_distribution(dist)
        layout = dist if dist in BUILTIN else f"distribution {Path(dist).name} ({_sha(dist)})"
    strategy = load_strategy(spec.strategy or DEFAULT_STRATEGY)
    profile = json.dumps(o.profile.to_json(), sort_keys=True)
    return {"seed": spec.seed, "robots": spec.robots, "minutes": float(spec.minutes), "layout": layout,
            "strategy": strategy.hash, "robot_profile": o.profile.name,
            "robot_profile_settings": hashlib.sha256(profile.encode()).hexdigest()[:16],
            "firmware": spec.firmware, "prediction_runs": spec.prediction_runs,
            "faults": [f.describe() for f in o.faults], "calibration": spec.calibration,
            "calibration_rounds": spec.calibration_rounds if spec.calibration else None,
            "hold_seconds": float(spec.hold_seconds) if spec.calibration else None,
            # only when on: a batch from before the setting keeps its identity
            **({"robots_pass_through": True} if spec.robots_pass_through else {})}


def _difference(old: dict, new: dict) -> str | None:
    """The first setting that differs, in words: 'robots 6, not 4'."""
    for key in list(IDENTITY_OPTIONS) + sorted(set(old) | set(new)):
        if old.get(key) != new.get(key):
            def show(v):
                return "none" if v in (None, []) else ",".join(map(str, v)) if isinstance(v, list) else f"{v}"
            what = IDENTITY_OPTIONS.get(key, key)
            return f"{key.replace('_', ' ')} {show(old.get(key))}, not {show(new.get(key))} ({what})"
    return None


# ----------------------------------------------------------------------------- the folder

def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)  # a file or a folder alike
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_tree(root: Path) -> None:
    """Every file and folder under root on disk (a finished trial, before it takes its name): its
    databases may have committed without fsync (durability "crash"), its figures were written plainly."""
    for folder, _, files in os.walk(root):
        for name in files:
            path = Path(folder) / name
            if path.is_file() and not path.is_symlink():
                _fsync(path)
        _fsync(Path(folder))


def _read_json(path: Path, fix: str = "remove its folder to run that trial again") -> dict | None:
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UserError(f"{path}: damaged ({exc}); {fix}") from None
    if not isinstance(data, dict):
        raise UserError(f"{path}: damaged (not an object); {fix}")
    return data


@contextlib.contextmanager
def _batch_lock(out: Path):
    """One batch at a time in a folder (a second one would run the same trials twice)."""
    fd = os.open(out / ".batch.lock", os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise UserError(f"{out}: another batch is running in this folder") from None
        yield
    finally:
        os.close(fd)


def _check_folder(out: Path, conditions: dict | None) -> None:
    """OUT is a new folder, an empty one, or this batch's: its batch.json agrees."""
    saved = _read_json(out / "batch.json", "remove it: the trials' folders are checked one by one")
    if saved is None:
        write_json_atomic(out / "batch.json", {"format": BATCH_FORMAT, "conditions": conditions})
        return
    old = saved.get("conditions")
    if old != conditions:
        if old is None or conditions is None:
            raise UserError(f"{out}: holds a batch of {'mixed' if old is None else 'uniform'} trials; "
                            "choose another --out")
        raise UserError(f"{out}: holds a batch run with {_difference(old, conditions)}: give the same options "
                        "to resume it, or another --out")


def finished(out: Path, spec: TrialSpec, ident: dict) -> dict | None:
    """The row of a finished trial of this spec in OUT (None if it has not finished); a finished
    trial whose spec or record contradicts this one is refused, naming the difference."""
    folder = out / spec.folder
    if not folder.exists():
        return None
    saved = _read_json(folder / "spec.json")
    rec = _read_json(folder / "trial.json")
    unit = _read_json(folder / "unit.json")
    if saved is None or rec is None or unit is None:
        raise UserError(f"{folder}: not a finished trial (spec.json, trial.json or unit.json is missing); "
                        "remove the folder to run that trial again")
    try:
        before = TrialSpec.from_json(saved["spec"])
    except (KeyError, TypeError) as exc:
        raise UserError(f"{folder / 'spec.json'}: damaged ({exc}); remove its folder to run that trial again") \
            from None
    diff = _difference(saved.get("identity") or {}, ident)
    if diff is None:  # the record itself says the same (seed, robots, minutes, strategy, firmware)
        for key, value in (("seed", ident["seed"]), ("robots", ident["robots"]), ("minutes", ident["minutes"]),
                           ("strategy", ident["strategy"]), ("firmware", ident["firmware"])):
            if rec.get(key) != value:
                diff = f"{key} {rec.get(key)} in its trial.json, not {value}"
                break
    if diff is not None:
        raise UserError(f"{folder}: a finished trial run with {diff}: give the same options to resume the "
                        "batch, or another --out")
    return row(before, rec, unit, resumed=True)


def row(spec: TrialSpec, rec: dict | None, unit: dict, resumed: bool = False) -> dict:
    """One row of the table: the trial's conditions, what it collected, the prediction, its cost."""
    rec = rec or {}
    pred = rec.get("sim_prediction") or {}
    on_plan = rec.get("sim_prediction_on_plan") or {}
    profile = rec.get("robot_profile") or {}
    return {
        "trial": spec.folder, "seed": spec.seed, "strategy": rec.get("strategy") or unit.get("strategy"),
        "robot_profile": profile.get("name") or unit.get("robot_profile"), "robots": spec.robots,
        "distribution": rec.get("distribution") or (None if spec.plan else spec.distribution or "clustered"),
        "plan": spec.plan, "minutes": float(spec.minutes), "speed": "max" if spec.speed is None else spec.speed,
        "firmware": spec.firmware, "faults": " ".join(spec.faults), "collected": rec.get("collected"),
        "prediction_mean": pred.get("mean"), "prediction_sd": pred.get("sd"), "prediction_runs": pred.get("runs"),
        "ratio": rec.get("ratio"), "prediction_on_plan_mean": on_plan.get("mean"),
        "prediction_on_plan_sd": on_plan.get("sd"), "ratio_on_plan": rec.get("ratio_on_plan"),
        "lost": sum((rec.get("lost") or {}).values()) if rec else None,
        "wall_s": unit.get("wall_s"), "trial_wall_s": rec.get("wall_seconds"), "status": unit.get("status"),
        "resumed": resumed, "error": unit.get("error"),
    }


def write_table(out: Path, rows: list[dict]) -> list[Path]:
    """trials.csv always; trials.parquet too when pyarrow is installed. Both written atomically."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows({k: ("" if r.get(k) is None else r[k]) for k in COLUMNS} for r in rows)
    write_text_atomic(out / TABLE, buf.getvalue())
    written = [out / TABLE]
    try:  # heavy: pyarrow, optional (the parquet table is written where it is installed)
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return written
    columns = {k: [r.get(k) for r in rows] for k in COLUMNS}
    # one type per column: the speed is 'max' or a number, so text; the rest as read
    columns["speed"] = [str(v) for v in columns["speed"]]
    sink = pa.BufferOutputStream()
    pq.write_table(pa.table(columns), sink)
    write_bytes_atomic(out / "trials.parquet", sink.getvalue().to_pybytes())
    return written + [out / "trials.parquet"]


def as_frame(rows: list[dict]):
    """The rows as a pandas DataFrame, the table's columns in order."""
    import pandas as pd  # heavy: pandas, optional, for a DataFrame

    return pd.DataFrame(rows, columns=list(COLUMNS))


# ----------------------------------------------------------------------------- one unit: a trial

_RUNNING: set = set()  # the trial processes this process started (Popen, zygote.ForkedTrial), to stop on Ctrl-C
_RUNNING_LOCK = threading.Lock()
_STOPPING = threading.Event()  # set by an interrupted batch: no unit of it starts a trial after that


def run_unit(spec_json: dict, ident: dict, out: str) -> dict:
    """Runs one trial in its own process, in OUT/.partial/NAME, then renames it to OUT/NAME; the
    row. Runs on a worker (a local thread or a Dask worker), so OUT must be a path it sees."""
    spec = TrialSpec.from_json(spec_json)
    out_dir = Path(out)
    final = out_dir / spec.folder
    partial = out_dir / PARTIAL / spec.folder
    partial.parent.mkdir(parents=True, exist_ok=True)
    # The lock lives as long as the trial's process (it inherits the descriptor): a trial left
    # running by a killed batch is waited for before its folder is cleared.
    lock = os.open(out_dir / PARTIAL / f"{spec.folder}.lock", os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if final.exists():
            raise RuntimeError(f"{final} appeared while the batch ran")
        if partial.exists():
            shutil.rmtree(partial)  # an unfinished earlier attempt: started afresh
        partial.mkdir()
        write_json_atomic(partial / "spec.json", {"spec": spec.to_json(), "identity": ident})
        env = dict(os.environ)
        root = str(Path(__file__).resolve().parents[2])  # this checkout's code, wherever the worker starts
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        env["CI"] = "true"  # no progress bar inside a trial: the batch has its own
        t0 = time.monotonic()
        forks = zygote.shared(env)  # forked from a process that has the trial's code imported, if it can be
        with (partial / "console.log").open("wb") as log:
            with _RUNNING_LOCK:
                if _STOPPING.is_set():
                    raise RuntimeError("the batch was interrupted")
                proc = None
                if forks is not None:
                    try:
                        proc = forks.start(partial, log.fileno(), lock, env)
                    except zygote.ZygoteError as exc:
                        log.write(f"note: {exc}; the trial's process starts afresh\n".encode())
                        log.flush()
                if proc is None:
                    proc = subprocess.Popen([sys.executable, "-m", "host.field.batch", str(partial)],
                                            stdin=subprocess.PIPE, stdout=log, stderr=subprocess.STDOUT, env=env,
                                            cwd=str(partial), pass_fds=(lock,))
                _RUNNING.add(proc)
            try:
                code = proc.wait()
            finally:
                with _RUNNING_LOCK:
                    _RUNNING.discard(proc)
                if proc.stdin is not None:
                    proc.stdin.close()
        wall = round(time.monotonic() - t0, 2)
        rec = None
        if code == 0:
            try:
                rec = json.loads((partial / "trial.json").read_text())
            except (OSError, ValueError):
                rec = None
        unit = {"wall_s": wall, "returncode": code, "host": socket.gethostname(),
                "strategy": ident.get("strategy"), "robot_profile": ident.get("robot_profile")}
        if rec is None:
            how = f"ended by signal {-code}" if code < 0 else f"ended with status {code}"
            last = _last_line(partial / "console.log") if code in (1, 2) else None
            unit.update(status="failed", error=last or f"the trial's process {how} (its console.log: {partial})")
            write_json_atomic(partial / "unit.json", unit)
            return row(spec, None, unit)
        unit.update(status="ok" if rec.get("complete", True) else "incomplete", error=None)
        write_json_atomic(partial / "unit.json", unit)
        _fsync_tree(partial)  # what the name promises survives a power cut too
        os.rename(partial, final)  # the trial is finished exactly when its folder has its name
        _fsync(out_dir)
        return row(spec, rec, unit)
    finally:
        os.close(lock)


def _last_line(path: Path) -> str | None:
    try:
        lines = [ln.strip() for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return None
    return lines[-1][:300] if lines else None


def _watch_stdin() -> None:
    """Ends this process when its batch has gone (its stdin, a pipe from the unit, closes)."""
    def watch():
        # os.read on the descriptor, not sys.stdin: a daemon thread blocked inside a buffered
        # reader would hold its lock when the interpreter shuts down, which is a fatal error
        fd = sys.stdin.fileno()
        try:
            while os.read(fd, 1 << 16):
                pass
        except OSError:
            pass
        os._exit(CHILD_GONE)

    threading.Thread(target=watch, name="batch-watch", daemon=True).start()


def _child(partial: Path) -> int:
    """A trial's process: the spec in partial/spec.json, the trial written to partial."""
    from .trial import Trial  # heavy: the trial runs the simulator (numba), httpx, the serial link

    _watch_stdin()
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    spec = TrialSpec.from_json(json.loads((partial / "spec.json").read_text())["spec"])
    try:
        rec = Trial(spec.options(partial)).run()
    except UserError as exc:
        print(f"error: {exc}", flush=True)
        return 2
    print(f"{rec['collected']} tags collected by {rec['robots']} robots in {rec['minutes']:g} min", flush=True)
    return 0


# ----------------------------------------------------------------------------- the batch

def check_specs(specs: list[TrialSpec]) -> tuple[list[TrialSpec], list[dict]]:
    """Every spec checked (one line for the first problem), files made absolute, identities taken."""
    if not specs:
        raise UserError("a batch needs at least one trial")
    if len(specs) > MAX_TRIALS:
        raise UserError(f"{len(specs)} trials: a batch takes at most {MAX_TRIALS}")
    names: set[str] = set()
    resolved, identities = [], []
    cache: dict = {}
    for spec in specs:
        if not isinstance(spec, TrialSpec):
            raise UserError(f"a batch's trials are TrialSpec, not {type(spec).__name__}")
        spec.check_types()
        if not NAME_RE.fullmatch(spec.folder):
            raise UserError(f"trial name {spec.folder[:60]!r}: letters, digits, '.', '_' and '-', not first '.'")
        if spec.folder in names:
            raise UserError(f"two trials of the batch are named {spec.folder}")
        names.add(spec.folder)
        if not (isinstance(spec.seed, int) and 0 <= spec.seed <= MAX_SEED):
            raise UserError(f"{spec.folder}: the seed must be 0…{MAX_SEED}")
        r = spec.resolved()
        key = replace(r, seed=0, name=None)  # files are read once per distinct spec
        if key not in cache:
            cache[key] = identity(r)
        identities.append({**cache[key], "seed": r.seed})
        resolved.append(r)
    return resolved, identities


def run_batch(specs: list[TrialSpec], out: Path, executor=None, progress=None, uniform: bool = False,
              on_row=None) -> list[dict]:
    """Runs every trial of `specs` not finished in `out` yet, each as a unit on `executor`
    (sim.executors.open_executor's; None: one after another, here), and writes the table
    OUT/trials.csv. Returns the rows, in the order of `specs` (as_frame(rows): a DataFrame).
    progress(k): k more trials are finished (those finished before count at once). uniform:
    the trials differ only by their seed (the command line's batch), and a re-run must give the
    same conditions even for trials not run yet; otherwise a mixed batch, checked trial by trial.
    on_row(row): called as each trial ends."""
    specs, identities = check_specs(specs)
    _STOPPING.clear()
    conditions = None
    if uniform:
        common = [{k: v for k, v in ident.items() if k != "seed"} for ident in identities]
        if any(c != common[0] for c in common):
            raise UserError("uniform=True: the trials differ by more than their seed")
        conditions = common[0]
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UserError(f"{out} exists and is not a folder")
    if out.is_dir() and not (out / "batch.json").exists() and any(p.name != ".batch.lock" for p in out.iterdir()):
        raise UserError(f"{out}: not a batch's folder (it holds other files and no batch.json); choose another --out")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"--out {out}: cannot make the folder ({exc.strerror or exc})") from None
    with _batch_lock(out):
        _check_folder(out, conditions)
        rows: dict[str, dict] = {}
        for spec, ident in zip(specs, identities):
            got = finished(out, spec, ident)
            if got is not None:
                rows[spec.folder] = got
        if progress and rows:
            progress(len(rows))
        pending = [(s, i) for s, i in zip(specs, identities) if s.folder not in rows]

        def done(r: dict) -> None:
            rows[r["trial"]] = r
            write_table(out, [rows[s.folder] for s in specs if s.folder in rows])
            if progress:
                progress(1)
            if on_row:
                on_row(r)

        if executor is None:
            for spec, ident in pending:
                done(run_unit(spec.to_json(), ident, str(out)))
        else:
            futures = {executor.submit(run_unit, spec.to_json(), ident, str(out)): spec for spec, ident in pending}
            try:
                for fut in as_completed(futures):
                    done(fut.result())
            except BaseException:
                for fut in futures:
                    fut.cancel()
                _stop_running()
                raise
        table = [rows[s.folder] for s in specs]
        write_table(out, table)
        for s in specs:  # a finished trial's lock is no longer needed (no process of it can be left)
            if rows[s.folder]["status"] != "failed":
                (out / PARTIAL / f"{s.folder}.lock").unlink(missing_ok=True)
        with contextlib.suppress(OSError):
            (out / PARTIAL).rmdir()  # only if empty
    return table


def _stop_running() -> None:
    """Ends the trial processes started here (an interrupted batch: their folders stay partial)."""
    with _RUNNING_LOCK:
        _STOPPING.set()
        procs = list(_RUNNING)
    for p in procs:
        with contextlib.suppress(OSError):
            p.kill()


def summary(rows: list[dict]) -> str:
    earlier = sum(r["resumed"] for r in rows)
    failed = [r for r in rows if r["status"] == "failed"]
    incomplete = [r for r in rows if r["status"] == "incomplete"]
    words = [f"{len(rows)} trials ({earlier} finished before, {len(rows) - earlier} now)"]
    collected = [r["collected"] for r in rows if r["collected"] is not None]
    if collected:
        words.append(f"collected {min(collected)}…{max(collected)} (mean {sum(collected) / len(collected):.1f})")
    if incomplete:
        words.append(f"{len(incomplete)} incomplete (records lost): " + ", ".join(r["trial"] for r in incomplete))
    if failed:
        words.append(f"{len(failed)} failed: " + "; ".join(f"{r['trial']}: {r['error']}" for r in failed[:3])
                     + (" …" if len(failed) > 3 else ""))
    return "; ".join(words)


if __name__ == "__main__":  # a trial's own process (run_unit starts it)
    if len(sys.argv) != 2:
        sys.exit("usage: python -m host.field.batch PARTIAL-FOLDER (started by a batch)")
    sys.exit(_child(Path(sys.argv[1])))
