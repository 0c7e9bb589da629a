"""The robot's body (host.robot.body.RobotBody) method by method, on the virtual robot: the
stand-in firmware on a pty driving a simulated body, rendered frames read by the real detectors,
the real link. The simulated body covers 3 % more than it reports and holds its heading 2° off
the compass (VirtualRobot's defaults), so the pose estimate drifts as a real robot's does."""

import math

import pytest

from host.robot.beacon import BeaconDetector, virtual_calibration
from host.robot.body import MAX_DRIVE_CM, SURVEY_STEPS, RobotBody, Settings
from host.robot.localisation import Pose
from host.robot.tags import make_detector
from host.robot.virtual import World


def _body(robot, link, nest=None, start_pose=Pose(0.0, 0.0, 0.0), **kw) -> RobotBody:
    return RobotBody(link, robot.down, robot.front, make_detector("zxing"), BeaconDetector(virtual_calibration()),
                     nest=nest, clock=robot.clock, start_pose=start_pose, **kw)


def _place(robot, x, y, heading=0.0):
    robot.body.x, robot.body.y, robot.body.heading = x, y, heading


def test_turn_face_and_drive_move_the_pose_with_the_body(virtual_robot):
    robot, link = virtual_robot(world=World({}))
    body = _body(robot, link)
    body.face(90.0)
    assert body.pose.heading == pytest.approx(robot.body.heading % 360.0, abs=1.0)
    assert body.pose.heading == pytest.approx(90.0, abs=1.0)
    cm = MAX_DRIVE_CM + 40.0
    driven, blocked = body.drive(cm)
    assert not blocked and driven == pytest.approx(cm, abs=1.0)
    drives = [float(c.split()[1]) for c in robot.firmware.log if c.startswith("DRIVE")]
    assert len(drives) == 2 and max(drives) <= MAX_DRIVE_CM and sum(drives) == pytest.approx(cm)
    # the estimate is where the body really is, but for the 3 % scale and 2° heading errors
    assert math.hypot(body.pose.x - robot.body.x, body.pose.y - robot.body.y) < 0.06 * cm
    assert body.pose.x == pytest.approx(driven, abs=1.0) and abs(body.pose.y) < 1.0


def test_an_obstacle_stops_a_drive_and_avoid_turns_clear_of_it(virtual_robot):
    robot, link = virtual_robot(world=World({}))
    # a wall at y = 60 cm, seen by the ranger while the robot faces it
    robot.body.range_fn = lambda b: 60.0 - b.y if math.cos(math.radians(b.heading)) > 0.5 else 300.0
    body = _body(robot, link)
    driven, blocked = body.drive(200.0)
    assert blocked and 20.0 < driven < 60.0 and robot.body.y < 60.0
    body.avoid()
    assert body.state == "avoid" and body.record.states == ["avoid"]
    assert math.cos(math.radians(body.pose.heading)) <= 0.5 + 0.05  # turned until the ranger is clear
    assert robot.body.y < 60.0  # and drove its 30 cm away from the wall, never into it


def test_drive_within_fence_stops_short_of_the_fence(virtual_robot):
    robot, link = virtual_robot(world=World({}))
    _place(robot, 0.0, 440.0)
    body = _body(robot, link, start_pose=Pose(0.0, 440.0, 0.0))
    fence = Settings().fence_cm * (1.0 - Settings().fence_margin)
    assert body.room_to_fence() == pytest.approx(fence - 440.0)
    assert body.room_to_fence(180.0) == pytest.approx(fence + 440.0)
    assert body.drive_within_fence(100.0) is True  # the fence cut the leg short
    assert body.pose.y == pytest.approx(fence, abs=1.0)
    body.face(180.0)
    assert body.drive_within_fence(50.0) is False  # back toward the nest: room enough
    assert body.pose.y == pytest.approx(fence - 50.0, abs=1.5)
    assert robot.body.farthest <= Settings().fence_cm


def test_look_down_reads_the_tag_ahead_and_places_it_on_the_floor(virtual_robot):
    robot, link = virtual_robot(world=World({7: (0.0, 40.0, 30.0)}))
    body = _body(robot, link)
    assert body.look_down() == []  # the tag is 40 cm ahead, out of the 12.8 × 9.6 cm view
    body.drive(40.0 - body.geometry.down_offset_cm)
    tags = body.look_down()
    assert [t.tag_id for t in tags] == [7] and tags[0].payload == "T007"
    x, y = body.tag_floor_position(tags[0])
    assert math.hypot(x - 0.0, y - 40.0) < 1.0 + 0.06 * 40.0  # within the drift of dead reckoning


def test_survey_counts_the_other_tags_once_each_and_ends_where_it_began(virtual_robot):
    # the found tag ahead, three more where the down camera's view passes as the robot turns in place
    r = 12.0  # RobotGeometry.down_offset_cm: the view's centre circles the robot at this radius
    world = World({1: (0.0, r, 0.0), 2: (r, 0.0, 0.0), 3: (0.0, -r, 0.0), 4: (-r, 0.0, 0.0)})
    robot, link = virtual_robot(world=world, scale_error=0.0)
    body = _body(robot, link)
    body.known_tags.add("4")  # read before: gone, as a collected resource is
    seen = body.survey("1")
    assert seen == {"2", "3"} and body.last_survey == seen
    assert body.record.states == ["survey"]
    turns = [c for c in robot.firmware.log if c.startswith("TURN")]
    assert len(turns) == SURVEY_STEPS
    assert abs((body.pose.heading + 180.0) % 360.0 - 180.0) < 2.0  # 36 × 10°: back to its heading


def test_localise_fixes_a_drifted_pose_from_the_beacon(virtual_robot):
    robot, link = virtual_robot(world=World({}))
    _place(robot, 30.0, -120.0)
    drifted = Pose(45.0, -105.0, 0.0)
    body = _body(robot, link, start_pose=drifted)
    assert body.localise() is True
    (before, after, source), = body.record.fixes
    assert (before.x, before.y) == (drifted.x, drifted.y) and after == body.pose  # (turned to the beacon)
    assert math.hypot(body.pose.x - robot.body.x, body.pose.y - robot.body.y) < 3.0


def test_localise_without_a_beacon_is_a_bounded_spin_and_a_counted_failure(virtual_robot):
    world = World({})
    world.beacon_lit = False
    robot, link = virtual_robot(world=world)
    _place(robot, 0.0, -120.0)
    start = Pose(0.0, -120.0, 0.0)
    body = _body(robot, link, start_pose=start)
    assert body.localise() is False
    turns = [c for c in robot.firmware.log if c.startswith("TURN")]
    assert len(turns) == Settings().beacon_search_turns  # one full turn of 30° steps, then give up
    assert body.record.localisation_failures == 1 and not body.record.fixes
    assert (body.pose.x, body.pose.y) == (start.x, start.y)  # dead reckoning stands


def test_return_to_nest_ends_within_reach_of_the_beacon_with_a_fix(virtual_robot):
    robot, link = virtual_robot(world=World({}))
    _place(robot, 150.0, 200.0, 45.0)
    body = _body(robot, link, start_pose=Pose(150.0, 200.0, 45.0))
    body.return_to_nest()
    assert body.record.states == ["return"] and body.record.fixes
    assert body.pose.distance_to_nest <= 70.0 and math.hypot(robot.body.x, robot.body.y) <= 70.0


class RecordingNest:
    """A NestServer that records what it is sent."""

    def __init__(self):
        self.calls = []

    def claim(self, tag, x_m, y_m):
        return None

    def lay_pheromone(self, x_m, y_m, count):
        self.calls.append(("lay_pheromone", x_m, y_m, count))

    def pheromone_choice(self):
        return None

    def pose(self, t, x_m, y_m, heading_deg, state):
        self.calls.append(("pose", t, x_m, y_m, heading_deg, state))

    def event(self, t, kind, data=None):
        self.calls.append(("event", t, kind, data))

    def flush(self, force=False):
        self.calls.append(("flush", force))
        return 0


class ManualClock:
    def __init__(self, t=100.0):
        self.t = t

    def __call__(self):
        return self.t


def test_states_events_and_telemetry_reach_the_nest_stamped_and_paced():
    nest, clock = RecordingNest(), ManualClock()
    body = RobotBody(None, None, None, None, None, nest=nest, clock=clock, start_pose=Pose(150.0, -50.0, 90.0),
                     settings=Settings(flush_every_s=2.0))
    clock.t += 1.0
    assert body.elapsed == 1.0  # counted from the body's creation
    body.enter("travel")
    assert nest.calls == [("pose", 1.0, 1.5, -0.5, 90.0, "travel"), ("flush", False)]  # the first flush is due
    nest.calls.clear()
    clock.t += 1.5
    body.enter("search")
    body.event("find", {"tag": "T001"})
    body.event("uninformed")
    assert nest.calls == [("pose", 2.5, 1.5, -0.5, 90.0, "search"), ("event", 2.5, "find", {"tag": "T001"}),
                          ("event", 2.5, "uninformed", {})]  # 1.5 s after the last flush: none yet
    nest.calls.clear()
    clock.t += 0.5
    body.telemetry_pose()
    assert nest.calls[-1] == ("flush", False)  # 2 s after the last one
    nest.calls.clear()
    body.flush()
    assert nest.calls == []
    body.flush(force=True)
    assert nest.calls == [("flush", True)]
    assert body.record.states == ["travel", "search"] and body.state == "search"


def test_without_a_nest_the_bookkeeping_still_records():
    body = RobotBody(None, None, None, None, None, nest=None, clock=ManualClock())
    body.enter("at_nest")
    body.event("note", {})
    body.flush(force=True)
    assert body.record.states == ["at_nest"] and body.state == "at_nest"
