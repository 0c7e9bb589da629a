"""Every subcommand under hostile option values, read from the parsers themselves.

The cases are made by walking `harvester`'s argparse tree (sim.cli.build_parser), so a new
subcommand or option joins the table by being added: for every option that takes a value, a
value that is not UTF-8 text; for every integer option, the values just outside its documented
range (harvester_common.bounds), a huge one, NaN and a word; for every float option, NaN, ±inf,
a word and, where it has a range, values outside it; for every TCP port option, a busy port;
for every path argument of a command, one inside a folder that does not exist (when it is the
command's input, the command ends there). Each case must end in one line on stderr and exit
status 2, within a few seconds, leaving no file behind. The cases run in this process, each
from an empty folder, `main` reading its command line with a parser built once per process:
building it takes about 16 ms, a case about 3 ms, and argparse's parsing changes nothing in it.
"""

from __future__ import annotations

import argparse
import functools
import os
import signal
import socket
import time
from pathlib import Path

import pytest

from harvester_common.bounds import BOUNDS
from sim import cli as sim_cli
from sim.cli import build_parser, main

CASE_SECONDS = 5.0
NOT_UTF8 = os.fsdecode(b"\xff\xfe-not-utf8")  # what a shell passes for bytes that are not UTF-8


def leaf_commands(parser: argparse.ArgumentParser, path=()):
    """(command words, parser) of every parser that runs something (has a func default)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                if sub.add_help is False:  # a placeholder saying the host extra is missing
                    continue
                yield from leaf_commands(sub, (*path, name))
    if parser.get_default("func") is not None and path:
        yield path, parser


def _value_actions(parser):
    return [a for a in parser._actions
            if not isinstance(a, (argparse._SubParsersAction, argparse._HelpAction, argparse._VersionAction))
            and a.nargs != 0 and not isinstance(a, (argparse._StoreTrueAction, argparse._StoreFalseAction,
                                                    argparse._StoreConstAction, argparse._CountAction))]


def _placeholder(action, where: Path) -> list[str]:
    """A value for a required argument that is not the one tested (the tested one fails first)."""
    if action.choices:
        value = str(next(iter(action.choices)))
    elif action.type in (int, float):
        value = "1"
    elif action.type is Path:
        value = str(where / f"missing-{action.dest}")
    else:
        value = "x"
    n = action.nargs if isinstance(action.nargs, int) else 1
    return [value] * n


def _hostile_values(action) -> list[tuple[str, str]]:
    """(label, value) pairs that the action must refuse."""
    values = [("not-utf8", NOT_UTF8)]
    bound = BOUNDS.get(action.dest)
    if action.type is int:
        lo, hi = (bound.lo, bound.hi) if bound else (None, None)
        values += [("nan", "nan"), ("word", "many"), ("float", "1.5"), ("huge", "1" + "0" * 30)]
        if lo is not None:
            values += [("below", str(int(lo) - 1)), ("above", str(int(hi) + 1))]
            if lo > 0:
                values.append(("zero", "0"))
            if lo >= 0:
                values.append(("negative", "-1"))
        if action.dest == "port":
            values.append(("busy", "BUSY-PORT"))
    elif action.type is float:
        values += [("nan", "nan"), ("inf", "inf"), ("-inf", "-inf"), ("word", "many"), ("huge", "1e999")]
        if bound is not None:
            values += [("below", repr(bound.lo - max(1.0, abs(bound.lo)))),
                       ("above", repr(bound.hi + max(1.0, abs(bound.hi))))]
    elif action.type is Path and not action.option_strings:
        values.append(("missing-folder", "MISSING-FOLDER"))
    return values


def cases():
    out = []
    for path, parser in leaf_commands(build_parser()):
        actions = _value_actions(parser)
        for action in actions:
            for label, value in _hostile_values(action):
                out.append((path, action.dest, label, value))
    return out


CASES = cases()


def _argv(path, parser, dest, value, where: Path) -> list[str]:
    argv = list(path)
    for action in _value_actions(parser):
        n = action.nargs if isinstance(action.nargs, int) else 1
        if action.dest == dest:
            flag = [action.option_strings[-1]] if action.option_strings else []
            argv += flag + [value] * n
        elif action.required:
            flag = [action.option_strings[-1]] if action.option_strings else []
            argv += flag + _placeholder(action, where)
    for group in parser._mutually_exclusive_groups:  # a required choice (link: --port or --virtual)
        if group.required and not any(a.dest == dest for a in group._group_actions):
            first = group._group_actions[0]
            argv += [first.option_strings[-1]] + ([] if first.nargs == 0 else _placeholder(first, where))
    return argv


@functools.cache
def _parsers() -> dict:
    """The tree's leaf parsers, built once for the module: the cases only read them."""
    return dict(leaf_commands(build_parser()))


@functools.cache
def _command_parser() -> argparse.ArgumentParser:
    """The parser each case's `main` parses with (sim.cli.build_parser, built once)."""
    return build_parser()


def _parser_of(path):
    return _parsers()[path]


class CaseTimeout(Exception):
    pass


def _alarm(signum, frame):
    raise CaseTimeout(f"still running after {CASE_SECONDS:g} s")


@pytest.fixture(scope="session")  # one per process: cheap, so the cases share out over every worker
def busy_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        yield s.getsockname()[1]


def _files(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


@pytest.mark.parametrize("path, dest, label, value", CASES,
                         ids=[f"{' '.join(p)}:{d}:{lab}" for p, d, lab, _ in CASES])
def test_a_hostile_option_value_is_one_line_and_exit_2_leaving_nothing(tmp_path, monkeypatch, capsys, busy_port,
                                                                       path, dest, label, value):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sim_cli, "build_parser", _command_parser)
    if value == "BUSY-PORT":
        value = str(busy_port)
    elif value == "MISSING-FOLDER":
        value = str(tmp_path / "no-such-folder" / "input")
    argv = _argv(path, _parser_of(path), dest, value, tmp_path)
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, CASE_SECONDS)
    t0 = time.monotonic()
    try:
        try:
            code = main(argv)
        except SystemExit as exc:
            code = exc.code
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    seconds = time.monotonic() - t0
    err = capsys.readouterr().err
    assert code == 2, (argv, code, err[-500:])
    assert err.count("\n") == 1 and "Traceback" not in err, (argv, err[-800:])
    if label not in ("missing-folder",):
        option = {a.dest: a for a in _value_actions(_parser_of(path))}[dest]
        names = option.option_strings or [option.dest, option.metavar or ""]
        assert label == "not-utf8" and "UTF-8" in err or any(n and n in err for n in names), (argv, err)
    assert seconds < CASE_SECONDS
    assert _files(tmp_path) == [], _files(tmp_path)


def test_every_integer_option_has_a_documented_range():
    missing = sorted({f"{' '.join(p)} {a.option_strings[-1] if a.option_strings else a.dest}"
                      for p, parser in leaf_commands(build_parser()) for a in _value_actions(parser)
                      if a.type is int and a.dest not in BOUNDS})
    assert not missing, "integer options without a range in harvester_common/bounds.py: " + ", ".join(missing)


def test_the_table_reaches_every_subcommand_and_counts_what_the_readme_says(repo_root):
    commands = {p for p, _ in leaf_commands(build_parser())}
    assert {("evolve",), ("evaluate",), ("sweep",), ("compare",), ("field", "plan"), ("trial",),
            ("trial", "report"), ("errormodel", "fit"), ("nest", "serve"), ("nest", "add-robot")} <= commands
    assert {p for p, *_ in CASES} == commands - {p for p, parser in leaf_commands(build_parser())
                                                 if not _value_actions(parser)}
    readme = " ".join((repo_root / "README.md").read_text().split())  # across line breaks
    assert f"{len(CASES)} (subcommand, option, value) cases" in readme, len(CASES)


def _fingerprint(parser: argparse.ArgumentParser) -> list:
    """Everything of a parser tree that parsing could change: its defaults and every action's."""
    def show(v):  # a function by its name: a fresh parser's are other objects of the same code
        return f"{v.__module__}.{v.__qualname__}" if callable(v) else repr(v)

    out = [(parser.prog, [(k, show(v)) for k, v in sorted(parser._defaults.items())])]
    for a in parser._actions:
        out.append((type(a).__name__, tuple(a.option_strings), a.dest, a.nargs, show(a.const), show(a.default),
                    getattr(a.type, "__name__", repr(a.type)), repr(list(a.choices) if a.choices else None),
                    a.required, a.help, a.metavar))
        if isinstance(a, argparse._SubParsersAction):
            for name, sub in a.choices.items():
                out += [name, *_fingerprint(sub)]
    return out


def test_parsing_every_case_changes_nothing_in_the_parser(tmp_path, monkeypatch, busy_port):
    """Why the cases may share one parser: parsing every command line of the table, each as its
    case gives it, leaves the parser as it was built."""
    import contextlib
    import io

    monkeypatch.chdir(tmp_path)
    parser = build_parser()
    before = _fingerprint(parser)
    for path, dest, label, value in CASES:
        value = {"BUSY-PORT": str(busy_port), "MISSING-FOLDER": str(tmp_path / "no-such-folder" / "input")}.get(value,
                                                                                                             value)
        with contextlib.redirect_stderr(io.StringIO()), contextlib.redirect_stdout(io.StringIO()):
            try:
                parser.parse_args(_argv(path, _parser_of(path), dest, value, tmp_path))
            except SystemExit:
                pass
    assert _fingerprint(parser) == before
    assert _fingerprint(build_parser()) == before  # and a fresh one is the same

