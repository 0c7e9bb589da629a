"""Every simulator command end to end, and every kind of bad input it must refuse cleanly."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from PIL import Image

from harvester_common.params import PARAMETERS, as_vector, parameter_hash
from in_process import harvester_here
from sim.header import header_hash


def harvester(*args, cwd=None, check=True):
    """`harvester ARGS` in this process (tests/in_process.py): the same main, status and output."""
    return harvester_here(*args, cwd=cwd, check=check)


def harvester_process(*args, cwd=None, check=True):
    """`python -m sim.cli ARGS` in an interpreter of its own: the entry point itself, and Dask's
    local cluster (worker processes of its own)."""
    proc = subprocess.run([sys.executable, "-m", "sim.cli", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd, timeout=600, env={**__import__("os").environ, "CI": "true"})
    if check and proc.returncode != 0:
        raise AssertionError(f"harvester {' '.join(map(str, args))} failed:\n{proc.stdout}\n{proc.stderr}")
    return proc


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "run"
    harvester("evolve", "--distribution", "powerlaw", "--robots", "4", "--population", "10",
              "--generations", "3", "--evaluations", "2", "--seed", "3", "--workers", "2", "--out", out)
    return out


def test_evolve_writes_the_run(run_dir):
    for name in ("config.json", "checkpoint.json", "generations.csv", "strategy.json", "cpfa_params.h"):
        assert (run_dir / name).is_file(), name
    s = json.loads((run_dir / "strategy.json").read_text())
    assert set(s["parameters"]) == {p.name for p in PARAMETERS}
    assert s["conditions"]["robots"] == 4 and s["seed"] == 3
    assert s["hash"] == parameter_hash(as_vector(s["parameters"]))
    assert "harvester_version" in s


def test_evolve_resume_of_a_finished_run_changes_nothing(run_dir):
    before = (run_dir / "strategy.json").read_text()
    harvester("evolve", "--out", run_dir, "--resume")
    assert (run_dir / "strategy.json").read_text() == before


@pytest.mark.slow
def test_evaluate_prints_mean_and_sd_and_writes_csv(run_dir, tmp_path):
    p = harvester("evaluate", run_dir / "strategy.json", "--distribution", "powerlaw", "--robots", "4",
                  "--error", "iant", "--runs", "5", "--seed", "2", "--csv", tmp_path / "runs.csv")
    assert "mean" in p.stdout and "sd" in p.stdout
    rows = (tmp_path / "runs.csv").read_text().strip().splitlines()
    assert rows[0].startswith("run,collected") and len(rows) == 6
    again = harvester("evaluate", run_dir / "strategy.json", "--distribution", "powerlaw", "--robots", "4",
                      "--runs", "5", "--seed", "2")
    assert again.stdout == p.stdout


def test_header_compiles_and_d_overrides(run_dir, tmp_path):
    out = tmp_path / "cpfa_params.h"
    harvester("header", run_dir / "strategy.json", "-o", out)
    text = out.read_text()
    assert text.count("#ifndef CPFA_") == 7
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler to check the header with")
    src = tmp_path / "use.c"
    src.write_text('#include "cpfa_params.h"\n#include "cpfa_params.h"\n#include <stdio.h>\n'
                   'int main(void){printf("%.6f %s %d\\n", (double)CPFA_RATE_PHEROMONE_DECAY, '
                   'CPFA_PARAMS_HASH, CPFA_EVOLVED_ROBOTS); return 0;}\n')
    for extra, expect in [([], None), (["-DCPFA_RATE_PHEROMONE_DECAY=0.5f"], "0.500000")]:
        exe = tmp_path / "use"
        subprocess.run([cc, "-Wall", "-Werror", "-I", str(tmp_path), *extra, str(src), "-o", str(exe)], check=True)
        printed = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split()
        s = json.loads((run_dir / "strategy.json").read_text())
        # the header's hash covers every value it carries; strategy.json's, the 7 parameters
        assert printed[1] == header_hash(as_vector(s["parameters"]), s["conditions"], s["fitness"], s["seed"])
        assert printed[1] != s["hash"] and printed[2] == "4"
        if expect:
            assert printed[0] == expect
        else:
            assert abs(float(printed[0]) - s["parameters"]["rate_pheromone_decay"]) < 1e-6


@pytest.mark.slow
def test_plot_and_render(run_dir, tmp_path):
    harvester("plot", run_dir, "-o", tmp_path / "fit.png")
    harvester("render", run_dir / "strategy.json", "--distribution", "powerlaw", "--seed", "2",
              "-o", tmp_path / "hour.png", "--gif", tmp_path / "hour.gif", "--frames", "4")
    assert Image.open(tmp_path / "fit.png").size[0] > 300
    assert Image.open(tmp_path / "hour.png").size[0] > 300
    gif = Image.open(tmp_path / "hour.gif")
    assert gif.n_frames == 4


def test_information_off_option(run_dir):
    p = harvester("evaluate", run_dir / "strategy.json", "--information", "off", "--runs", "2")
    assert "information off" in p.stdout


BAD = [
    (["evolve", "--out", "{tmp}/r", "--population", "1"], "population"),
    (["evolve", "--out", "{tmp}/r", "--distribution", "spiral"], "unknown distribution"),
    (["evolve", "--out", "{tmp}/r", "--error", "fuzzy"], "unknown error model"),
    (["evolve", "--out", "{tmp}/r", "--robots", "0"], "robots"),
    (["evolve", "--out", "{tmp}/r", "--mutation-rate", "2"], "mutation_rate"),
    (["evolve", "--out", "{tmp}/r", "--workers", "0", "--generations", "1"], "workers"),
    (["evolve", "--out", "{tmp}/full"], "not empty"),
    (["evolve", "--out", "{tmp}/none", "--resume"], "nothing to resume"),
    (["evolve", "--out", "{tmp}/r", "--dask-scheduler", "tcp://127.0.0.1:9", "--generations", "1"],
     "cannot reach the Dask scheduler at tcp://127.0.0.1:9 within 1 s"),  # HARVESTER_DASK_TIMEOUT below
    (["evolve", "--out", "{tmp}/r", "--distribution", "{tmp}/bad.toml"], "piles"),
    (["evaluate", "{tmp}/missing.json"], "no such file"),
    (["evaluate", "{tmp}/notjson.json"], "not valid JSON"),
    (["evaluate", "{tmp}/badparams.json"], "rate_pheromone_decay"),
    (["evaluate", "{tmp}/good.json", "--runs", "0"], "runs"),
    (["evaluate", "{tmp}/good.json", "--neighbour-detection", "1.5"], "neighbour detection"),
    (["header", "{tmp}/badparams.json", "-o", "{tmp}/x.h"], "rate_pheromone_decay"),
    (["plot", "{tmp}/none", "-o", "{tmp}/x.png"], "generations.csv"),
    (["render", "{tmp}/good.json", "-o", "{tmp}/x.png", "--frames", "1", "--gif", "{tmp}/x.gif"], "frames"),
]


@pytest.mark.parametrize("args,message", BAD, ids=[f"{a[0]}-{m}" for a, m in BAD])
def test_bad_input_gets_a_clear_error(tmp_path, monkeypatch, args, message):
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "precious.txt").write_text("keep")
    (tmp_path / "bad.toml").write_text("grid = [50, 50]\npiles = []\n")
    (tmp_path / "notjson.json").write_text("{parameters")
    good = {p.name: 0.1 for p in PARAMETERS}
    (tmp_path / "good.json").write_text(json.dumps({"parameters": good}))
    (tmp_path / "badparams.json").write_text(json.dumps({"parameters": {**good, "rate_pheromone_decay": -1}}))
    # in this process (tests/in_process.py); a closed port is retried until the connect timeout:
    # 1 s here, not the default 10
    monkeypatch.setenv("HARVESTER_DASK_TIMEOUT", "1")
    proc = harvester_here(*[a.format(tmp=tmp_path) for a in args])
    assert proc.returncode == 2, proc.stderr
    assert message in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr
    assert (tmp_path / "full" / "precious.txt").read_text() == "keep"


@pytest.mark.parametrize("value", ["0", "nan", "inf", "ten", "601"])
def test_a_dask_timeout_setting_out_of_range_is_a_one_line_error(tmp_path, monkeypatch, capsys, value):
    from sim.cli import main

    monkeypatch.setenv("HARVESTER_DASK_TIMEOUT", value)
    code = main(["evolve", "--out", str(tmp_path / "r"), "--dask-scheduler", "tcp://127.0.0.1:9",
                 "--generations", "1"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err, err
    assert f"HARVESTER_DASK_TIMEOUT='{value}' is not a number of seconds from 0.1 to 600" in err
    assert not (tmp_path / "r").exists()


def test_unknown_command_and_no_command():
    assert harvester_process("frobnicate", check=False).returncode == 2
    assert harvester_process(check=False).returncode == 2


@pytest.mark.slow
def test_evolve_on_dask_local_equals_local_threads(tmp_path):
    common = ["--distribution", "random", "--population", "6", "--generations", "2", "--evaluations", "2",
              "--seed", "9"]
    harvester_process("evolve", *common, "--dask-local", "2", "--out", tmp_path / "dask")
    harvester("evolve", *common, "--workers", "1", "--out", tmp_path / "local")
    for name in ("generations.csv", "strategy.json", "cpfa_params.h"):
        assert (tmp_path / "dask" / name).read_text() == (tmp_path / "local" / name).read_text()


def test_resume_refuses_contradicting_settings(run_dir):
    p = harvester_here("evolve", "--out", run_dir, "--resume", "--population", "50")
    assert p.returncode == 2 and "differs from the run's" in p.stderr


@pytest.mark.parametrize("option, value, have", [
    (["--turn", "wrap"], "wrap", "'clip'"),
    (["--neighbour-detection", "0.55"], "0.55", "0.43"),
    (["--layouts", "per-swarm"], "per-swarm", "'shared'"),
    (["--no-probability-cap"], "True", "False"),
    (["--no-pheromones"], "True", "False"),
    (["--fidelity-draw-without-find"], "True", "False"),
])
def test_resume_refuses_a_world_setting_that_contradicts_the_run(run_dir, option, value, have):
    before = {p.name: p.read_bytes() for p in run_dir.iterdir() if p.is_file()}
    p = harvester_here("evolve", "--out", run_dir, "--resume", *option)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    # the message names the option, its value and the run's own
    assert f"{option[0]} {value} differs from the run's {have}" in p.stderr
    assert {p.name: p.read_bytes() for p in run_dir.iterdir() if p.is_file()} == before


def test_resume_accepts_the_run_own_turn(run_dir):
    p = harvester("evolve", "--out", run_dir, "--resume", "--turn", "clip", "--neighbour-detection", "0.43")
    assert "best fitness" in p.stdout


def test_resume_takes_the_runs_own_error_file_and_refuses_another(tmp_path):
    model = tmp_path / "robot.toml"
    model.write_text((Path(__file__).resolve().parents[2] / "results" / "calibration" / "robot.toml").read_text())
    out = tmp_path / "run"
    common = ["--population", "4", "--evaluations", "1", "--seed", "3"]
    harvester("evolve", *common, "--generations", "1", "--error", model, "--out", out)
    # the same file: the run's own model (the record names the model, its file and its SHA-256)
    p = harvester("evolve", "--out", out, "--resume", "--error", model)
    assert "best fitness" in p.stdout
    other = tmp_path / "other.toml"
    other.write_text(model.read_text().replace("0.", "0.0", 1))  # another model, the same name
    p = harvester_here("evolve", "--out", out, "--resume", "--error", other)
    assert p.returncode == 2 and f"--error {other} differs from the run's 'robot'" in p.stderr
