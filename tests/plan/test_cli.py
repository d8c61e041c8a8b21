import json

import pytest

from fleetform.cli import main


def run(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    out = capsys.readouterr()
    return exc.value.code, out.out, out.err


def test_plan_from_file_writes_plan_json_and_plot(tmp_path, capsys):
    inp = tmp_path / "in.json"
    inp.write_text(json.dumps({"positions": [[0, 0], [1.5, 0.2], [0.3, 1.7], [2.0, 2.0]]}))
    out = tmp_path / "plan.json"
    png = tmp_path / "plan.png"
    code, text, _ = run(["plan", str(inp), "-o", str(out), "--plot", str(png)], capsys)
    assert code == 0
    doc = json.loads(out.read_text())
    for key in (
        "leader",
        "slots",
        "parent",
        "assignment",
        "schedule",
        "pyramid_frame",
        "trajectories",
        "stats",
    ):
        assert key in doc
    assert set(doc["trajectories"][0]) >= {
        "robot",
        "goal",
        "heading_deg",
        "distance",
        "start",
        "duration",
    }
    assert set(doc["stats"]) >= {
        "total_distance",
        "max_distance",
        "crossings",
        "min_clearance",
        "safe",
        "plan_seconds",
    }
    assert set(doc["pyramid_frame"]) == {"origin", "beta_deg"}
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "SAFE" in text


def test_an_unsafe_plan_exits_1_and_is_still_written(tmp_path, capsys):
    # Two robots swapping places head-on (test_unsafe_plan_says_so_loudly): a script that checks
    # the exit code must not walk it; PLAN.json and the figure are there to look at.
    inp = tmp_path / "in.json"
    inp.write_text(
        json.dumps(
            {"positions": [[0, 0], [0.5, 0]], "radius": 0.24, "spacing": 0.5, "angle_deg": 80}
        )
    )
    out, png = tmp_path / "plan.json", tmp_path / "plan.png"
    code, text, err = run(["plan", str(inp), "-o", str(out), "--plot", str(png)], capsys)
    assert code == 1
    assert json.loads(out.read_text())["stats"]["safe"] is False and png.is_file()
    assert "NOT SAFE" in text and "fleetform: warning: plan is NOT safe" in err
    code, text, _ = run(["plan", str(inp), "--json"], capsys)
    assert code == 1 and json.loads(text)["stats"]["safe"] is False


def test_plan_random_json(capsys):
    code, text, _ = run(["plan", "--random", "12", "--seed", "3", "--json"], capsys)
    assert code == 0
    assert len(json.loads(text)["assignment"]) == 12


BAD = [
    ('{"positions": [[0, 0], [NaN, 1]]}', "positions"),
    ('{"positions": [[0, 0], [Infinity, 1]]}', "positions"),
    ('{"positions": [[true, 0], [3, 1]]}', "positions"),
    ('{"positions": [[0, 0], ["3", 1]]}', "positions"),
    ('{"positions": [[0, 0, 1]]}', "positions"),
    ('{"positions": []}', "positions"),
    ('{"positions": [[0, 0], [0.1, 0]]}', "robot 0 and robot 1"),
    ('{"positions": [[0, 0], [3, 0]], "spacing": 0.2}', "spacing"),
    ('{"positions": [[0, 0], [3, 0]], "angle_deg": 95}', "angle_deg"),
    ('{"positions": [[0, 0], [3, 0]], "angle_deg": 0}', "angle_deg"),
    ('{"positions": [[0, 0], [3, 0]', "malformed JSON"),
    ("[1, 2, 3]", "JSON object"),
    ('{"robots": []}', "positions"),
    ('{"positions": [[0, 0], [3, 0]], "ids": [4]}', "ids: 1 ids for 2 positions"),
    ('{"positions": [[0, 0], [3, 0]], "ids": [4, 4]}', "ids: robot id(s) [4] appear twice"),
    ('{"positions": [[0, 0], [3, 0]], "ids": [4, true]}', "ids.1"),
    # REPORTS.json's rule: 2**63 went into PLAN.json although localize refuses it
    ('{"positions": [[0, 0], [3, 0]], "ids": [4, 9223372036854775808]}', "'ids.1': robot id must"),
    ('{"positions": [[0, 0], [3, 0]], "ids": [4, "5"]}', "'ids.1': robot id must be a whole"),
    ('{"positions": [[0, 0], [3, 0]], "ids": [4, 4.5]}', "'ids.1': robot id must be a whole"),
    ('{"positions": [[0, 0], [3, 0]], "ids": [4, 4.0]}', "ids: robot id(s) [4] appear twice"),
]


def test_ids_written_as_whole_floats_are_read_as_reports_read_them(tmp_path, capsys):
    """ "ids": [1.0, 2.0, 3.0] was refused ("Input should be a valid integer"), where REPORTS.json
    takes 2.0 as robot 2."""
    inp = tmp_path / "in.json"
    inp.write_text(json.dumps({"positions": [[0, 0], [3, 0], [0, 3]], "ids": [1.0, 2.0, 3.0]}))
    code, text, _ = run(["plan", str(inp), "--json"], capsys)
    assert code == 0 and json.loads(text)["ids"] == [1, 2, 3]


@pytest.mark.parametrize("text,match", BAD)
def test_bad_input_one_line_exit_2_nothing_written(tmp_path, capsys, text, match):
    inp = tmp_path / "in.json"
    inp.write_text(text)
    out = tmp_path / "plan.json"
    code, _, err = run(["plan", str(inp), "-o", str(out)], capsys)
    assert code == 2
    assert match in err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()


def test_a_repeated_id_in_a_large_input_is_refused_with_the_same_message():
    """100,000 robots, two ids twice: each id was counted over the whole list (79 s to refuse)."""
    from fleetform.errors import InputError
    from fleetform.plan import parse_plan_input

    n = 100_000
    ids = list(range(n))
    ids[-1], ids[-2] = 5, 17
    doc = {"positions": [[3.0 * i, 0.0] for i in range(n)], "ids": ids}
    with pytest.raises(InputError, match=r"^big.json: ids: robot id\(s\) \[5, 17\] appear twice$"):
        parse_plan_input(doc, "big.json")


def test_localizes_other_outputs_given_to_plan_are_named_with_what_to_give(tmp_path, capsys):
    """`localize --json | plan -` said "unknown field 'ready'" and a --truth file "unknown field
    'seed'": neither said what the file was or what plan takes."""
    reports, truth = tmp_path / "r.json", tmp_path / "t.json"
    argv = ["localize", "--simulate", "4", "--seed", "1", "-o", str(reports), "--truth", str(truth)]
    assert run(argv, capsys)[0] == 0
    result = tmp_path / "result.json"
    code, text, _ = run(["localize", str(reports), "--json"], capsys)
    result.write_text(text)
    plan = tmp_path / "plan.json"
    assert run(["plan", "--random", "3", "-o", str(plan)], capsys)[0] == 0
    for path, what in (
        (result, "this is `fleetform localize --json`'s output, not POSITIONS.json"),
        (truth, "this is `fleetform localize --simulate --truth`'s file of true positions"),
        (plan, "this is PLAN.json"),
    ):
        code, _, err = run(["plan", str(path)], capsys)
        assert code == 2 and err.startswith(f"fleetform: error: {path}: {what}"), err
        assert err.count("\n") == 1 and "unknown field" not in err
    assert "written by `localize -o FILE`" in run(["plan", str(result)], capsys)[2]
    doc = json.loads(truth.read_text())
    del doc["seed"]  # as the message says: the true positions, planned
    truth.write_text(json.dumps(doc))
    assert run(["plan", str(truth)], capsys)[0] == 0


def test_missing_and_binary_input_files(tmp_path, capsys):
    code, _, err = run(["plan", str(tmp_path / "nope.json")], capsys)
    assert code == 2 and "cannot read" in err
    binary = tmp_path / "b.json"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    code, _, err = run(["plan", str(binary)], capsys)
    assert code == 2 and err.count("\n") == 1


def test_bad_options_exit_2(tmp_path, capsys):
    code, _, err = run(["plan", "--random", "5", "--strategy", "greedy"], capsys)
    assert code == 2 and "strategy" in err
    code, _, err = run(["plan", "--random", "5", "--angle", "90"], capsys)
    assert code == 2 and "angle" in err
    code, _, err = run(["plan"], capsys)
    assert code == 2 and "INPUT.json" in err


def test_unwritable_outputs_are_one_line_and_leave_nothing(tmp_path, capsys):
    inp = tmp_path / "in.json"
    inp.write_text(json.dumps({"positions": [[0, 0], [1.5, 0.2], [0.3, 1.7]]}))
    out = tmp_path / "plan.json"
    code, _, err = run(["plan", str(inp), "-o", str(out), "--plot", "/proc/nope/x.png"], capsys)
    assert code == 2 and err.count("\n") == 1 and "cannot write" in err
    assert not out.exists()
    code, _, err = run(["plan", str(inp), "-o", "/proc/x.json"], capsys)
    assert code == 2 and err.count("\n") == 1


def test_absurd_coordinates_are_refused(tmp_path, capsys):
    inp = tmp_path / "in.json"
    inp.write_text(json.dumps({"positions": [[0, 0], [1e300, 1e300]]}))
    code, _, err = run(["plan", str(inp)], capsys)
    assert code == 2 and "beyond" in err and err.count("\n") == 1


def test_a_profile_sets_the_planners_numbers_and_options_still_win(tmp_path, capsys):
    code, text, _ = run(
        ["plan", "--random", "4", "--seed", "1", "--profile", "nao", "--json"], capsys
    )
    assert code == 0
    doc = json.loads(text)
    assert (doc["spacing"], doc["radius"]) == (0.8, 0.2)
    code, text, _ = run(
        ["plan", "--random", "4", "--profile", "nao", "--spacing", "1.5", "--json"], capsys
    )
    assert code == 0 and json.loads(text)["spacing"] == 1.5
    inp = tmp_path / "in.json"
    inp.write_text(json.dumps({"positions": [[0, 0], [1, 0]], "spacing": 1.2}))
    code, text, _ = run(["plan", str(inp), "--json"], capsys)
    assert code == 0 and json.loads(text)["spacing"] == 1.2  # the file's field over the default
    code, _, err = run(["plan", "--random", "4", "--profile", "drone"], capsys)
    assert code == 2 and "unknown profile" in err


def test_a_profile_given_wins_over_positions_json_and_says_so(tmp_path, capsys):
    # POSITIONS.json always holds spacing, angle_deg and radius (localize's profile, paper-sim's
    # 2.0 m by default): `plan POSITIONS.json --profile nao` must plan at the NAOs' 0.8 m.
    reports = tmp_path / "reports.json"
    positions = tmp_path / "positions.json"
    assert run(["localize", "--simulate", "4", "--seed", "1", "-o", str(reports)], capsys)[0] == 0
    assert run(["localize", str(reports), "-o", str(positions)], capsys)[0] == 0
    assert json.loads(positions.read_text())["spacing"] == 2.0
    code, text, err = run(["plan", str(positions), "--profile", "nao", "--json"], capsys)
    assert code == 0 and json.loads(text)["spacing"] == 0.8
    assert err.count("\n") == 1 and "spacing 0.8 from --profile nao" in err and "2" in err
    code, text, err = run(
        ["plan", str(positions), "--profile", "nao", "--spacing", "1.5", "--json"], capsys
    )
    assert code == 0 and json.loads(text)["spacing"] == 1.5 and err == ""  # the option wins
    code, text, err = run(["plan", str(positions), "--profile", "paper-sim", "--json"], capsys)
    assert code == 0 and json.loads(text)["spacing"] == 2.0 and err == ""  # nothing to say


def test_plan_json_names_the_robots_of_positions_json_by_their_ids(tmp_path, capsys):
    """Reports of robots 10, 20, ...: POSITIONS.json lists its rows' ids, and PLAN.json said
    "leader 2" and "robot 0..4" (the rows), so a robot holding PLAN.json could not find its own
    trajectory."""
    reports = tmp_path / "reports.json"
    positions = tmp_path / "positions.json"
    assert run(["localize", "--simulate", "5", "--seed", "1", "-o", str(reports)], capsys)[0] == 0
    docs = json.loads(reports.read_text())
    for doc in docs:
        doc["id"] = 10 * (doc["id"] + 1)
    reports.write_text(json.dumps(docs))
    assert run(["localize", str(reports), "-o", str(positions)], capsys)[0] == 0
    ids = json.loads(positions.read_text())["ids"]
    assert ids == [10, 20, 30, 40, 50]
    code, text, _ = run(["plan", str(positions), "--json"], capsys)
    plan = json.loads(text)
    assert code == 0 and plan["ids"] == ids and plan["leader_id"] == ids[plan["leader"]]
    assert [t["id"] for t in plan["trajectories"]] == [
        ids[t["robot"]] for t in plan["trajectories"]
    ]
    code, text, _ = run(["plan", "--random", "3", "--json"], capsys)
    assert code == 0 and "ids" not in json.loads(text)  # rows are robots 0..N-1
    plan_path = tmp_path / "plan.json"  # straight from the reports, the same
    assert run(["localize", str(reports), "--plan", str(plan_path)], capsys)[0] == 0
    assert json.loads(plan_path.read_text())["ids"] == ids


def test_plan_messages_name_robots_by_their_ids_and_obstacles_as_obstacles(tmp_path, capsys):
    """With ids, the summary said "leader: robot 4" (a row), an overlap "robot 0 and robot 1",
    and an unsafe plan "members 0 and 3" where 3 was obstacle 0."""
    inp = tmp_path / "in.json"
    inp.write_text(json.dumps({"positions": [[0, 0], [0.1, 0], [3, 3]], "ids": [100, 200, 300]}))
    code, _, err = run(["plan", str(inp)], capsys)
    assert code == 2 and "robot 100 and robot 200 are 0.100 m apart" in err
    # robot 11 walks from (0, 0) to the slot at (0, 3) past the obstacle at (0, 0.4)
    inp.write_text(
        json.dumps(
            {"positions": [[0, 0], [3, 0], [0, 3]], "obstacles": [[0.0, 0.4]], "ids": [11, 22, 33]}
        )
    )
    code, text, err = run(["plan", str(inp), "--strategy", "paper", "--json"], capsys)
    stats = json.loads(text)["stats"]
    assert code == 1 and "NOT safe: robot 11 and obstacle 0 come within" in err
    assert stats["closest_pair"] == [0, 3]  # rows, then obstacles: as before
    assert stats["closest_pair_names"] == ["robot 11", "obstacle 0"]
    inp.write_text(json.dumps({"positions": [[0, 0], [3, 0.5], [-2.5, 1]], "ids": [7, 8, 9]}))
    code, text, err = run(["plan", str(inp)], capsys)
    leader = json.loads(run(["plan", str(inp), "--json"], capsys)[1])["leader_id"]
    assert code == 0 and f"leader: robot {leader}\n" in text
    inp.write_text(json.dumps({"positions": [[0, 0], [3, 0.5]]}))  # no ids: the rows
    code, text, _ = run(["plan", str(inp), "--json"], capsys)
    assert json.loads(text)["stats"]["closest_pair_names"] == ["robot 0", "robot 1"]


def test_starts_too_close_for_the_guarantee_are_said_before_the_plan(tmp_path, capsys):
    # 0.45 m apart: CAPT's bound 0.318 m is less than 2 x 0.2 m. One note line, then the plan,
    # verified exactly (safe here) and exit code 0.
    inp = tmp_path / "in.json"
    inp.write_text(json.dumps({"positions": [[0, 0], [0.45, 0], [3, 3]]}))
    code, text, err = run(["plan", str(inp)], capsys)
    assert code == 0
    assert err.splitlines() == [
        "fleetform: note: no clearance guarantee: robot 0 and robot 1 start 0.450 m apart, so "
        "CAPT's bound Delta / sqrt(2) = 0.318 m is less than 2 x radius = 0.400 m (starts at "
        "least 0.566 m apart would do); the plan is verified exactly"
    ]
    assert "guaranteed clearance: 0.318 m (CAPT's bound, proven by the strategy; less than" in text
    assert "-> SAFE" in text


def test_a_large_fleet_gets_the_swap_stable_guarantee(capsys):
    code, text, err = run(["plan", "--random", "1700", "--json"], capsys)
    assert code == 0 and err == ""
    stats = json.loads(text)["stats"]
    assert json.loads(text)["strategy"] == "swap-stable"
    assert stats["safe"] and stats["min_clearance"] >= stats["guaranteed_clearance"] >= 0.4


def test_output_through_a_symbolic_link_writes_its_target(tmp_path, capsys):
    target = tmp_path / "real" / "plan.json"
    target.parent.mkdir()
    target.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    code, _, err = run(["plan", "--random", "5", "-o", str(link)], capsys)
    assert code == 0, err
    assert link.is_symlink()
    assert json.loads(target.read_text())["assignment"]


def test_output_into_a_fifo_is_written_into_not_replaced(tmp_path, capsys):
    import contextlib
    import os
    import stat
    import threading

    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got: list[bytes] = []

    def read() -> None:
        with open(fifo, "rb") as fh:
            got.append(fh.read())

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        code, _, err = run(["plan", "--random", "5", "-o", str(fifo)], capsys)
    finally:
        reader.join(timeout=10)
        if reader.is_alive():
            # Nothing opened the FIFO for writing: unblock the reader. Non-blocking, so that
            # this open can never wait for a reader that has gone.
            with contextlib.suppress(OSError):
                os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
            reader.join(timeout=10)
    assert code == 0, err
    assert stat.S_ISFIFO(fifo.stat().st_mode)
    assert json.loads(got[0])["assignment"]


def test_the_readmes_input_with_an_obstacle_leaves_its_slot_empty(tmp_path, capsys):
    # README: plan with obstacles is the paper's matching step alone, a slot an obstacle holds
    # (here the leader's) stays empty; `fleetform obstacles` is the whole method.
    import re
    from pathlib import Path

    readme = (Path(__file__).parents[2] / "README.md").read_text()
    block = re.search(r"\*\*INPUT\.json\*\*.*?```json\n(.*?)```", readme, flags=re.S)
    assert block is not None and "obstacles" in json.loads(block[1])
    inp = tmp_path / "in.json"
    inp.write_text(block[1])
    code, text, _ = run(["plan", str(inp)], capsys)
    assert code == 0 and "leader: slot held by an obstacle" in text
    code, text, _ = run(["plan", str(inp), "--json"], capsys)
    plan = json.loads(text)
    assert code == 0 and plan["leader"] == -1 and plan["obstacle_slots"] == [0]
    assert 0 not in plan["assignment"] and len(plan["slots"]) == len(plan["assignment"]) + 1


def test_the_summary_says_crossings_are_paths_not_collisions(capsys):
    """'crossings: 590' beside SAFE read as a contradiction: paths cross, robots pass apart."""
    code, _, err = run(["plan", "--random", "1000", "--seed", "2", "-o", "-"], capsys)
    (line,) = [x for x in err.splitlines() if x.startswith("crossings: ")]
    assert code == 0 and "cross in the plane" in line and "clearance below" in line
    code, _, err = run(["plan", "--random", "3", "--seed", "2", "-o", "-"], capsys)
    assert code == 0 and "crossings: 0\n" in err


def test_the_summary_says_the_patterns_numbers_and_when_they_are_the_default(tmp_path, capsys):
    """NAO positions planned without --profile got paper-sim's 2 m pyramid and nothing said so:
    the summary names d_e, phi_e and the radius, and says when they are the default."""
    inp = tmp_path / "in.json"
    inp.write_text(json.dumps({"positions": [[0, 0], [0.7, 0.1], [0.2, 0.8]]}))
    out = tmp_path / "plan.json"
    for extra, want in (
        ([], "pattern: d_e 2 m, phi_e 30 deg, discs of radius 0.2 m (paper-sim's, the default"),
        (["--profile", "nao"], "pattern: d_e 0.8 m, phi_e 30 deg, discs of radius 0.2 m"),
        (["--spacing", "1.2"], "pattern: d_e 1.2 m, phi_e 30 deg, discs of radius 0.2 m"),
    ):
        code, text, _ = run(["plan", str(inp), "-o", str(out), *extra], capsys)
        (line,) = [x for x in text.splitlines() if x.startswith("pattern:")]
        assert code == 0 and line.startswith(want)
        assert ("default" in line) == (not extra)
