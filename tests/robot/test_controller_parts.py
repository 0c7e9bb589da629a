"""The parts the robot's body and the Controller are plugged into satisfy their Protocols, method by
method: a renamed method or a changed argument shows here rather than deep inside a run."""

import inspect

import pytest

from host.robot import body, controller
from host.robot.beacon import BeaconDetector
from host.robot.camera import DeviceCamera, ImageFolderSource, StreamCamera, SyntheticSource, VideoFileSource
from host.robot.link import Link
from host.robot.nest_client import NestClient
from host.robot.tags import AprilTagDetector, OpenCVQRDetector, ZxingDetector

PARTS = [(body.RobotLink, Link), (body.NestServer, NestClient),
         (body.BeaconFinder, BeaconDetector),
         *[(body.TagDetector, d) for d in (ZxingDetector, OpenCVQRDetector, AprilTagDetector)],
         *[(body.FrameSource, s) for s in (DeviceCamera, StreamCamera, VideoFileSource, ImageFolderSource,
                                           SyntheticSource)]]


def members(protocol) -> list[str]:
    return [name for name, value in vars(protocol).items() if inspect.isfunction(value) and not name.startswith("_")]


@pytest.mark.parametrize("protocol, part", PARTS, ids=lambda x: x.__name__)
def test_every_part_takes_what_the_controller_passes(protocol, part):
    assert issubclass(part, protocol)
    for name in members(protocol):
        wanted = inspect.signature(getattr(protocol, name))
        given = inspect.signature(getattr(part, name))
        # every argument the controller may pass is accepted under the same name and kind
        for p in list(wanted.parameters.values())[1:]:
            if p.kind is p.VAR_POSITIONAL:
                assert any(q.kind is q.VAR_POSITIONAL for q in given.parameters.values()), (part, name)
            else:
                assert p.name in given.parameters, (part, name, p.name)
                assert given.parameters[p.name].kind in (p.kind, p.POSITIONAL_OR_KEYWORD), (part, name, p.name)


def test_the_protocols_name_every_call_the_body_and_the_controller_make():
    source = inspect.getsource(body.RobotBody) + inspect.getsource(controller.Controller)
    for attribute, protocol in [("link", body.RobotLink), ("nest", body.NestServer)]:
        called = {line.split(f"self.{attribute}.", 1)[1].split("(", 1)[0]
                  for line in source.splitlines() if f"self.{attribute}." in line}
        assert called == set(members(protocol)), attribute
