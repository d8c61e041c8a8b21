"""Every command's --help at 80 columns names every option in full (rich's option table cut
`--noise-distance` to `--noise-distan…`), and says what each of them does."""

from __future__ import annotations

import re

import pytest
import typer

from fleetform.cli import app, main


def _commands() -> list[tuple[list[str], object]]:
    """Every command and group, as the words that name it and its click command."""
    found = []

    def walk(path: list[str], command: object) -> None:
        found.append((path, command))
        for name, sub in sorted(getattr(command, "commands", {}).items()):
            walk([*path, name], sub)

    walk([], typer.main.get_command(app))
    return found


COMMANDS = _commands()


def _help(path: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    with pytest.raises(SystemExit) as exc:
        main([*path, "--help"])
    out = capsys.readouterr().out
    assert exc.value.code == 0, out
    return out


@pytest.mark.parametrize(
    ("path", "command"), COMMANDS, ids=[" ".join(p) or "fleetform" for p, _ in COMMANDS]
)
def test_every_option_is_named_in_full_in_help_at_80_columns(path, command, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "80")
    text = _help(path, capsys)
    assert "…" not in text
    assert max(len(line) for line in text.splitlines()) <= 80
    names = ["--help"] + [
        name
        for param in command.params  # type: ignore[attr-defined]
        if param.param_type_name == "option" and not getattr(param, "hidden", False)
        for name in (*param.opts, *param.secondary_opts)
    ]
    for name in names:
        assert re.search(rf"(?<![\w-]){re.escape(name)}(?![\w-])", text), f"{name} in\n{text}"


@pytest.mark.parametrize("name", ["obstacles", "montecarlo"])
def test_every_option_of_the_studies_says_what_it_does(name):
    command = dict((" ".join(p), c) for p, c in COMMANDS)[name]
    for param in command.params:  # type: ignore[attr-defined]
        if param.param_type_name == "option":
            assert param.help, f"{name} {param.opts[0]} has no help"
