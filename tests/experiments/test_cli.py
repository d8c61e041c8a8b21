import csv
import json
import re

import pytest

from fleetform.cli import main


def _run(args, capsys):
    with pytest.raises(SystemExit) as exc:
        main(args)
    out = capsys.readouterr()
    return exc.value.code, out.out, out.err


def test_montecarlo_writes_every_file(tmp_path, capsys):
    out = tmp_path / "mc"
    code, stdout, _ = _run(
        ["montecarlo", "--robots", "5", "--runs", "3", "--seed", "1", "--out", str(out)], capsys
    )
    assert code in (0, None)
    assert sorted(p.name for p in out.iterdir()) == [
        ".fleetform-out",
        "errors.png",
        "examples.png",
        "runs.csv",
        "summary.json",
    ]
    s = json.loads((out / "summary.json").read_text())
    for key in (
        "runs",
        "success_rate",
        "collision_runs",
        "r_d_abs_p50",
        "r_d_abs_p95",
        "r_phi_abs_p50",
        "r_phi_abs_p95",
        "parameters",
        "seed",
    ):
        assert key in s
    assert s["runs"] == 3 and s["seed"] == 1 and s["parameters"]["robots"] == 5
    # The readings of the paper's noise are recorded: theta_e = phi_e, delta_d_ij's draw.
    assert s["parameters"]["theta_e_rad"] == pytest.approx(0.5235987755982988)
    assert s["parameters"]["noise"]["distance_draw"] == "magnitude"
    assert s["parameters"]["identification"] == "auto"  # the library's default
    rows = list(csv.DictReader((out / "runs.csv").read_text().splitlines()))
    assert [r["run"] for r in rows] == ["0", "1", "2"]
    assert "success" in stdout


def _record_errors_titles(monkeypatch):
    """The titles errors.png is drawn with, as the study draws them."""
    import fleetform.experiments

    drawn = fleetform.experiments.plot_errors
    titles = []

    def plot_errors(study, envelope=None, title=""):
        titles.append(title)
        return drawn(study, envelope, title)

    monkeypatch.setattr(fleetform.experiments, "plot_errors", plot_errors)
    return titles


def _capture_errors_titles(monkeypatch):
    """The titles errors.png is drawn with, the three example missions not run."""
    import fleetform._cli.montecarlo

    monkeypatch.setattr(fleetform._cli.montecarlo, "_write_examples", lambda *a: None)
    return _record_errors_titles(monkeypatch)


def test_errors_png_names_the_method_and_the_noise(tmp_path, capsys, monkeypatch):
    """Its title read "10 robots, 100 runs, seed 2019" alone: fleetform's closed-loop histograms
    passed for the paper's Fig. 15."""
    titles = _capture_errors_titles(monkeypatch)
    args = ["montecarlo", "--robots", "3", "--obstacles", "1", "--runs", "1", "--seed", "4"]
    code, _, _ = _run([*args, "--open-loop", "--out", str(tmp_path / "mc")], capsys)
    assert code in (0, None)
    assert titles == [
        "3 robots among 1 obstacle, 1 run, seed 4\n"
        "noise (delta_d_ij 0.1, delta_d_i 0.1, delta_eta_i 0.05), "
        "method fleetform-open-loop (auto ids, lsq, auto, open loop)"
    ]


def test_montecarlo_identification_reaches_the_study(tmp_path, capsys):
    out = tmp_path / "mc"
    args = ["montecarlo", "--robots", "4", "--runs", "1", "--identification", "paper"]
    code, _, _ = _run([*args, "--out", str(out)], capsys)
    assert code in (0, None)
    s = json.loads((out / "summary.json").read_text())
    assert s["parameters"]["identification"] == "paper"


def test_montecarlo_paper_writes_both_settings_and_the_table(tmp_path, capsys, monkeypatch):
    import fleetform.experiments

    drawn = fleetform.experiments.plot_examples
    titles = []

    def plot_examples(results, title=""):
        titles.append(title)
        return drawn(results, title)

    monkeypatch.setattr(fleetform.experiments, "plot_examples", plot_examples)
    errors_titles = _record_errors_titles(monkeypatch)
    out = tmp_path / "paper"
    # The comparison fixes the methods (schedule, identification, ...): see the test below for
    # the options that would change them.
    args = ["montecarlo", "--paper", "--runs", "2"]
    code, stdout, _ = _run([*args, "--out", str(out)], capsys)
    assert code in (0, None)
    for setting in ("setting1", "setting2"):
        for method, identification in (
            ("paper", "paper"),
            ("paper-frame", "given"),
            ("fleetform", "auto"),
        ):
            folder = out / f"{setting}-{method}"
            assert (folder / "summary.json").exists() and (folder / "errors.png").exists()
            parameters = json.loads((folder / "summary.json").read_text())["parameters"]
            assert parameters["schedule"] == "synchronized"
            assert parameters["identification"] == identification
    table = (out / "paper_table.md").read_text()
    assert "+-13 %" in table and "+-30 %" in table
    assert (out / "examples.png").exists() and (out / "paper.json").exists()
    assert (out / "examples-paper.png").exists()
    assert "setting2" in stdout
    # Fig. 16 is drawn with fleetform's method (examples.png) and with the paper's Fig. 16's
    # (examples-paper.png): each title says which
    assert titles == [
        "setting2 noise (delta_d_ij 0.1, delta_d_i 0.1, delta_eta_i 0.05), "
        "method fleetform (auto ids, lsq, auto, closed loop)",
        "setting2 noise (delta_d_ij 0.1, delta_d_i 0.1, delta_eta_i 0.05), "
        "method paper (paper ids, chain, paper, open loop)",
    ]
    # each errors.png names its setting's noise and its method (it read "setting2, fleetform")
    assert len(errors_titles) == 10
    assert errors_titles[0] == (
        "10 robots, 2 runs, seed 0\n"
        "setting1 noise (delta_d_ij 0.1, delta_d_i 0, delta_eta_i 0), "
        "method paper (paper ids, chain, paper, open loop)"
    )
    assert errors_titles[-1].endswith(
        "setting2 noise (delta_d_ij 0.1, delta_d_i 0.1, delta_eta_i 0.05), "
        "method fleetform (auto ids, lsq, auto, closed loop)"
    )


def test_the_console_counts_one_run_and_one_obstacle_in_the_singular(tmp_path, capsys):
    """It read "1 runs of 2 robots" and "1 obstacles"."""
    _, stdout, _ = _run(
        ["montecarlo", "--robots", "2", "--runs", "1", "--out", str(tmp_path / "m")], capsys
    )
    assert stdout.startswith("1 run of 2 robots in ")
    args = ["obstacles", "--robots", "2", "--obstacles", "1", "--out", str(tmp_path / "o")]
    _, stdout, _ = _run(args, capsys)
    assert stdout.startswith("2 robots, 1 obstacle, seed 0: ")


def test_the_console_line_of_an_obstacle_study_names_the_obstacles(tmp_path, capsys):
    """It read "5 runs of 8 robots" for a study among 7 obstacles."""
    args = ["montecarlo", "--robots", "3", "--obstacles", "2", "--runs", "2"]
    _, stdout, _ = _run([*args, "--out", str(tmp_path / "m")], capsys)
    assert stdout.startswith("2 runs of 3 robots among 2 obstacles in ")


def test_obstacles_draws_fig17(tmp_path, capsys):
    out = tmp_path / "obst"
    code, _, _ = _run(
        ["obstacles", "--robots", "5", "--obstacles", "3", "--seed", "2", "--out", str(out)],
        capsys,
    )
    assert code in (0, None)
    assert sorted(p.name for p in out.iterdir()) == [".fleetform-out", "obstacles.png", "run.json"]
    run = json.loads((out / "run.json").read_text())
    assert run["collided"] is False or run["min_robot_obstacle"] >= 0.4
    assert run["parameters"]["procedure"]["relocalize"] is True
    # a run that ran to its end has no failure: null, as in mission.json (it was "")
    assert run["success"] is True and run["failure"] is None


def test_obstacles_png_names_the_fleet_the_seed_the_method_and_the_noise(
    tmp_path, capsys, monkeypatch
):
    """Fig. 17's six panels had no overall title: nothing said what drew them."""
    import fleetform.experiments

    drawn = fleetform.experiments.plot_obstacle_run
    titles = []

    def plot_obstacle_run(result, title=""):
        fig = drawn(result, title)
        titles.append(fig._suptitle.get_text())
        return fig

    monkeypatch.setattr(fleetform.experiments, "plot_obstacle_run", plot_obstacle_run)
    args = ["obstacles", "--robots", "3", "--obstacles", "2", "--seed", "5", "--open-loop"]
    code, _, _ = _run([*args, "--method", "chain", "--out", str(tmp_path / "o")], capsys)
    assert code in (0, 1)
    assert titles == [
        "3 robots among 2 obstacles, seed 5\n"
        "noise (delta_d_ij 0.1, delta_d_i 0.1, delta_eta_i 0.05), "
        "method chain-auto (auto ids, chain, auto, open loop)"
    ]


def test_obstacles_no_relocalize_plans_from_dead_reckoning(tmp_path, capsys):
    out = tmp_path / "blind"
    args = ["obstacles", "--robots", "8", "--obstacles", "7", "--seed", "1", "--out", str(out)]
    code, _, _ = _run([*args, "--no-relocalize"], capsys)
    assert code in (0, None)
    run = json.loads((out / "run.json").read_text())
    assert run["parameters"]["procedure"]["relocalize"] is False
    assert run["relocalized"] == 0
    code, _, _ = _run([*args[:-1], str(tmp_path / "seen")], capsys)
    seen = json.loads((tmp_path / "seen" / "run.json").read_text())
    assert seen["relocalized"] >= 1


@pytest.mark.parametrize(
    "args, words",
    [
        (["--runs", "0"], "--runs"),
        (["--noise-distance", "-0.1"], "--noise-distance: must be within [0, 0.5]"),
        (["--noise-heading", "5"], "--noise-heading: must be within [0, 1]"),
        (["--noise-trajectory", "nan"], "--noise-trajectory"),
        (["--obstacles", "5000"], "obstacles"),
        (["--obstacles", "-1"], "obstacles: must be within 0..100 "),
        (["--robots", "0"], "robots"),
        (["--robots", "1"], "'--robots'"),
        # it did nothing, silently: without obstacles there is nothing to go around
        (["--no-relocalize"], "--no-relocalize: only with --obstacles K"),
        (["--workers", "0"], "--workers"),
        (["--method", "magic"], "method"),
        (["--strategy", "bogus"], "strategy"),
        (["--schedule", "whenever"], "schedule"),
        (["--identification", "guess"], "identification"),
        (["--distance-draw", "gauss"], "distance draw"),
        (["--theta-e", "-1"], "theta_e"),
    ],
)
def test_bad_input_is_one_line_and_exit_2_with_nothing_written(tmp_path, capsys, args, words):
    out = tmp_path / "never"
    code, _, err = _run(["montecarlo", *args, "--out", str(out)], capsys)
    assert code == 2
    assert err.count("\n") == 1 and words in err
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("robots", ["1", "0", "1001"])
def test_obstacles_refuses_the_fleets_montecarlo_refuses(robots, tmp_path, capsys):
    """`obstacles --robots 1` reported a success, where `montecarlo --robots 1` is refused;
    `--robots 1001` was told "(1 only among obstacles)", which the CLI refuses too."""
    out = tmp_path / "never"
    lines = []
    for command in (["obstacles", "--obstacles", "2"], ["montecarlo", "--runs", "1"]):
        code, _, err = _run([*command, "--robots", robots, "--out", str(out)], capsys)
        assert code == 2 and err.count("\n") == 1
        lines.append(err.replace(command[0], "COMMAND"))
    assert lines[0] == lines[1] and "'--robots'" in lines[0]
    assert "among obstacles" not in lines[0]
    assert list(tmp_path.iterdir()) == []


def test_the_clis_largest_fleet_is_the_librarys(tmp_path, capsys):
    from fleetform.experiments._config import MAX_MEMBERS

    code, _, err = _run(
        ["montecarlo", "--robots", str(MAX_MEMBERS + 1), "--out", str(tmp_path / "m")], capsys
    )
    assert code == 2 and f"less than or equal to {MAX_MEMBERS}" in err


def test_unwritable_output_folder(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code, _, err = _run(["montecarlo", "--runs", "1", "--out", str(blocker / "sub")], capsys)
    assert code == 2 and err.count("\n") == 1
    code, _, err = _run(["obstacles", "--obstacles", "0", "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "--obstacles" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_summary_json_is_the_same_with_one_and_two_workers(tmp_path, capsys):
    files = []
    for w in ("1", "2"):
        out = tmp_path / f"w{w}"
        code, _, _ = _run(
            [
                "montecarlo",
                "--robots",
                "5",
                "--runs",
                "4",
                "--seed",
                "9",
                "--workers",
                w,
                "--out",
                str(out),
            ],
            capsys,
        )
        assert code in (0, None)
        files.append(((out / "summary.json").read_bytes(), (out / "runs.csv").read_bytes()))
    assert files[0] == files[1]


@pytest.mark.parametrize(
    "args",
    [
        ["montecarlo", "--paper", "--runs", "1"],
        ["montecarlo", "--robots", "4", "--runs", "1"],
        ["obstacles", "--robots", "4", "--obstacles", "2"],
    ],
)
def test_running_again_into_the_same_folder_replaces_it(tmp_path, capsys, args):
    # The help says the folder is replaced at the end: a second run, and a run into an empty
    # folder, do that (they were refused: "is a folder, expected a file name").
    out = tmp_path / "out"
    out.mkdir()
    code, _, err = _run([*args, "--out", str(out)], capsys)  # into the empty folder
    assert code in (0, None), err
    (out / "stale.txt").write_text("from before")  # a file an older run wrote, listed:
    with (out / ".fleetform-out").open("a") as mark:
        mark.write("stale.txt\n")
    code, _, err = _run([*args, "--out", str(out)], capsys)  # into its own folder
    assert code in (0, None), err
    assert not (out / "stale.txt").exists()
    assert not [p for p in tmp_path.iterdir() if p.name != "out"]  # no temporary left beside it


def test_a_study_leaves_stderr_empty_and_says_null_as_an_empty_cell(tmp_path, capsys):
    # The progress bar shows only on a terminal (it left blank lines in a pipe); a distance that
    # was not measured (no obstacle) is an empty cell in runs.csv, null in summary.json.
    out = tmp_path / "mc"
    code, _, err = _run(["montecarlo", "--robots", "4", "--runs", "2", "--out", str(out)], capsys)
    assert code in (0, None)
    assert err == ""
    rows = list(csv.DictReader((out / "runs.csv").read_text().splitlines()))
    assert rows and all(r["min_robot_obstacle"] == "" for r in rows)
    assert "inf" not in (out / "runs.csv").read_text()


def test_montecarlo_with_a_sensing_range_records_it(tmp_path, capsys):
    out = tmp_path / "mc"
    args = ["montecarlo", "--robots", "40", "--runs", "2", "--sensing-range", "6", "--out"]
    code, stdout, _ = _run([*args, str(out)], capsys)
    assert code in (0, None)
    s = json.loads((out / "summary.json").read_text())
    assert s["parameters"]["sensing_range"] == 6.0 and s["runs"] == 2


@pytest.mark.parametrize("bad", ["0", "-2", "nan"])
def test_a_bad_sensing_range_is_one_line(bad, tmp_path, capsys):
    args = ["montecarlo", "--sensing-range", bad, "--out", str(tmp_path / "mc")]
    with pytest.raises(SystemExit) as exc:
        main(args)
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err.strip().startswith("fleetform: error: sensing range")
    assert len(err.strip().splitlines()) == 1 and list(tmp_path.iterdir()) == []


def test_an_obstacle_run_that_fails_says_why_and_exits_1(tmp_path, capsys):
    """It printed "failed; direction none, max |r_d| nan %" and exited 0; the record's reason
    counted the obstacles as robots."""
    out = tmp_path / "ob"
    args = ["obstacles", "--robots", "8", "--obstacles", "7", "--seed", "1"]
    code, stdout, _ = _run([*args, "--sensing-range", "0.3", "--out", str(out)], capsys)
    assert code == 1
    assert "failed: localization (members 0..7 robots, 8..14 obstacles): " in stdout
    assert "(15 members, " in stdout and "15 robots" not in stdout
    assert "nan" not in stdout
    run = json.loads((out / "run.json").read_text())
    assert run["failure"].startswith("localization (members 0..7 robots, 8..14 obstacles)")


@pytest.mark.parametrize(
    ("given", "named"),
    [
        (["--open-loop"], "--closed-loop/--open-loop"),
        (["--method", "chain", "--noise-distance", "0.1"], "--noise-distance, --method"),
        (
            ["--identification", "auto", "--schedule", "synchronized"],
            "--identification, --schedule",
        ),
    ],
)
def test_paper_refuses_the_options_its_settings_and_methods_fix(tmp_path, capsys, given, named):
    """`--paper --open-loop` ran the paper's four methods, two of them closed loop, without a
    word: an option --paper fixes is refused even when it repeats a default, naming it, exit 2,
    nothing written."""
    out = tmp_path / "m"
    code, _, err = _run(["montecarlo", "--paper", "--runs", "1", *given, "--out", str(out)], capsys)
    assert code == 2 and err.count("\n") == 1, err
    assert f"--paper fixes {named} " in err
    assert not out.exists()


def test_a_study_whose_runs_fail_says_why_and_leaves_their_errors_empty(tmp_path, capsys):
    # Seeing 1 m, nobody sees anybody: the console said "success 0.0 %" alone, and runs.csv
    # gave the failed runs r_d_abs_max 0, which reads as a perfect pyramid.
    out = tmp_path / "mc"
    args = ["montecarlo", "--sensing-range", "1", "--runs", "2", "--out", str(out)]
    code, stdout, _ = _run(args, capsys)
    assert code in (0, None)
    assert "success 0.0 %" in stdout
    assert re.search(r"why runs failed.*\n +2  localization: nobody sees anybody\n", stdout)
    rows = list(csv.DictReader((out / "runs.csv").read_text().splitlines()))
    assert len(rows) == 2
    for r in rows:
        assert r["success"] == "0" and "nobody sees anybody" in r["failure"]
        for col in ("r_d_abs_max", "r_phi_abs_max", "r_d_abs_mean", "r_phi_abs_mean"):
            assert r[col] == ""
    s = json.loads((out / "summary.json").read_text())
    assert s["failure_kinds"] == {"localization: nobody sees anybody": 2}


def test_a_study_whose_runs_all_succeed_names_no_failure(tmp_path, capsys):
    out = tmp_path / "mc"
    code, stdout, _ = _run(
        ["montecarlo", "--robots", "4", "--runs", "2", "--out", str(out)], capsys
    )
    assert code in (0, None)
    assert "success 100.0 %" in stdout and "why runs failed" not in stdout
    rows = list(csv.DictReader((out / "runs.csv").read_text().splitlines()))
    assert all(float(r["r_d_abs_max"]) > 0 for r in rows)
    assert json.loads((out / "summary.json").read_text())["failure_kinds"] == {}


def test_the_console_names_every_failure_kind_it_can_and_counts_the_rest():
    from fleetform._cli.montecarlo import _FAILURE_KINDS_SHOWN, failure_lines

    kinds = [(f"kind {chr(97 + i)}", 10 - i) for i in range(_FAILURE_KINDS_SHOWN + 2)]
    one_more = failure_lines(kinds[: _FAILURE_KINDS_SHOWN + 1])
    assert len(one_more) == _FAILURE_KINDS_SHOWN + 2  # the title and every kind, none hidden
    assert not any("other kinds" in line for line in one_more)
    two_more = failure_lines(kinds)
    assert two_more[-1].split() == [str(kinds[-2][1] + kinds[-1][1]), "2", "other", "kinds"]


def test_the_paper_table_says_how_many_runs_its_percentiles_pool():
    """It said "runs 1000" where the percentiles pooled the 926 runs that reached a formation
    (the others' Algorithm 2 result refused by the map check); errors.png said so, not it."""
    from fleetform._cli.montecarlo import paper_table

    summary = {
        "runs": 1000,
        "failed_runs": 74,
        "r_d_abs_p90": 0.129,
        "r_d_abs_p95": 0.152,
        "r_phi_abs_p90": 0.259,
        "r_phi_abs_p95": 0.311,
        "success_rate": 0.474,
        "collision_runs": 136,
    }
    row = {"setting": "setting2", "method": "paper", "envelope": {"r_d": 0.2, "r_phi": 0.3}}
    head, rule, line = paper_table([{**row, "summary": summary}]).splitlines()
    cells = [c.strip() for c in line.strip("|").split("|")]
    columns = [c.strip() for c in head.strip("|").split("|")]
    assert len(columns) == len(cells) == rule.count("|") - 1
    assert dict(zip(columns, cells, strict=True))["runs"] == "1000"
    assert dict(zip(columns, cells, strict=True))["runs measured"] == "926"
