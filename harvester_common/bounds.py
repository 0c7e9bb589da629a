"""The command line's one validation layer: the documented range of every count, size and seed.

`harvester` checks every numeric option against BOUNDS (by the option's name) once argparse has
read it and before the command runs, so a value out of range is one line and exit status 2
before any file is written. The bounds are outer ones, set by what 24 GB of memory and a day of
CPU allow (the simulator runs about 50 M robot-ticks a second on one core: README, simulator
speed); a command checks tighter where its own meaning asks (a virtual trial's 64 robots).
Work that grows as a product (runs × robots × ticks, a sweep's points × runs) is bounded by
check_work. Every integer option must have a bound here (tests/cli reads the parsers and
fails on one that has none); a float option without one must still be finite.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import UserError
from .units import TICKS_PER_HOUR

MAX_SEED = 2**63 - 1  # numpy's SeedSequence takes any non-negative int; the nest stores a signed 64-bit one
MAX_ROBOTS = 10_000  # 13 times the largest swarm studied (768); the arena holds no more than a few thousand
MAX_RUNS = 100_000  # the paper measures with 100; 1,000 times that is still under a day
MAX_TICKS = TICKS_PER_HOUR * 24 * 7  # a simulated week of ticks per run
# A day of 2 cores at 50 M robot-ticks/s, rounded down: the work of one command at most.
MAX_ROBOT_TICKS = 8 * 10**12
MAX_SWEEP_POINTS = 100_000  # a sweep's grid or sample: its points and their results are held in memory
MAX_GRID_CELLS = 4096 * 4096  # a distribution's grid: 16 M cells, the 'large' arena (250²) 268 times over
# A batch of virtual field trials: a week of 2 cores at the shortest trials (half a minute, about
# 10 s each); an hour-long trial takes a minute or more.
MAX_TRIALS = 10_000


@dataclass(frozen=True)
class Bound:
    lo: float
    hi: float
    unit: str = ""
    what: str = ""  # what a value out of range is not, for the message

    def text(self) -> str:
        return f"{_show(self.lo)}…{_show(self.hi)}" + (f" {self.unit}" if self.unit else "")


def _show(v) -> str:
    return str(v) if isinstance(v, int) else f"{v:g}"


# By the option's dest (its long name with '_' for '-'). Integers first, then floats.
BOUNDS: dict[str, Bound] = {
    "seed": Bound(0, MAX_SEED),
    "robots": Bound(1, MAX_ROBOTS),
    "runs": Bound(1, MAX_RUNS),
    "prediction_runs": Bound(1, 10_000),
    "ticks": Bound(1, MAX_TICKS),
    "population": Bound(2, 100_000),
    "generations": Bound(1, 1_000_000),
    "evaluations": Bound(1, 10_000),
    "tournament_size": Bound(1, 100_000),
    "elitism": Bound(0, 100_000),
    "repeats": Bound(1, 10_000),
    "repeat": Bound(1, MAX_TRIALS, "trials"),
    "trials": Bound(1, MAX_TRIALS, "trials"),  # experiment field-tolerance: per distribution and strategy
    "reference_size": Bound(1, MAX_ROBOTS),
    "workers": Bound(1, 1024),
    "dask_local": Bound(1, 1024),
    "sample": Bound(1, MAX_SWEEP_POINTS),
    "frames": Bound(2, 1000),
    "trips": Bound(1, 1_000_000),
    "calibration_rounds": Bound(1, 10_000),
    "port": Bound(0, 65535, what="a TCP port"),
    "foxglove": Bound(1, 65535, what="a TCP port"),
    "max_body": Bound(1024, 2**31 - 1, "bytes"),
    "max_connections": Bound(16, 1_000_000),
    "threshold": Bound(0, 255, "grey levels"),
    "baud": Bound(300, 4_000_000),
    # floats (the GA's rates and the error model's probabilities are checked where they are read,
    # naming the setting: here they need only be finite)
    "minutes": Bound(0.0, 24 * 60.0, "minutes"),
    "hold_seconds": Bound(0.0, 600.0, "s"),
    "speed": Bound(1e-6, 1e9),
    "radius_cm": Bound(0.0, 10_000.0, "cm"),
    "clear_cm": Bound(0.1, 500.0, "cm"),
    # the simulator's fence: from a cell and a half (every neighbour of the nest inside) to far
    # beyond the large arena's corners (15,000 cm), where it changes nothing
    "fence_cm": Bound(12.0, 1_000_000.0, "cm"),
    "size_mm": Bound(1.0, 1000.0, "mm"),
    "hfov": Bound(1.0, 179.0, "°"),
    "bearing": Bound(-360.0, 360.0, "°"),
    "timeout": Bound(0.001, 3600.0, "s"),
    "motion_timeout": Bound(0.001, 86400.0, "s"),
    "request_timeout": Bound(0.1, 3600.0, "s"),
    "robot_radius_cm": Bound(0.1, 1000.0, "cm"),
    "down_offset_cm": Bound(0.1, 1000.0, "cm"),
    "down_px_per_cm": Bound(0.1, 10_000.0),
    "rate_pheromone_decay": Bound(0.0, 1000.0),
    "tick_seconds": Bound(0.001, 3600.0, "s"),
    "arena": Bound(0.001, 2000.0, "m"),
}


def option_name(dest: str) -> str:
    return "--" + dest.replace("_", "-")


def check_value(dest: str, value) -> None:
    """One option's value (a list's values each) against its bound; finite if a float."""
    if isinstance(value, (list, tuple)):
        for v in value:
            check_value(dest, v)
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return
    name = option_name(dest)
    if isinstance(value, float) and not math.isfinite(value):
        raise UserError(f"{name} must be a finite number, got {value}")
    bound = BOUNDS.get(dest)
    if bound is not None and not bound.lo <= value <= bound.hi:
        why = f" (not {bound.what})" if bound.what else ""
        unit = f" {bound.unit}" if bound.unit else ""
        raise UserError(f"{name} {_show(value)} is out of range{why}: at least {_show(bound.lo)} and at most "
                        f"{_show(bound.hi)}{unit}")


def check_args(args) -> None:
    """Every numeric option of a parsed command line (argparse's Namespace)."""
    for dest, value in sorted(vars(args).items()):
        if dest != "func":
            check_value(dest, value)


def check_text(argv: list[str]) -> None:
    """Arguments are text: a name that is not valid UTF-8 (bytes the shell passed through) cannot
    be printed in a message or stored in a record, so it is refused before anything runs."""
    for arg in argv:
        try:
            arg.encode("utf-8")
        except UnicodeEncodeError:
            raise UserError(f"the argument {arg.encode('utf-8', 'surrogateescape')[:60]!r} is not valid "
                            "UTF-8 text") from None


def check_work(what: str, robot_ticks: float) -> None:
    """A command's whole simulation (runs × robots × ticks, summed over what it compares)."""
    if robot_ticks > MAX_ROBOT_TICKS:
        raise UserError(f"{what} is {robot_ticks:.3g} robot-ticks of simulation, more than a day of this machine "
                        f"allows ({MAX_ROBOT_TICKS:.0e}): ask for fewer runs, robots or ticks")


def check_port_free(port: int, host: str = "127.0.0.1", option: str = "--port", host_option: str = "--host") -> None:
    """A TCP port a command will listen on must be free: refused in one line before anything is
    written (a server that cannot bind fails later, after its database or folder is made)."""
    import socket

    if not port:
        return  # 0: any free port
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except (socket.gaierror, UnicodeError) as exc:
        raise UserError(f"{host_option} {host!r}: not an address to listen on ({exc})") from None
    family, kind, proto, _, address = infos[0]
    with socket.socket(family, kind, proto) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server does: a TIME_WAIT port is free
        try:
            s.bind(address)
        except OSError as exc:
            raise UserError(f"{option} {port}: cannot listen on {host}:{port} ({exc.strerror or exc})") from None
