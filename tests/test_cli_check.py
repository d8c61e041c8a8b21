"""A check run over every command with a fixed list of bad inputs (issue 16): no traceback, exit code
2 with one line on stderr for an input error (or 0 when the input is fine after all), and nothing
written but the inputs themselves."""

from __future__ import annotations

import json
import signal
from collections.abc import Iterator
from pathlib import Path

import pytest

from fleetform.cli import main

# Input files, by name: each bad in its own way.
BAD_FILES: dict[str, bytes] = {
    "malformed.json": b'{"positions": [[0, 0], [1, 1]',
    "empty.json": b"",
    "list.json": b"[1, 2, 3]",
    "string.json": b'"positions"',
    "words.json": b'{"positions": "here", "robots": "three", "seed": "x"}',
    "nan.json": b'{"positions": [[NaN, 0], [1, 1]], "robots": [{"x": NaN, "y": 0}]}',
    "huge.json": b'{"positions": [[1e300, 0], [0, 1e300]], "robots": [{"x": 1e300, "y": 0}]}',
    "binary.json": bytes(range(256)),
    "typo.json": b'{"positionz": [[0, 0]], "robotz": []}',
}
# Stand-ins for a path: a missing file, a folder given as a file.
MISSING = "missing.json"
FOLDER = "a-folder"


def _inputs() -> list[str]:
    return [*BAD_FILES, MISSING, FOLDER]


# Every command that reads a file the user names, with {f} the bad file and {o} an output path.
FILE_COMMANDS = [
    ["plan", "{f}", "-o", "{o}/plan.json"],
    ["plan", "--random", "4", "--profile", "{f}", "-o", "{o}/plan.json"],
    ["localize", "{f}", "-o", "{o}/positions.json"],
    ["localize", "--simulate", "3", "--rescans", "{f}", "-o", "{o}/r.json"],
    ["sim", "view", "--scene", "{f}", "-o", "{o}/v.png"],
    ["sim", "scene", "--scene", "{f}", "-o", "{o}/s.png"],
    ["sim", "search", "--scene", "{f}"],
    ["mission", "--scene", "{f}", "--out", "{o}/m"],
    ["vision", "recognize", "{f}"],
    ["vision", "recognize", "{f}", "--mbase", "{f}"],
    ["vision", "compass", "{f}", "{f}"],
    ["vision", "dbase", "--mbase", "{f}", "-o", "{o}/d.json"],
]

# Bad values on the command line (no file involved); {o} an output path.
VALUE_COMMANDS = [
    ["demo", "--robots", "0", "--out", "{o}/d"],
    ["demo", "--seed", "-1", "--out", "{o}/d"],
    ["demo", "--robots", "nan", "--out", "{o}/d"],
    ["plan", "--random", "5", "--spacing", "nan"],
    ["plan", "--random", "5", "--spacing", "-1"],
    ["plan", "--random", "5", "--angle", "90"],
    ["plan", "--random", "5", "--radius", "inf"],
    ["plan", "--random", "5", "--max-speed", "0"],
    ["plan", "--random", "5", "--strategy", "best"],
    ["plan", "--random", "5", "--schedule", "later"],
    ["plan", "--random", "5", "--profile", "nosuch"],
    ["plan", "--random", "99999999999999999999"],
    ["localize", "--simulate", "0", "-o", "{o}/r.json"],
    ["localize", "--simulate", "3", "--noise", "nan", "-o", "{o}/r.json"],
    ["localize", "--simulate", "3", "--noise", "-1", "-o", "{o}/r.json"],
    ["sim", "view", "--robots", "3", "--robot", "7", "-o", "{o}/v.png"],
    ["sim", "view", "--robots", "3", "--yaw", "1e300", "-o", "{o}/v.png"],
    ["sim", "view", "--robots", "3", "--light", "nan", "-o", "{o}/v.png"],
    ["sim", "view", "--robots", "3", "--resolution", "7x7", "-o", "{o}/v.png"],
    ["sim", "search", "--robots", "3", "--method", "slow"],
    ["montecarlo", "--runs", "0", "--out", "{o}/mc"],
    ["montecarlo", "--robots", "1", "--runs", "1", "--out", "{o}/mc"],
    ["montecarlo", "--noise-distance", "nan", "--runs", "1", "--out", "{o}/mc"],
    ["obstacles", "--obstacles", "0", "--out", "{o}/ob"],
    ["mission", "--robots", "3", "--naoqi", "x", "--out", "{o}/m"],
    ["mission", "--robots", "3", "--profile", "nosuch", "--out", "{o}/m"],
    ["agent", "--id", "-1", "--fleet", "f", "--robot", "tcp://127.0.0.1:1", "--robots", "3"],
    ["fleet", "up", "--robots", "1", "--out", "{o}/f"],
    ["nosuch-command"],
]

# Outputs that cannot be written: under a file, a folder where a file goes, a file where a folder goes.
OUTPUT_COMMANDS = [
    ["plan", "--random", "4", "-o", "{bad}"],
    ["plan", "--random", "4", "--plot", "{bad}"],
    ["localize", "--simulate", "3", "-o", "{bad}"],
    ["sim", "view", "--robots", "2", "-o", "{bad}"],
    ["sim", "scene", "--robots", "2", "-o", "{bad}"],
    ["vision", "mbase", "-o", "{bad}"],
    ["vision", "dbase", "-o", "{bad}"],
    ["localize", "--simulate", "3", "--truth", "{bad}", "-o", "-"],
    ["sim", "view", "--robots", "2", "--save-scene", "{bad}", "-o", "-"],
    ["mission", "--robots", "3", "--out", "{bad}"],
    ["montecarlo", "--runs", "1", "--out", "{bad}"],
    ["demo", "--out", "{bad}"],
]


class _TooLong(Exception):
    pass


@pytest.fixture
def deadline() -> Iterator[None]:
    # A bad input must be refused at once, not after a whole run: 60 s at most, then the test fails.
    def expire(*_: object) -> None:
        raise _TooLong

    old = signal.signal(signal.SIGALRM, expire)
    signal.alarm(60)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def _refused(args: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    """``args`` end in exit code 2 and one line on stderr."""
    with pytest.raises(SystemExit) as exc:
        main(args)
    out = capsys.readouterr()
    assert exc.value.code == 2, f"{args}: exit {exc.value.code}\n{out.err}"
    lines = out.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fleetform: error: "), f"{args}:\n{out.err}"


def _check(
    args: list[str], tmp: Path, capsys: pytest.CaptureFixture[str], before: set[Path]
) -> None:
    with pytest.raises(SystemExit) as exc:
        main(args)
    out = capsys.readouterr()
    code = exc.value.code
    assert code in (0, 2), f"{args}: exit {code}\n{out.err}"
    if code == 2:
        lines = out.err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("fleetform: error: "), f"{args}:\n{out.err}"
        after = {p for p in tmp.rglob("*")}
        assert after == before, f"{args} left {sorted(map(str, after - before))}"


def _make_inputs(tmp: Path) -> None:
    for name, data in BAD_FILES.items():
        (tmp / name).write_bytes(data)
    (tmp / FOLDER).mkdir()


@pytest.mark.parametrize("command", FILE_COMMANDS, ids=lambda c: " ".join(c[:3]))
def test_every_command_refuses_every_bad_file_in_one_line(command, tmp_path, capsys, deadline):
    _make_inputs(tmp_path)
    out = tmp_path / "out"
    out.mkdir()  # the outputs' folder exists: the bad file is what is refused
    for bad in _inputs():
        before = set(tmp_path.rglob("*"))
        args = [a.replace("{f}", str(tmp_path / bad)).replace("{o}", str(out)) for a in command]
        _check(args, tmp_path, capsys, before)


@pytest.mark.parametrize("command", VALUE_COMMANDS, ids=lambda c: " ".join(c))
def test_every_bad_value_is_one_line(command, tmp_path, capsys, deadline):
    out = tmp_path / "out"
    out.mkdir()  # the outputs' folder exists: the bad value is what is refused
    args = [a.replace("{o}", str(out)) for a in command]
    _refused(args, capsys)
    assert list(tmp_path.rglob("*")) == [out]


@pytest.mark.parametrize("command", OUTPUT_COMMANDS, ids=lambda c: " ".join(c[:3]))
@pytest.mark.parametrize("kind", ["under a file", "a folder", "in a missing folder"])
def test_an_output_that_cannot_be_written_is_one_line(command, kind, tmp_path, capsys, deadline):
    """... and an output's missing folders are not made (`-o nonexist/dir/p.json` made them and
    wrote there): --out DIR makes DIR, not the folders above it."""
    blocker = tmp_path / "file"
    blocker.write_text("x")
    folder = tmp_path / "folder"
    folder.mkdir()
    bad = {
        "under a file": blocker / "sub" / "x.png",
        "a folder": folder,
        "in a missing folder": tmp_path / "nonexist" / "dir" / "x.png",
    }[kind]
    if "--out" in command and kind == "a folder":
        bad = blocker  # a folder output given an existing file
    args = [a.replace("{bad}", str(bad)) for a in command]
    before = set(tmp_path.rglob("*"))
    _refused(args, capsys)
    assert set(tmp_path.rglob("*")) == before
    assert json.dumps(args)  # the case itself is printable in a failure
