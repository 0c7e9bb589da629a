"""A searching robot aligns on a tag before it reads it (paper §3.4), the fix by the beacon where it
stands after a search, and the ranger's echo checked against the beacon's size: on the virtual
robot (stand-in firmware on a pty, rendered frames, the real link and detectors)."""

import math

import numpy as np
import pytest

from host.field.physics import ErrorDownView
from host.field.profile import RobotProfile
from host.robot.beacon import BeaconDetector, virtual_calibration
from host.robot.body import ALIGN_MOVES, RobotBody, RobotGeometry
from host.robot.camera import SyntheticSource
from host.robot.localisation import Pose, ranger_blocked
from host.robot.tags import make_detector
from host.robot.virtual import World


def _body(robot, link, start_pose=Pose(0.0, 0.0, 0.0)) -> RobotBody:
    return RobotBody(link, robot.down, robot.front, make_detector("zxing"), BeaconDetector(virtual_calibration()),
                     clock=robot.clock, start_pose=start_pose)


def _moves(robot) -> int:
    return sum(1 for c in robot.firmware.log if c.startswith(("DRIVE", "MOTORS", "TURN")))


@pytest.mark.parametrize("right, ahead", [(5.5, 0.0), (0.0, 5.8), (0.0, -5.6), (-4.0, 5.5)])
def test_a_tag_at_the_edge_of_the_view_is_aligned_on_and_read(virtual_robot, right, ahead):
    """A tag cut by the frame cannot be read; the robot centres it and reads it."""
    robot, link = virtual_robot(world=World({3: (right, 12.0 + ahead, 0.0)}), scale_error=0.0, heading_bias=0.0)
    body = _body(robot, link)
    assert body.look_down() == []  # cut by the frame: not read from here
    before = _moves(robot)
    look = body.search_look()
    assert [t.tag_id for t in look.tags] == [3] and look.aligned
    assert 1 <= _moves(robot) - before <= 2 * ALIGN_MOVES
    # the robot now stands with the tag near the middle of its view
    h = math.radians(robot.body.heading)
    cx, cy = robot.body.x + 12.0 * math.sin(h), robot.body.y + 12.0 * math.cos(h)
    assert math.hypot(cx - right, cy - 12.0 - ahead) < 2.5


def test_a_tag_wholly_in_view_is_read_without_moving(virtual_robot):
    robot, link = virtual_robot(world=World({4: (1.0, 13.0, 30.0)}))
    body = _body(robot, link)
    before = _moves(robot)
    look = body.search_look()
    assert [t.tag_id for t in look.tags] == [4] and not look.aligned and _moves(robot) == before


def test_a_tag_it_cannot_read_is_aligned_on_once_then_passed_over(virtual_robot):
    robot, link = virtual_robot(world=World({5: (4.5, 15.0, 0.0)}))
    unreadable = RobotProfile(read_probability_centre=0.0, read_probability_edge=0.0)
    view = ErrorDownView(robot.world, robot.body, RobotGeometry(), np.random.default_rng(0), unreadable,
                         np.random.default_rng(1))
    robot.down = SyntheticSource(view.render, "unreadable down camera")
    body = _body(robot, link)
    look = body.search_look()
    assert look.tags == [] and look.aligned
    before = _moves(robot)
    again = body.search_look()
    assert again.tags == [] and not again.aligned and _moves(robot) == before  # passed over, not again
    body.forget_passed_over()  # a new search may try it again
    assert body.search_look().aligned


def test_an_empty_floor_gives_nothing_to_align_on(virtual_robot):
    robot, link = virtual_robot(world=World({}))
    body = _body(robot, link)
    before = _moves(robot)
    look = body.search_look()
    assert look.tags == [] and not look.aligned and _moves(robot) == before


def test_the_fix_where_it_stands_corrects_dead_reckoning_far_from_the_nest(virtual_robot):
    """A robot far out, its estimate a metre off: the fix by the beacon (the ranger's reach, then
    the beacon's size beyond it) puts it back within a few cm."""
    robot, link = virtual_robot(world=World({}))
    for true in ((0.0, -250.0), (380.0, 200.0)):
        robot.body.x, robot.body.y = true
        body = _body(robot, link, start_pose=Pose(true[0] + 80.0, true[1] - 60.0, 0.0))
        assert body.localise()
        d = math.hypot(*true)
        assert math.hypot(body.pose.x - true[0], body.pose.y - true[1]) < 0.04 * d + 3.0, (true, body.pose)
        assert body.record.fixes[-1][2] == ("ranger" if d < 300 else "beacon size")


@pytest.mark.parametrize("range_cm, vision, blocked", [
    (120.0, 130.0, False), (60.0, 130.0, True), (40.0, 48.0, False), (299.0, 600.0, True),
    (300.0, 600.0, False), (None, 100.0, False), (100.0, None, False),
])
def test_a_ranger_echo_well_short_of_the_beacons_size_is_another_robot(range_cm, vision, blocked):
    assert ranger_blocked(range_cm, vision) is blocked
