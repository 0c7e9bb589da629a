"""Poses, the nest fix and the fence, on cases worked out by hand."""

import math

import pytest

from host.robot.localisation import Pose, distance_to_fence, nest_fix, turn_between
from host.robot.render import BEACON_RADIUS_CM


def test_compass_frame_dead_reckoning():
    p = Pose(0.0, 0.0, 0.0).advanced(100.0)  # north
    assert (p.x, p.y) == pytest.approx((0.0, 100.0))
    p = p.turned_to(90.0).advanced(50.0)  # then east
    assert (p.x, p.y) == pytest.approx((50.0, 100.0))
    assert p.bearing_to(0.0, 0.0) == pytest.approx(math.degrees(math.atan2(-50, -100)) % 360)


@pytest.mark.parametrize("a, b, turn", [(10, 20, 10), (350, 10, 20), (10, 350, -20), (0, 180, -180), (90, 270, -180)])
def test_shortest_signed_turn(a, b, turn):
    assert turn_between(a, b) == pytest.approx(turn)


def test_fix_stands_behind_the_range_along_the_heading():
    # Facing east (90°) at the beacon, 40 cm of range: the robot is west of the nest.
    pose, source = nest_fix(90.0, 40.0, 75.0, robot_radius_cm=10.0)
    assert source == "ranger"
    assert (pose.x, pose.y) == pytest.approx((-(40.0 + BEACON_RADIUS_CM + 10.0), 0.0), abs=1e-9)
    # Beyond the ranger's 300 cm the beacon's size gives the distance.
    pose, source = nest_fix(180.0, 300.0, 420.0, robot_radius_cm=10.0)
    assert source == "beacon size" and (pose.x, pose.y) == pytest.approx((0.0, 430.0), abs=1e-9)
    assert nest_fix(0.0, 300.0, None, 10.0) is None


def test_distance_to_the_fence():
    assert distance_to_fence(Pose(0, 0, 0), 0.0, 500.0) == pytest.approx(500.0)
    assert distance_to_fence(Pose(0, 300, 0), 0.0, 500.0) == pytest.approx(200.0)
    assert distance_to_fence(Pose(0, 300, 0), 180.0, 500.0) == pytest.approx(800.0)
    assert distance_to_fence(Pose(400, 0, 0), 0.0, 500.0) == pytest.approx(300.0)
