"""A batch's trial processes forked from the zygote (host.field.zygote): the same trial as a fresh
process gives, and the same process to the unit: its exit status, its pipe (closed, the trial
ends), its kill, the batch's lock held while it runs; the zygote ends with its batch; a zygote that
cannot start leaves the batch to fresh processes."""

from __future__ import annotations

import fcntl
import json
import os
import signal
import time
from pathlib import Path

import pytest

from host.field import zygote
from host.field.batch import CHILD_GONE, TrialSpec, check_specs, run_unit

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.slow


def _env() -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(ROOT), CI="true")


def _partial(tmp_path: Path, name: str, minutes: float) -> tuple[Path, int]:
    """A trial's folder as run_unit prepares it, and its lock (held)."""
    (resolved,), (ident,) = check_specs([TrialSpec(seed=3, robots=1, minutes=minutes, prediction_runs=2, name=name)])
    partial = tmp_path / name
    partial.mkdir()
    (partial / "spec.json").write_text(json.dumps({"spec": resolved.to_json(), "identity": ident}))
    lock = os.open(tmp_path / f"{name}.lock", os.O_RDWR | os.O_CREAT, 0o644)
    fcntl.flock(lock, fcntl.LOCK_EX)
    return partial, lock


def _start(z: zygote.Zygote, tmp_path: Path, name: str, minutes: float = 30) -> zygote.ForkedTrial:
    """A trial forked by z as run_unit starts one; the unit's copy of the lock closed, as it does."""
    partial, lock = _partial(tmp_path, name, minutes)
    with (partial / "console.log").open("wb") as log:
        proc = z.start(partial, log.fileno(), lock)
    os.close(lock)  # the unit's copy: the trial's process still holds the lock
    return proc


@pytest.fixture(scope="module")
def forks():
    z = zygote.Zygote(_env())
    yield z
    z.close()


def test_a_forked_trial_is_the_trial_a_fresh_process_runs(tmp_path, monkeypatch):
    (spec,), (ident,) = check_specs([TrialSpec(seed=2, robots=2, minutes=1, prediction_runs=2)])
    rows, forked = {}, {}
    for how in ("fresh", "forked"):
        monkeypatch.setenv("HARVESTER_TRIAL_ZYGOTE", "0" if how == "fresh" else "1")
        (tmp_path / how).mkdir()
        before = sum(z._token for z in zygote._zygotes.values())
        rows[how] = run_unit(spec.to_json(), ident, str(tmp_path / how))
        forked[how] = sum(z._token for z in zygote._zygotes.values()) - before
        assert rows[how]["status"] == "ok", rows[how]
    assert forked == {"fresh": 0, "forked": 1}
    a, b = (json.loads((tmp_path / how / spec.folder / "trial.json").read_text()) for how in ("fresh", "forked"))
    for key in ("collected", "collected_per_robot", "claims", "sim_prediction", "robot_constants", "lost"):
        assert a[key] == b[key], key
    logs = [(tmp_path / how / spec.folder / "console.log").read_text().splitlines()[-1] for how in ("fresh", "forked")]
    assert logs[0] == logs[1] and "tags collected by 2 robots" in logs[0]


def test_its_exit_status_its_kill_and_the_lock_it_holds(forks, tmp_path):
    proc = _start(forks, tmp_path, "long")
    other = os.open(tmp_path / "long.lock", os.O_RDWR)
    try:
        with pytest.raises(BlockingIOError):
            fcntl.flock(other, fcntl.LOCK_EX | fcntl.LOCK_NB)
        proc.kill()
        assert proc.wait() == -signal.SIGKILL
        fcntl.flock(other, fcntl.LOCK_EX | fcntl.LOCK_NB)  # released with the process
    finally:
        os.close(other)
        proc.stdin.close()


def test_a_closed_pipe_ends_the_trial_as_a_gone_batch_does(forks, tmp_path):
    proc = _start(forks, tmp_path, "gone")
    time.sleep(0.5)
    proc.stdin.close()
    assert proc.wait() == CHILD_GONE


def test_a_trial_whose_zygote_is_killed_is_waited_for_and_counts_as_failed(tmp_path):
    z = zygote.Zygote(_env())
    proc = _start(z, tmp_path, "lost")
    z.proc.kill()
    z.proc.wait()
    time.sleep(0.5)
    proc.stdin.close()  # the trial ends (its pipe), and its status, which only the zygote had, is lost
    assert proc.wait() == 1
    z.close()


def test_a_trial_that_fails_exits_as_it_would_afresh(forks, tmp_path):
    partial = tmp_path / "broken"
    partial.mkdir()  # no spec.json: the trial's process fails with a traceback
    lock = os.open(tmp_path / "broken.lock", os.O_RDWR | os.O_CREAT, 0o644)
    with (partial / "console.log").open("wb") as log:
        proc = forks.start(partial, log.fileno(), lock)
    os.close(lock)
    assert proc.wait() == 1
    proc.stdin.close()
    assert "FileNotFoundError" in (partial / "console.log").read_text()


def test_the_zygote_ends_with_its_batch_and_its_trial_goes_on_until_its_pipe_closes(tmp_path):
    z = zygote.Zygote(_env())
    proc = _start(z, tmp_path, "orphan")
    z.close()
    assert z.proc.returncode == 0
    try:
        os.kill(proc.pid, 0)  # still running, reparented
    finally:
        proc.stdin.close()
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        try:
            os.kill(proc.pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    else:
        pytest.fail("the orphaned trial did not end when its pipe closed")


def test_a_zygote_that_cannot_start_leaves_the_batch_to_fresh_processes(tmp_path, monkeypatch):
    shadow = tmp_path / "shadow" / "host"
    shadow.mkdir(parents=True)
    (shadow / "__init__.py").write_text("raise ImportError('not this project')\n")
    env = dict(os.environ, PYTHONPATH=str(shadow.parent))  # the zygote's `-m host.field.zygote` fails
    monkeypatch.chdir(tmp_path)  # (`-m` looks in the working folder first)
    with pytest.raises(zygote.ZygoteError):
        zygote.Zygote(env)
    monkeypatch.setattr(zygote, "_zygotes", {})
    monkeypatch.setattr(zygote, "_zygote_failed", False)
    assert zygote.shared(env) is None and zygote._zygote_failed
    monkeypatch.setattr(zygote, "_zygote_failed", False)
    monkeypatch.setenv("HARVESTER_TRIAL_ZYGOTE", "0")
    assert zygote.shared(_env()) is None  # turned off


def test_one_zygote_serves_environments_that_differ_where_no_import_reads(tmp_path, monkeypatch):
    monkeypatch.setattr(zygote, "_zygotes", {})
    monkeypatch.setattr(zygote, "_zygote_failed", False)
    base = _env()
    z = zygote.shared(dict(base, PYTEST_CURRENT_TEST="a (call)"))
    try:
        assert zygote.shared(dict(base, PYTEST_CURRENT_TEST="b (call)", HARVESTER_X="1")) is z
        other = zygote.shared(dict(base, PYTHONHASHSEED="7"))  # read as the interpreter starts
        assert other is not None and other is not z
        with pytest.raises(zygote.ZygoteError):
            z.start(tmp_path, 1, 2, dict(base, NUMBA_DISABLE_JIT="1"))
    finally:
        for each in zygote._zygotes.values():
            each.close()


def test_the_forked_process_takes_its_units_environment_folder_and_descriptors(tmp_path):
    (tmp_path / "log").write_bytes(b"")
    log = os.open(tmp_path / "log", os.O_WRONLY)
    r, w = os.pipe()
    lock = os.open(tmp_path / "lock", os.O_RDWR | os.O_CREAT, 0o644)

    def child(partial):  # what the trial's process would run: reports what it sees, on its fd 1
        # (os.write: under pytest, sys.stdout is pytest's capture, not the descriptor)
        os.write(1, f"env {os.environ.get('HARVESTER_ASKED')} {'HARVESTER_GONE' in os.environ}\n".encode())
        os.write(1, f"cwd {os.getcwd() == str(partial)}\n".encode())
        os.write(1, f"stdin {os.read(0, 5)}\n".encode())
        return 7

    a, b = __import__("socket").socketpair()
    os.environ["HARVESTER_GONE"] = "1"
    try:
        pid = os.fork()
        if pid == 0:
            zygote._run_trial(b, [r, log, lock], str(tmp_path), {"HARVESTER_ASKED": "yes", "PATH": os.environ["PATH"]},
                              child)
        os.write(w, b"hello")
        _, status = os.waitpid(pid, 0)
    finally:
        del os.environ["HARVESTER_GONE"]
        for fd in (r, w, log, lock):
            os.close(fd)
        a.close(), b.close()
    assert os.waitstatus_to_exitcode(status) == 7
    assert (tmp_path / "log").read_text().splitlines() == ["env yes False", "cwd True", "stdin b'hello'"]
