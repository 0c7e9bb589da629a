"""The calibration protocol drives the robot through its body's public interface only
(host.robot.body.RobotBody), so that the same protocol drives a real robot and a virtual one:
no attribute starting with `_` is read from anything but `self`."""

import ast
from pathlib import Path

import pytest

CALIBRATION = Path(__file__).resolve().parents[2] / "host" / "calibration"


def private_uses(source: str) -> list[str]:
    """`owner._name` accesses in source whose owner is not `self` (dunders included: `x.__dict__`
    reaches inside an object as much as `x._state` does)."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Attribute) and node.attr.startswith("_"):
            if not (isinstance(node.value, ast.Name) and node.value.id == "self"):
                found.append(f"line {node.lineno}: {ast.unparse(node)}")
    return found


@pytest.mark.parametrize("path", sorted(CALIBRATION.glob("*.py")), ids=lambda p: p.name)
def test_calibration_uses_no_private_attribute_of_another_object(path):
    assert private_uses(path.read_text()) == []


def test_the_check_sees_a_private_attribute_of_another_object():
    source = "def f(self, c):\n    self._note(1)\n    c._event('x')\n    c.body._drive(3)\n    c.pose.x\n"
    assert private_uses(source) == ["line 3: c._event", "line 4: c.body._drive"]
