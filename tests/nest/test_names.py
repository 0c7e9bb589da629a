"""Names and ids are matched whole: a regex `$` also matches before a trailing newline, so every
name and id pattern of the project is applied with fullmatch (or, in pydantic, by its Rust
engine, whose `$` is the end of the text)."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from harvester_common.errors import UserError
from host.nest import principals
from host.nest.fastpath import PATH
from host.nest.models import Claim, NewPrincipal
from host.robot import board
from host.robot.protocol import parse_line, seal
from sim.cli import main


@pytest.mark.parametrize("name", ["nl\n", "a\n", "r1\r", "r1\n\n", "\nr1", "r 1", ""])
def test_a_name_with_a_newline_or_space_is_refused(name):
    with pytest.raises(UserError):
        principals.check_name(name)
    with pytest.raises(ValueError):
        NewPrincipal(name=name)


def test_nest_add_robot_refuses_a_trailing_newline_before_making_the_database(tmp_path, capsys):
    db = tmp_path / "nest.db"
    assert main(["nest", "add-robot", "nl\n", "--db", str(db)]) == 2
    err = capsys.readouterr().err
    assert "is not valid" in err and err.count("\n") == 1
    assert not db.exists()


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=70))
def test_an_accepted_name_is_exactly_the_documented_form(name):
    try:
        principals.check_name(name)
    except UserError:
        return
    assert 1 <= len(name) <= 64 and name[0].isascii() and name[0].isalnum()
    assert all(c.isascii() and (c.isalnum() or c in "_.-") for c in name)


def test_other_patterns_match_whole_texts():
    assert PATH.fullmatch("/api/v1/runs/a/robots/r1/telemetry\n") is None
    assert PATH.fullmatch("/api/v1/runs/a/robots/r1/telemetry") is not None
    with pytest.raises(ValueError):
        Claim(tag="T001\n", request_id="x", x=0, y=0)
    with pytest.raises(ValueError):
        Claim(tag="T001", request_id="x\n", x=0, y=0)
    assert board._INTEGER.fullmatch("12\n") is None and board._FLOAT.fullmatch("1.5\n") is None
    assert parse_line(seal(b"<1 OK")) is not None
