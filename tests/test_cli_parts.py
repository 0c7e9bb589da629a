"""The `harvester` tool without the host extra: simulator commands work, host commands say
what to install instead of failing with a traceback."""

import subprocess
import sys

import pytest

BLOCK = "import sys; sys.modules['cv2'] = None; sys.modules['uvicorn'] = None; sys.modules['fastapi'] = None; "


def run_without_host_extra(*args):
    code = BLOCK + f"from sim.cli import main; sys.exit(main({list(args)!r}))"
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("args", [["tags", "read", "x.png"], ["robot", "--virtual"], ["link", "--port", "P", "INFO"]])
def test_host_commands_name_the_missing_extra(args):
    p = run_without_host_extra(*args)
    assert p.returncode == 2
    assert "host extra" in p.stderr and "Traceback" not in p.stderr


def test_simulator_commands_still_work(tmp_path):
    p = run_without_host_extra("--help")
    assert p.returncode == 0 and "evolve" in p.stdout
    bad = run_without_host_extra("evaluate", str(tmp_path / "missing.json"))
    assert bad.returncode == 2 and "no such file" in bad.stderr
