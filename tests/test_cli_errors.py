"""What a new user trips over (issue 16): every case gets one line on stderr and exit code 2, or
does its job, and never a traceback."""

import io
import json
import sys

import pytest

from fleetform.cli import main
from fleetform.errors import InputError


def _run(args, capsys):
    with pytest.raises(SystemExit) as exc:
        main(args)
    out = capsys.readouterr()
    return exc.value.code, out.out, out.err


def _one_line_exit_2(args, capsys, *words):
    code, _, err = _run(args, capsys)
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fleetform: error: "), err
    for w in words:
        assert w in lines[0]
    return lines[0]


@pytest.mark.parametrize(
    "args",
    [
        ["plan", "--random", "5", "--seed", "-3"],
        ["demo", "--seed", "-3", "--out", "{tmp}/d"],
        ["localize", "--simulate", "4", "--seed", "-3"],
        ["sim", "view", "--robots", "3", "--seed", "-3", "-o", "{tmp}/v.png"],
        ["sim", "scene", "--robots", "3", "--seed", "-3", "-o", "{tmp}/s.png"],
        ["sim", "search", "--robots", "3", "--seed", "-3"],
    ],
)
def test_a_negative_seed_is_one_line(args, tmp_path, capsys):
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    _one_line_exit_2(args, capsys, "--seed")
    assert list(tmp_path.iterdir()) == []


def test_a_negative_seed_in_a_scene_file_is_one_line(tmp_path, capsys):
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps({"robots": [{"x": 0, "y": 0}, {"x": 1, "y": 0}], "seed": -3}))
    _one_line_exit_2(["sim", "view", "--scene", str(scene), "-o", str(tmp_path / "v.png")], capsys)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.json"]


@pytest.mark.parametrize(
    "args, words",
    [
        (["plan", "--random", "100000000000"], ["--random", "1000000"]),
        (["plan", "--random", "5", "--spacing", "1e300"], ["spacing", "1e+06"]),
        (["plan", "--random", "5", "--radius", "1e300"], ["radius", "1e+300"]),
        (["plan", "--random", "0"], ["--random", "see 'fleetform plan --help'"]),
        (["demo", "--robots", "0"], ["--robots"]),
        (["plan", "--no-such-option"], ["--no-such-option"]),
    ],
)
def test_sizes_and_values_out_of_range_are_one_line(args, words, capsys):
    line = _one_line_exit_2(args, capsys, *words)
    assert len(line) < 200  # no 300-digit number, no usage box


def test_a_misspelt_key_in_input_json_is_refused_naming_the_right_one(tmp_path, capsys):
    inp = tmp_path / "in.json"
    inp.write_text(json.dumps({"positions": [[0, 0], [3, 0], [0, 3]], "spacng": 5}))
    _one_line_exit_2(["plan", str(inp)], capsys, "'spacng'", "did you mean 'spacing'")


def test_positions_json_from_localize_still_plans(tmp_path, capsys):
    # POSITIONS.json carries localize's own keys besides the planner's: still accepted.
    reports, out = tmp_path / "reports.json", tmp_path / "positions.json"
    code, _, err = _run(["localize", "--simulate", "4", "--seed", "1", "-o", str(reports)], capsys)
    assert code in (0, None), err
    code, _, err = _run(["localize", str(reports), "-o", str(out)], capsys)
    assert code in (0, None), err
    assert "ids" in json.loads(out.read_text())
    code, text, err = _run(["plan", str(out)], capsys)
    assert code in (0, None), err
    assert "robots: 4" in text


def test_one_robot_and_one_obstacle_write_json_with_nulls():
    """A run's record with no robot pair says null, never NaN (JSON has no NaN). The CLI refuses
    one robot (`obstacles --robots 1`, as `montecarlo`); the library still runs it."""
    import numpy as np

    from fleetform.experiments import MissionConfig, simulate_mission

    result = simulate_mission(MissionConfig(robots=1, obstacles=1), np.random.default_rng(0))
    run = json.loads(json.dumps(result.to_json(0), allow_nan=False))
    assert run["min_robot_robot"] is None


def test_a_scene_without_robots_has_nobody_to_search_or_view(tmp_path, capsys):
    scene = tmp_path / "empty.json"
    scene.write_text(json.dumps({"robots": []}))
    _one_line_exit_2(["sim", "search", "--scene", str(scene)], capsys, "no robots")
    line = _one_line_exit_2(
        ["sim", "view", "--scene", str(scene), "-o", str(tmp_path / "v.png")], capsys, "no robots"
    )
    assert "0..-1" not in line
    _one_line_exit_2(["sim", "search", "--robots", "0"], capsys, "--robots")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty.json"]


def test_too_many_robots_for_the_room_says_the_range_it_takes(capsys):
    line = _one_line_exit_2(["sim", "search", "--robots", "100000"], capsys, "--robots")
    assert "[0, 60]" not in line


@pytest.mark.parametrize("command", ["view", "scene"])
def test_an_unwritable_save_scene_leaves_no_picture(command, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    png = tmp_path / "x.png"
    _one_line_exit_2(
        ["sim", command, "--robots", "3", "-o", str(png), "--save-scene", str(blocker / "s.json")],
        capsys,
    )
    assert not png.exists()


def test_a_picture_is_written_in_the_format_its_name_says(tmp_path, capsys):
    jpg, png = tmp_path / "plan.jpg", tmp_path / "view.png"
    code, _, err = _run(["plan", "--random", "4", "--plot", str(jpg)], capsys)
    assert code in (0, None), err
    assert jpg.read_bytes()[:3] == b"\xff\xd8\xff"  # JPEG, not PNG bytes under a .jpg name
    code, _, err = _run(["sim", "view", "--robots", "2", "-o", str(tmp_path / "v.jpg")], capsys)
    assert code in (0, None), err
    assert (tmp_path / "v.jpg").read_bytes()[:3] == b"\xff\xd8\xff"
    _one_line_exit_2(["plan", "--random", "4", "--plot", str(tmp_path / "p.gif")], capsys, ".gif")
    _one_line_exit_2(
        ["sim", "view", "--robots", "2", "-o", str(tmp_path / "v.bmp")], capsys, ".bmp"
    )
    assert not png.exists() and not (tmp_path / "p.gif").exists()


def test_the_same_file_for_two_outputs_is_refused(tmp_path, capsys):
    same = tmp_path / "x.png"
    _one_line_exit_2(
        ["plan", "--random", "4", "-o", str(same), "--plot", str(same)], capsys, "same file"
    )
    _one_line_exit_2(
        ["sim", "scene", "--robots", "2", "-o", str(same), "--save-scene", str(same)],
        capsys,
        "same file",
    )
    assert not same.exists()


def test_an_output_that_is_an_input_is_refused_before_anything_is_computed(
    tmp_path, capsys, monkeypatch
):
    """`localize R.json -o R.json` exited 0 and replaced the hand-written reports with
    POSITIONS.json; `plan P.json -o P.json` too."""
    reports, positions = tmp_path / "r.json", tmp_path / "p.json"
    argv = ["localize", "--simulate", "4", "--seed", "1", "-o", str(reports)]
    assert _run(argv, capsys)[0] in (0, None)
    assert _run(["localize", str(reports), "-o", str(positions)], capsys)[0] in (0, None)
    kept = {path: path.read_bytes() for path in (reports, positions)}
    (tmp_path / "link.json").symlink_to(reports)
    profile = tmp_path / "prof.json"
    profile.write_text('{"base": "paper-sim"}')
    kept[profile] = profile.read_bytes()
    scene = tmp_path / "s.json"
    argv = ["sim", "scene", "--robots", "2", "-o", str(tmp_path / "a.png"), "--save-scene"]
    assert _run([*argv, str(scene)], capsys)[0] in (0, None)
    kept[scene] = scene.read_bytes()
    line = _one_line_exit_2(["localize", str(reports), "-o", str(reports)], capsys)
    assert line == (
        f"fleetform: error: -o {reports}: is the input file {reports}; give another name (it "
        "would be overwritten)"
    )
    for args in (
        ["localize", str(tmp_path / "link.json"), "--plan", str(reports)],
        ["localize", str(positions), "--rescans", str(reports), "-o", str(reports)],
        ["localize", "--simulate", "3", "--profile", str(profile), "--truth", str(profile)],
        ["plan", str(positions), "-o", str(positions)],
        ["plan", str(positions), "--plot", str(positions)],
        ["plan", "--random", "3", "--profile", str(profile), "-o", str(profile)],
        ["sim", "scene", "--scene", str(scene), "-o", "b.png", "--save-scene", str(scene)],
        ["sim", "serve", "--scene", str(scene), "--seed", "5", "--save-scene", str(scene)],
        ["agent", "--id", "0", "--robots", "2", "--fleet", "lab", "--robot", "tcp://127.0.0.1:1"]
        + ["--profile", str(profile), "--record", str(profile)],
    ):
        _one_line_exit_2(args, capsys, "is the input file")
    assert {path: path.read_bytes() for path in kept} == kept
    # standard input and output are never "the same file", nor is a device written into
    assert _run(["plan", str(positions), "-o", "/dev/null"], capsys)[0] in (0, None)
    argv = [
        "localize",
        str(reports),
        "-o",
        "/dev/null",
        "--plan",
        "/dev/null",
    ]  # (both thrown away)
    assert _run(argv, capsys)[0] in (0, None)
    monkeypatch.setattr("sys.stdin", io.StringIO(positions.read_text()))
    assert _run(["plan", "-", "-o", "-"], capsys)[0] in (0, None)


def test_no_negative_zero_in_a_plan(tmp_path, capsys):
    # A centred fleet's pyramid frame sits at the origin, often at -0.000 before rounding.
    out = tmp_path / "plan.json"
    for seed in range(8):
        code, text, _ = _run(["plan", "--random", "3", "--seed", str(seed), "-o", str(out)], capsys)
        assert code in (0, None)
        assert "-0.000" not in text
        assert "-0.0," not in out.read_text() and "-0.0\n" not in out.read_text()


def test_a_wrong_mbase_file_says_so_without_numpys_pickle_advice(tmp_path, capsys):
    fake = tmp_path / "mbase.npz"
    fake.write_text('{"not": "an archive"}')
    image = tmp_path / "img.png"
    code, _, err = _run(["sim", "view", "--robots", "2", "-o", str(image)], capsys)
    assert code in (0, None), err
    line = _one_line_exit_2(["vision", "recognize", str(image), "--mbase", str(fake)], capsys)
    assert "not an M-base file" in line and "pickle" not in line


def test_a_dash_writes_the_document_to_standard_output_alone(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a file called '-' would land here
    code, out, err = _run(["plan", "--random", "4", "-o", "-"], capsys)
    assert code in (0, None), err
    assert len(json.loads(out)["assignment"]) == 4  # stdout is PLAN.json, nothing else
    assert "strategy:" in err and not (tmp_path / "-").exists()
    code, out, err = _run(["localize", "--simulate", "4", "--seed", "1", "-o", "-"], capsys)
    assert code in (0, None), err
    # its summary on stderr, as the stages after it in a pipe print theirs (it said nothing)
    assert err.startswith("wrote reports of 4 robots (seed 1, ") and "standard output" in err
    reports = tmp_path / "reports.json"
    reports.write_text(out)
    code, out, err = _run(["localize", str(reports), "-o", "-"], capsys)
    assert code in (0, None), err
    assert len(json.loads(out)["positions"]) == 4


def test_a_json_input_given_as_a_dash_is_read_from_standard_input(tmp_path, capsys, monkeypatch):
    """`localize --simulate 4 -o - | localize - -o - | plan - -o -` said `-: cannot read`."""
    import io

    code, out, err = _run(["localize", "--simulate", "4", "--seed", "1", "-o", "-"], capsys)
    assert code in (0, None), err
    monkeypatch.setattr("sys.stdin", io.StringIO(out))
    code, out, err = _run(["localize", "-", "-o", "-"], capsys)
    assert code in (0, None), err
    monkeypatch.setattr("sys.stdin", io.StringIO(out))
    code, out, err = _run(["plan", "-", "-o", "-"], capsys)
    assert code in (0, None), err
    assert len(json.loads(out)["assignment"]) == 4
    monkeypatch.setattr("sys.stdin", io.StringIO('{"positions": [[0, 0]'))
    _one_line_exit_2(["plan", "-"], capsys, "-: malformed JSON")
    # the stage before failed and wrote nothing: "-: malformed JSON ... Expecting value"
    for empty in ("", "\n"):
        monkeypatch.setattr("sys.stdin", io.StringIO(empty))
        line = _one_line_exit_2(["plan", "-"], capsys)
        assert line == "fleetform: error: standard input is empty (did the command before it fail?)"
        monkeypatch.setattr("sys.stdin", io.StringIO(empty))
        _one_line_exit_2(["localize", "-"], capsys, "standard input is empty")
    _one_line_exit_2(["localize", "-", "--rescans", "-"], capsys, "REPORTS.json - and --rescans -")


def test_json_written_with_a_byte_order_mark_is_read(tmp_path, capsys, monkeypatch):
    """Windows PowerShell writes UTF-8 with a byte-order mark: "malformed JSON ... Unexpected
    UTF-8 BOM" refused the file, and standard input too."""
    import io

    reports = tmp_path / "r.json"
    code, out, err = _run(["localize", "--simulate", "4", "--seed", "1", "-o", "-"], capsys)
    assert code in (0, None), err
    reports.write_bytes(b"\xef\xbb\xbf" + out.encode())
    positions = tmp_path / "p.json"
    code, _, err = _run(["localize", str(reports), "-o", str(positions)], capsys)
    assert code in (0, None), err
    monkeypatch.setattr("sys.stdin", io.StringIO("\ufeff" + positions.read_text()))
    code, out, err = _run(["plan", "-", "--json"], capsys)
    assert code in (0, None), err
    assert len(json.loads(out)["assignment"]) == 4


@pytest.mark.parametrize(
    "robots, words",
    [
        ([{"x": 0, "y": 0}, {"x": 0.11, "y": 0}], ["robot 1", "overlaps robot 0"]),
        ([{"x": 0, "y": 0}, {"x": 7, "y": 0}], ["robot 1", "outside the room"]),
    ],
)
@pytest.mark.parametrize("command", ["view", "scene", "search"])
def test_every_sim_command_refuses_the_same_scenes(robots, words, command, tmp_path, capsys):
    """`sim scene` used to draw scenes that `sim view` refused: one validation for all."""
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps({"robots": robots}))
    args = ["sim", command, "--scene", str(scene)]
    if command != "search":
        args += ["-o", str(tmp_path / "out.png")]
    _one_line_exit_2(args, capsys, "scene.json", *words)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.json"]


@pytest.mark.parametrize(
    "args, key",
    [
        (["localize", "--simulate", "4", "-o", "{tmp}/r.json", "--truth", "-"], "positions"),
        (["sim", "view", "--robots", "2", "-o", "{tmp}/v.png", "--save-scene", "-"], "robots"),
        (["sim", "scene", "--robots", "2", "-o", "{tmp}/s.png", "--save-scene", "-"], "robots"),
    ],
)
def test_every_text_output_takes_a_dash_and_stdout_holds_it_alone(
    args, key, tmp_path, capsys, monkeypatch
):
    monkeypatch.chdir(tmp_path)  # a file called '-' would land here
    code, out, err = _run([a.replace("{tmp}", str(tmp_path)) for a in args], capsys)
    assert code in (0, None), err
    assert key in json.loads(out)  # one JSON document, no "wrote" line mixed in
    assert "wrote" in err and not (tmp_path / "-").exists()


@pytest.mark.parametrize(
    "args, words",
    [
        (["localize", "--simulate", "4", "--truth", "-"], ["--truth -", "give -o FILE"]),
        (["localize", "--simulate", "4", "-o", "-", "--truth", "-"], ["-o - and --truth -"]),
        (["localize", "--simulate", "4", "-o", "-", "--json"], ["-o - and --json"]),
        (["plan", "--random", "4", "-o", "-", "--json"], ["-o - and --json"]),
        # a picture and a JSON document ran together on standard output
        (["plan", "--random", "4", "-o", "-", "--plot", "-"], ["standard output"]),
        (["sim", "view", "--robots", "2", "-o", "-", "--save-scene", "-"], ["standard output"]),
        (["sim", "scene", "--robots", "2", "-o", "-", "--save-scene", "-"], ["standard output"]),
    ],
)
def test_two_documents_for_standard_output_are_refused(args, words, capsys):
    _one_line_exit_2(args, capsys, *words)


PNG_START, PNG_END = b"\x89PNG\r\n\x1a\n", b"IEND\xaeB`\x82"


def _blank_picture(tmp_path):
    import cv2
    import numpy as np

    image = tmp_path / "blank.png"
    cv2.imwrite(str(image), np.full((240, 320, 3), 90, np.uint8))
    return image


@pytest.mark.parametrize(
    "args, said",
    [
        (["plan", "--random", "5", "-o", "{tmp}/p.json", "--plot", "-"], "wrote {tmp}/p.json"),
        (["sim", "view", "--robots", "3", "-o", "-"], "(320x240, robot 0)"),
        (["sim", "scene", "--robots", "3", "-o", "-"], "(3 robots)"),
        (["vision", "recognize", "{tmp}/blank.png", "--annotate", "-"], "no NAO"),
    ],
)
def test_a_picture_on_standard_output_is_alone_there(args, said, tmp_path, capsysbinary):
    """`> out.png` got the picture, then the summary and `wrote -` as text, exit 0: an
    unreadable picture. Standard output now holds the picture alone; the lines go to stderr."""
    _blank_picture(tmp_path)
    with pytest.raises(SystemExit) as exc:
        main([a.replace("{tmp}", str(tmp_path)) for a in args])
    out, err = capsysbinary.readouterr()
    assert exc.value.code in (0, None), err
    assert out.startswith(PNG_START) and out.endswith(PNG_END)
    assert out.count(PNG_END) == 1
    assert said.replace("{tmp}", str(tmp_path)) in err.decode()


def test_the_m_base_and_d_base_on_standard_output_are_alone_there(capsysbinary, monkeypatch):
    import io

    import numpy as np

    import fleetform.experiments
    from fleetform.vision import default_dbase, default_mbase

    # the files as built, without building them (seconds and minutes in the simulated world)
    monkeypatch.setattr(fleetform.experiments, "build_mbase", lambda **kw: default_mbase())
    monkeypatch.setattr(fleetform.experiments, "build_dbase", lambda mb, **kw: default_dbase())
    with pytest.raises(SystemExit) as exc:
        main(["vision", "mbase", "-o", "-"])
    out, err = capsysbinary.readouterr()
    assert exc.value.code in (0, None), err
    with np.load(io.BytesIO(out), allow_pickle=False) as z:  # the archive and nothing after it
        assert z["format"]
    assert b"74 masks" in err
    with pytest.raises(SystemExit) as exc:
        main(["vision", "dbase", "-o", "-"])
    out, err = capsysbinary.readouterr()
    assert exc.value.code in (0, None), err
    assert json.loads(out)["format"]
    assert b"coefficient pairs" in err and b"| theta |" in err


@pytest.mark.parametrize(
    "args, words",
    [
        (["plan", "--random", "5", "--plot", "-", "--json"], ["--plot - and --json"]),
        (["vision", "recognize", "{tmp}/blank.png", "--json", "--annotate", "-"], ["--json"]),
    ],
)
def test_a_picture_and_a_document_for_standard_output_are_refused(args, words, tmp_path, capsys):
    _blank_picture(tmp_path)
    _one_line_exit_2([a.replace("{tmp}", str(tmp_path)) for a in args], capsys, *words)


@pytest.mark.parametrize(("workers", "stop"), [("1", "SIGTERM"), ("2", "SIGTERM"), ("2", "SIGHUP")])
def test_sigterm_leaves_no_temporary_folder(workers, stop, tmp_path, stopped_at_end):
    """A study stopped by SIGTERM (a job scheduler's stop) cleans up and exits with 143 at once,
    its worker processes too (they used to finish their queue first: minutes); SIGHUP (the
    terminal closed) likewise, with 129 (it left the temporary folder behind)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    proc = subprocess.Popen(
        [sys.executable, "-m", "fleetform.cli", "montecarlo", "--runs", "100000"]
        + ["--robots", "30", "--workers", workers, "--out", str(tmp_path / "mc")],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        start_new_session=True,  # its own process group: the workers go with it, whatever happens
        env={**os.environ, "PYTHONFAULTHANDLER": "1"},  # SIGABRT prints where every thread is
        # as from a terminal: under nohup (SIGHUP ignored, and kept so by fleetform, as nohup
        # means) the study would rightly go on
        preexec_fn=lambda: signal.signal(getattr(signal, stop), signal.SIG_DFL),
    )
    stopped_at_end(proc)
    deadline = time.monotonic() + 60
    while not list(tmp_path.iterdir()) and time.monotonic() < deadline:
        assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else ""
        time.sleep(0.05)
    if [p.name.endswith(".tmp") for p in tmp_path.iterdir()] != [True]:
        # (once in a whole run the folder had come and gone: say what the study said)
        code = proc.poll()
        said = proc.stderr.read().decode() if proc.stderr is not None and code is not None else ""
        raise AssertionError(f"no temporary folder; exit code {code}, stderr: {said!r}")
    time.sleep(1.0)  # the workers are busy
    sig = getattr(signal, stop)
    proc.send_signal(sig)
    try:
        code = proc.wait(timeout=20)
    except subprocess.TimeoutExpired:  # say where it hangs
        proc.send_signal(signal.SIGABRT)
        _, err = proc.communicate(timeout=10)
        raise AssertionError(f"no exit 20 s after {stop}; its threads:\n{err.decode()}") from None
    assert code == 128 + sig
    assert list(tmp_path.iterdir()) == []
    # said, as Ctrl-C's "fleetform: interrupted" is (it ended without a word)
    assert proc.stderr is not None
    assert proc.stderr.read().decode().splitlines()[-1] == f"fleetform: stopped by {stop}"


def _children(pid):
    """The pids of a process's children (Linux /proc), [] when unknown."""
    from pathlib import Path

    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def test_a_study_worker_killed_for_memory_ends_the_study_with_one_line(tmp_path, stopped_at_end):
    """The kernel's out-of-memory killer ends a worker: the study used to wait for it forever
    (multiprocessing.Pool); it now stops with one line and exit 1, and cleans up."""
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    if not Path(f"/proc/{os.getpid()}/task/{os.getpid()}/children").exists():
        pytest.skip("needs Linux /proc children lists")
    proc = subprocess.Popen(
        [sys.executable, "-m", "fleetform.cli", "montecarlo", "--runs", "100000"]
        + ["--robots", "30", "--workers", "2", "--out", str(tmp_path / "mc")],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    stopped_at_end(proc)
    deadline = time.monotonic() + 60
    while len(_children(proc.pid)) < 2 and time.monotonic() < deadline:
        assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else ""
        time.sleep(0.05)
    workers = _children(proc.pid)
    assert len(workers) == 2, workers
    time.sleep(0.5)  # the workers are busy
    os.kill(workers[0], signal.SIGKILL)
    assert proc.wait(timeout=60) == 1
    err = proc.stderr.read().decode() if proc.stderr else ""
    assert err.strip().splitlines() == [
        "fleetform: error: a worker process of the study died (killed for memory?)"
    ], err
    assert list(tmp_path.iterdir()) == []
    deadline = time.monotonic() + 10  # the other worker was killed too (reaped at once)
    while Path(f"/proc/{workers[1]}").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not Path(f"/proc/{workers[1]}").exists()


@pytest.mark.slow
def test_vision_dbase_prints_no_blank_line_in_a_pipe(tmp_path):
    """It printed a blank line (a progress display meant for a terminal, cleared in a pipe).
    (For an M-base of 8 orientations and 2 side masks: the shipped one's 74 take 15 s more.)"""
    import subprocess
    import sys

    from fleetform.experiments._calibrate import build_mbase
    from fleetform.vision import save_mbase

    save_mbase(build_mbase(step_deg=45), tmp_path / "mb.npz")
    out = tmp_path / "d.json"
    done = subprocess.run(
        [sys.executable, "-m", "fleetform.cli", "vision", "dbase", "-o", str(out)]
        + ["--mbase", str(tmp_path / "mb.npz")],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""
    lines = done.stdout.splitlines()
    assert lines[0] == f"{out}: 10 coefficient pairs" and "" not in lines
    assert "| theta |" in done.stdout and out.exists()


def test_the_demos_error_names_the_users_folder_not_a_probe_file(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("")
    line = _one_line_exit_2(["demo", "--out", str(afile / "d")], capsys, str(afile / "d"))
    assert ".demo" not in line and ".check" not in line


def test_sim_serve_with_the_scene_on_standard_output_says_its_addresses_on_stderr(capsys):
    args = ["sim", "serve", "--robots", "2", "--base-port", "0", "--seconds", "0"]
    code, out, err = _run([*args, "--save-scene", "-"], capsys)
    assert code in (0, None), err
    assert len(json.loads(out)["robots"]) == 2
    assert "robot 0: tcp://127.0.0.1:" in err and "robot 1: tcp://" in err


@pytest.mark.parametrize("host", ["", " "])
def test_sim_serve_refuses_an_empty_host(host, tmp_path, capsys):
    """libqi listened on loopback for an empty --host but said tcp://:PORT, an address that
    `mission --naoqi` and `nao check` refuse: one line, before any world is built."""
    scene = tmp_path / "s.json"
    args = ["sim", "serve", "--robots", "1", "--base-port", "0", "--seconds", "0"]
    line = _one_line_exit_2([*args, "--host", host, "--save-scene", str(scene)], capsys)
    assert line.startswith(f"fleetform: error: --host {host!r}: give an address to listen on")
    assert not scene.exists()


_OUT_COMMANDS = [
    ["demo"],
    ["mission", "--robots", "3"],
    ["montecarlo", "--robots", "3", "--runs", "1"],
    ["montecarlo", "--paper", "--runs", "1"],
    ["obstacles", "--robots", "5", "--obstacles", "2"],
    ["fleet", "up", "--robots", "3"],
]


@pytest.mark.parametrize("command", _OUT_COMMANDS, ids=" ".join)
def test_an_output_folder_named_a_dash_is_refused(command, tmp_path, capsys, monkeypatch):
    """`montecarlo --out -` made a folder named `-`, where every file output's `-` is standard
    output: one line, exit 2, before any work, nothing made."""
    monkeypatch.chdir(tmp_path)
    _one_line_exit_2([*command, "--out", "-"], capsys, "-: a folder cannot go to standard output")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("command", _OUT_COMMANDS, ids=" ".join)
@pytest.mark.parametrize("where", ["a folder", "the current folder"])
def test_a_folder_of_the_users_own_is_never_replaced(command, where, tmp_path, capsys, monkeypatch):
    """`--out` on a folder fleetform did not write (a typo like `--out ~`, or `--out .`) used to
    delete what it held; now one line, exit 2, and everything stays."""
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.txt").write_text("years of work")
    out = str(mine)
    if where == "the current folder":
        monkeypatch.chdir(mine)
        out = "."
    if where == "a folder":
        words = ["exists without .fleetform-out", "holds thesis.txt"]
    else:
        words = ["is the current folder"]
    line = _one_line_exit_2([*command, "--out", out], capsys, *words)
    assert line.startswith(f"fleetform: error: {out}: ")
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["mine", "thesis.txt"]
    assert (mine / "thesis.txt").read_text() == "years of work"


@pytest.mark.parametrize("where", ["the current folder", "a folder holding it"])
def test_the_current_folder_is_never_replaced_even_empty(where, tmp_path, capsys, monkeypatch):
    """An empty current folder was replaced under the user (the shell left in a deleted
    folder), as was one holding it."""
    here = tmp_path / "a" / "b"
    here.mkdir(parents=True)
    monkeypatch.chdir(here)
    out = "." if where == "the current folder" else ".."
    args = ["montecarlo", "--robots", "3", "--runs", "1", "--out", out]
    _one_line_exit_2(args, capsys, "is the current folder or holds it")
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["a", "b"]


def test_an_empty_folder_or_fleetforms_own_is_replaced(tmp_path, capsys):
    out = tmp_path / "mc"
    out.mkdir()
    args = ["montecarlo", "--robots", "3", "--runs", "1", "--out", str(out)]
    code, _, err = _run(args, capsys)
    assert code in (0, None), err
    assert (out / ".fleetform-out").is_file() and (out / "runs.csv").is_file()
    code, _, err = _run(args, capsys)  # fleetform's folder: replaced
    assert code in (0, None), err
    assert (out / "runs.csv").is_file()


def test_a_file_of_the_users_in_fleetforms_folder_is_never_deleted(tmp_path, capsys):
    """A later --out replaced the folder whole, and with it notes a user had added beside the
    results. Files an earlier run wrote and this one does not still go (they are listed)."""
    out = tmp_path / "mc"
    args = ["montecarlo", "--robots", "3", "--runs", "1", "--out", str(out)]
    code, _, err = _run(args, capsys)
    assert code in (0, None), err
    written = sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file())
    mark = (out / ".fleetform-out").read_text().splitlines()
    assert sorted(set(written) - {".fleetform-out"}) == [w for w in mark if w in written]
    (out / "sub").mkdir()
    (out / "sub" / "notes.txt").write_text("what I saw")
    line = _one_line_exit_2(args, capsys, "sub/notes.txt", "did not write")
    assert line.startswith(f"fleetform: error: {out}: ")
    assert (out / "sub" / "notes.txt").read_text() == "what I saw"
    (out / "sub" / "notes.txt").unlink()
    (out / "sub").rmdir()
    mark_lines = (out / ".fleetform-out").read_text() + "old.png\n"  # as an older run wrote it
    (out / ".fleetform-out").write_text(mark_lines)
    (out / "old.png").write_text("an older run's picture")
    code, _, err = _run(args, capsys)
    assert code in (0, None), err
    assert not (out / "old.png").exists() and (out / "runs.csv").is_file()


@pytest.mark.parametrize(
    "rid", [2**63, 99999999999999999999, 10**300, -1], ids=["2**63", "20-digit", "301-digit", "-1"]
)
@pytest.mark.parametrize("where", ["reports", "rescans"])
def test_a_robot_id_outside_0_to_2_63_is_one_line(rid, where, tmp_path, capsys):
    """A 20-digit id was an OverflowError traceback (numpy's int64), exit 1."""
    good = [
        {"id": 0, "count": 1, "neighbors": [[-1, 0]]},
        {"id": 1, "count": 1, "neighbors": [[1, 0]]},
    ]
    bad = {"id": rid, "count": 1, "neighbors": [[1, 0]]}
    reports, rescans = tmp_path / "r.json", tmp_path / "s.json"
    reports.write_text(json.dumps([bad, good[0]] if where == "reports" else good))
    args = ["localize", str(reports), "-o", str(tmp_path / "x.json")]
    if where == "rescans":
        rescans.write_text(json.dumps([bad]))
        args += ["--rescans", str(rescans)]
    line = _one_line_exit_2(args, capsys, "field 'id'", "0..2**63-1")
    assert len(line) < 200  # no 300-digit number
    assert not (tmp_path / "x.json").exists()


def test_the_largest_robot_id_localizes_and_plans(tmp_path, capsys):
    top = 2**63 - 1
    reports, out = tmp_path / "r.json", tmp_path / "x.json"
    reports.write_text(
        json.dumps(
            [
                {"id": top, "count": 1, "neighbors": [[1, 0]]},
                {"id": 0, "count": 1, "neighbors": [[-1, 0]]},
            ]
        )
    )
    code, _, err = _run(["localize", str(reports), "-o", str(out)], capsys)
    assert code in (0, None), err
    assert json.loads(out.read_text())["ids"] == [0, top]
    code, _, err = _run(["plan", str(out)], capsys)
    assert code in (0, None), err


@pytest.mark.parametrize(
    "args, words",
    [
        (["--restart", "2"], ["--restart", "give --kill"]),
        (["--kill", "1@walk", "--restart", "2"], ["--restart goes with --on-death rejoin"]),
        (["--kill", "1@walk", "--restart", "2", "--on-death", "continue"], ["'continue'"]),
        (["--kill", "5@walk"], ["--kill 5@walk", "0..2"]),
        (["--kill", "1@lunch"], ["--kill 1@lunch"]),
    ],
)
def test_fleet_up_refuses_faults_it_would_not_run_before_printing_anything(
    args, words, tmp_path, capsys, monkeypatch
):
    """--restart without --kill or --on-death rejoin was ignored (the mission ran as if it was
    not given); a wrong --kill printed the start-up banner before its error."""
    pytest.importorskip("zenoh")
    import fleetform.agent

    def started(*_a, **_k):
        raise AssertionError("the fleet was started")

    monkeypatch.setattr(fleetform.agent, "fleet_up", started)
    out = tmp_path / "fx"
    code, text, err = _run(["fleet", "up", "--robots", "3", "--out", str(out), *args], capsys)
    assert code == 2 and text == "", err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fleetform: error: "), err
    assert all(w in lines[0] for w in words), lines[0]
    assert not out.exists()


def test_an_agent_given_both_robots_and_discover_says_they_exclude_each_other(capsys):
    line = _one_line_exit_2(
        ["agent", "--id", "0", "--fleet", "lab", "--robot", "tcp://127.0.0.1:1"]
        + ["--robots", "2", "--discover", "3"],
        capsys,
        "exclude each other",
    )
    assert "give the fleet's size (--robots N) or" not in line
    _one_line_exit_2(
        ["agent", "--id", "0", "--fleet", "lab", "--robot", "tcp://127.0.0.1:1"],
        capsys,
        "--robots N",
        "--discover S",
    )


@pytest.mark.parametrize("name", ["nc.txt", "nc.gif", "nc.json"])
def test_nao_check_refuses_a_picture_name_it_cannot_write_as_named(name, tmp_path, capsys):
    """It wrote PNG bytes under any name (nc.txt); `sim view` and `plan --plot` refuse."""
    out = tmp_path / name
    # port 1: refused before any connection is tried (no robot needed)
    _one_line_exit_2(["nao", "check", "tcp://127.0.0.1:1", "-o", str(out)], capsys, name, ".png")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.sim
def test_nao_check_writes_the_picture_in_the_format_its_name_says(tmp_path, capsys):
    pytest.importorskip("qi")
    from fleetform.experiments import mission_scene
    from fleetform.sim import World
    from fleetform.sim._serve import serve_world

    jpg = tmp_path / "c.jpg"
    with World.from_scene(mission_scene(2, seed=3)) as world, serve_world(world, base_port=0) as s:
        code, text, err = _run(["nao", "check", s.urls[0], "-o", str(jpg)], capsys)
    assert code in (0, None), text + err
    assert jpg.read_bytes()[:3] == b"\xff\xd8\xff"  # JPEG, not PNG bytes under a .jpg name


@pytest.mark.sim
def test_nao_check_with_the_picture_on_standard_output_says_its_checks_on_stderr(capsysbinary):
    pytest.importorskip("qi")
    from fleetform.experiments import mission_scene
    from fleetform.sim import World
    from fleetform.sim._serve import serve_world

    with World.from_scene(mission_scene(2, seed=3)) as world, serve_world(world, base_port=0) as s:
        with pytest.raises(SystemExit) as exc:
            main(["nao", "check", s.urls[0], "-o", "-"])
    out, err = capsysbinary.readouterr()
    assert exc.value.code in (0, None), err
    assert out.startswith(PNG_START) and out.endswith(PNG_END)
    assert b"picture: ok" in err and b"all checks passed" in err


def test_a_temporary_folder_left_by_a_killed_run_goes_at_the_next_run(tmp_path, capsys):
    """SIGKILL leaves no time to clean up: the next run into the same folder removes what a
    writer no longer running left, and keeps a running one's."""
    dead = tmp_path / ".mc.99999999-abcd.tmp"  # above any pid_max: no such process
    alive = tmp_path / ".mc.1-abcd.tmp"  # init runs
    for folder in (dead, alive):
        folder.mkdir()
        (folder / "runs.csv").write_text("half written")
    args = ["montecarlo", "--robots", "3", "--runs", "1", "--out", str(tmp_path / "mc")]
    code, _, err = _run(args, capsys)
    assert code in (0, None), err
    assert not dead.exists() and alive.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == [".mc.1-abcd.tmp", "mc"]


@pytest.mark.parametrize(
    "args, words",
    [
        (["mission", "--robots", "3", "--settle", "1"], ["--settle goes with --naoqi"]),
        # entries count from 1, robot ids from 0: both are said
        (
            ["mission", "--naoqi", "127.0.0.1:1,,127.0.0.1:2"],
            ["--naoqi: entry 2 of", "is empty (robot 1's address"],
        ),
        (
            ["mission", "--naoqi", "127.0.0.1:1,127.0.0.1:2,"],
            ["--naoqi: entry 3 of", "is empty (robot 2's address"],
        ),
        (  # one robot under two names was driven as two robots, both at one pose
            ["mission", "--naoqi", "127.0.0.1:19559,localhost:19559,127.0.0.1:19561"],
            ["entries 1 (tcp://127.0.0.1:19559) and 2 (tcp://localhost:19559) are one robot"],
        ),
    ],
)
def test_mission_options_that_would_be_ignored_or_shift_ids_are_refused(
    args, words, tmp_path, capsys
):
    """--settle without --naoqi was accepted and ignored; an empty --naoqi entry was skipped, so
    every robot after it got the id of the one before."""
    _one_line_exit_2([*args, "--out", str(tmp_path / "m")], capsys, *words)
    assert list(tmp_path.iterdir()) == []


def test_a_mount_point_is_refused_before_any_work(tmp_path, capsys, monkeypatch):
    """A mount point (a docker volume given as --out /out) cannot be renamed: the study ran to
    its end, then failed and left its results in a hidden folder."""
    import os.path

    mnt = tmp_path / "mnt"
    mnt.mkdir()
    real = os.path.ismount
    monkeypatch.setattr(os.path, "ismount", lambda p: str(p) == str(mnt) or real(p))
    args = ["montecarlo", "--robots", "3", "--runs", "1", "--out", str(mnt)]
    _one_line_exit_2(args, capsys, "is a mount point")
    assert list(tmp_path.rglob("*")) == [mnt]


def test_an_output_inside_a_folder_fleetform_wrote_is_refused(tmp_path, capsys):
    """`--out mc1/inner` was accepted, then the next run into mc1 deleted it without a word."""
    args = ["montecarlo", "--robots", "3", "--runs", "1", "--out"]
    code, _, err = _run([*args, str(tmp_path / "mc1")], capsys)
    assert code in (0, None), err
    _one_line_exit_2([*args, str(tmp_path / "mc1" / "inner")], capsys, "is inside", "mc1")
    assert not (tmp_path / "mc1" / "inner").exists()


def test_a_bind_mount_is_refused_as_a_mount_point(tmp_path, capsys, monkeypatch):
    """os.path.ismount misses a bind mount on the same file system: the study ran to its end,
    then could not rename the folder."""
    from fleetform import _io

    mnt = tmp_path / "bind"
    mnt.mkdir()
    monkeypatch.setattr(_io, "_mount_points", lambda: {mnt.resolve()})
    args = ["montecarlo", "--robots", "3", "--runs", "1", "--out", str(mnt)]
    _one_line_exit_2(args, capsys, "is a mount point")


def test_a_final_rename_that_fails_puts_the_previous_output_back(tmp_path, capsys, monkeypatch):
    import os
    from pathlib import Path

    out = tmp_path / "mc"
    args = ["montecarlo", "--robots", "3", "--runs", "1", "--out", str(out)]
    code, _, err = _run(args, capsys)
    assert code in (0, None), err
    before = (out / "runs.csv").read_text()
    real = os.replace

    def second_fails(src, dst):
        if Path(src).parent == tmp_path and str(src).endswith(".tmp"):
            # the new folder into place, once the old one is aside: as a busy mount refuses it
            raise OSError(16, "Device or resource busy")
        return real(src, dst)

    monkeypatch.setattr(os, "replace", second_fails)
    _one_line_exit_2([*args[:-1], str(out)], capsys, "cannot replace it", "busy")
    monkeypatch.setattr(os, "replace", real)
    assert (out / "runs.csv").read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mc"]


def test_ctrl_c_says_interrupted_and_exits_130(monkeypatch, capsys):
    """Typer turns Ctrl-C into exit code 130 and says nothing; fleetform says it was
    interrupted (one line, no traceback)."""
    import fleetform._cli.localize as cli_localize

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli_localize, "_simulate", interrupted)
    code, _, err = _run(["localize", "--simulate", "5"], capsys)
    assert code == 130 and err.strip().splitlines() == ["fleetform: interrupted"]


@pytest.mark.parametrize(
    ("missing", "extra", "args"),
    [
        ("qi", "naoqi", ["nao", "check", "tcp://127.0.0.1:1", "-o", "{o}/check.png"]),
        ("qi", "naoqi", ["mission", "--naoqi", "127.0.0.1,127.0.0.2", "--out", "{o}/m"]),
        ("zenoh", "agent", ["fleet", "up", "--robots", "3", "--out", "{o}/fu"]),
        ("zenoh", "agent", ["agent", "--id", "0", "--fleet", "f", "--robot", "x", "--robots", "2"]),
    ],
    ids=lambda v: " ".join(v[:2]) if isinstance(v, list) else v,
)
def test_a_missing_extra_says_how_to_install_it_as_the_readme_does(
    missing, extra, args, tmp_path, capsys, monkeypatch
):
    """fleetform is not on PyPI: `pip install 'fleetform[agent]'` could not be followed; and
    `nao check` without qi said 'connect FAILED', exit 1, where the others exit 2."""
    monkeypatch.setitem(sys.modules, missing, None)  # `import qi` raises ImportError
    args = [a.replace("{o}", str(tmp_path)) for a in args]
    line = _one_line_exit_2(args, capsys, f"pip install -e '.[{extra}]' in fleetform's source")
    assert "fleetform[" not in line
    assert list(tmp_path.iterdir()) == []


def test_a_file_added_while_the_command_runs_and_an_empty_folder_are_kept(tmp_path, capsys):
    """Output folders were checked only when the command started: a file the user put in OUT
    while a mission ran (minutes) was deleted with the old folder, and an empty folder of the
    user's was never listed and went too."""
    from fleetform._io import atomic_dir

    out = tmp_path / "out"
    with atomic_dir(out) as tmp:
        (tmp / "a.json").write_text("{}")
    (out / "empty").mkdir()
    with pytest.raises(InputError, match="holds empty/, which fleetform did not write"):
        with atomic_dir(out):
            pass
    (out / "empty").rmdir()
    with atomic_dir(out) as tmp:
        (tmp / "b.json").write_text("{}")
        (out / "notes.txt").write_text("written during the run")
    assert sorted(p.name for p in out.iterdir()) == [".fleetform-out", "b.json"]
    kept = [p for p in tmp_path.iterdir() if p.name.startswith("out.kept-")]
    assert len(kept) == 1 and (kept[0] / "notes.txt").read_text() == "written during the run"
    assert f"kept as {kept[0]}" in capsys.readouterr().err


@pytest.mark.parametrize("opening", ["[", '{"a": '])
def test_json_nested_too_deeply_is_one_line(tmp_path, capsys, opening):
    """A file of 100,000 nested lists or objects ended in a RecursionError's traceback."""
    deep = tmp_path / "deep.json"
    closing = "]" if opening == "[" else "}"
    deep.write_text(opening * 100_000 + ("" if opening == "[" else "1") + closing * 100_000)
    for args in (["plan", str(deep)], ["localize", str(deep)], ["plan", "--random", "3"]
                 + ["--profile", str(deep)]):  # fmt: skip
        _one_line_exit_2(args, capsys, "JSON nested too deeply")


_TWICE = {
    "in.json": '{"positions": [[0, 0], [3, 0], [0, 3]], "spacing": 2.0, "spacing": 0.5}',
    "reports.json": '[{"id": 0, "count": 0, "neighbors": [], "id": 1}]',
    "profile.json": '{"base": "paper-sim", "sharp_range": true, "sharp_range": false}',
    "scene.json": '{"robots": [{"x": 0, "y": 0, "x": 1}, {"x": 1, "y": 1}]}',
    "once.json": '[{"id": 0, "count": 0, "neighbors": []}]',
}


@pytest.mark.parametrize(
    "args, name, key",
    [
        (["plan", "{tmp}/in.json"], "in.json", "spacing"),
        (["localize", "{tmp}/reports.json"], "reports.json", "id"),
        (["localize", "{tmp}/once.json", "--rescans", "{tmp}/reports.json"], "reports.json", "id"),
        (
            ["plan", "--random", "3", "--profile", "{tmp}/profile.json"],
            "profile.json",
            "sharp_range",
        ),
        (["sim", "scene", "--scene", "{tmp}/scene.json", "-o", "{tmp}/s.png"], "scene.json", "x"),
    ],
)
def test_a_key_given_twice_in_a_json_input_is_one_line_naming_it(args, name, key, tmp_path, capsys):
    """JSON keeps the last of a key given twice without a word: INPUT.json's second "spacing"
    planned at 0.5 m, a report's second "id" was robot 1's, a scene's robot stood at x = 1."""
    for file, text in _TWICE.items():
        (tmp_path / file).write_text(text)
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    line = _one_line_exit_2(args, capsys, f"{tmp_path / name}: key '{key}' appears twice")
    assert "give it once" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(_TWICE)


def test_a_key_given_twice_on_standard_input_and_in_a_dbase_is_refused(
    tmp_path, capsys, monkeypatch
):
    from fleetform.vision import load_dbase

    monkeypatch.setattr("sys.stdin", io.StringIO(_TWICE["in.json"]))
    _one_line_exit_2(["plan", "-"], capsys, "-: key 'spacing' appears twice")
    dbase = tmp_path / "d.json"
    dbase.write_text('{"format": "fleetform-dbase-1", "format": "x", "entries": []}')
    with pytest.raises(InputError, match="d.json: key 'format' appears twice"):
        load_dbase(dbase)
