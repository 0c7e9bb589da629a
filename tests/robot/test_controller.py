"""The CPFA controller on the virtual robot: the stand-in firmware on a pty driving a simulated
body, rendered camera frames read by the real detectors, the real link, the real nest server."""

import functools
import math

import numpy as np
import pytest

from host.robot.beacon import BeaconDetector, virtual_calibration
from host.robot.camera import CameraError
from host.robot.controller import Controller
from host.robot.nest_client import NestClient
from host.robot.tags import make_detector
from host.robot.virtual import World

# Searching close to the nest, returning to finds (λ_sf small: Pois(c, λ_sf) ≈ 1), laying often.
FORAGER = dict(probability_switch_to_search=0.1, probability_return_to_nest=0.02, uninformed_search_variation=0.6,
               rate_informed_search_decay=0.1, rate_site_fidelity=0.01, rate_laying_pheromone=0.01,
               rate_pheromone_decay=0.01)
ALLOWED = {"at_nest": {"travel", "idle"}, "travel": {"search", "avoid"}, "search": {"survey", "return", "avoid"},
           "survey": {"return"}, "return": {"at_nest", "avoid", "return"}, "avoid": {"search", "return", "travel"},
           "idle": set()}


@pytest.fixture
def virtual(virtual_robot):
    """virtual(world=…, seed=…) → (robot, link), the firmware carrying FORAGER (conftest)."""
    return functools.partial(virtual_robot, params=FORAGER)


def _controller(robot, link, params=FORAGER, seed=10, nest=None, **kw):
    return Controller(link, robot.down, robot.front, make_detector("zxing"), BeaconDetector(virtual_calibration()),
                      params, np.random.default_rng(seed), nest=nest, clock=robot.clock, **kw)


def _assert_cpfa_sequence(states):
    assert states[0] == "at_nest" and states[-1] == "idle"
    for a, b in zip(states, states[1:]):
        assert b in ALLOWED[a], f"{a} → {b} is not a CPFA transition: {states}"


def test_forages_through_the_cpfa_states_and_localises_at_the_nest(virtual):
    robot, link = virtual(seed=0)
    record = _controller(robot, link).run(max_trips=3)
    _assert_cpfa_sequence(record.states)
    assert record.trips == 3 and record.states.count("at_nest") == 4
    assert len(record.finds) >= 1
    # Every find is followed by its survey, and the survey's count c = 1 + neighbours seen.
    surveyed = [i for i, s in enumerate(record.states) if s == "survey"]
    assert len(surveyed) == len(record.finds) and all(f.count >= 1 for f in record.finds)
    for find in record.finds:  # where the tag really is, within the drift of dead reckoning
        tx, ty, _ = robot.world.tags[int(find.tag[1:])]
        assert math.hypot(find.x - tx, find.y - ty) < 1.0 + 0.06 * math.hypot(tx, ty)
    # Each return ended in a fix from the beacon; the fix corrected a drifted dead reckoning and
    # the last one agrees with where the body really is.
    assert len(record.fixes) >= 3 and record.localisation_failures == 0
    assert max(math.hypot(b.x - f.x, b.y - f.y) for b, f, _ in record.fixes) > 1.0
    last = record.fixes[-1][1]
    assert math.hypot(last.x - robot.body.x, last.y - robot.body.y) < 3.0
    assert math.hypot(last.x, last.y) < 70.0  # back within reach of the beacon
    # After a find with λ_sf small the robot goes back by site fidelity.
    assert "site_fidelity" in record.decisions


def test_site_fidelity_takes_the_robot_back_to_its_find(virtual):
    robot, link = virtual(seed=0)
    ctl = _controller(robot, link)
    record = ctl.run(max_trips=1)
    assert record.finds and record.decisions == ["site_fidelity"]
    find = record.finds[-1]
    target, informed = ctl._next
    assert informed == "site_fidelity" and target == (find.x, find.y)
    ctl._search = lambda informed: None  # no search: straight back from where travel ended
    robot.body.trail.clear()
    ctl.run(max_trips=2)
    closest = min(math.hypot(x - find.x, y - find.y) for x, y in robot.body.trail)
    assert closest < 1.0 + 0.06 * math.hypot(find.x, find.y)  # the travel leg ended at the find


def test_the_fence_holds_the_true_position_within_5_m(virtual):
    robot, link = virtual(world=World({}), seed=3)
    far = dict(FORAGER, probability_switch_to_search=0.0, probability_return_to_nest=0.05)
    record = _controller(robot, link, params=far, seed=4).run(max_trips=2)
    _assert_cpfa_sequence(record.states)
    assert robot.body.farthest > 420.0  # it did travel out to the fence …
    assert robot.body.farthest <= 500.0  # … and never past it, for all the drift of dead reckoning


def test_a_server_outage_loses_no_claim(virtual, nest_server, tmp_path):
    nest_server.start_run()
    robot, link = virtual(seed=1)
    client = NestClient(nest_server.url, nest_server.robots["r1"], tmp_path / "outbox.sqlite", timeout=10.0)
    ctl = _controller(robot, link, nest=client, seed=11)
    ctl.run(max_trips=1)
    nest_server.stop()  # the nest goes down mid-run; the robot keeps foraging
    ctl.run(max_trips=4)
    during = len(ctl.record.finds)
    assert during >= 2 and len(client.outbox) > 0
    assert "pheromone" not in ctl.record.decisions[1:]  # no waypoints without the server
    nest_server.start()
    ctl.run(max_trips=5)
    assert len(client.outbox) == 0
    state = nest_server.state()
    claimed = {t["tag"] for t in state["tags"] if t["robot"] == "r1"}
    assert claimed == {f.tag for f in ctl.record.finds}
    me = next(r for r in state["robots"] if r["name"] == "r1")
    assert me["claims"] == len(ctl.record.finds) and len(me["track"]) > 10


def test_a_lost_beacon_is_a_bounded_spin_and_a_logged_failure(virtual):
    world = World.scattered(np.random.default_rng(5), 40)
    world.beacon_lit = False
    robot, link = virtual(world=world, seed=5)
    record = _controller(robot, link, seed=6).run(max_trips=1)
    assert record.localisation_failures >= 1 and not record.fixes
    turns = [c for c in robot.firmware.log if c.startswith("TURN")]
    assert len(turns) < 12 * 3 + 200  # bounded: one spin per localisation round, not endless
    assert record.states[-2:] == ["at_nest", "idle"]


class BrokenCamera:
    def read(self):
        raise CameraError("camera 1: the device stopped giving frames")


def test_a_camera_failure_stops_the_motors_with_a_clear_error(virtual):
    robot, link = virtual(seed=2)
    ctl = _controller(robot, link)
    ctl.body.down_camera = BrokenCamera()
    with pytest.raises(CameraError, match="stopped giving frames"):
        ctl.run(max_trips=1)
    assert robot.firmware.log[-1] == "STOP" and robot.firmware.motion is None


def test_an_unplugged_cable_mid_run_is_reconnected_and_the_run_goes_on(virtual):
    import threading

    robot, link = virtual(seed=0)
    ctl = _controller(robot, link)
    threading.Timer(0.3, robot.port.unplug).start()
    threading.Timer(0.7, robot.port.replug).start()
    record = ctl.run(max_trips=3)
    _assert_cpfa_sequence(record.states)
    assert link.stats["reconnects"] >= 1
    assert "STOP" in robot.firmware.log  # the link stopped the motors on reconnecting
    assert record.trips == 3 and record.fixes


def test_without_a_find_it_follows_a_waypoint_from_the_server(virtual, nest_server, tmp_path):
    nest_server.start_run()
    other = NestClient(nest_server.url, nest_server.robots["r2"], tmp_path / "r2.sqlite", timeout=10.0)
    other.connect()
    other.lay_pheromone(1.0, 0.5, 4)  # r2 found a pile at (100, 50) cm
    robot, link = virtual(world=World({}), seed=7)
    client = NestClient(nest_server.url, nest_server.robots["r1"], tmp_path / "r1.sqlite", timeout=10.0)
    quitter = dict(FORAGER, probability_return_to_nest=1.0)  # gives up at once: comes back without a find
    ctl = _controller(robot, link, params=quitter, nest=client, seed=8)
    record = ctl.run(max_trips=1)
    assert not record.finds and record.decisions == ["pheromone"]
    target, informed = ctl._next
    assert informed == "pheromone" and target == pytest.approx((100.0, 50.0))
    robot.body.trail.clear()
    ctl.run(max_trips=2)
    closest = min(math.hypot(x - 100.0, y - 50.0) for x, y in robot.body.trail)
    assert closest < 1.0 + 0.06 * math.hypot(100.0, 50.0)
    other.close(), client.close()
