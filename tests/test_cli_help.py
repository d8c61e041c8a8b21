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


@pytest.mark.parametrize(
    ("path", "command"), COMMANDS, ids=[" ".join(p) or "fleetform" for p, _ in COMMANDS]
)
def test_flags_are_shown_as_flags(path, command, capsys, monkeypatch):
    # rich's panel of a group showed `--help <bool>`, as if the flag took a value
    monkeypatch.setenv("COLUMNS", "80")
    assert "<bool>" not in _help(path, capsys)


def _one_paragraph(text: str) -> str:
    return " ".join(text.replace("│", " ").split())


def test_demo_help_speaks_only_of_its_own_options(capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "80")
    text = _help(["demo"], capsys)
    assert "--scene" not in text  # demo has no --scene for --seed to replace the seed of


@pytest.mark.parametrize("path", [["mission"], ["fleet", "up"], ["agent"]])
def test_the_profiles_the_nao_commands_offer_are_the_ones_they_take(path, capsys, monkeypatch):
    from fleetform._cli import load_nao_profile
    from fleetform.errors import InputError

    monkeypatch.setenv("COLUMNS", "80")
    text = _one_paragraph(_help(path, capsys))
    assert "Fleet profile: nao, or a profile JSON file" in text
    assert "paper-sim, the paper's 2D simulation, is refused" in text
    load_nao_profile("nao")
    with pytest.raises(InputError, match="sensing_range"):
        load_nao_profile("paper-sim")


def test_no_help_sends_the_reader_to_the_readme_for_what_moved_to_docs():
    """The README was split into docs/cli.md and docs/formats.md: `mission --profile` still said
    'a profile JSON file (README)', where the profile file is described in docs/formats.md."""
    for path, command in COMMANDS:
        for param in command.params:  # type: ignore[attr-defined]
            assert "(README)" not in (getattr(param, "help", None) or ""), (path, param.name)
    profile = dict((" ".join(p), c) for p, c in COMMANDS)["mission"]
    (option,) = [p for p in profile.params if p.name == "profile"]  # type: ignore[attr-defined]
    assert "(docs/formats.md)" in option.help
