"""The README's command lines run as written: every option they show exists on that command, and
the command table and the code blocks give every required option (`montecarlo --paper` lacked
`--out`). docs/cli.md, the command reference, is held to the same: its synopses are complete, and
every `fleetform ...` it names has the options it shows."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest
import typer

from fleetform.cli import app

README = Path(__file__).resolve().parents[1] / "README.md"
CLI_MD = Path(__file__).resolve().parents[1] / "docs" / "cli.md"


def _commands() -> list[tuple[str, bool]]:
    """(command line, complete?) for every `fleetform ...` of the README; complete for the command
    table's and the code blocks' lines, not for a command named in passing in the prose."""
    text = README.read_text()
    found: list[tuple[str, bool]] = []
    blocks = re.findall(r"```bash\n(.*?)```", text, flags=re.S)
    for block in blocks:
        for line in block.replace("\\\n", " ").splitlines():
            for part in re.split(r"&&|\|", line.split("#", 1)[0]):
                if part.strip().startswith("fleetform "):
                    found.append((part.strip(), True))
    prose = re.sub(r"```.*?```", "", text, flags=re.S)
    for line in prose.splitlines():
        if line.startswith("| `fleetform "):
            # The command cell: every command in it complete ("`vision compass A.png B.png`" too).
            cell, line = re.split(r"(?<!\\)\|", line)[1:3]
            for span in re.findall(r"`([^`]*)`", cell):
                span = span.replace("\\|", "|")
                found.append((span if span.startswith("fleetform ") else f"fleetform {span}", True))
        for span in re.findall(r"`([^`]*)`", line):
            for part in span.split("&&"):
                if part.strip().startswith("fleetform "):
                    found.append((part.strip(), False))
    return found


def _reference_commands() -> list[tuple[str, bool]]:
    """(command line, complete?) for docs/cli.md: each code block's `fleetform ...` lines (a
    synopsis, its indented continuation lines joined; `|` there separates alternatives) complete,
    those named in the prose not."""
    text = CLI_MD.read_text()
    found: list[tuple[str, bool]] = []
    for block in re.findall(r"```\n(.*?)```", text, flags=re.S):
        for line in re.sub(r"\n[ \t]+", " ", block).splitlines():
            if line.startswith("fleetform ") and "| fleetform " not in line:
                found.append((line.strip(), True))
    prose = re.sub(r"```.*?```", "", text, flags=re.S)
    for span in re.findall(r"`([^`]*)`", prose.replace("\n", " ")):
        if span.startswith("fleetform "):
            found.append((span, False))
    return found


def _resolve(words: list[str]) -> tuple[Any, list[str]]:
    cmd: Any = typer.main.get_command(app)
    rest = words[1:]
    while hasattr(cmd, "commands") and rest and rest[0] in cmd.commands:
        cmd, rest = cmd.commands[rest[0]], rest[1:]
    return cmd, rest


def _flags(words: list[str]) -> set[str]:
    # "[--kill ID@walk [--restart S]]", "(--robots N \\| --scene S)": the flags alone.
    return {m for w in words for m in re.findall(r"(?<![\w-])(--?[a-z][\w-]*)", w)}


COMMANDS = _commands()
REFERENCE = _reference_commands()


def test_the_readme_shows_commands():
    assert len(COMMANDS) > 20 and any(complete for _, complete in COMMANDS)


def test_the_command_reference_shows_every_command():
    """docs/cli.md has a synopsis of every command but the `sim` ones (docs/sim.md's)."""
    shown = set()
    for line, complete in REFERENCE:
        words = line.split()
        rest = _resolve(words)[1]
        if complete:
            shown.add(" ".join(words[1 : len(words) - len(rest)]))
    group: Any = typer.main.get_command(app)
    every = {
        f"{name} {sub}" if hasattr(cmd, "commands") else name
        for name, cmd in group.commands.items()
        for sub in getattr(cmd, "commands", {None: None})
    }
    assert {c for c in every if not c.startswith("sim ") or c == "sim serve"} <= shown


@pytest.mark.parametrize(
    "line, complete", COMMANDS + REFERENCE, ids=[c for c, _ in COMMANDS + REFERENCE]
)
def test_a_readme_command_runs_as_written(line, complete):
    cmd, rest = _resolve(line.split())
    assert not hasattr(cmd, "commands"), f"{line!r}: no such command"
    options = [p for p in cmd.params if getattr(p, "param_type_name", "") == "option"]
    known = {o for p in options for o in (*p.opts, *p.secondary_opts)}
    shown = _flags(rest)
    assert shown <= known, f"{line!r}: no option {sorted(shown - known)}"
    if complete:
        missing = [max(p.opts, key=len) for p in options if p.required and not set(p.opts) & shown]
        assert not missing, f"{line!r}: leaves out the required {missing}"


def test_the_readmes_pipe_runs_as_written(tmp_path):
    """The README says the commands pipe into each other; no input took `-` (`-: cannot read`)."""
    import json
    import subprocess
    import sys

    blocks = re.findall(r"```bash\n(.*?)```", README.read_text(), flags=re.S)
    pipes = [line for b in blocks for line in b.splitlines() if "| fleetform " in line]
    assert len(pipes) == 1, pipes
    # each `fleetform` as this interpreter runs it
    line = re.sub(r"(^|\| )fleetform ", rf"\1{sys.executable} -m fleetform.cli ", pipes[0])
    done = subprocess.run(
        ["bash", "-o", "pipefail", "-c", line],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    plan = json.loads((tmp_path / "plan.json").read_text())
    assert (
        sorted(plan["assignment"]) == sorted(set(plan["assignment"]))
        and len(plan["assignment"]) == 6
    )
    assert "robots: 6" in done.stderr and done.stdout == ""
