"""docs/sim.md's command-line section: every `fleetform sim` command, with options it has."""

from __future__ import annotations

import re
from pathlib import Path

import typer

from fleetform.cli import app

SIM_MD = Path(__file__).resolve().parents[2] / "docs" / "sim.md"


def _usage() -> dict[str, str]:
    """Each `fleetform sim X ...` of the command-line section's block, its continuation lines
    joined: {X: the options shown}."""
    section = SIM_MD.read_text().split("## Command line", 1)[1]
    block = re.search(r"```\n(.*?)```", section, flags=re.S)
    assert block is not None
    usage: dict[str, str] = {}
    name = ""
    for line in block[1].splitlines():
        start = re.match(r"fleetform sim (\w+)(.*)", line)
        if start:
            name = start[1]
            usage[name] = start[2]
        elif name:
            usage[name] += " " + line.strip()
    return usage


def test_the_command_line_section_shows_every_sim_command_with_its_options() -> None:
    """`sim serve` and `sim search` were only in the README, vision.md and mission.md."""
    group = typer.main.get_command(app).commands["sim"]  # type: ignore[attr-defined]
    usage = _usage()
    assert sorted(usage) == sorted(group.commands)
    for name, shown in usage.items():
        known = {o for p in group.commands[name].params for o in p.opts}
        flags = set(re.findall(r"(?<![\w-])(--?[a-z][\w-]*)", shown))
        assert flags <= known, f"sim {name}: no option {sorted(flags - known)}"
