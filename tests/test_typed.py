"""fleetform is a typed library: code written against it is checked by mypy with fleetform's own
annotations (without the PEP 561 marker, mypy skipped every fleetform module as untyped and saw
``Any`` for all of it: a ``walk`` returning the wrong type went unnoticed)."""

from __future__ import annotations

import subprocess
import sys
from importlib import resources
from pathlib import Path

import pytest


def test_the_package_carries_the_pep_561_marker() -> None:
    assert (resources.files("fleetform") / "py.typed").is_file()


@pytest.mark.slow
def test_mypy_checks_a_users_robot_against_the_robot_protocol(tmp_path: Path) -> None:
    script = tmp_path / "lab.py"
    # a robot of one's own whose walk answers text where the protocol wants a WalkResult
    script.write_text(
        "from fleetform.robot import Robot\n"
        "from fleetform.plan import plan_formation\n"
        "class Lab:\n"
        "    def walk(self, distance_m: float) -> str:\n"
        "        return 'done'\n"
        "def use(robot: Robot) -> None: ...\n"
        "use(Lab())\n"
        "reveal_type(plan_formation)\n"
    )
    out = subprocess.run(
        [sys.executable, "-m", "mypy", "--strict", "--no-incremental", str(script)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    ).stdout
    assert "import-untyped" not in out and "missing library stubs" not in out
    assert "def (" in out  # the function's real signature, not Any
    assert 'incompatible type "Lab"; expected "Robot"' in out
