"""What `--help` says is what the commands do: defaults, and usages that can be typed as shown."""

import subprocess
import sys

import pytest

from sim.cli import main


def help_text(capsys, *argv) -> str:
    with pytest.raises(SystemExit) as exit_:
        main([*argv, "--help"])
    assert exit_.value.code == 0
    return " ".join(capsys.readouterr().out.split())  # argparse's line wrapping aside


@pytest.mark.parametrize("command, source", [("render", "the strategy's conditions"),
                                             ("evaluate", "the strategy's conditions"),
                                             ("compare", "the first strategy file's conditions")])
def test_commands_that_read_a_strategy_say_their_world_is_the_strategys(capsys, command, source):
    text = help_text(capsys, command)
    for option, fallback in [("--distribution", "clustered"), ("--robots", "6"), ("--error", "iant")]:
        after = text.split(f"{option} {option[2:].upper()} ", 1)[1]
        assert after.split(")", 1)[0].endswith(f"(default: {source}, else {fallback}"), option


def test_evolve_states_the_papers_defaults(capsys):
    text = help_text(capsys, "evolve")
    assert "swarm size (default 6)" in text and "file (default clustered)" in text
    assert "strategy's conditions" not in text


def nest_module(*argv) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "host.nest", *argv], capture_output=True, text=True, timeout=120)


def test_python_m_host_nest_prints_usages_that_can_be_typed():
    top = nest_module("--help")
    assert top.returncode == 0 and top.stdout.startswith("usage: python -m host.nest [-h] NEST_COMMAND")
    serve = nest_module("serve", "--help")
    assert serve.returncode == 0 and serve.stdout.startswith("usage: python -m host.nest serve [-h]")
    # and what the usage shows runs: the command, as typed, reaches the database check
    typed = nest_module("runs", "--db", "/nonexistent/nest.db")
    assert typed.returncode == 2 and "no such nest database" in typed.stderr and "Traceback" not in typed.stderr


def _parsers(parser, path=()):
    import argparse

    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _parsers(sub, (*path, name))


def test_no_help_shows_a_doubled_percent_sign():
    """argparse %-formats an option's help but not a description: '95 %%' there is printed as is."""
    from sim.cli import build_parser

    texts = {" ".join(path) or "harvester": parser.format_help() for path, parser in _parsers(build_parser())}
    assert len(texts) > 30
    doubled = [name for name, text in texts.items() if "%%" in text]
    assert doubled == []
    assert "95 % CIs" in " ".join(texts["errormodel fit"].split())
    assert "95% CI" in " ".join(texts["compare"].split())


def test_trial_usage_shows_its_two_forms_and_nothing_looks_required(capsys):
    with pytest.raises(SystemExit):
        main(["trial", "--help"])
    out = capsys.readouterr().out
    usage = out.split("\n\n", 1)[0]
    forms = [line.strip() for line in usage.splitlines() if "harvester trial" in line]
    assert forms[0].startswith("usage: harvester trial [-h] [--virtual]")
    assert forms[1].startswith("harvester trial report [-h] --run RUN --db DB --plan PLAN")
    assert not usage.rstrip().endswith("report ...") and "report ..." not in usage
    text = " ".join(out.split())
    assert "with --plan the plan fixes the layout" in text
    assert "(the layout, every robot's draws)" not in text
