"""``fleetform localize`` command."""

from __future__ import annotations

import json

import numpy as np
import pytest
from numpy.testing import assert_allclose

from fleetform.cli import main


def run(argv, capsys):
    try:
        main(argv)
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_an_unsafe_plan_from_localize_exits_1_and_is_still_written(tmp_path, capsys):
    # Two robots 0.5 m apart swapping places head-on with 0.24 m discs, as `fleetform plan`'s
    # test has them: localize --plan said NOT safe and exited 0, so a script walked it. The
    # warning names the two robots by their ids (it named neither).
    reports = tmp_path / "reports.json"
    reports.write_text(
        json.dumps(
            [
                {"id": 70, "count": 1, "neighbors": [[0.5, 0]]},
                {"id": 90, "count": 1, "neighbors": [[-0.5, 0]]},
            ]
        )
    )
    plan = tmp_path / "plan.json"
    argv = ["localize", str(reports), "--plan", str(plan), "--radius", "0.24"]
    code, _out, err = run([*argv, "--spacing", "0.5", "--angle", "80"], capsys)
    assert code == 1 and "plan is NOT safe: robot 70 and robot 90 come within" in err
    stats = json.loads(plan.read_text())["stats"]
    assert stats["safe"] is False and stats["closest_pair_names"] == ["robot 70", "robot 90"]
    code, _out, _err = run([*argv, "--spacing", "2.0"], capsys)
    assert code == 0


def test_localize_plan_walks_at_the_profiles_speed_as_plan_does(tmp_path, capsys):
    """``localize REPORTS --profile P --plan OUT`` planned at 0.1 m/s whatever P's max_speed,
    while ``plan POSITIONS --profile P`` walked at it: the two plans' durations differed."""
    profile = tmp_path / "slow.json"
    profile.write_text(json.dumps({"base": "paper-sim", "name": "slow", "max_speed": 0.05}))
    reports, positions = tmp_path / "reports.json", tmp_path / "positions.json"
    argv = ["localize", "--simulate", "6", "--seed", "1", "-o", str(reports)]
    assert run(argv, capsys)[0] == 0
    from_localize, from_plan = tmp_path / "a.json", tmp_path / "b.json"
    argv = ["localize", str(reports), "--profile", str(profile), "-o", str(positions)]
    code, _out, err = run([*argv, "--plan", str(from_localize)], capsys)
    assert code == 0, err
    code, _out, err = run(
        ["plan", str(positions), "--profile", str(profile), "-o", str(from_plan)], capsys
    )
    assert code == 0, err
    a, b = (json.loads(p.read_text()) for p in (from_localize, from_plan))
    assert a["max_speed"] == b["max_speed"] == 0.05
    for key in ("spacing", "angle_deg", "radius"):
        assert a[key] == b[key]
    assert_allclose(
        [t["duration"] for t in a["trajectories"]], [t["duration"] for t in b["trajectories"]]
    )


def test_simulate_at_another_spacing_scales_the_sensing_range_too(tmp_path, capsys):
    """--simulate --spacing 5 scaled the fleet and the noise but kept the range at 3.625 m:
    nobody saw anybody (every count 0, exit 0). Now the reports are those at 2.0 m scaled, and
    they localize with the profile of that scale."""
    reports = {}
    for spacing in ("2.0", "5"):
        path = tmp_path / f"r{spacing}.json"
        argv = ["localize", "--simulate", "15", "--seed", "3", "--spacing", spacing]
        assert run([*argv, "-o", str(path)], capsys)[0] == 0
        reports[spacing] = json.loads(path.read_text())
    assert [r["count"] for r in reports["5"]] == [r["count"] for r in reports["2.0"]]
    assert sum(r["count"] for r in reports["5"]) > 0
    for small, large in zip(reports["2.0"], reports["5"], strict=True):
        assert_allclose(
            np.reshape(large["neighbors"], (-1, 2)), 2.5 * np.reshape(small["neighbors"], (-1, 2))
        )
    profile = tmp_path / "prof.json"
    profile.write_text(
        json.dumps(
            {"base": "paper-sim", "spacing": 5, "sensing_range": 9.0625, "position_noise": 0.5}
        )
    )
    code, out, err = run(["localize", str(tmp_path / "r5.json"), "--profile", str(profile)], capsys)
    assert code == 0 and "NOT READY" not in out and "unidentified: 0" in out, err
    # a profile's fleet scales as a whole too: its noise was kept in metres (0.1 m for the nao
    # profile at any --spacing), a fraction of d_e without a profile
    nao = {}
    for spacing in ("0.8", "1.6"):
        path = tmp_path / f"n{spacing}.json"
        argv = ["localize", "--simulate", "8", "--seed", "2", "--profile", "nao"]
        assert run([*argv, "--spacing", spacing, "-o", str(path)], capsys)[0] == 0
        nao[spacing] = json.loads(path.read_text())
    for small, large in zip(nao["0.8"], nao["1.6"], strict=True):
        assert_allclose(
            np.reshape(large["neighbors"], (-1, 2)), 2.0 * np.reshape(small["neighbors"], (-1, 2))
        )


def test_reports_at_another_scale_are_told_what_sets_the_range_and_the_bounds(tmp_path, capsys):
    """Robots spaced 5 m apart: "beyond the sensing range 3.625 m" and, with --sensing-range,
    "the noise bounds cannot explain" did not say that both are the profile's, nor that
    --profile FILE sets them."""
    from fleetform.errors import SensingRangeError
    from fleetform.localize import parse_reports

    reports = tmp_path / "r.json"
    argv = ["localize", "--simulate", "15", "--seed", "3", "--spacing", "5", "-o", str(reports)]
    assert run(argv, capsys)[0] == 0
    out = tmp_path / "p.json"
    code, _, err = run(["localize", str(reports), "-o", str(out)], capsys)
    assert code == 2 and err.count("\n") == 1 and not out.exists()
    assert "is beyond the sensing range 3.625 m" in err
    assert "the sensing range 3.625 m and the noise bounds (0.2 m, +-1 deg) are paper-sim's" in err
    assert "set by --profile FILE, e.g. {" in err
    argv = ["localize", str(reports), "--sensing-range", "9.0625"]
    code, _, err = run([*argv, "-o", str(out)], capsys)
    assert code == 2 and err.count("\n") == 1 and not out.exists()
    assert "9.0625 m is --sensing-range's, the noise bounds (0.2 m, +-1 deg) are paper-sim's" in err
    code, text, _ = run(argv, capsys)  # the summary says it too, after its warnings
    assert code == 0 and "NOT READY" in text and "note: the sensing range 9.0625 m is" in text
    # the library's message knows no CLI: no option in it
    with pytest.raises(SensingRangeError) as exc:
        parse_reports(json.loads(reports.read_text()))
    assert "--profile" not in str(exc.value)


def test_reports_at_the_profiles_scale_are_not_sent_to_another_profile(tmp_path, capsys):
    """Two robots' reports left out of a fleet at the right scale: the warnings said so, and a
    note then sent the user to a profile of another scale, which was not the fault."""
    reports = tmp_path / "r.json"
    assert run(["localize", "--simulate", "40", "--seed", "1", "-o", str(reports)], capsys)[0] == 0
    kept = [r for r in json.loads(reports.read_text()) if r["id"] not in (5, 17)]
    (tmp_path / "some.json").write_text(json.dumps(kept))
    code, text, _ = run(["localize", str(tmp_path / "some.json"), "--profile", "paper-sim"], capsys)
    assert code == 0 and "WARNING" in text and "note:" not in text, text


def test_simulate_localize_plan(tmp_path, capsys):
    reports = tmp_path / "reports.json"
    truth = tmp_path / "truth.json"
    code, out, _ = run(
        ["localize", "--simulate", "8", "--seed", "4", "-o", str(reports), "--truth", str(truth)],
        capsys,
    )
    assert code == 0 and "wrote" in out
    doc = json.loads(reports.read_text())
    assert len(doc) == 8 and doc[0].keys() == {"id", "count", "neighbors"}
    positions = tmp_path / "positions.json"
    plan = tmp_path / "plan.json"
    code, out, err = run(
        ["localize", str(reports), "-o", str(positions), "--plan", str(plan)], capsys
    )
    assert code == 0, err
    pos = json.loads(positions.read_text())
    assert len(pos["positions"]) == 8
    assert pos["ids"] == list(range(8))
    assert pos["spacing"] == 2.0 and pos["angle_deg"] == 30.0 and pos["radius"] == 0.2
    assert pos["positions"][pos["common_frame_robot"]] == [0.0, 0.0]
    assert all(i < k for i, k in pos["pairs"])
    p = json.loads(plan.read_text())
    assert len(p["assignment"]) == 8 and len(p["trajectories"]) == 8
    # POSITIONS.json is the planner's INPUT.json.
    code, _, err = run(["plan", str(positions)], capsys)
    assert code == 0, err


def test_simulated_reports_with_ids_localize_by_their_ids(tmp_path, capsys):
    """--simulate had no way to write neighbor_ids, so --identification given had no reports to
    read but hand-made ones."""
    reports, truth = tmp_path / "reports.json", tmp_path / "truth.json"
    code, out, err = run(
        ["localize", "--simulate", "12", "--seed", "2", "--with-ids", "--noise", "0"]
        + ["--orientation-noise", "0", "-o", str(reports), "--truth", str(truth)],
        capsys,
    )
    assert code == 0 and "each naming the robots it saw" in out, err
    doc = json.loads(reports.read_text())
    p_world = np.array(json.loads(truth.read_text())["positions"])
    for r in doc:  # each neighbour named by the robot it is: its true relative position
        assert len(r["neighbor_ids"]) == r["count"] > 0
        assert_allclose(r["neighbors"], p_world[r["neighbor_ids"]] - p_world[r["id"]], atol=1e-9)
    positions = tmp_path / "positions.json"
    code, out, err = run(
        ["localize", str(reports), "--identification", "given", "-o", str(positions), "--json"],
        capsys,
    )
    assert code == 0, err
    result = json.loads(out)
    assert result["ready"] and result["identification"] == "given" and not result["unidentified"]
    pos = json.loads(positions.read_text())
    where = np.array(pos["positions"])[np.argsort(pos["ids"])]
    k = pos["common_frame_robot"]  # (fixed frames parallel to the world's: a translation)
    assert_allclose(where, p_world - p_world[k], atol=1e-6)
    code, _, err = run(["localize", str(reports), "--with-ids"], capsys)
    assert code == 2 and "--with-ids: only with --simulate N" in err


def test_json_output(tmp_path, capsys):
    reports = tmp_path / "r.json"
    run(["localize", "--simulate", "5", "--seed", "1", "-o", str(reports)], capsys)
    code, out, _ = run(["localize", str(reports), "--json", "--method", "chain"], capsys)
    assert code == 0
    doc = json.loads(out)
    assert doc["ready"] and len(doc["positions"]) == 5 and doc["must_search"] == []


BAD = [
    ([], "empty"),
    ([{"id": 0, "count": 3, "neighbors": [[1.0, 0.0]]}], "robot 0"),
    (
        [{"id": 0, "count": 1, "neighbors": [[1.0, 0.0]]}, {"id": 0, "count": 0, "neighbors": []}],
        "appears twice",
    ),
    (
        [{"id": 0, "count": 0, "neighbors": []}, {"id": 1, "count": 0, "neighbors": []}],
        "nobody saw anybody",
    ),
    ([{"id": 4, "count": 1, "neighbors": [[0.0, 50.0]]}], "beyond the sensing range"),
    ([{"id": True, "count": 1, "neighbors": [[1.0, 0.0]]}], "field 'id'"),
    ([{"id": 0, "count": 1, "neighbors": [[1.0, False]]}], "field 'neighbors.0.1'"),
    (
        [
            {"id": 0, "count": 1, "neighbors": [[2.0, 0.0]]},
            {"id": 1, "count": 1, "neighbors": [[-2.0, 0.0]]},
            {"id": 2, "count": 0, "neighbors": []},
        ],
        "must search again",
    ),
]


@pytest.mark.parametrize(("data", "match"), BAD)
def test_bad_input_one_line_exit_2_nothing_written(tmp_path, capsys, data, match):
    src = tmp_path / "r.json"
    src.write_text(json.dumps(data))
    out = tmp_path / "pos.json"
    plan = tmp_path / "plan.json"
    code, _, err = run(["localize", str(src), "-o", str(out), "--plan", str(plan)], capsys)
    assert code == 2
    assert err.count("\n") == 1 and match in err
    assert not out.exists() and not plan.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]


@pytest.mark.parametrize(
    "data", [d for d, m in BAD if m not in ("nobody saw anybody", "must search again")]
)
def test_a_malformed_report_names_its_file(tmp_path, capsys, data):
    # (as plan's messages do: "fleetform: error: r.json: reports[0] (robot 0): field ...")
    src = tmp_path / "r.json"
    src.write_text(json.dumps(data))
    code, _, err = run(["localize", str(src)], capsys)
    assert code == 2 and err.startswith(f"fleetform: error: {src}: reports")


def test_a_malformed_rescan_names_its_file(tmp_path, capsys):
    reports = tmp_path / "r.json"
    run(["localize", "--simulate", "4", "--seed", "1", "-o", str(reports)], capsys)
    rescans = tmp_path / "again.json"
    rescans.write_text(json.dumps([{"id": 0, "count": 1, "neighbors": [[1.0, "a"]]}]))
    code, _, err = run(["localize", str(reports), "--rescans", str(rescans)], capsys)
    assert code == 2 and err.startswith(f"fleetform: error: {rescans}: rescans[0]"), err


def test_bad_files_and_options(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    code, _, err = run(["localize", str(bad)], capsys)
    assert code == 2 and "malformed JSON" in err
    code, _, err = run(["localize", str(tmp_path / "missing.json")], capsys)
    assert code == 2 and "cannot read" in err
    code, _, err = run(["localize"], capsys)
    assert code == 2 and "REPORTS.json" in err
    good = tmp_path / "r.json"
    run(["localize", "--simulate", "4", "-o", str(good)], capsys)
    code, _, err = run(["localize", str(good), "--method", "bfs"], capsys)
    assert code == 2 and "method" in err
    code, _, err = run(["localize", str(good), "--epsilon", "0"], capsys)
    assert code == 2 and "epsilon" in err


def test_ambiguous_fleet_json_lists_them_and_no_positions_are_written(tmp_path, capsys):
    # Robots 2 and 3 see only their hubs 0 and 1, from the same offset: they cannot be told apart.
    reps = [
        {"id": 0, "count": 2, "neighbors": [[0.0, 3.0], [3.0, 0.0]]},
        {"id": 1, "count": 2, "neighbors": [[0.0, 3.0], [-3.0, 0.0]]},
        {"id": 2, "count": 1, "neighbors": [[0.0, -3.0]]},
        {"id": 3, "count": 1, "neighbors": [[0.0, -3.0]]},
        {"id": 4, "count": 2, "neighbors": [[-3.0, 0.0], [3.0, 0.0]]},
    ]
    src = tmp_path / "r.json"
    src.write_text(json.dumps(reps))
    code, out, _ = run(["localize", str(src), "--json"], capsys)
    assert code == 0
    doc = json.loads(out)
    assert not doc["ready"]
    assert sorted(map(tuple, doc["ambiguous"])) == [(0, 0), (1, 0), (2, 0), (3, 0)]
    assert {2, 3} <= set(doc["must_search"])
    code, out, err = run(["localize", str(src), "-o", str(tmp_path / "pos.json")], capsys)
    assert code == 2 and "must search again" in err
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]


def test_rescans_settle_an_ambiguous_fleet(tmp_path, capsys):
    # Benchmark fleet 252 (15 robots): ambiguous after the first search; the robots that must
    # search again do so twice and the fleet is ready, every identity right.
    from fleetform.localize import (
        localize,
        random_fleet,
        reports_to_json,
        simulate_reports,
    )

    noise = {"position_noise": 0.2, "orientation_noise_deg": 1.0}
    p_world = random_fleet(15, rng=252)
    reps = simulate_reports(p_world, rng=10_252, **noise)
    must = list(localize(reps).must_search)
    again = []
    for k in (1, 2):
        again += simulate_reports(p_world, rng=[252, k], robots=must, **noise)
    reports, rescans = tmp_path / "r.json", tmp_path / "again.json"
    reports.write_text(json.dumps(reports_to_json(reps)))
    rescans.write_text(json.dumps(reports_to_json(again)))
    code, out, _ = run(["localize", str(reports)], capsys)
    assert code == 0 and "NOT READY" in out and "ambiguous" in out
    positions = tmp_path / "p.json"
    code, out, err = run(
        ["localize", str(reports), "--rescans", str(rescans), "-o", str(positions)], capsys
    )
    assert code == 0, err
    assert f"searches made again: {2 * len(must)} used" in out and "NOT READY" not in out
    assert len(json.loads(positions.read_text())["positions"]) == 15
    code, out, _ = run(["localize", str(reports), "--rescans", str(reports), "--json"], capsys)
    assert code == 0 and json.loads(out)["rescans_used"] == 15
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"id": 0}))
    code, _, err = run(["localize", str(reports), "--rescans", str(bad)], capsys)
    assert code == 2 and "expected a JSON list" in err


def test_nao_scale_reports_localize_with_the_nao_profile(tmp_path, capsys):
    reports = tmp_path / "r.json"
    code, _, _ = run(
        [
            "localize",
            "--simulate",
            "6",
            "--profile",
            "nao",
            "--noise",
            "0.05",
            "--seed",
            "3",
            "-o",
            str(reports),
        ],
        capsys,
    )
    assert code == 0
    code, text, _ = run(["localize", str(reports), "--profile", "nao", "--json"], capsys)
    assert code == 0
    out = json.loads(text)
    assert out["ready"] and len(out["ids"]) == 6


def test_search_again_makes_a_simulated_fleet_ready_that_its_first_search_left_open(
    tmp_path, capsys
):
    # 100 robots, seed 2: the first search (the reports --simulate writes) leaves 6 robots to
    # search again; --search-again localizes the same fleet as it would localize itself
    reports = tmp_path / "reports.json"
    assert run(["localize", "--simulate", "100", "--seed", "2", "-o", str(reports)], capsys)[0] == 0
    code, out, _ = run(["localize", str(reports), "--json"], capsys)
    first = json.loads(out)
    assert code == 0 and not first["ready"] and len(first["must_search"]) == 6
    positions, truth = tmp_path / "positions.json", tmp_path / "truth.json"
    argv = ["localize", "--simulate", "100", "--seed", "2", "--search-again"]
    code, out, err = run([*argv, "-o", str(positions), "--truth", str(truth)], capsys)
    assert code == 0, err
    assert "robot(s) stepped aside" in out and "NOT READY" not in out
    # the robots that stayed kept their searches, counted as made again: the summary says so
    assert "searches made again:" in out and "count as searches from the same spot" in out
    doc = json.loads(positions.read_text())
    assert len(doc["positions"]) == 100 and doc["ids"] == list(range(100))
    assert len(json.loads(truth.read_text())["positions"]) == 100  # where they stand at the end
    code, out, _ = run([*argv, "--json"], capsys)
    again = json.loads(out)
    assert again["ready"] and again["steps_aside"] + again["rescans"] >= 1
    assert len(again["positions"]) == 100


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--search-again"], "only with --simulate"),
        (["--simulate", "50", "--search-again", "--identification", "paper"], "auto"),
        (["--simulate", "5", "--search-again", "--with-ids"], "--with-ids: not with --search"),
    ],
)
def test_search_again_needs_a_simulated_fleet(tmp_path, capsys, argv, match):
    out = tmp_path / "positions.json"
    code, _, err = run(["localize", *argv, "-o", str(out)], capsys)
    assert code == 2 and match in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


@pytest.mark.parametrize(
    "given",
    [
        ["--truth", "{tmp}/t.json"],
        ["--seed", "0"],  # the default, given: refused too
        ["--noise", "0.2"],
        ["--orientation-noise", "2"],
        ["--with-ids"],
    ],
)
def test_options_of_a_simulated_fleet_are_refused_with_reports(tmp_path, capsys, given):
    """They were silently ignored: `--truth T.json` wrote nothing, `--noise` changed nothing."""
    reports = tmp_path / "r.json"
    code, _, err = run(["localize", "--simulate", "4", "-o", str(reports)], capsys)
    assert code == 0, err
    given = [a.replace("{tmp}", str(tmp_path)) for a in given]
    code, out, err = run(["localize", str(reports), *given], capsys)
    assert code == 2 and out == ""
    assert err.strip().splitlines() == [f"fleetform: error: {given[0]}: only with --simulate N"]
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]


@pytest.mark.parametrize(
    ("given", "named"),
    [
        # localize --simulate 4 --with-ids --identification given --method chain --epsilon 0.3
        # exited 0 and wrote the reports: the three did nothing
        (["--with-ids", "--identification", "given", "--method", "chain", "--epsilon", "0.3"],
         "--identification, --method, --epsilon"),
        (["--identification", "auto"], "--identification"),  # the default, given: refused too
        (["--method", "lsq"], "--method"),
        (["--angle", "40"], "--angle"),
        (["--radius", "0.3"], "--radius"),
    ],
)  # fmt: skip
def test_options_that_only_localize_are_refused_with_simulate_alone(tmp_path, capsys, given, named):
    reports = tmp_path / "r.json"
    code, out, err = run(["localize", "--simulate", "4", *given, "-o", str(reports)], capsys)
    assert code == 2 and out == ""
    assert err.strip().splitlines() == [
        f"fleetform: error: {named}: --simulate N alone only writes reports; localize them "
        "(localize REPORTS.json ...), or add --search-again"
    ]
    assert not reports.exists()


def test_options_that_localize_are_taken_with_search_again(tmp_path, capsys):
    positions = tmp_path / "p.json"
    argv = ["localize", "--simulate", "6", "--search-again", "--method", "chain"]
    code, _, err = run([*argv, "--epsilon", "0.7", "--angle", "40", "-o", str(positions)], capsys)
    assert code == 0, err
    doc = json.loads(positions.read_text())
    assert doc["method"] == "chain" and doc["angle_deg"] == 40


def test_a_simulated_fleets_defaults_apply_when_not_given(capsys):
    code, default, _ = run(["localize", "--simulate", "4"], capsys)
    assert code == 0
    code, given, _ = run(
        ["localize", "--simulate", "4", "--seed", "0", "--noise", "0.1"]
        + ["--orientation-noise", "1"],
        capsys,
    )
    assert code == 0 and json.loads(given) == json.loads(default)


def test_a_simulated_fleet_takes_the_profiles_noise_when_none_is_given(tmp_path, capsys):
    """`--profile nao` simulated 0.1 x d_e = 0.08 m and 1 degree, not the profile's bounds, 0.1 m
    and 2 degrees, as its summary said."""
    default, given = tmp_path / "default.json", tmp_path / "given.json"
    argv = ["localize", "--simulate", "4", "--profile", "nao"]
    code, out, err = run([*argv, "-o", str(default)], capsys)
    assert code == 0 and "noise disc 0.1 m, compass +-2 deg" in out + err
    more = ["--noise", "0.125", "--orientation-noise", "2", "-o", str(given)]
    code, _, _ = run([*argv, *more], capsys)
    assert code == 0 and json.loads(given.read_text()) == json.loads(default.read_text())


@pytest.mark.parametrize(
    "given, words",
    [
        (["--noise", "100"], "--noise: must be within [0, 0.5] (a fraction of d_e), got 100.0"),
        (["--noise", "-1"], "--noise: must be within [0, 0.5]"),
        (["--orientation-noise", "400"], "--orientation-noise: must be within [0, 30] (degrees)"),
        (["--orientation-noise", "-1"], "--orientation-noise: must be within [0, 30]"),
    ],
)
def test_a_simulated_fleets_noise_is_bounded_as_the_monte_carlo_studys(
    tmp_path, capsys, given, words
):
    """`--noise 100` made reports with a 200 m error disc; `montecarlo` stops at 0.5 d_e."""
    out = tmp_path / "r.json"
    code, _, err = run(["localize", "--simulate", "5", *given, "-o", str(out)], capsys)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith(f"fleetform: error: {words}")
    assert not out.exists()


def test_localize_and_montecarlo_bound_the_observation_noise_in_the_same_words(tmp_path, capsys):
    _, _, localize = run(["localize", "--simulate", "5", "--noise", "0.6"], capsys)
    args = ["montecarlo", "--runs", "1", "--noise-distance", "0.6", "--out", str(tmp_path / "m")]
    _, _, montecarlo = run(args, capsys)
    assert localize.replace("--noise:", "--noise-distance:") == montecarlo
    assert "must be within [0, 0.5] (a fraction of d_e), got 0.6" in localize


def test_search_again_holds_the_fleet_to_the_noise_it_is_simulated_with(tmp_path, capsys):
    """--noise 0.2 draws errors up to 0.4 m; the fleet was held to the default 0.2 m bounds, and
    the sound identification then named wrong robots (2 of 300 robots' detections)."""
    import numpy as np

    from fleetform.localize import neighbours_in_range

    truth = tmp_path / "truth.json"
    argv = ["localize", "--simulate", "300", "--search-again", "--noise", "0.2", "--json"]
    code, out, err = run([*argv, "--truth", str(truth)], capsys)
    assert code == 0, err
    doc = json.loads(out)
    seen = neighbours_in_range(np.array(json.loads(truth.read_text())["positions"]), 3.625)
    wrong = sum(
        int(k >= 0 and k != seen[i][j])
        for i, row in enumerate(doc["neighbor_ids"])
        for j, k in enumerate(row)
    )
    assert doc["identification"] == "sound" and wrong == 0


def test_reports_of_a_shorter_range_are_named_as_such(tmp_path, capsys):
    """Reports of NAOs (seen up to 1.45 m) localized without --profile (3.625 m, every robot
    within it seen) disagree with their map. The message said only that identities were likely
    wrong; it names two robots the map puts in sight of each other that did not see each other,
    their distance, and the likely cause, and --json lists every such pair."""
    reports = tmp_path / "r.json"
    argv = ["localize", "--simulate", "6", "--seed", "1", "--profile", "nao", "-o", str(reports)]
    assert run(argv, capsys)[0] == 0
    code, _, err = run(["localize", str(reports), "-o", str(tmp_path / "p.json")], capsys)
    assert code == 2 and err.count("\n") == 1, err
    assert "neither saw the other" in err and "shorter sensing range" in err
    code, out, _ = run(["localize", str(reports), "--json"], capsys)
    result = json.loads(out)
    assert result["disagreements"] == len(result["unseen"]) > 0
    a, b, d = result["unseen"][0]
    assert f"robots {a} and {b} {d:.2f} m apart" in err
    assert all(1.45 < d < 3.625 for _, _, d in result["unseen"])


def test_nao_reports_given_no_profile_are_told_to_give_the_nao_profile(tmp_path, capsys):
    """A mission's own reports (a NAO fleet, 0.8 m apart) given to localize without a profile
    were told only of "robots at another scale" and a 5 m profile file as the example."""
    reports = tmp_path / "r.json"
    argv = ["localize", "--simulate", "8", "--seed", "1", "--profile", "nao", "-o", str(reports)]
    assert run(argv, capsys)[0] == 0
    code, _, err = run(["localize", str(reports), "-o", str(tmp_path / "p.json")], capsys)
    assert code == 2 and err.count("\n") == 1
    assert "a NAO fleet's scale (d_e 0.8 m)" in err and "give --profile nao" in err
    code, _, err = run(
        ["localize", str(reports), "--profile", "nao", "-o", str(tmp_path / "p.json")], capsys
    )
    assert code == 0, err
