"""``fleetform agent`` (one robot's agent over Zenoh) and ``fleetform fleet up`` (a fleet of them)."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from fleetform._cli import OUT_HELP, load_nao_profile, profile_file, schedule_option
from fleetform._cli.mission import (
    DbaseOpt,
    MbaseOpt,
    OpenLoopOpt,
    ProfileOpt,
    ScheduleOpt,
    SeedOpt,
    add_room,
    bases_recognizer,
    preload_figures,
    stop_on_signals,
)
from fleetform.errors import InputError
from fleetform.robot import MAX_SETTLE_S

if TYPE_CHECKING:
    from fleetform.agent._up import FleetEvent

fleet_app = typer.Typer(
    help="A fleet of agents, one process per robot, on this machine.", no_args_is_help=True
)

DropOpt = Annotated[
    float,
    typer.Option(
        "--drop", min=0.0, max=0.99, help="Fault: lose this fraction of outgoing messages."
    ),
]
DelayOpt = Annotated[
    float,
    typer.Option(
        "--delay",
        min=0.0,
        max=5.0,  # fleetform.agent.MAX_DELAY_S
        help="Fault: delay each message by up to this many seconds (at most 5: the agents wait "
        "only 10 s for each other at the end, and an agent sends its delayed messages before "
        "it leaves).",
    ),
]
OnDeathOpt = Annotated[
    str,
    typer.Option(
        "--on-death",
        help="When an agent dies: stop (every robot stops, the mission ends naming it), "
        "continue (the others finish when its trajectory keeps clear of theirs) or rejoin (they "
        "stop, wait for it to come back and begin again from where they stand).",
    ),
]


def _require_extras() -> None:
    """The agents' extras (eclipse-zenoh, qi) are there, or one line saying how to get them."""
    from fleetform.agent._zenoh import require_zenoh
    from fleetform.naoqi._robot import _quiet_qi

    require_zenoh()
    _quiet_qi()


def register(app: typer.Typer) -> None:
    """Add ``agent`` and the ``fleet`` group to ``app``."""
    app.command("agent")(agent_cmd)
    app.add_typer(fleet_app, name="fleet")


def agent_cmd(
    me: Annotated[int, typer.Option("--id", min=0, help="This robot's id (0..N-1).")],
    fleet: Annotated[str, typer.Option("--fleet", help="The fleet's name (its Zenoh keys).")],
    robot: Annotated[
        str, typer.Option("--robot", help="The robot: tcp://HOST:PORT or a NAO's host name.")
    ],
    robots: Annotated[
        int | None, typer.Option("--robots", min=2, help="The roster: ids 0..N-1.")
    ] = None,
    discover: Annotated[
        float | None,
        typer.Option(
            "--discover",
            min=0.0,
            max=3600.0,
            help="Instead: the agents seen in S seconds.",
        ),
    ] = None,
    zenoh: Annotated[
        Path | None,
        typer.Option("--zenoh", help="Zenoh configuration file (JSON5: TLS, access control)."),
    ] = None,
    listen: Annotated[
        list[str] | None,
        typer.Option("--listen", help="Zenoh endpoint to listen on, e.g. tcp/0.0.0.0:7447."),
    ] = None,
    connect: Annotated[
        list[str] | None,
        typer.Option("--connect", help="Zenoh endpoint of a peer or router (repeat)."),
    ] = None,
    seed: Annotated[
        int,
        typer.Option(
            "--seed",
            min=0,
            help="Seed of the faults' draws: which messages --drop loses and how long --delay "
            "holds each (recorded as agent.fault_seed; an agent drives a robot, it seeds no "
            "world).",
        ),
    ] = 0,
    profile: ProfileOpt = "nao",
    schedule: ScheduleOpt = "synchronized",
    open_loop: OpenLoopOpt = False,
    on_death: OnDeathOpt = "stop",
    drop: DropOpt = 0.0,
    delay: DelayOpt = 0.0,
    join_timeout: Annotated[
        float, typer.Option("--join-timeout", min=0.0, help="Seconds to wait for the roster.")
    ] = 60.0,
    record: Annotated[
        Path | None,
        typer.Option(
            "--record",
            help="Write this agent's record (JSON) here (-: standard output, the lines on stderr).",
        ),
    ] = None,
    state: Annotated[
        Path | None,
        typer.Option(
            "--state",
            help="Keep what a restart needs here (started again with it, the agent rejoins; "
            "a file: not -).",
        ),
    ] = None,
    rejoin_timeout: Annotated[
        float,
        typer.Option(
            "--rejoin-timeout", min=0.0, help="--on-death rejoin: seconds to wait for the dead."
        ),
    ] = 60.0,
    settle: Annotated[
        float | None,
        typer.Option(
            "--settle",
            min=0.0,
            max=MAX_SETTLE_S,
            help="Seconds a picture waits after a motion (a real camera streams; default "
            "1 / fps + 0.1 s, 0 for a virtual NAO), as mission --naoqi --settle.",
        ),
    ] = None,
    mbase: MbaseOpt = None,
    dbase: DbaseOpt = None,
    quiet: Annotated[bool, typer.Option("--quiet", help="Print only the outcome.")] = False,
) -> None:
    """One robot's agent: drive the robot, run the mission with the others over Zenoh.

    Every robot (or a computer beside it) runs one agent. The agents find each other through the listen and connect endpoints (or a Zenoh router), wait for the roster, and run the same mission: each searches with its own camera, publishes its report, localizes and plans from everyone's, walks when every live agent's plan digest agrees, and keeps in step with the others.

    Exit code 0 when the pyramid stands, 1 when the mission failed (the record says why), 2 for bad input or a robot or fleet that cannot be reached, 130 after Ctrl-C, 143 after SIGTERM, 129 after SIGHUP (the robot is stopped; once the mission began, --record holds it as far as it went).
    """
    from fleetform._io import check_not_an_input, check_one_on_stdout, check_outputs
    from fleetform.agent import run_agent, zenoh_config
    from fleetform.agent._run import check_roster, check_state_file
    from fleetform.agent._zenoh import check_reachable
    from fleetform.mission import MissionParams, check_death_policy
    from fleetform.naoqi import normalize_url

    check_death_policy(on_death)
    check_state_file(state)
    # --record -: the record alone on stdout, every line for a person on stderr
    to_stderr = check_one_on_stdout(record=record)
    check_outputs(record, state)  # written at the end and at every barrier: refused before
    for option, path in (("--record", record), ("--state", state)):  # (--state is read too)
        check_not_an_input(option, path, zenoh, profile_file(profile))
    _require_extras()
    check_roster(fleet, me, robots, discover)  # (run_agent's, before the banner names others)
    robot = normalize_url(robot)  # (run_agent's too: before the banner names it)
    prof = load_nao_profile(profile)
    params = MissionParams(
        schedule=schedule_option(schedule), closed_loop=not open_loop, frames_per_robot=0
    )
    config = zenoh_config(zenoh, listen=listen or (), connect=connect or ())
    check_reachable(config)  # (run_agent's too: before the banner)
    recognizer = bases_recognizer(mbase, dbase)  # (bad files refused before the banner)

    def show(event: str, phase: Any) -> None:
        if not quiet and event == "end":
            typer.echo(_phase_line(me, phase), err=to_stderr)

    if not quiet:
        typer.echo(_joining_line(me, fleet, robot, robots, discover, join_timeout), err=to_stderr)
    with stop_on_signals():
        data = run_agent(
            me=me,
            size=robots,
            discover_s=discover,
            robot_url=robot,
            fleet=fleet,
            profile=prof,
            params=params,
            config=config,
            drop=drop,
            delay_s=delay,
            seed=seed,
            on_death=on_death,
            join_timeout_s=join_timeout,
            record=record,
            state_file=state,
            rejoin_timeout_s=rejoin_timeout,
            progress=show,
            settle_s=settle,
            recognizer=recognizer,
        )
    outcome = "pyramid built" if data["success"] else f"mission failed: {data['failure']}"
    sent = data["agent"]["messages"]
    typer.echo(
        f"robot {me}: {outcome}; sent {sum(sent.values())} messages, "
        f"{sum(data['agent']['bytes'].values())} bytes",
        err=to_stderr,
    )
    if not data["success"]:
        raise typer.Exit(1)


def _phase_line(me: int, phase: Any) -> str:
    """An ended phase as the agent prints it: as ``fleetform mission`` does, its notes after it."""
    from fleetform._cli.mission import phase_line

    return f"robot {me}: " + phase_line(phase, markup=False)


def _joining_line(
    me: int, fleet: str, robot: str, robots: int | None, discover: float | None, timeout_s: float
) -> str:
    """What a starting agent waits for, and how long, before its mission begins."""
    if robots is None:
        return (
            f"robot {me}: connecting to {robot}, then gathering the agents of fleet {fleet!r} "
            f"seen within {discover or 0:g} s"
        )
    from fleetform._text import id_runs

    others = id_runs([j for j in range(robots) if j != me])
    return (
        f"robot {me}: connecting to {robot}, then waiting up to {timeout_s:g} s for robot(s) "
        f"{others} to join fleet {fleet!r}"
    )


@fleet_app.command("up")
def up_cmd(
    out: Annotated[Path, typer.Option("--out", help=OUT_HELP)],
    robots: Annotated[
        int | None, typer.Option("--robots", min=2, max=12, help="A random fleet of N NAOs.")
    ] = None,
    scene: Annotated[
        Path | None,
        typer.Option("--scene", help="Scene JSON file (robots all facing the same way)."),
    ] = None,
    seed: SeedOpt = None,
    profile: ProfileOpt = "nao",
    schedule: ScheduleOpt = "synchronized",
    open_loop: OpenLoopOpt = False,
    drop: DropOpt = 0.0,
    delay: DelayOpt = 0.0,
    on_death: OnDeathOpt = "stop",
    restart: Annotated[
        float | None,
        typer.Option(
            "--restart",
            min=0.0,
            help="Fault: start the killed agent again after S seconds (needs --kill and "
            "--on-death rejoin).",
        ),
    ] = None,
    kill: Annotated[
        str | None,
        typer.Option(
            "--kill",
            help="Fault: kill agent ID when it reaches WHEN (walk: its first step; or a phase), "
            "as ID@WHEN, e.g. 2@walk (ID alone: @walk).",
        ),
    ] = None,
    gif: Annotated[bool, typer.Option("--gif/--no-gif", help="Write mission.gif.")] = True,
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
    timeout: Annotated[
        float,
        typer.Option(
            "--timeout",
            min=1.0,
            help="Give up after this many seconds from the start: the agents are stopped (within "
            "5 s) and OUT is written with their logs and the reason (exit code 1; unless every "
            "agent had ended its mission: then its outcome).",
        ),
    ] = 600.0,
) -> None:
    """Start virtual NAOs and one agent process per robot on loopback, and run the mission.

    Shows the fleet's phases live (and each kill, restart and rejoin), collects every agent's record into one mission.json and figure (as `fleetform mission` does, plus each agent's messages under "agents"), prints its phases as `fleetform mission` does, and stops everything it started on exit or Ctrl-C. The agents' own records and logs are kept in OUT/agents/.

    Exit code 0 when the pyramid stands, 1 when the mission failed, 2 for bad input, 130 after Ctrl-C, 143 after SIGTERM, 129 after SIGHUP (every process it started is stopped, OUT still written).
    """
    from rich.console import Console
    from rich.markup import escape

    from fleetform._io import atomic_dir, check_out_dir
    from fleetform.agent import check_faults, fleet_up, interrupted_run
    from fleetform.errors import interrupting_signal
    from fleetform.mission import check_death_policy

    if (robots is None) == (scene is None):
        raise InputError("give exactly one of --robots N or --scene FILE")
    if profile == "-":  # (its agents read the profile too, and their standard input is closed)
        raise InputError("fleet up: --profile - is not taken: give the profile as a file")
    check_death_policy(on_death)
    _require_extras()
    schedule_option(schedule)  # the agents' own check, before anything starts
    prof = load_nao_profile(profile)
    sc = _up_scene(robots, scene, seed, prof)
    killing = _kill_spec(kill)
    check_faults(len(sc.robots), killing, restart, on_death, delay)  # before the banner
    check_out_dir(out)
    preload_figures()  # (as `mission` does: an interruption must not leave matplotlib half-imported)
    console = Console(stderr=True, highlight=False, soft_wrap=True)
    n = len(sc.robots)
    if not as_json:
        console.print(
            f"[bold]fleetform fleet up[/]: {n} agents (one process each) and {n} virtual NAOs, "
            f"Zenoh on loopback, profile {prof.name}, {schedule}, "
            f"{'open' if open_loop else 'closed'} loop"
            + (f", {drop:.0%} of messages dropped" if drop else "")
            + (f", messages delayed by up to {delay:g} s" if delay else "")
        )
    said: set[tuple[int, str]] = set()
    killed: set[int] = set()  # (killed and not started again: it never says it ended)

    def show(states: dict[int, dict[str, Any]]) -> None:
        if not as_json:
            for line in _fleet_lines(states, n, said, killed):
                console.print(f"  [cyan]{escape(line)}[/]")

    def event(line: FleetEvent) -> None:
        if line.kind == "killed":
            killed.add(line.robot)
        elif line.kind == "restarted":
            killed.discard(line.robot)
        if not as_json:
            console.print(f"  [yellow]{escape(line)}[/]")

    stopped: BaseException | None = None
    with atomic_dir(out) as tmp, stop_on_signals():
        try:
            run = fleet_up(
                sc,
                seed=sc.seed,
                folder=tmp / "agents",
                profile=profile,
                schedule=schedule,
                closed_loop=not open_loop,
                drop=drop,
                delay_s=delay,
                on_death=on_death,
                kill=killing,
                restart_after_s=restart,
                timeout_s=timeout,
                on_state=show,
                on_event=event,
            )
        except BaseException as exc:
            # Ctrl-C or a stop signal, the agents stopped: OUT is written without the GIF, as
            # `mission` writes an interrupted mission's; another signal meanwhile ends at once
            interrupted = interrupted_run(exc)
            if interrupted is None:
                raise
            run, stopped = interrupted, exc
            _note_interrupted(run.record, exc, "stopping the agents", gif)
        record = run.record
        try:
            _write_up(tmp, record, gif and stopped is None, sc)
        except BaseException as exc:
            if stopped is not None or interrupting_signal(exc) is None:
                raise
            stopped = exc
            _note_interrupted(record, exc, "writing the outputs", gif)
            _write_up(tmp, record, False, sc)
    _report_up(record, out, console, as_json, exit_on_failure=stopped is None)
    if stopped is not None:
        raise stopped


def _fleet_lines(
    states: dict[int, dict[str, Any]],
    n: int,
    said: set[tuple[int, str]],
    killed: set[int] | None = None,
) -> list[str]:
    """fleet up's live lines for its ``n`` agents' latest ``states``: one as the first agent comes
    to a phase ("fleet: walk"; of a later attempt, after a rejoin, "fleet: search (attempt 1)";
    under --on-death rejoin, "fleet: waiting for a dead robot to rejoin"), and "fleet: every agent
    ended" once all have, the ``killed`` (not started again) counted as ended; ``said`` holds the
    (attempt, phase) already said. (A line per robot
    said each phase four times over for four robots; the phases' summaries come once the records
    are merged, ``_report_up``.)"""
    from fleetform.agent._up import _PHASE_ORDER

    gone = killed or set()
    new: list[tuple[int, int, int, str]] = []
    for st in states.values():
        phase = st.get("phase")
        if not isinstance(phase, str) or not phase:
            continue
        attempt = int(st.get("attempt", 0))
        if phase == "ended":
            if not all(i in gone or states.get(i, {}).get("phase") == "ended" for i in range(n)):
                continue
            attempt = -1  # (once, whatever the attempt)
        if (attempt, phase) not in said:
            said.add((attempt, phase))
            # (in the order they came: by attempt, barriers passed, then the mission's order)
            order = _PHASE_ORDER.index(phase) if phase in _PHASE_ORDER else -1
            new.append((attempt if attempt >= 0 else 1 << 30, int(st.get("seq", 0)), order, phase))
    lines = []
    for attempt, _seq, _order, phase in sorted(new):
        if phase == "ended":
            dead = sorted(gone)
            lines.append(
                "fleet: every agent ended"
                + (f" (robot {', '.join(map(str, dead))} killed)" if dead else "")
            )
        elif phase == "waiting":
            lines.append("fleet: waiting for a dead robot to rejoin")
        else:
            lines.append(f"fleet: {phase}" + (f" (attempt {attempt})" if attempt else ""))
    return lines


def _up_scene(robots: int | None, scene: Path | None, seed: int | None, prof: Any) -> Any:
    """The scene of ``--scene`` (its seed replaced by ``--seed`` when given) or a random one of
    ``--robots`` NAOs; every robot facing the same way."""
    from fleetform.experiments import (
        check_fleet_size,
        check_one_heading,
        mission_scene,
        seeded_scene,
    )
    from fleetform.sim import load_scene

    sc = (
        seeded_scene(load_scene(scene), seed)
        if scene is not None
        else mission_scene(int(robots or 0), seed=seed or 0, profile=prof)
    )
    check_fleet_size(sc, scene)  # (check_faults said "the scene has 0 robot(s)": which?)
    check_one_heading(sc, scene)
    return sc


def _kill_spec(kill: str | None) -> tuple[int, str] | None:
    """``--kill ID@WHEN`` as (ID, WHEN), WHEN "walk" when left out."""
    if kill is None:
        return None
    who, _, when = kill.partition("@")
    try:
        return int(who), when or "walk"
    except ValueError:
        raise InputError(f"--kill {kill!r}: ID@WHEN, e.g. 2@walk") from None


def _write_up(tmp: Path, record: dict[str, Any], gif: bool, scene: Any) -> None:
    """scene.json, mission.json, mission.png and (with the truth) mission.gif into ``tmp``;
    the record's truth gets the room of ``scene`` (``add_room``)."""
    from fleetform._cli.plan import save_figure
    from fleetform._io import write_bytes_atomic, write_json_atomic
    from fleetform.mission import animate_mission, plot_mission

    if (tmp / "agents" / "scene.json").exists():  # (moved already by an interrupted first call)
        (tmp / "agents" / "scene.json").replace(tmp / "scene.json")
    add_room(record, scene)
    write_json_atomic(tmp / "mission.json", record)
    save_figure(plot_mission(record), tmp / "mission.png")
    if gif and record.get("truth") is not None:
        write_bytes_atomic(tmp / "mission.gif", animate_mission(record))


def _note_interrupted(record: dict[str, Any], exc: BaseException, during: str, gif: bool) -> None:
    """``record["interrupted"]``: the signal behind ``exc``, and, when the mission had ended
    (the fleet's record says nothing of it), ``during`` what; the GIF not written."""
    from fleetform.errors import interrupting_signal

    if record.get("interrupted") is None:
        record["interrupted"] = {"signal": interrupting_signal(exc), "phase": None, "while": during}
    if gif:
        record["interrupted"]["skipped"] = ["mission.gif"]


def _report_up(
    record: dict[str, Any], out: Path, console: Any, as_json: bool, *, exit_on_failure: bool = True
) -> None:
    """The summary (JSON on stdout, or lines with one per agent on stderr); exit 1 on failure
    (unless ``exit_on_failure`` is False: an interruption goes on with its own code)."""
    from fleetform._cli.mission import _summary, _summary_lines, phase_line

    if as_json:
        summary = _summary(record, out)
        summary["agents"] = record["agents"]
        typer.echo(json.dumps(summary, indent=2))
    else:
        # the phases as `mission` prints them, from the merged record (each agent's own are
        # in its log)
        for p in record["phases"]:
            console.print(phase_line(_phase_of(p)))
        for line in _summary_lines(record, out):
            console.print(line)
        for a in record["agents"]:
            sent = a.get("messages") or {}
            # (an agent without a record: what fleet up heard it publish, drops unknown)
            heard = "" if a.get("record", True) else " heard"
            dropped = a.get("dropped")
            console.print(
                f"  robot {a['id']}: exit {a['exit_code']}, {sum(sent.values())} messages{heard} "
                f"({', '.join(f'{k} {v}' for k, v in sorted(sent.items()))})"
                + ("" if dropped is None else f", {dropped} dropped")
                + (f"; {a['failure']}" if a["failure"] else "")
            )
    sys.stderr.flush()
    if exit_on_failure and not record["success"]:
        raise typer.Exit(1)


def _phase_of(entry: dict[str, Any]) -> Any:
    """A ``Phase`` from its entry in ``mission.json``'s ``phases``."""
    from fleetform.mission import Phase

    return Phase(
        name=str(entry["name"]),
        sim_seconds=float(entry["sim_seconds"]),
        wall_seconds=float(entry.get("wall_seconds") or 0.0),
        summary=str(entry["summary"]),
        notes=list(entry.get("notes") or []),
    )
