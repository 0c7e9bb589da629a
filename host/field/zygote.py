"""A process that has imported a trial's code once and forks each of a batch's trial processes.

A batch runs every trial in a process of its own (host.field.batch). Started afresh, such a process
spends about 2.5 s of CPU importing what a trial needs (numpy, numba, OpenCV, FastAPI, uvicorn,
matplotlib, scipy) before its trial begins; forked from this one, it has them already. In every
other way it is the process a fresh start gives: its stdin a pipe from its unit (it ends when the
pipe closes: host.field.batch._watch_stdin), its output to its console.log, the batch's lock on its
folder inherited, its working folder its trial's, its exit status its own, and the unit kills it by
its pid.

The zygote only imports: it holds no thread of its own when it forks, so each trial's process
starts single-threaded, as a fresh one does. It ends when the process that started it does (their
socket closes); a trial it forked goes on until its own unit's pipe closes.

The two ends talk over a SOCK_SEQPACKET socket pair, a message a JSON list, the three descriptors
of a start request passed with it (SCM_RIGHTS):
    → ["start", TOKEN, PARTIAL-FOLDER] + (stdin, console.log, lock)
    ← ["ready"] once, ["started", TOKEN, PID], ["ended", PID, EXIT-CODE] (negative: its signal)
"""

from __future__ import annotations

import atexit
import importlib
import json
import os
import re
import select
import signal
import socket
import subprocess
import sys
import threading
import time
import traceback
from concurrent.futures import Future
from pathlib import Path

# what a trial's process imports before its trial (host.field.batch._child and the trial's own
# deferred imports); each is imported here once, not in every trial's process
PRELOAD = ("host.field.trial", "host.field.report", "host.nest.app", "uvicorn", "matplotlib.pyplot",
           "scipy.optimize", "scipy.special", "cv2", "zxingcpp")
READY_TIMEOUT_S = 120.0
MAX_MESSAGE = 1 << 18  # a start request carries the trial process's environment
# Variables read while the preloaded modules are imported (the interpreter's, numba's, OpenMP's and
# BLAS's, matplotlib's, OpenCV's, the locale and the paths): trial processes that differ in one of
# these get a zygote of their own; any other variable is set in the forked process itself.
IMPORT_ENV = re.compile(r"(PYTHON|NUMBA_|OMP_|OPENBLAS_|MKL_|NUMEXPR_|MPL|OPENCV_|LD_|XDG_|LANG|LC_)"
                        r"|(PATH|HOME|TMPDIR)$")


class ZygoteError(RuntimeError):
    """The zygote could not start a trial's process (the batch starts one afresh instead)."""


class ForkedTrial:
    """A trial's process forked by the zygote, as the unit uses a subprocess.Popen: wait(), kill(),
    and stdin, the write end of its pipe (closed once it has ended)."""

    def __init__(self, pid: int, stdin, ended: Future):
        self.pid, self.stdin, self._ended = pid, stdin, ended
        self.returncode: int | None = None

    def wait(self) -> int:
        try:
            self.returncode = self._ended.result()
        except ZygoteError:
            # the zygote was killed under its trial: the status is lost; wait for the process to go
            while _alive(self.pid):
                time.sleep(0.2)
            self.returncode = 1
        return self.returncode

    def kill(self) -> None:
        # not once the zygote has reaped it (the pid may be another's by then); but with the zygote
        # gone, nothing reaps it, and the pid stays its own until it is waited for
        if not self._ended.done() or self._ended.exception() is not None:
            try:
                os.kill(self.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # another user's process has the pid: it exists
    return True


class Zygote:
    """The batch's end: starts the zygote (with env, the trial processes' environment) and forks
    trial processes from it, from any thread."""

    def __init__(self, env: dict[str, str]):
        self.env = dict(env)
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        try:
            self.proc = subprocess.Popen([sys.executable, "-m", "host.field.zygote", str(theirs.fileno())],
                                         pass_fds=(theirs.fileno(),), env=env, stdin=subprocess.DEVNULL,
                                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        finally:
            theirs.close()
        self.sock = ours
        self._lock = threading.Lock()
        self._token = 0
        self._starts: dict[int, Future] = {}
        self._ends: dict[int, Future] = {}
        self._ready = Future()
        self.dead = False  # set once the zygote has gone (its socket closed)
        self._reader = threading.Thread(target=self._read, name="zygote-reader", daemon=True)
        self._reader.start()
        try:
            self._ready.result(timeout=READY_TIMEOUT_S)
        except BaseException:
            self.close()
            raise ZygoteError("the trial zygote did not start") from None

    def _read(self) -> None:
        try:
            while True:
                data = self.sock.recv(MAX_MESSAGE)
                if not data:
                    break
                msg = json.loads(data)
                with self._lock:
                    if msg[0] == "ready":
                        self._ready.set_result(True)
                    elif msg[0] == "started":  # (a pid's "ended" always comes after its "started")
                        ended = self._ends[msg[2]] = Future()
                        self._starts.pop(msg[1]).set_result((msg[2], ended))
                    elif msg[0] == "ended":  # the pid is free again: a later child may have it
                        self._ends.pop(msg[1]).set_result(msg[2])
        except (OSError, ValueError, KeyError, IndexError):
            pass
        # the zygote is gone: what waits for it learns so
        with self._lock:
            gone = ZygoteError("the trial zygote ended")
            for f in [self._ready, *self._starts.values(), *self._ends.values()]:
                if not f.done():
                    f.set_exception(gone)
            self._starts.clear()
            self.dead = True

    def start(self, partial: Path, log_fd: int, lock_fd: int, env: dict[str, str] | None = None) -> ForkedTrial:
        """Forks a trial's process for the trial in `partial`: output to log_fd, holding lock_fd, its
        environment env (by default the zygote's; it must agree with it on IMPORT_ENV's)."""
        env = dict(self.env if env is None else env)
        if import_env(env) != import_env(self.env):
            raise ZygoteError("the trial's environment differs from its zygote's where imports read it")
        r, w = os.pipe()
        try:
            with self._lock:
                if self.dead:
                    raise ZygoteError("the trial zygote ended")
                self._token += 1
                token, started = self._token, Future()
                self._starts[token] = started
                request = json.dumps(["start", token, str(partial), env]).encode()
                socket.send_fds(self.sock, [request], [r, log_fd, lock_fd])
            pid, ended = started.result(timeout=READY_TIMEOUT_S)
        except BaseException as exc:
            os.close(w)
            if isinstance(exc, (OSError, TimeoutError)):
                raise ZygoteError(f"the trial zygote did not fork ({exc})") from None
            raise
        finally:
            os.close(r)
        return ForkedTrial(pid, os.fdopen(w, "wb"), ended)

    def close(self) -> None:
        # shutdown, not only close: it wakes the reader's recv, and the zygote sees the end at once
        try:
            self.sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self.sock.close()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


def import_env(env: dict[str, str]) -> frozenset:
    """The variables of env that the preloaded imports read (IMPORT_ENV)."""
    return frozenset((k, v) for k, v in env.items() if IMPORT_ENV.match(k))


MAX_ZYGOTES = 4  # environments (as imports read them) a process keeps a zygote for
_zygotes: dict[frozenset, Zygote] = {}
_zygote_lock = threading.Lock()
_zygote_failed = False


def shared(env: dict[str, str]) -> Zygote | None:
    """This process's zygote for trial processes with the environment env (started on first use),
    or None where it cannot run (then the batch starts each trial's process afresh).
    HARVESTER_TRIAL_ZYGOTE=0 turns it off."""
    global _zygote_failed
    if os.environ.get("HARVESTER_TRIAL_ZYGOTE", "1") == "0" or not hasattr(os, "fork"):
        return None
    key = import_env(env)
    with _zygote_lock:
        z = _zygotes.get(key)
        if z is not None and z.dead:
            del _zygotes[key]
            z = None
        if z is None and not _zygote_failed and len(_zygotes) < MAX_ZYGOTES:
            try:
                z = _zygotes[key] = Zygote(env)
                # ended and waited for as this process ends, so that the trials' CPU, which the
                # zygote has waited for, counts among this process's children's (getrusage)
                atexit.register(z.close)
            except ZygoteError:
                _zygote_failed = True  # once: the batch goes on with fresh processes
        return z


# ----------------------------------------------------------------------------- the zygote's side

def _serve(sock: socket.socket) -> None:
    for name in PRELOAD:
        importlib.import_module(name)
    from host.field import batch  # heavy: a trial's code (imported already, by PRELOAD)

    sock.send(json.dumps(["ready"]).encode())
    children: set[int] = set()
    while True:
        readable, _, _ = select.select([sock], [], [], 0.05)
        if readable:
            msg, fds, _, _ = socket.recv_fds(sock, MAX_MESSAGE, 3)
            if not msg:
                break  # the batch's process is gone
            kind, token, partial, env = json.loads(msg)
            if kind != "start" or len(fds) != 3:
                for fd in fds:
                    os.close(fd)
                continue
            sys.stdout.flush(), sys.stderr.flush()
            pid = os.fork()
            if pid == 0:
                _run_trial(sock, fds, partial, env, batch._child)
            for fd in fds:
                os.close(fd)
            children.add(pid)
            sock.send(json.dumps(["started", token, pid]).encode())
        while children:
            pid, status = os.waitpid(-1, os.WNOHANG)
            if pid == 0:
                break
            children.discard(pid)
            sock.send(json.dumps(["ended", pid, os.waitstatus_to_exitcode(status)]).encode())


def _run_trial(sock: socket.socket, fds: list[int], partial: str, env: dict[str, str], child) -> None:
    """In the forked process: becomes the trial's process as a fresh start makes it, runs the trial,
    and exits with its status (never returns)."""
    code = 1
    try:
        sock.close()
        stdin_fd, log_fd, lock_fd = fds
        os.dup2(stdin_fd, 0)
        os.dup2(log_fd, 1)
        os.dup2(log_fd, 2)
        os.close(stdin_fd), os.close(log_fd)  # the lock's descriptor stays open: the lock is held while this runs
        os.chdir(partial)
        os.environ.clear()
        os.environ.update(env)
        sys.argv = ["host.field.batch", partial]
        code = child(Path(partial))
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    except BaseException:
        traceback.print_exc()
        code = 1
    finally:
        try:
            sys.stdout.flush(), sys.stderr.flush()
        finally:
            os._exit(code)


if __name__ == "__main__":
    if len(sys.argv) != 2 or not sys.argv[1].isdigit():
        sys.exit("usage: python -m host.field.zygote FD (started by a batch)")
    the_socket = socket.socket(fileno=int(sys.argv[1]))
    try:
        _serve(the_socket)
    except (BrokenPipeError, ConnectionResetError):
        pass
