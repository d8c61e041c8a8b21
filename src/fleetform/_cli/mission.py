"""``fleetform mission`` and ``fleetform demo``: the whole mission on simulated NAOs, with its outputs.

Outputs (written to a temporary folder, renamed at the end): ``mission.json`` (the record),
``mission.png`` (Fig. 24-style top view), ``mission.gif`` (the top view animated), ``scene.json``
(the start, to run it again with ``--scene``) and ``frames/`` (pictures of the first search with the
detections drawn).
"""

from __future__ import annotations

import contextlib
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from fleetform._cli import OUT_HELP, load_nao_profile, profile_file, schedule_option
from fleetform._text import counted, first_few
from fleetform.errors import InputError
from fleetform.robot import BODY_RADIUS_M, CAMERA_RANGE_M, MAX_SETTLE_S

if TYPE_CHECKING:
    from collections.abc import Callable

    from fleetform.mission import MissionResult, Phase
    from fleetform.sim import Scene

RobotsOpt = Annotated[
    int | None,
    typer.Option("--robots", min=2, max=30, help="A random fleet of this many NAOs (2-30)."),
]
NaoqiOpt = Annotated[
    str | None,
    typer.Option(
        "--naoqi",
        help="NAOs over NAOqi: comma-separated tcp://HOST:PORT or host names (port 9559).",
    ),
]
MbaseOpt = Annotated[
    Path | None,
    typer.Option(
        "--mbase",
        help="The NAOs' own M-base (`fleetform vision mbase`'s format; default: the shipped "
        "one, made from the simulated NAO). mission: with --naoqi.",
    ),
]
DbaseOpt = Annotated[
    Path | None,
    typer.Option(
        "--dbase",
        help="The NAOs' own D-base, the distance model (`fleetform vision dbase`'s format; "
        "default: the shipped one, the simulated NAO's). mission: with --naoqi.",
    ),
]


def bases_recognizer(mbase: Path | None, dbase: Path | None) -> Any:
    """A recognizer of the M-base and D-base files given (the shipped ones for those not), or
    None when neither is: the mission's default. Bad files are refused (InputError) here,
    before any robot is reached."""
    if mbase is None and dbase is None:
        return None
    from fleetform._cli.vision import recognizer_of
    from fleetform.vision import default_dbase, default_mbase, load_dbase, load_mbase

    # (the shipped D-base too, which the search would take: an M-base it does not fit is refused)
    return recognizer_of(
        load_mbase(mbase) if mbase is not None else default_mbase(),
        load_dbase(dbase) if dbase is not None else default_dbase(),
        mbase,
        dbase,
    )


SceneOpt = Annotated[
    Path | None,
    typer.Option("--scene", help="Scene JSON file (robots all facing the same way)."),
]
SeedOpt = Annotated[
    int | None,
    typer.Option(
        "--seed",
        min=0,
        help="Seed of the random fleet and every noise (default 0; with --scene it replaces the "
        "scene's seed, by default the scene's).",
    ),
]
DemoSeedOpt = Annotated[
    int | None,
    typer.Option("--seed", min=0, help="Seed of the random fleet and every noise (default 0)."),
]
ProfileOpt = Annotated[
    str,
    typer.Option(
        "--profile",
        help=f"Fleet profile: nao, or a profile JSON file (docs/formats.md) with a sensing range "
        f"of at most {CAMERA_RANGE_M:g} m and a radius of at least {BODY_RADIUS_M:g} m (a NAO's camera "
        f"and body); paper-sim, the paper's 2D simulation, is refused.",
    ),
]
ScheduleOpt = Annotated[
    str,
    typer.Option("--schedule", help="synchronized (everyone together) or leader-first (paper)."),
]
OpenLoopOpt = Annotated[
    bool,
    typer.Option(
        "--open-loop/--closed-loop",
        help="Skip (or make, the default) the followers' camera correction after arriving.",
    ),
]
GifOpt = Annotated[bool, typer.Option("--gif/--no-gif", help="Write mission.gif (a few seconds).")]
FramesOpt = Annotated[
    bool, typer.Option("--frames/--no-frames", help="Write the search's camera frames.")
]


class _Display:
    """The phases as they run: a spinner on the phase under way, one line per phase done."""

    def __init__(self, quiet: bool, title: str) -> None:
        from rich.console import Console

        self.console = Console(stderr=True, highlight=False, soft_wrap=True)
        self.quiet = quiet
        self.title = title
        self.status: Any = None

    def __call__(self, event: str, phase: Phase) -> None:
        from rich.markup import escape

        if self.quiet:
            return
        if self.title:  # once the world stands and the mission begins
            self.console.print(self.title)
            self.title = ""
        if event == "begin":
            text = f"[bold cyan]{phase.name}[/]: {escape(phase.summary)}"
            if self.status is None:
                self.status = self.console.status(text)
                self.status.start()
            else:
                self.status.update(text)
            return
        self.console.print(phase_line(phase))

    def close(self) -> None:
        if self.status is not None:
            self.status.stop()
            self.status = None


def phase_line(phase: Phase, *, markup: bool = True) -> str:
    """An ended phase's console line: its name, simulated seconds, summary and notes
    (``phase_notes``), as ``mission``, ``fleet up`` (from the merged record) and each agent print
    it; Rich markup unless ``markup`` is False (plain text)."""
    from rich.markup import escape

    notes = phase_notes(phase)
    if not markup:
        return f"{phase.name:>10} {phase.sim_seconds:6.1f} s  {phase.summary}" + (
            f"  ({notes})" if notes else ""
        )
    return f"[bold cyan]{phase.name:>10}[/] {phase.sim_seconds:6.1f} s  {escape(phase.summary)}" + (
        f"  [yellow]({escape(notes)})[/]" if notes else ""
    )


def phase_notes(phase: Phase) -> str:
    """A phase's notes as its console line shows them: "robot 1: ...; robots 0, 2: ...; ..."
    ("" without). One text noted for several robots is said once, with their ids, where it
    first came (mission.json keeps a note per robot)."""
    robots: dict[str, list[int]] = {}
    parts: list[tuple[str, list[int] | None]] = []
    for f in phase.notes:
        what = str(f["what"])
        if f["robot"] is None:
            parts.append((what, None))
        elif what in robots:
            robots[what].append(int(f["robot"]))
        else:
            robots[what] = [int(f["robot"])]
            parts.append((what, robots[what]))
    return "; ".join(
        what
        if ids is None
        else f"robot {ids[0]}: {what}"
        if len(ids) == 1
        else f"robots {first_few([str(i) for i in ids], 6)}: {what}"
        for what, ids in parts
    )


def run_and_write(
    *,
    robots: int | None,
    scene_path: Path | None,
    seed: int | None,
    profile: str,
    schedule: str,
    open_loop: bool,
    out: Path,
    as_json: bool,
    gif: bool,
    frames: bool,
    title: str,
    naoqi: str | None = None,
    settle: float | None = None,
    mbase: Path | None = None,
    dbase: Path | None = None,
) -> None:
    """Run one mission (simulated NAOs, or NAOs over NAOqi), write its outputs, print a summary;
    exit 1 if it failed.

    SIGTERM and SIGHUP end it as Ctrl-C does, all the way: every robot is told to stop, and the
    outputs are still written (without the slow extras, the GIF and the frames), ``mission.json``
    saying by which signal, in which phase (or that it came while the outputs were written);
    the interruption then goes on (exit code 130, 143, 129). Another signal meanwhile ends the
    command at once."""
    from fleetform._io import check_out_dir
    from fleetform.errors import interrupting_signal
    from fleetform.mission import MissionParams, interrupted_result

    with stop_on_signals():
        if sum(v is not None for v in (robots, scene_path, naoqi)) != 1:
            raise InputError("give exactly one of --robots N, --scene FILE or --naoqi URLS")
        from fleetform._io import check_one_from_stdin

        check_one_from_stdin(("--scene", scene_path), ("--profile", profile_file(profile)))
        if settle is not None and naoqi is None:
            raise InputError("--settle goes with --naoqi (a simulated camera renders on demand)")
        if (mbase is not None or dbase is not None) and naoqi is None:
            raise InputError(
                "--mbase and --dbase go with --naoqi (the simulated NAOs are the shipped bases' "
                "own: `fleetform vision mbase` and `dbase` make them)"
            )
        recognizer = bases_recognizer(mbase, dbase)
        if seed is not None and naoqi is not None:
            raise InputError(
                "--seed goes with --robots or --scene (NAOs over NAOqi have no seed: virtual "
                "ones take theirs from `fleetform sim serve --seed`)"
            )
        check_out_dir(out)
        preload_figures()
        prof = load_nao_profile(profile)
        params = MissionParams(
            schedule=schedule_option(schedule),
            closed_loop=not open_loop,
            frames_per_robot=8 if frames else 0,
        )
        loop = "closed" if params.closed_loop else "open"
        scene: Scene | None = None
        urls: list[str] | None = None
        run: Callable[[Any], tuple[MissionResult, Scene | None]]
        if naoqi is not None:
            urls = _urls(naoqi)
            what, run_seed = f"{len(urls)} NAOs over NAOqi", None

            def run(display: Any) -> tuple[MissionResult, Scene | None]:
                return _naoqi_mission(urls, prof, params, display, settle, recognizer), None
        else:
            from fleetform.experiments import (
                check_fleet_size,
                check_one_heading,
                mission_scene,
                seeded_scene,
                simulate_nao_mission,
            )
            from fleetform.sim import load_scene

            scene = (
                seeded_scene(load_scene(scene_path), seed)
                if scene_path is not None
                else mission_scene(int(robots or 0), seed=seed or 0, profile=prof)
            )
            check_fleet_size(scene, scene_path)  # simulate_nao_mission's, naming the file
            check_one_heading(scene, scene_path)
            what, run_seed = f"{len(scene.robots)} simulated NAOs", scene.seed
            start_scene = scene

            def run(display: Any) -> tuple[MissionResult, Scene | None]:
                return simulate_nao_mission(
                    scene=start_scene, profile=prof, params=params, progress=display
                )

        display = _Display(
            as_json,
            f"[bold]{title}[/]: {what}, profile {prof.name}, {params.schedule}, {loop} loop",
        )
        try:
            result, scene = run(display)
        except BaseException as exc:
            display.close()
            _write_interrupted(
                out, interrupted_result(exc), scene, gif, as_json, display, seed=run_seed, urls=urls
            )
            raise
        finally:
            display.close()
        record = result.to_json(seed=run_seed)
        record["naoqi"] = urls
        try:
            _write(out, result, record, scene, gif=gif, frames=frames)
        except BaseException as exc:
            signal_name = interrupting_signal(exc)
            if signal_name is None:
                raise
            # the mission had ended: it stays as it was, the record says what was not written
            record["interrupted"] = {
                "signal": signal_name,
                "phase": None,
                "while": "writing the outputs",
            }
            if _write_after(out, result, record, scene, _extras(result, gif), display):
                _report(record, out, as_json, display)
            raise
        _report(record, out, as_json, display)
        if not result.success:
            raise typer.Exit(1)


def preload_figures() -> None:
    """Import what the figures need before the mission: a Ctrl-C that came while matplotlib was
    first imported left it half-imported, and the outputs written after the interruption then
    failed with a traceback (``module 'matplotlib' has no attribute 'get_data_path'``)."""
    import matplotlib.backends.backend_agg  # noqa: F401
    import matplotlib.figure  # noqa: F401
    import matplotlib.lines  # noqa: F401
    import matplotlib.patches  # noqa: F401


def _write_after(
    out: Path,
    result: MissionResult,
    record: dict[str, Any],
    scene: Scene | None,
    skipped: list[str],
    display: _Display,
) -> bool:
    """An interrupted command's outputs, without the slow extras; whether they were written.
    A failure here is one line: the interruption, which goes on after it, is the news."""
    from rich.markup import escape

    try:
        _write(out, result, record, scene, gif=False, frames=False, skipped=skipped)
    except Exception as exc:  # noqa: BLE001 - never a traceback over the interruption
        display.console.print(escape(f"fleetform: {out} not written after the interruption: {exc}"))
        return False
    return True


def _extras(result: MissionResult, gif: bool) -> list[str]:
    """The slow outputs an interrupted command does not write: those it would have."""
    skipped = ["mission.gif"] if gif and result.paths is not None else []
    return skipped + (["frames/"] if result.frames else [])


def _write(
    out: Path,
    result: MissionResult,
    record: dict[str, Any],
    scene: Scene | None,
    *,
    gif: bool,
    frames: bool,
    skipped: list[str] | None = None,
) -> None:
    """``out`` written whole (``atomic_dir``); an interrupted command's record (``skipped``
    given) names the outputs it left out."""
    from fleetform._io import atomic_dir

    if skipped is not None and record.get("interrupted") is not None:
        record["interrupted"]["skipped"] = skipped
    add_room(record, scene)
    with atomic_dir(out) as tmp:
        _write_outputs(tmp, result, record, scene, gif=gif, frames=frames)


def add_room(record: dict[str, Any], scene: Scene | None) -> None:
    """``record["truth"]["room"]``: the simulated room, so that the pictures draw its walls and
    distractor cubes: ``{"size": metres, "distractors": [{"x", "y", "size"}]}`` as ``scene``
    gives them (world frame, metres). Nothing without a scene or a truth (NAOs over NAOqi: no
    room is known)."""
    truth = record.get("truth")
    if scene is None or truth is None:
        return
    truth["room"] = {
        "size": float(scene.room_size),
        "distractors": [
            {"x": float(d.x), "y": float(d.y), "size": float(d.size)} for d in scene.distractors
        ],
    }


def _write_interrupted(
    out: Path,
    result: MissionResult | None,
    scene: Scene | None,
    gif: bool,
    as_json: bool,
    display: _Display,
    *,
    seed: int | None,
    urls: list[str] | None = None,
) -> None:
    """The outputs of a mission that Ctrl-C or a stop signal ended (``result``, from
    ``interrupted_result``; nothing when None: it ended before the mission began)."""
    if result is None:
        return
    record = result.to_json(seed=seed)
    record["naoqi"] = urls
    if _write_after(out, result, record, scene, _extras(result, gif), display):
        _report(record, out, as_json, display)


def _report(record: dict[str, Any], out: Path, as_json: bool, display: _Display) -> None:
    if as_json:
        typer.echo(json.dumps(_summary(record, out), indent=2))
    else:
        for line in _summary_lines(record, out):
            display.console.print(line)


def _urls(text: str) -> list[str]:
    from fleetform.naoqi._robot import normalize_url, resolve_url

    parts = [u.strip() for u in text.split(",")]
    if "" in parts:  # robot k is the k-th address: a gap would shift every id after it
        k = parts.index("")
        raise InputError(
            f"--naoqi: entry {k + 1} of {text!r} is empty (robot {k}'s address; entries "
            "count from 1, robot ids from 0)"
        )
    urls = [normalize_url(u) for u in parts]
    if len(urls) < 2:
        raise InputError(f"--naoqi: a mission needs 2 or more robots, got {len(urls)}")
    for k, url in enumerate(urls):
        if url in urls[:k]:
            j = urls.index(url)
            raise InputError(
                f"--naoqi: entries {j + 1} and {k + 1} are both {url}: a robot is listed twice"
            )
    where = [resolve_url(u) for u in urls]
    for k, place in enumerate(where):
        if place in where[:k]:
            j = where.index(place)
            raise InputError(
                f"--naoqi: entries {j + 1} ({urls[j]}) and {k + 1} ({urls[k]}) are one robot "
                f"(both {place[0]} port {place[1]}): a robot is listed twice"
            )
    return urls


def _check_one_each(robots: list[Any], urls: list[str]) -> None:
    """InputError when two entries reached one NAO (its Wi-Fi and its Ethernet address, or a
    host name of it): it was driven as two robots, searching, planning and walking twice.
    Asked of NAOqi's service directory, before any robot is woken (``NaoqiRobot.identity``)."""
    seen: dict[str, int] = {}
    for k, robot in enumerate(robots):
        who = robot.identity()
        if who in seen:
            j = seen[who]
            raise InputError(
                f"--naoqi: entries {j + 1} ({urls[j]}) and {k + 1} ({urls[k]}) reach one NAO "
                f"({who}): a robot is listed twice"
            )
        seen[who] = k


def _naoqi_mission(
    urls: list[str],
    prof: Any,
    params: Any,
    display: Any,
    settle: float | None = None,
    recognizer: Any = None,
) -> MissionResult:
    """Connect every NAO (robot k is the k-th URL), run the mission, release them all. A virtual
    NAO's ground truth (``FleetformTruth``, which a real NAO has not) is used for the errors."""

    from fleetform.naoqi import NaoqiRobot

    robots: list[NaoqiRobot] = []
    try:
        with stop_on_signals():
            for k, url in enumerate(urls):
                robots.append(NaoqiRobot(url, name=f"{k} ({url})", stand=False))
            _check_one_each(robots, urls)  # (before any is woken)
            for r in robots:
                r.stand()
            virtual = all(r.is_virtual() for r in robots)
            for r in robots:
                if settle is not None:
                    r.settle_s = settle
                elif virtual:
                    r.settle_s = 0.0  # a virtual camera renders on demand: no stale frames
            return _run(robots, prof, params, display, virtual, recognizer)
    finally:
        for r in robots:
            r.close()


def _run(
    robots: list[Any], prof: Any, params: Any, display: Any, virtual: bool, recognizer: Any = None
) -> MissionResult:
    """The mission on connected NAOs; a virtual NAO's ground truth gives the errors."""
    import numpy as np

    from fleetform.mission import run_mission

    def truth() -> Any:
        return np.array([r.true_pose() for r in robots])

    def clock(k: int) -> float:
        return float(robots[k].sim_clock())

    return run_mission(
        robots,
        profile=prof,
        params=params,
        truth=truth if virtual else None,
        clock=clock if virtual else None,
        progress=display,
        recognizer=recognizer,
    )


def stop_on_signals() -> contextlib.AbstractContextManager[None]:
    """SIGTERM and SIGHUP end the process as Ctrl-C does (SystemExit), so that every robot is told
    to stop on the way out; the handlers before are put back after."""
    from fleetform._io import STOP_SIGNALS, exit_on_signals

    return exit_on_signals(STOP_SIGNALS, replace=True, interrupt=True)


def _write_outputs(
    tmp: Path,
    result: MissionResult,
    record: dict[str, Any],
    scene: Scene | None,
    *,
    gif: bool,
    frames: bool = True,
) -> None:
    import cv2

    from fleetform._cli.plan import save_figure
    from fleetform._io import write_bytes_atomic, write_json_atomic
    from fleetform.mission import animate_mission, draw_detections, plot_mission
    from fleetform.sim import save_scene

    write_json_atomic(tmp / "mission.json", record)
    if scene is not None:
        save_scene(scene, tmp / "scene.json")
    save_figure(plot_mission(record), tmp / "mission.png")
    if gif and record.get("truth") is not None:
        write_bytes_atomic(tmp / "mission.gif", animate_mission(record))
    if frames and result.frames:
        (tmp / "frames").mkdir()
        for frame in result.frames:
            img = draw_detections(frame.image, frame.detections, label=frame.caption)
            ok, png = cv2.imencode(".png", img)
            if ok:
                write_bytes_atomic(tmp / "frames" / f"{frame.name}.png", png.tobytes())


def _summary(record: dict[str, Any], out: Path) -> dict[str, Any]:
    keys: tuple[str, ...] = ("success", "failure", "robots", "max_error_m", "median_error_m")
    keys += ("leader_error_m", "max_heading_error_deg", "contacts", "interrupted")
    summary = {k: record.get(k) for k in keys}
    summary.update(
        sim_seconds=record["sim_seconds"],
        wall_seconds=record["wall_seconds"],
        phases=[
            {k: p[k] for k in ("name", "sim_seconds", "summary", "notes")} for p in record["phases"]
        ],
        out=str(out),
    )
    return summary


def _leader_and_headings(record: dict[str, Any]) -> str:
    """ ", leader 1.5 cm from its place, headings within 3.2 deg" (what is known of it)."""
    text = ""
    if record.get("leader_error_m") is not None:
        text += f", leader {record['leader_error_m'] * 100:.1f} cm from its place"
    if record.get("max_heading_error_deg") is not None:
        text += f", headings within {record['max_heading_error_deg']:.1f} deg"
    return text


def _summary_lines(record: dict[str, Any], out: Path) -> list[str]:
    from rich.markup import escape

    lines = []
    measured = record["max_error_m"] is not None
    if record["success"] and not measured:
        lines.append(
            "[bold green]pyramid built[/]: every phase done, no walk stopped (no ground truth: "
            "the errors are not measured)"
        )
    elif record["success"]:
        lines.append(
            f"[bold green]pyramid built[/]: {counted(len(record['errors']), 'follower')}, error "
            f"max {record['max_error_m'] * 100:.1f} cm, median "
            f"{record['median_error_m'] * 100:.1f} cm (tolerance "
            f"{record['tolerance_m'] * 100:.0f} cm){_leader_and_headings(record)}, "
            f"{counted(record['contacts'], 'contact')}"
        )
    else:
        # the record says why (phase, robot, numbers), a failure or a shortfall alike
        why = escape(record["failure"] or "no reason recorded")  # text, never markup
        lines.append(f"[bold red]mission failed[/]: {why}")
    clock = "simulated" if record["truth"] is not None else "of the robots' time"
    lines.append(
        f"{record['sim_seconds']:.0f} s {clock} in {record['wall_seconds']:.1f} s; "
        f"{record['bus']['messages']} messages, {record['bus']['bytes']} bytes over the bus"
    )
    files = ["mission.json", "mission.png"] + (
        ["scene.json"] if (out / "scene.json").exists() else []
    )
    if (out / "mission.gif").exists():
        files.append("mission.gif")
    if (out / "frames").exists():
        files.append(f"frames/ ({len(list((out / 'frames').iterdir()))} pictures)")
    if (out / "agents").is_dir():  # (fleet up's)
        files.append("agents/ (each agent's record, state and log)")
    lines.append(escape(f"wrote {out}/: {', '.join(files)}"))
    stopped = record.get("interrupted")
    if stopped is not None:
        left = stopped.get("skipped") or []
        lines.append(
            escape(
                f"interrupted by {stopped['signal']}"
                + (f" while {stopped['while']}" if stopped.get("while") else "")
                + (f": {', '.join(left)} not written" if left else "")
            )
        )
    return lines


def register(app: typer.Typer) -> None:
    """Add ``mission`` and ``demo`` to ``app``."""

    @app.command("mission")
    def mission_cmd(
        out: Annotated[Path, typer.Option("--out", help=OUT_HELP)],
        robots: RobotsOpt = None,
        scene: SceneOpt = None,
        naoqi: NaoqiOpt = None,
        seed: SeedOpt = None,
        profile: ProfileOpt = "nao",
        schedule: ScheduleOpt = "synchronized",
        open_loop: OpenLoopOpt = False,
        as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
        gif: GifOpt = True,
        frames: FramesOpt = True,
        settle: Annotated[
            float | None,
            typer.Option(
                "--settle",
                min=0.0,
                max=MAX_SETTLE_S,
                help="--naoqi: seconds a picture waits after a motion (a real camera streams; "
                "default 1 / fps + 0.1 s, 0 for virtual NAOs).",
            ),
        ] = None,
        mbase: MbaseOpt = None,
        dbase: DbaseOpt = None,
    ) -> None:
        """Run the whole mission: search, exchange, localize, plan, walk, turn, correct.

        On simulated NAOs (--robots N or --scene FILE), or on NAOs over NAOqi (--naoqi URLS: real NAOs on port 9559, or virtual ones from `fleetform sim serve`).

        Exit code 0 when the pyramid stands (every follower within d_e / 8 of its place, no contact), 1 when the mission failed (mission.json says why), 2 for bad input or a robot that cannot be reached, 130 after Ctrl-C, 143 after SIGTERM, 129 after SIGHUP (the robots are stopped, OUT still written).
        """
        run_and_write(
            naoqi=naoqi,
            settle=settle,
            mbase=mbase,
            dbase=dbase,
            robots=robots,
            scene_path=scene,
            seed=seed,
            profile=profile,
            schedule=schedule,
            open_loop=open_loop,
            out=out,
            as_json=as_json,
            gif=gif,
            frames=frames,
            title="fleetform mission",
        )

    @app.command("demo")
    def demo_cmd(
        out: Annotated[Path, typer.Option("--out", help="Output folder.")] = Path("fleetform-demo"),
        robots: Annotated[
            int, typer.Option("--robots", min=2, max=30, help="Fleet size (2-30).")
        ] = 3,
        seed: DemoSeedOpt = None,
    ) -> None:
        """The main job: 3 simulated NAOs find each other with their cameras and build a pyramid."""
        run_and_write(
            robots=robots,
            scene_path=None,
            seed=seed,
            profile="nao",
            schedule="synchronized",
            open_loop=False,
            out=out,
            as_json=False,
            gif=True,
            frames=True,
            title="fleetform demo",
        )
        sys.stderr.flush()
        typer.echo("where to go next:")
        typer.echo("  fleetform mission --robots 6 --seed 1 --out m6    a larger fleet")
        typer.echo("  fleetform montecarlo --paper --out mc              the paper's Fig. 15 study")
        typer.echo("  fleetform plan --random 15 --seed 0 -o plan.json   the planner alone")
        typer.echo("  fleetform --help                                   every stage")
