"""host.robot.rig: `harvester robot`'s rig is opened in one place and closed on the way out."""

import argparse
import logging
import os
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from harvester_common.errors import UserError
from host.robot.body import RobotGeometry
from host.robot.rig import close_quietly, open_rig


def robot_args(tmp_path: Path, **given) -> argparse.Namespace:
    values = dict(virtual=True, world="scattered", speed=50.0, beacon_calibration=None, nest=None, token=None,
                  db=tmp_path / "nest.db", outbox=None, port=None, down_camera=None, front_camera=None)
    return argparse.Namespace(**{**values, **given})


def test_a_virtual_rig_is_closed_on_the_way_out_even_after_an_error(tmp_path, capsys):
    with pytest.raises(RuntimeError, match="mid-run"):
        with open_rig(robot_args(tmp_path), np.random.default_rng(1), RobotGeometry(), None) as rig:
            port = Path(rig.port)
            assert port.exists() and rig.nest_url.startswith("http://127.0.0.1:")
            assert rig.controller_clock is not None and rig.local_nest is not None
            assert rig.outbox.parent == Path("runs/virtual")
            frame = rig.down.read()
            assert frame.ndim == 3
            raise RuntimeError("mid-run")
    assert not port.exists()  # the virtual firmware's pseudo-terminal is gone
    with sqlite3.connect(tmp_path / "nest.db") as db:  # the local nest ended its run when it stopped
        assert db.execute("SELECT stopped_at IS NOT NULL FROM runs").fetchall() == [(1,)]
    assert "watch it forage on the dashboard" in capsys.readouterr().out


def test_a_virtual_rig_with_a_nest_needs_the_robots_token_and_leaves_nothing_open(tmp_path):
    before = set(os.listdir("/proc/self/fd"))
    with pytest.raises(UserError, match="--nest needs --token"):
        with open_rig(robot_args(tmp_path, nest="http://127.0.0.1:9"), np.random.default_rng(1),
                      RobotGeometry(), None):
            pass
    assert set(os.listdir("/proc/self/fd")) <= before  # the virtual robot it had started is closed


@pytest.mark.parametrize("given, message", [
    ({}, "--down-camera and --front-camera"),
    ({"down_camera": "0", "front_camera": "1"}, "--nest URL and --token"),
])
def test_a_real_rig_names_what_it_lacks(tmp_path, given, message):
    with pytest.raises(UserError, match=message):
        with open_rig(robot_args(tmp_path, virtual=False, port="/dev/nonexistent", **given),
                      np.random.default_rng(1), RobotGeometry(), None):
            pass


def test_a_failing_close_is_logged_not_raised(caplog):
    def broken():
        raise OSError("the camera went away")

    with caplog.at_level(logging.WARNING, logger="host.robot.rig"):
        close_quietly(broken)
    assert "while closing: the camera went away" in caplog.text
