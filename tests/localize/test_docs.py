"""docs/localize.md says what "auto" does above 40 robots, as the code does it: `"sound"` with a
sensing range and sharp noise bounds, else the paper's result or `"consistent"` (its "Limits" once
said `"consistent"` alone, beside sections saying `"sound"`)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from fleetform.localize import (
    IDENTIFICATIONS,
    NoiseBounds,
    localize,
    random_fleet,
    simulate_reports,
)

DOC = Path(__file__).resolve().parents[2] / "docs" / "localize.md"


def _bullets() -> list[str]:
    """The page's bullets ("* ..." with their continuation lines), one string each."""
    out: list[str] = []
    for line in DOC.read_text().splitlines():
        if re.match(r"\s*\* ", line):
            out.append(line.strip())
        elif out and line.startswith("  ") and line.strip():
            out[-1] += " " + line.strip()
        else:
            out.append("")
    return [b for b in out if b]


def test_every_bullet_on_fleets_above_40_robots_names_sound():
    beyond = r"\b(above|beyond) 40 robots|40 robots[^.]*\b(above|beyond)\b"
    above = [b for b in _bullets() if re.search(beyond, b)]
    assert above
    for bullet in above:
        assert '"sound"' in bullet, bullet[:160]


def test_the_documented_identification_values_are_every_one():
    line = next(x for x in DOC.read_text().splitlines() if x.startswith("loc.identification"))
    for name in IDENTIFICATIONS:
        if name != "auto":
            assert f'"{name}"' in line, name


def _fleet():
    p = random_fleet(60, rng=3)
    return simulate_reports(p, position_noise=0.2, orientation_noise_deg=1.0, rng=4)


def test_auto_above_40_robots_is_sound_by_default():
    assert localize(_fleet()).identification == "sound"


@pytest.mark.parametrize(
    "kw",
    [
        {"sensing_range": None},
        {"noise": None},
        {"noise": NoiseBounds(position_noise=0.2, orientation_noise_deg=1.0, sharp_range=False)},
    ],
    ids=["no range", "no bounds", "not sharp"],
)
def test_auto_above_40_robots_without_what_sound_needs_is_the_paper_or_consistent(kw):
    assert localize(_fleet(), **kw).identification in ("paper", "consistent")


def test_the_documented_reports_localize_ready(tmp_path, capsys):
    # The example was a 2-robot fleet whose robot 0 listed 2 neighbours: one stayed unidentified.
    import json

    from fleetform.cli import main

    block = re.search(r"REPORTS\.json: .*?```json\n(.*?)```", DOC.read_text(), flags=re.S)
    assert block is not None
    reports = tmp_path / "reports.json"
    reports.write_text(block[1])
    with pytest.raises(SystemExit) as exc:
        main(["localize", str(reports), "--json"])
    assert exc.value.code in (0, None)
    result = json.loads(capsys.readouterr().out)
    assert result["ready"] and result["unidentified"] == [] and result["must_search"] == []
    assert len(result["positions"]) == len(json.loads(block[1]))


def test_the_default_sensing_range_is_the_3_625_m_the_page_names():
    """It was 1.45 * 2.0 / 0.8 = 3.6249999999999996, shown so in help(localize)."""
    import pydoc

    from fleetform.localize import DEFAULT_SENSING_RANGE, NAO_SENSING_RANGE
    from fleetform.profile import PROFILES

    assert DEFAULT_SENSING_RANGE == 3.625 == PROFILES["paper-sim"].sensing_range
    assert DEFAULT_SENSING_RANGE == pytest.approx(NAO_SENSING_RANGE * 2.0 / 0.8)
    assert "`DEFAULT_SENSING_RANGE = 3.625` m" in DOC.read_text()
    shown = pydoc.render_doc(localize, renderer=pydoc.plaintext)
    assert re.search(r"sensing_range\b[^,]*= 3\.625,", shown)  # (pydoc's annotation text varies)
