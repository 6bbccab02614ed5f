"""Every command's --help on an 80-column terminal: no option name cut, no help text that lost its default."""

from __future__ import annotations

import re

import pytest
import typer
from typer.testing import CliRunner

from ebus_mc.cli import app


def _commands(group: click.Command, path: tuple[str, ...] = ()):
    yield path, group
    if hasattr(group, "commands"):  # a group (typer's own click or click's)
        for name, cmd in group.commands.items():
            yield from _commands(cmd, path + (name,))


COMMANDS = [(path, cmd) for path, cmd in _commands(typer.main.get_command(app))]


def _flat(text: str) -> str:
    """Words joined by single spaces; a word broken at its hyphen over two lines joined again."""
    return " ".join(re.sub(r"-\n\s*", "-", text).split())


@pytest.mark.parametrize("path,cmd", COMMANDS, ids=[" ".join(p) or "ebus-mc" for p, _ in COMMANDS])
def test_help_shows_every_option_whole_with_its_default(path, cmd):
    res = CliRunner().invoke(app, [*path, "--help"], terminal_width=80, env={"COLUMNS": "80"})
    assert res.exit_code == 0, res.output
    out = res.output
    flat = _flat(out)
    # a group's list of commands shows each command's first sentence, cut to the width by click ("..."):
    # that is a summary with the whole text one --help away; an option's text is never cut
    options = out.split("\nCommands:")[0]
    assert "\u2026" not in out and "..." not in re.sub(r"\]\.\.\.", "]", options), f"cut text in:\n{out}"
    assert max(len(line) for line in out.splitlines()) <= 80, f"a line wider than 80 columns:\n{out}"
    assert not re.search(r"\s\.(\s|$)", out), f"a help text ends in ' .' (lost text):\n{out}"
    for param in cmd.params:
        if getattr(param, "param_type_name", "") != "option" or param.hidden:
            continue
        for name in param.opts + param.secondary_opts:
            assert re.search(rf"(^|[\s,/]){re.escape(name)}([\s,=/]|$)", out, re.M), f"{name} not shown whole:\n{out}"
        help_text = param.help or ""
        for bracket in re.findall(r"\[default:[^\]]*\]", help_text):
            assert _flat(bracket) in flat, f"{param.opts[0]}: '{bracket}' was eaten:\n{out}"
        if isinstance(param.show_default, str):
            assert _flat(f"[default: {param.show_default}]") in flat, f"{param.opts[0]}: default not shown:\n{out}"
        elif param.default is not None and not param.is_flag and param.show_default is not False \
                and not isinstance(param.default, (list, tuple)):
            shown = str(param.default.value if hasattr(param.default, "value") else param.default)
            assert _flat(f"[default: {shown}]") in flat, f"{param.opts[0]}: default {shown!r} not shown:\n{out}"


def test_builtin_help_says_it_overwrites_the_repository_cycles():
    res = CliRunner().invoke(app, ["cycles", "synth", "--help"], terminal_width=80)
    assert "OVERWRITING the files in the repository's cycles/ folder" in _flat(res.output)
