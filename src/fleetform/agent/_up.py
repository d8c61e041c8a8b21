"""``fleetform fleet up``: a virtual-NAO server and one agent process per robot, on loopback.

The supervisor starts everything, watches the agents' states over Zenoh (an observer that
publishes nothing), injects the faults asked for (an agent killed mid-walk), waits for every
agent to end, merges their records into one ``mission.json``, and stops whatever it started
on the way out, also on Ctrl-C or a failure.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from fleetform._parallel import child_env
from fleetform._text import counted
from fleetform.agent._zenoh import MAX_DELAY_S
from fleetform.errors import InputError, interrupting_signal

if TYPE_CHECKING:
    from fleetform.sim import Scene

__all__ = ["FleetRun", "check_faults", "fleet_up"]

log = logging.getLogger(__name__)

#: What ``--kill ID@WHEN`` may name: mid-walk (the agent's first walking step), or a phase.
KILL_WHEN = ("walk", "search", "localize", "plan", "turn", "correct")

#: Seconds the agents are given to end by themselves when Ctrl-C (SIGINT) interrupted fleet up (it
#: passes the signal on: they stop their robots and write their records) before SIGTERM.
AGENTS_OWN_STOP_S = 3.0

#: Seconds the agents (together) and then the server are given to stop when asked (SIGTERM)
#: before they are killed: an agent stops its robot and closes its Zenoh session in well under 1 s.
STOP_GRACE_S = 5.0

#: Seconds the agents are given to end by themselves once the virtual-NAO server has died (their
#: robots' next call fails at once; a failed agent waits up to 10 s for the others' end).
SERVER_GONE_S = 15.0


@dataclass
class FleetRun:
    """What ``fleet_up`` gathered: the merged record, each agent's exit code, the fault's
    timing (wall clock: the kill, and how the others stopped)."""

    record: dict[str, Any]
    exit_codes: dict[int, int | None]
    timed_out: bool = False
    killed: int | None = None
    killed_at: float | None = None
    restarted: bool = False
    #: how far each other robot moved from 2 s after the kill to the end, or, when the killed
    #: agent was started again, to its rejoin (the others wait for it until then, and walk
    #: again after); None for every robot when it rejoined within 2 s of its death
    moved_after_2s_m: dict[int, float | None] = field(default_factory=dict)
    folder: Path | None = None
    #: the virtual-NAO server ended before fleet up stopped it: ``phase`` (that of the agent
    #: furthest on when it died, by the states heard, ``_working_phase``; None when every agent
    #: heard of had ended its mission, or no state had been heard yet) and ``exit_code``
    server_died: dict[str, Any] | None = None
    #: why the ``--kill`` asked for was not done (the fleet ended first, ``_kill_missed``), the
    #: record's ``faults.kill_not_done``; None when it was, or none was asked for
    kill_missed: str | None = None


class FleetEvent(str):
    """A line ``fleet_up`` gives ``on_event``: the text to show, and what it says as data,
    ``kind`` ("killed", "restarted", "rejoined" or "not killed": the fleet ended before the kill
    was due) and ``robot`` (a display that keeps count of
    the dead need not read the text)."""

    kind: str
    robot: int

    def __new__(cls, text: str, kind: str, robot: int) -> FleetEvent:
        event = super().__new__(cls, text)
        event.kind, event.robot = kind, robot
        return event


#: Seconds fleet up waits for the virtual NAOs' true poses: a server that hangs without dying
#: (SIGSTOP) must not hold up its loop (its deadline, the server's death, the display, Ctrl-C).
TRUTH_TIMEOUT_S = 1.0


def _truth_reader(url: str, timeout_s: float = TRUTH_TIMEOUT_S) -> Any:
    """A session to one virtual NAO's ground truth: every robot's true pose, (N, 3), asked for
    within ``timeout_s``; RuntimeError (as qi's for a server gone) when it does not answer."""
    from fleetform.naoqi._robot import _quiet_qi

    qi = _quiet_qi()
    session = qi.Session()
    session.connect(url)
    service = session.service("FleetformTruth")

    def poses() -> np.ndarray:
        answer = _answer(qi, service.fleetPoses(_async=True), timeout_s, "fleetPoses")
        return np.asarray(answer, dtype=np.float64).reshape(-1, 3)

    poses.session = session  # type: ignore[attr-defined]
    return poses


def _answer(qi: Any, future: Any, timeout_s: float, call: str) -> Any:
    """A qi future's value within ``timeout_s`` (``wait_future``: Ctrl-C interrupts the wait);
    RuntimeError, as qi's for a server gone, when it is not answered in time or failed."""
    from fleetform.naoqi._robot import wait_future

    try:
        return wait_future(qi, future, timeout_s)
    except TimeoutError:
        raise RuntimeError(f"{call}: no answer within {timeout_s:g} s") from None


def check_faults(
    n: int,
    kill: tuple[int, str] | None,
    restart_after_s: float | None,
    on_death: str,
    delay_s: float = 0.0,
) -> None:
    """Refuse a fleet of ``n`` agents and its faults that ``fleet_up`` cannot run as asked: fewer
    than 2 robots, a ``kill`` (id, when) outside the fleet or its phases, a restart without a
    kill or without ``on_death="rejoin"`` (it was ignored: a restarted agent only rejoins a fleet
    that waits for it), or a delay beyond ``MAX_DELAY_S``."""
    if n < 2:
        raise InputError(f"the scene has {n} robot(s); a mission needs 2 or more")
    if not 0.0 <= delay_s <= MAX_DELAY_S:
        raise InputError(f"--delay {delay_s:g}: within 0..{MAX_DELAY_S:g} s")
    if kill is not None and (not 0 <= kill[0] < n or kill[1] not in KILL_WHEN):
        raise InputError(
            f"--kill {kill[0]}@{kill[1]}: an id within 0..{n - 1} and one of {', '.join(KILL_WHEN)}"
        )
    if restart_after_s is not None and kill is None:
        raise InputError("--restart S starts again the agent --kill ID@WHEN killed: give --kill")
    if restart_after_s is not None and on_death != "rejoin":
        raise InputError(
            f"--restart goes with --on-death rejoin (under {on_death!r} the fleet does not wait "
            "for the restarted agent)"
        )


def fleet_up(
    scene: Scene,
    *,
    seed: int,
    folder: Path,
    profile: str = "nao",
    schedule: str = "synchronized",
    closed_loop: bool = True,
    drop: float = 0.0,
    delay_s: float = 0.0,
    on_death: str = "stop",
    kill: tuple[int, str] | None = None,
    restart_after_s: float | None = None,
    fleet: str | None = None,
    timeout_s: float = 600.0,
    on_state: Callable[[dict[int, dict[str, Any]]], None] | None = None,
    on_event: Callable[[FleetEvent], None] | None = None,
) -> FleetRun:
    """Run the mission of ``scene`` as one agent process per robot (writing their records and
    logs into ``folder``); the merged record. Every process started is stopped before return.

    ``timeout_s`` counts from the call: then the agents are stopped (``STOP_GRACE_S``, then
    killed) and the record is what they left, failed with the agents' last states
    (``FleetRun.timed_out``), unless every agent had ended its mission (their outcome stands).
    A virtual-NAO server that dies meanwhile fails the mission naming it and the phase
    (``FleetRun.server_died``, the record's ``server_died``); the agents, their robots lost,
    are given ``SERVER_GONE_S`` to end.

    ``kill`` (id, when) kills that agent (SIGKILL) as it reaches ``when``: "walk" (its first
    walking step) or a phase's name (or, not heard there, at the first state heard past it; one
    the fleet ended before is said, "not killed", and is ``faults.kill_not_done``); ``restart_after_s`` starts it again that long after (it
    rejoins with its state file; give ``on_death="rejoin"``). ``on_state`` is called with every
    agent's latest state as they change (the live display), ``on_event`` with a line for each
    fault as it happens (a ``FleetEvent``: a str, with ``kind`` and ``robot``): the kill (the
    robot, when, its phase and attempt, what the others do), the restart, the fleet
    beginning again once the killed agent rejoined, and a kill not done.

    Raises InputError before anything starts for bad faults, or a ``profile`` (a built-in's name
    or a profile file) the agents would refuse: unreadable, or with a radius below a NAO's body.
    """
    from fleetform.agent._zenoh import ZenohLink, zenoh_config
    from fleetform.profile import load_profile
    from fleetform.robot import BODY_RADIUS_M, CAMERA_RANGE_M
    from fleetform.sim import save_scene
    from fleetform.sim._serve import free_port_block, spawn_server

    n = len(scene.robots)
    check_faults(n, kill, restart_after_s, on_death, delay_s)
    # each agent's own checks, before they start
    load_profile(profile, body_radius=BODY_RADIUS_M, camera_range=CAMERA_RANGE_M)
    t_wall0 = time.perf_counter()
    deadline = time.monotonic() + timeout_s
    name = fleet or f"up{os.getpid()}x{seed}"
    folder.mkdir(parents=True, exist_ok=True)
    scene_path = folder / "scene.json"
    save_scene(scene, scene_path)
    started = _Started()
    run = FleetRun(record={}, exit_codes={})
    try:
        started.server, urls = spawn_server(n, seed, scene=scene_path, seconds=timeout_s + 120.0)
        base = free_port_block(n)
        endpoints = [f"tcp/127.0.0.1:{base + i}" for i in range(n)]
        commands = _agent_commands(
            name, urls, endpoints, folder,
            seed=seed, drop=drop, delay_s=delay_s, profile=profile, schedule=schedule,
            closed_loop=closed_loop, on_death=on_death,
        )  # fmt: skip
        for i in range(n):
            started.spawn(i, commands[i], folder / f"agent-{i}.log")
        started.observer = ZenohLink(name, None, n, zenoh_config(connect=endpoints))
        started.hear(name)
        started.truth = _truth_reader(urls[0] if kill is None or kill[0] != 0 else urls[1])
        check_at, poses_at_2s, poses_at_rejoin = _watch(
            started, commands, folder, run,
            kill=kill, restart_after_s=restart_after_s, deadline=deadline, on_state=on_state,
            on_death=on_death, on_event=on_event,
        )  # fmt: skip
        failure = None
        if run.timed_out:
            states = _last_states(started.observer, n)
            started.stop_agents()
            check_at = None  # no kill's aftermath to wait for
            # (None when every agent had ended its mission: waiting for the others' end)
            failure = _timeout_failure(timeout_s, n, states, _record_interruptions(folder, n))
        elif run.server_died is not None:
            started.stop_agents()  # (those that did not end within SERVER_GONE_S)
        try:
            final, poses_at_2s = _final_poses(started.poses, check_at, poses_at_2s)
        except RuntimeError as exc:  # qi's: the server is gone
            # A terminal's Ctrl-C as the fleet ended may have reached the server first (it
            # printed a traceback): the signal, due any moment, ends fleet up as an interruption.
            time.sleep(0.5)
            if run.server_died is None:
                log.warning("the virtual NAOs' server stopped answering: %s", exc)
                run.server_died = {"phase": None, "exit_code": started.server.poll()}
            final = started.last_poses if started.last_poses is not None else scene_poses(scene)
        if poses_at_2s is not None:
            until = final if poses_at_rejoin is None else poses_at_rejoin
            for i in range(n):
                if i != run.killed:
                    run.moved_after_2s_m[i] = round(
                        float(np.hypot(*(until[i, :2] - poses_at_2s[i, :2]))), 5
                    )
        elif run.killed is not None and poses_at_rejoin is not None:  # (rejoined within 2 s)
            run.moved_after_2s_m = {i: None for i in range(n) if i != run.killed}
        run.exit_codes = {i: p.returncode for i, p in started.agents.items()}
        run.record = merge_records(
            folder, n, run.exit_codes, final, scene_poses(scene), run.killed, seed,
            failure=failure, stopped=run.timed_out, profile=profile, heard=started.heard,
            signalled=run.timed_out,
        )  # fmt: skip
        _note_server_death(run.record, run.server_died)
        run.record["wall_seconds"] = round(time.perf_counter() - t_wall0, 3)
        run.record["faults"] = _faults_record(run, drop, delay_s, on_death, kill)
        run.folder = folder
        return run
    except BaseException as exc:
        signal_name = interrupting_signal(exc)
        if signal_name is None or started.observer is None or started.truth is None:
            raise  # (before the agents could be watched: nothing to record)
        # Ctrl-C or a stop signal: the agents stopped, the record is what they left
        at_signal = started.observer.states()  # where they were when it came
        # The agents run in process groups of their own, so a terminal's Ctrl-C reaches fleet
        # up alone, as a supervisor's SIGINT does: passed on at once, it has each agent stop its
        # robot and write its record (exit code 130); they were sent SIGTERM meanwhile, their
        # exit codes said -15. A SIGTERM or SIGHUP stops them at once (given 3 s, virtual NAOs
        # finish a mission).
        if signal_name == "SIGINT":
            started.signal_agents(signal.SIGINT)
        states = _last_states(started.observer, n, wait_s=0.5)
        started.stop_agents(own_time_s=AGENTS_OWN_STOP_S if signal_name == "SIGINT" else 0.0)
        run.exit_codes = {i: p.returncode for i, p in started.agents.items()}
        # where each agent was: its last state heard, else its record (the observer may not
        # have heard any state yet: for the first seconds it is still connecting)
        interruptions = _record_interruptions(folder, n)
        recorded = {
            i: phase
            for i, stopped in interruptions.items()
            if stopped is not None
            if isinstance(phase := stopped.get("phase") or stopped.get("after"), str) and phase
        }
        # the fleet's own failure, unless every agent had ended its mission (then theirs stand)
        ended = all(i in interruptions and interruptions[i] is None for i in range(n))
        failure = None if ended else _interrupted_failure(signal_name, n, states, recorded)
        try:
            final = started.poses()
        except Exception:  # noqa: BLE001 - the server had the signal too (a terminal's Ctrl-C)
            final = started.last_poses if started.last_poses is not None else scene_poses(scene)
            if failure is not None:
                failure += (
                    "; the virtual NAOs had stopped too: a robot without a path is drawn where "
                    "it was last seen"
                )
        run.record = merge_records(
            folder, n, run.exit_codes, final, scene_poses(scene), run.killed, seed,
            failure=failure, stopped=f"stopped after {signal_name}", profile=profile,
            signalled=True, heard=started.heard,
        )  # fmt: skip
        _note_server_death(run.record, run.server_died)
        # The phase the signal came in: the record's of the interrupted agent furthest on (each
        # had the signal at once; one may still be finishing a phase the others have left), else
        # the furthest state heard then (a state is put at a barrier: it lags behind its
        # agent's phase), else the first state's.
        firsts = [_furthest_recorded(folder, n), _working_phase(at_signal, n)]
        firsts += [_working_phase(states, n)] + [states.get(i, {}).get("phase") for i in range(n)]
        run.record["interrupted"] = {
            "signal": signal_name,
            "phase": next((ph for ph in firsts if ph), None),
        }
        run.record["wall_seconds"] = round(time.perf_counter() - t_wall0, 3)
        run.record["faults"] = _faults_record(run, drop, delay_s, on_death, kill)
        run.folder = folder
        setattr(exc, _RUN, run)  # noqa: B010
        raise
    finally:
        try:
            started.close()
        except BaseException as exc:
            # Ctrl-C or a stop signal while its processes were stopped: the run is recorded
            if run.record and interrupting_signal(exc) and not hasattr(exc, _RUN):
                setattr(exc, _RUN, run)  # noqa: B010
            raise


_RUN = "fleetform_fleet_run"


def interrupted_run(exc: BaseException) -> FleetRun | None:
    """The run that Ctrl-C or a stop signal (``exc``, as ``fleet_up`` raised it) ended, its
    agents stopped: the record they left, failed, ``interrupted`` naming the signal; None when
    ``exc`` carries no run (it came before the agents could be watched)."""
    run = getattr(exc, _RUN, None)
    return run if isinstance(run, FleetRun) else None


def _agent_commands(
    name: str,
    urls: list[str],
    endpoints: list[str],
    folder: Path,
    *,
    seed: int,
    drop: float,
    delay_s: float,
    profile: str,
    schedule: str,
    closed_loop: bool,
    on_death: str,
) -> dict[int, list[str]]:
    """Each agent's command line: robot ``urls[i]``, listening on ``endpoints[i]`` and
    connecting to every other agent's, its record, state file and log in ``folder`` (its log
    holds what its console would show: the roster it waits for, each phase's line, warnings,
    the outcome)."""
    n = len(urls)
    commands: dict[int, list[str]] = {}
    for i in range(n):
        commands[i] = [
            sys.executable, "-m", "fleetform.cli", "agent",
            "--id", str(i), "--robots", str(n), "--fleet", name, "--robot", urls[i],
            "--listen", endpoints[i],
            *[a for j in range(n) if j != i for a in ("--connect", endpoints[j])],
            "--seed", str(seed), "--drop", str(drop), "--delay", str(delay_s),
            "--profile", profile, "--schedule", schedule,
            "--closed-loop" if closed_loop else "--open-loop",
            "--on-death", on_death, "--record", str(folder / f"agent-{i}.json"),
            # (not --quiet: its log then held its outcome alone; fleet up's console is its own)
            "--state", str(folder / f"agent-{i}.state.json"),
        ]  # fmt: skip
    return commands


@dataclass
class _Started:
    """What ``fleet_up`` started, named as soon as it exists, so that ``close()`` stops it on
    every path (a failure half-way, Ctrl-C): the agents, their log files, the observer's Zenoh
    session, the ground-truth session, the virtual-NAO server."""

    server: Any = None
    agents: dict[int, subprocess.Popen[bytes]] = field(default_factory=dict)
    logs: list[Any] = field(default_factory=list)
    observer: Any = None
    truth: Any = None
    #: every robot's true pose when last asked, (N, 3) (where it was, once the server is gone)
    last_poses: np.ndarray | None = None
    #: what the observer heard each agent publish: id -> (messages by kind, bytes by kind)
    heard: dict[int, tuple[dict[str, int], dict[str, int]]] = field(default_factory=dict)
    _hearing: Any = None
    _heard_lock: Any = field(default_factory=threading.Lock)

    def spawn(self, i: int, cmd: list[str], log_path: Path) -> None:
        """Start agent ``i`` (again, after a kill) with its output into ``log_path``, in a
        process group of its own: a terminal's Ctrl-C reaches fleet up alone, which passes it
        on (``signal_agents``), so that each agent has it once whoever sent it."""
        log_file = open(log_path, "wb")  # noqa: SIM115 - closed by close()
        self.logs.append(log_file)
        self.agents[i] = subprocess.Popen(
            cmd,
            stdin=subprocess.DEVNULL,
            stdout=log_file,
            stderr=subprocess.STDOUT,
            env=child_env(PYTHONUNBUFFERED="1"),
            process_group=0,
        )

    def signal_agents(self, sig: int) -> None:
        """Send ``sig`` to every agent still running."""
        for p in self.agents.values():
            if p.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    p.send_signal(sig)

    def hear(self, fleet: str) -> None:
        """Count every message the agents of ``fleet`` publish (puts; their queries and the
        replies go to the askers only), as the observer hears them: what is known of an agent
        that left no record (killed)."""

        def count(sample: Any) -> None:
            parts = str(sample.key_expr).split("/")
            if len(parts) != 4 or not parts[3].isdigit() or parts[2] == "alive":
                return
            kind, who = parts[2], int(parts[3])
            with self._heard_lock:
                messages, sizes = self.heard.setdefault(who, ({}, {}))
                messages[kind] = messages.get(kind, 0) + 1
                sizes[kind] = sizes.get(kind, 0) + len(sample.payload.to_bytes())

        self._hearing = self.observer.session.declare_subscriber(
            f"{self.observer.prefix}/**", count
        )

    def poses(self) -> np.ndarray:
        """Every robot's true pose now, (N, 3), kept in ``last_poses``; RuntimeError (qi's)
        when the server is gone."""
        self.last_poses = self.truth()
        return self.last_poses

    def stop_agents(self, own_time_s: float = 0.0) -> None:
        """Ask every agent still running to stop (SIGTERM: it stops its robot), and kill those
        that have not within ``STOP_GRACE_S`` (all together, not one after the other); first,
        give them ``own_time_s`` to end by themselves (a signal that reached them too)."""
        procs = list(self.agents.values())
        deadline = time.monotonic() + own_time_s
        while time.monotonic() < deadline and any(p.poll() is None for p in procs):
            time.sleep(0.05)
        _stop(procs)

    def close(self) -> None:
        # the server stops even when stopping the agents or closing a session raises (a third
        # Ctrl-C, say; it held its ports for minutes)
        try:
            self.stop_agents()
            for f in self.logs:
                f.close()
            if self.observer is not None:
                self.observer.close()
        finally:
            try:
                if self.truth is not None:
                    self.truth.session.close()
            finally:
                self._stop_server()

    def _stop_server(self) -> None:
        if self.server is not None:
            _stop([self.server])
            if self.server.stdout is not None:
                self.server.stdout.close()


def _stop(procs: list[subprocess.Popen[Any]]) -> None:
    """Ask ``procs`` to stop (SIGTERM), wait ``STOP_GRACE_S`` for all of them together, then
    kill the ones left and reap them. They are killed on every path: also when the wait is
    interrupted (a third Ctrl-C during ``close()``), which then goes on."""
    try:
        for p in procs:
            if p.poll() is None:
                p.terminate()
        deadline = time.monotonic() + STOP_GRACE_S
        for p in procs:
            try:
                p.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
    finally:
        _kill(procs)


def _kill(procs: list[subprocess.Popen[Any]]) -> None:
    """Kill those of ``procs`` still running, all of them before reaping any (an interruption
    while one is reaped leaves none running)."""
    left = [p for p in procs if p.poll() is None]
    for p in left:
        log.warning("process %d did not stop within %g s: killed", p.pid, STOP_GRACE_S)
        with contextlib.suppress(ProcessLookupError):
            p.kill()
    for p in left:
        p.wait(timeout=10)


def _watch(
    started: _Started,
    commands: dict[int, list[str]],
    folder: Path,
    run: FleetRun,
    *,
    kill: tuple[int, str] | None,
    restart_after_s: float | None,
    deadline: float,
    on_state: Callable[[dict[int, dict[str, Any]]], None] | None,
    on_death: str = "stop",
    on_event: Callable[[FleetEvent], None] | None = None,
) -> tuple[float | None, np.ndarray | None, np.ndarray | None]:
    """Until every agent has ended (and a restart asked for has been made), the ``deadline``
    (monotonic clock; then ``run.timed_out``) or ``SERVER_GONE_S`` after the virtual-NAO server
    died (noted in ``run.server_died``, with the phase the agents were in): show the agents'
    states as they change, kill and restart as asked (noted in ``run``, each said to
    ``on_event``, as the restarted agent's rejoin is), and take the true poses 2 s after the kill
    and when the restarted agent rejoins (and every second, for ``started.last_poses``). Returns
    (when the poses after the kill are due, monotonic clock; those poses if taken; those at the
    rejoin), None where there was none; the first two None too when it rejoined within 2 s."""
    agents, observer = started.agents, started.observer
    say = on_event or (lambda _line: None)
    t0 = time.monotonic()
    killed_mono, killed_in_attempt = 0.0, 0
    poses_at_rejoin: np.ndarray | None = None
    rejoin_measured = rejoin_said = False  # (each once: poses() may fail, the line is one)
    shown: dict[int, tuple[Any, ...]] = {}
    check_at: float | None = None
    restart_at: float | None = None
    poses_at_2s: np.ndarray | None = None
    states: dict[int, dict[str, Any]] = {}
    server_gone_at: float | None = None
    seen_at = 0.0
    while any(p.poll() is None for p in agents.values()) or restart_at is not None:
        if time.monotonic() > deadline:
            run.timed_out = True
            break
        if server_gone_at is None and started.server.poll() is not None:
            # the states heard before this look (an agent may already say it ended: its robot's
            # call failed)
            run.server_died = {
                "phase": _working_phase(states, len(commands)),
                "exit_code": started.server.returncode,
            }
            server_gone_at = time.monotonic()
            restart_at = None  # (nothing to rejoin)
        if server_gone_at is not None and time.monotonic() > server_gone_at + SERVER_GONE_S:
            break
        if server_gone_at is None and time.monotonic() - seen_at > 1.0:
            seen_at = time.monotonic()
            with contextlib.suppress(RuntimeError):  # (qi's: the server went meanwhile)
                started.poses()
        states = observer.states()
        now_key = {i: (s.get("phase"), s.get("what")) for i, s in states.items()}
        if on_state is not None and now_key != shown:
            on_state(states)
            shown = now_key
        if kill is not None and run.killed is None:
            victim, when = kill
            if _kill_due(states.get(victim, {}), when) and agents[victim].poll() is None:
                run.killed, run.killed_at = victim, time.time()
                agents[victim].kill()
                agents[victim].wait(timeout=10)
                killed_mono = time.monotonic()
                killed_in_attempt = int(states.get(victim, {}).get("attempt", 0))
                check_at = killed_mono + 2.0
                if restart_after_s is not None:
                    restart_at = killed_mono + restart_after_s
                line = _kill_line(victim, when, states.get(victim, {}), killed_mono - t0,
                                  on_death, restart_after_s)  # fmt: skip
                say(FleetEvent(line, "killed", victim))
        if restart_at is not None and time.monotonic() >= restart_at and run.killed is not None:
            restart_at = None
            started.spawn(
                run.killed, commands[run.killed], folder / f"agent-{run.killed}.restart.log"
            )
            run.restarted = True
            line = (
                f"robot {run.killed}: started again (--restart {restart_after_s:g}), "
                f"{time.monotonic() - t0:.1f} s after the start (its log: "
                f"agents/agent-{run.killed}.restart.log)"
            )
            say(FleetEvent(line, "restarted", run.killed))
        if (
            run.restarted
            and not rejoin_measured
            and _rejoined(observer, states, run.killed, killed_in_attempt)
        ):
            # back on the bus: from here the others stop waiting, turn north and walk again
            # (not the death's doing), so the death's effect is measured up to now
            rejoin_measured = True
            if server_gone_at is None:
                with contextlib.suppress(RuntimeError):  # (qi's: the server went meanwhile)
                    poses_at_rejoin = started.poses()
            if poses_at_2s is None:
                check_at = None  # (rejoined within 2 s: no poses after 2 s to compare)
        if (
            rejoin_measured
            and not rejoin_said
            and run.killed is not None
            and _begun_again(states, killed_in_attempt)
        ):
            # said once the fleet is at its next attempt: an agent whose token is back may
            # still fail (its robot out of reach, a stale twin's token)
            rejoin_said = True
            line = (
                f"robot {run.killed}: rejoined {time.monotonic() - killed_mono:.1f} s after its "
                f"death; the fleet begins again at attempt {_next_attempt(states)}"
            )
            say(FleetEvent(line, "rejoined", run.killed))
        if check_at is not None and poses_at_2s is None and time.monotonic() >= check_at:
            if server_gone_at is None:
                with contextlib.suppress(RuntimeError):
                    poses_at_2s = started.poses()
            check_at = None if poses_at_2s is None else check_at
        observer.wait(0.05)
    if kill is not None and run.killed is None:
        victim, when = kill
        code = agents[victim].poll()
        run.kill_missed = _kill_missed(states.get(victim, {}), when, code)
        say(
            FleetEvent(
                f"robot {victim}: not killed (--kill {victim}@{when}): {run.kill_missed}",
                "not killed",
                victim,
            )
        )
    return check_at, poses_at_2s, poses_at_rejoin


def _rejoined(
    observer: Any, states: dict[int, dict[str, Any]], killed: int | None, attempt: int
) -> bool:
    """Whether the agent ``killed`` in ``attempt``, started again, is back: the observer heard
    its liveliness token go and come again, or an agent's latest state (``states``) is of a
    later attempt (the observer's own connection to the restarted agent may come seconds after
    the others': they were seen at the next attempt's search first)."""
    if killed is None:
        return False
    if killed in observer.ever_died and killed in observer.alive():
        return True
    return _begun_again(states, attempt)


def _begun_again(states: dict[int, dict[str, Any]], attempt: int) -> bool:
    """Whether an agent's latest state (``states``) is of an attempt after ``attempt``: the
    fleet began again, its dead rejoined."""
    return any(int(st.get("attempt", 0)) > attempt for st in states.values())


def _kill_line(
    victim: int,
    when: str,
    st: dict[str, Any],
    after_s: float,
    on_death: str,
    restart_after_s: float | None,
) -> str:
    """What fleet up says as it kills ``victim`` (its last state ``st``), ``after_s`` seconds
    after the start: when, where, which attempt, and what the others do under ``on_death``."""
    where = f"in {st.get('phase') or 'no phase yet'} at '{st.get('what')}'"
    then = {
        "stop": "the others stop (--on-death stop)",
        "continue": "the others go on without it where its path keeps clear of theirs, else stop "
        "(--on-death continue)",
        "rejoin": "the others stop and wait for it (--on-death rejoin); "
        + (
            "nothing starts it again (no --restart)"
            if restart_after_s is None
            else f"started again in {restart_after_s:g} s (--restart)"
        ),
    }.get(on_death, f"--on-death {on_death}")
    return (
        f"robot {victim}: killed (--kill {victim}@{when}) {after_s:.1f} s after the start, "
        f"{where}, attempt {int(st.get('attempt', 0))}; {then}"
    )


def _next_attempt(states: dict[int, dict[str, Any]]) -> int:
    """The attempt a fleet whose agents' latest states are ``states`` begins when its dead
    rejoin (as a restarted agent works it out): the next after a failed or waiting one."""
    return max(
        (
            int(st.get("attempt", 0)) + (1 if st.get("failed") or st.get("waiting") else 0)
            for st in states.values()
        ),
        default=0,
    )


def _last_states(observer: Any, n: int, wait_s: float = 1.0) -> dict[int, dict[str, Any]]:
    """Every agent's latest state, asked for again (the observer only hears the states put, and
    a put may be lost or delayed), within ``wait_s``."""
    observer.ask(range(n))
    deadline = time.monotonic() + wait_s
    # the whole wait: states heard before the question may be old, and its answers come in it
    while time.monotonic() < deadline:
        observer.wait(0.05)
    return dict(observer.states())


def _timeout_failure(
    timeout_s: float,
    n: int,
    states: dict[int, dict[str, Any]],
    interruptions: dict[int, dict[str, Any] | None],
) -> str | None:
    """``mission.json``'s failure when the fleet did not end in time: where every agent was;
    None when every agent's record (``_record_interruptions``) says its mission had ended (they
    were waiting for each other's end: their outcome stands)."""
    if all(i in interruptions and interruptions[i] is None for i in range(n)):
        return None
    return (
        f"the fleet did not end within {timeout_s:g} s (--timeout), its agents were stopped; "
        + _where(n, states)
    )


#: A mission's phases in the order they come between two barriers' counts (``_working_phase``).
_PHASE_ORDER = ("search", "exchange", "localize", "step-aside", "plan", "walk", "back-off", "turn",
                "correct")  # fmt: skip


def _working_phase(states: dict[int, dict[str, Any]], n: int) -> str | None:
    """The phase of the agent furthest on in its mission (by the last states ``states``: the
    most barriers passed, then the phase it has come to since; a state heard may lag behind its
    agent's); None when every agent heard of had ended its mission, or none had said where it
    was. (An agent starts a phase before its next barrier: one at the walk and one still at the
    plan had the same count, and the lower id, at the plan, was taken.)"""
    working = [
        (
            int(st.get("attempt", 0)),
            int(st.get("seq", 0)),
            _PHASE_ORDER.index(phase) if phase in _PHASE_ORDER else -1,
            -i,
            phase,
        )
        for i in range(n)
        if isinstance(phase := (st := states.get(i, {})).get("phase"), str) and phase
        if phase != "ended"
    ]
    return max(working)[4] if working else None


def _exit_text(code: int | None) -> str:
    """How a process ended, by its exit code (negative: the signal that killed it)."""
    if code is None:
        return "it stopped answering"
    if code < 0:
        with contextlib.suppress(ValueError):
            return f"killed by {signal.Signals(-code).name}"
    return f"exit code {code}"


def _note_server_death(record: dict[str, Any], died: dict[str, Any] | None) -> None:
    """``record["server_died"]`` (None, or ``FleetRun.server_died``), and, when the server died
    while the fleet was in a phase, the failure saying so first (the agents' own failures then
    say how their robots were lost)."""
    record["server_died"] = died
    if died is None or record["success"] or not died["phase"]:
        return
    cause = (
        f"the virtual NAOs' server died during {died['phase']} ({_exit_text(died['exit_code'])})"
    )
    record["failure"] = f"{cause}; {record['failure']}" if record["failure"] else cause


def _interrupted_failure(
    signal_name: str, n: int, states: dict[int, dict[str, Any]], recorded: dict[int, str]
) -> str:
    """``mission.json``'s failure when Ctrl-C or a stop signal ended the fleet: where every
    agent was."""
    return f"interrupted by {signal_name}, its agents were stopped; " + _where(n, states, recorded)


def _record_interruptions(folder: Path, n: int) -> dict[int, dict[str, Any] | None]:
    """For each agent that wrote its record, the record's ``interrupted`` (how a signal ended
    its mission: its ``phase`` or ``after``), or None when its mission had ended."""
    out: dict[int, dict[str, Any] | None] = {}
    for i in range(n):
        try:
            record = json.loads((folder / f"agent-{i}.json").read_text())
        except (OSError, ValueError):
            continue
        if isinstance(record, dict):
            stopped = record.get("interrupted")
            out[i] = stopped if isinstance(stopped, dict) else None
    return out


def _furthest_recorded(folder: Path, n: int) -> str | None:
    """The phase a signal interrupted, by the records of the agents it interrupted: that of the
    one furthest on (the most phases begun; the lowest id of those); None without any."""
    found = []
    for i in range(n):
        try:
            record = json.loads((folder / f"agent-{i}.json").read_text())
            stopped = record["interrupted"]
            phase = stopped.get("phase") or stopped.get("after")
            begun = len(record["phases"])
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            continue
        if isinstance(phase, str) and phase:
            found.append((begun, -i, phase))
    return max(found)[2] if found else None


def _where(
    n: int, states: dict[int, dict[str, Any]], recorded: dict[int, str] | None = None
) -> str:
    """Where every agent was, by its last state (its phase from its record's interruption when
    there is one: a state is put at a barrier, it lags behind; then without the state's barrier,
    which belongs to the phase the state was put in), and where their logs are."""
    where = []
    for i in range(n):
        st = states.get(i)
        phase = None if st is None else st.get("phase")
        if st is not None and recorded and i in recorded and phase not in ("ended", recorded[i]):
            where.append(f"robot {i} in {recorded[i]} (its record)")
        elif st is None and recorded and i in recorded:
            where.append(f"robot {i} in {recorded[i]} (its record; no state heard)")
        elif st is None:
            where.append(f"robot {i}: no state heard")
        elif phase == "ended":
            how = " (failed)" if st.get("failed") else ""
            where.append(f"robot {i} had ended its mission{how}, waiting for the others' end")
        elif phase == "waiting":
            where.append(f"robot {i} waiting for a dead robot to rejoin (after '{st.get('what')}')")
        else:
            where.append(f"robot {i} in {phase or 'no phase yet'} at '{st.get('what')}'")
    return ", ".join(where) + " (their logs: agents/agent-*.log)"


def _kill_due(st: dict[str, Any], when: str) -> bool:
    """Whether the victim's latest state ``st`` has reached ``when`` (see ``KILL_WHEN``: "walk"
    is its first walking step, a state at "walk 0 start" is not yet) or a later phase of its
    mission (``_PHASE_ORDER``). fleet up polls the states and may never hear the victim in
    ``when`` (a search over before the observer is connected, a phase between two polls): the
    kill then comes at the first state heard past it. Not once its mission has ended."""
    phase = st.get("phase")
    if phase not in _PHASE_ORDER:  # ("ended", "waiting", or no state yet)
        return False
    if phase == when == "walk":
        what = str(st.get("what", ""))
        return what.startswith("walk") and "step" in what
    return _PHASE_ORDER.index(phase) >= _PHASE_ORDER.index(when)


def _kill_missed(st: dict[str, Any], when: str, exit_code: int | None) -> str:
    """Why a ``--kill`` at ``when`` was not done, by the victim's last state heard ``st`` and its
    agent's ``exit_code`` (None if still running)."""
    at = "its first walking step" if when == "walk" else when
    phase = st.get("phase")
    if not st:
        seen = "no state of its agent was heard"
    elif phase == "ended":
        seen = f"its agent ended its mission before fleet up heard it at {at} or later"
    else:
        seen = (
            f"fleet up never heard it at {at} or later (its last state: "
            f"{phase or 'no phase yet'} at '{st.get('what')}')"
        )
    return seen + ("" if exit_code is None else f"; its agent exited with code {exit_code}")


def _final_poses(
    truth: Any, check_at: float | None, poses_at_2s: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray | None]:
    """Every robot's true pose at the end, and 2 s after a kill (``check_at``): waits for
    either if it is not yet due. Returns (final, poses_at_2s)."""
    if check_at is not None and poses_at_2s is None:
        # Everyone ended within 2 s of the death: look where they stand 2 s after it.
        time.sleep(max(0.0, check_at - time.monotonic()))
        poses_at_2s = truth()
    if check_at is not None:
        time.sleep(max(0.0, check_at + 1.0 - time.monotonic()))
    return truth(), poses_at_2s


def _faults_record(
    run: FleetRun, drop: float, delay_s: float, on_death: str, kill: tuple[int, str] | None
) -> dict[str, Any]:
    """``mission.json``'s ``faults``: what was injected, and the kill as it happened."""
    return {
        "drop": drop,
        "delay_s": delay_s,
        "on_death": on_death,
        "kill": None
        if run.killed is None
        else {
            "robot": run.killed,
            "restarted": run.restarted,
            "when": kill[1] if kill else None,
            "at": round(run.killed_at or 0.0, 3),
            "others_moved_after_2s_m": {str(k): v for k, v in run.moved_after_2s_m.items()},
        },
        "kill_not_done": None
        if kill is None or run.killed is not None
        else {
            "robot": kill[0],
            "when": kill[1],
            "why": run.kill_missed or "the fleet was stopped before it was due",
        },
    }


def scene_poses(scene: Scene) -> np.ndarray:
    return np.array([[r.x, r.y, np.radians(r.theta_deg)] for r in scene.robots])


def merge_records(
    folder: Path,
    n: int,
    exit_codes: dict[int, int | None],
    final: np.ndarray,
    start: np.ndarray,
    killed: int | None,
    seed: int,
    *,
    failure: str | None = None,
    stopped: bool | str = False,
    profile: str = "nao",
    signalled: bool = False,
    heard: dict[int, tuple[dict[str, int], dict[str, int]]] | None = None,
) -> dict[str, Any]:
    """One mission record from the agents' own: the lowest id's view of what all agreed on
    (reports, plan, errors), each robot's notes and path from its own agent, every agent's
    messages and outcome under ``agents``. ``failure`` is the fleet's own (the timeout), before
    any agent's; ``stopped``: the agents without a record were stopped by ``fleet_up`` (at the
    timeout when True, else why); ``signalled``: a signal ended the agents' processes, so an exit
    code is no failure (their records say how their missions ended); ``heard``: what fleet up
    heard each agent publish (``_Started.heard``), the messages of an agent without a record.
    ``bus`` is the sum of ``agents``' messages and bytes. With no agent's record at all, a
    failed record of the start and final poses (``profile``'s tolerance)."""
    records: dict[int, dict[str, Any]] = {}
    for i in range(n):
        path = folder / f"agent-{i}.json"
        if path.exists():
            records[i] = json.loads(path.read_text())
    agents = _agent_outcomes(records, n, exit_codes, killed, stopped=stopped, heard=heard)
    failure = failure or _fleet_failure(agents, records, killed)
    if not records:
        base = _no_record(n, profile)
        _merge_truth(base["truth"], {}, n, start, final)
        base["agents"] = agents
        base["naoqi"] = [a["url"] for a in agents]
        base["bus"] = _bus(agents)
        base["failure"] = failure or "no agent left a record (their logs: agents/agent-*.log)"
        base["seed"] = seed
        return base
    base = dict(records[min(records)])
    # one agent's own view is not the fleet's: each agent's is under "agents"
    base.pop("agent", None)
    # an agent's own interruption is fleet up's stop (the timeout's SIGTERM, or the signal
    # fleet up had): the fleet's record says so only when fleet up itself was interrupted
    base["interrupted"] = None
    _merge_phases(base["phases"], records, n=n, reports=base.get("reports") or [])
    if killed is not None and killed not in records:  # (what the agents saw is what fleet up did)
        for phase in base["phases"]:
            phase["summary"] = str(phase.get("summary") or "").replace(
                f"robot {killed} stopped (its agent is gone)", f"robot {killed} stopped (killed)"
            )
    truth = base.get("truth")
    if truth is not None:
        from fleetform.mission._mission import final_errors

        _merge_truth(truth, records, n, start, final)
        # (each robot's final pose is now the world's, not one agent's view of it)
        base.update(final_errors(truth, base.get("plan"), measured=bool(base.get("errors"))))
    base["agents"] = agents
    base["naoqi"] = [a["url"] for a in agents]  # (as `mission --naoqi`'s: robot k's address)
    base["bus"] = _bus(agents)
    base["success"] = (
        len(records) == n
        and all(r["success"] for r in records.values())
        and (signalled or all(c == 0 for c in exit_codes.values()))
    )
    base["failure"] = None if base["success"] else (failure or base["failure"])
    base["seed"] = seed
    base["sim_seconds"] = max(r["sim_seconds"] for r in records.values())
    return base


def _bus(agents: list[dict[str, Any]]) -> dict[str, int]:
    """The fleet's ``bus``: every message (and byte) its agents sent, their wait for each
    other's end included, and those heard of an agent that left no record."""
    return {
        "messages": sum(sum(a["messages"].values()) for a in agents),
        "bytes": sum(sum(a["bytes"].values()) for a in agents),
    }


def _fleet_failure(
    agents: list[dict[str, Any]], records: dict[int, dict[str, Any]], killed: int | None
) -> str | None:
    """Why the mission failed. A survivor's failure says what happened (naming a robot that
    died), a missing record only that there is none; but when the survivors finished without
    the robot killed, that robot, not in place, comes first (a follower's error after it is its
    consequence: its parent, or a slot, was left empty)."""
    survivor = next((a["failure"] for a in agents if a["failure"] and a["id"] in records), None)
    if killed is not None and killed not in records and any(map(_ran_to_end, records.values())):
        dead = agents[killed]["failure"]
        return dead if survivor is None else f"{dead}; then {survivor}"
    return survivor or next((a["failure"] for a in agents if a["failure"]), None)


def _no_record(n: int, profile: str) -> dict[str, Any]:
    """A failed mission record with nothing in it (no phase, report or plan): the fields of
    ``MissionResult.to_json`` that ``mission.json`` always has."""
    from fleetform.mission import MissionParams
    from fleetform.mission._mission import final_errors
    from fleetform.profile import load_profile

    prof = load_profile(profile)
    params = MissionParams()
    return {
        "success": False,
        "failure": None,
        "ran_to_end": False,
        "robots": n,
        "seed": None,
        "profile": prof.to_json(),
        "mission": None,
        "phases": [],
        "reports": [],
        "rescans": [],
        "common_frame_robot": None,
        "plan": None,
        "errors": [],
        "max_error_m": None,
        "median_error_m": None,
        **final_errors(None, None, measured=False),  # (their nulls)
        "tolerance_m": params.tolerance(prof),
        "contacts": 0,
        "contact_events": [],
        "truth": {"start": [], "final": [], "paths": [], "common_to_world": None},
        "bus": {"messages": 0, "bytes": 0},
        "sim_seconds": 0.0,
        "wall_seconds": 0.0,
        "interrupted": None,
        "naoqi": None,
    }


def _ran_to_end(record: dict[str, Any]) -> bool:
    """The agent's mission ran to its end (a success, or a follower beyond the tolerance or a
    contact); records written before ``ran_to_end`` existed say so by a null failure."""
    return bool(record.get("ran_to_end", record["failure"] is None))


def _agent_outcomes(
    records: dict[int, dict[str, Any]],
    n: int,
    exit_codes: dict[int, int | None],
    killed: int | None,
    *,
    stopped: bool | str = False,
    heard: dict[int, tuple[dict[str, int], dict[str, int]]] | None = None,
) -> list[dict[str, Any]]:
    """Every agent's entry: its own record's ``agent`` part, exit code, success and failure (or
    why it left no record: killed by the fault, ``stopped`` by fleet up, or its exit code).
    Every field of ``_AGENT_FIELDS`` is there: null where unknown (a record written at a signal
    lacks what the fleet's end gives), and for an agent without a record (``record`` false) the
    messages ``heard`` from it."""
    agents: list[dict[str, Any]] = []
    for i in range(n):
        rec = records.get(i)
        messages, sizes = (heard or {}).get(i, ({}, {}))
        info: dict[str, Any] = {"id": i, **dict.fromkeys(_AGENT_FIELDS)}
        if rec:
            info.update(rec["agent"])
        else:
            info.update(messages=dict(messages), bytes=dict(sizes))
        info.update(
            record=rec is not None,
            exit_code=exit_codes.get(i),
            success=bool(rec and rec["success"]),
            failure=rec["failure"] if rec else None,
        )
        if rec is None:
            why = (
                "killed"
                if i == killed
                else (stopped if isinstance(stopped, str) else "stopped at the timeout")
                if stopped
                else f"exit code {exit_codes.get(i)}"
            )
            finished = i == killed and any(_ran_to_end(r) for r in records.values())
            info["failure"] = f"robot {i}'s agent ended without a record ({why})" + (
                "; the others finished without it" if finished else ""
            )
        agents.append(info)
    return agents


#: What every entry of ``mission.json``'s ``agents`` has (docs/formats.md: "fleet up's
#: additions"), besides ``id``, ``record``, ``exit_code``, ``success`` and ``failure``.
_AGENT_FIELDS = (
    "url", "fleet", "fault_seed", "started", "ended", "messages", "bytes", "dropped", "refused",
    "deaths", "stopped_at", "gone", "not_ended", "attempt", "earlier_attempts", "restarted",
    "drop", "interrupted",
)  # fmt: skip


def _merge_phases(
    phases: list[dict[str, Any]],
    records: dict[int, dict[str, Any]],
    *,
    n: int = 0,
    reports: list[dict[str, Any]] | None = None,
) -> None:
    """The lowest id's phases, each with the longest simulated time of any agent's same phase,
    every robot's notes from its own agent (those about a robot whose agent left no record, from
    the lowest id that has any: every agent notes a dead robot, each the same), and the agents'
    summaries merged: a robot of the ``n`` whose agent left no record (killed) counted in a
    search from its one of ``reports`` (the mission's, ``_unrecorded_searches``)."""
    first = min(records)
    unrecorded = _unrecorded_searches(
        phases, [j for j in range(n) if j not in records], reports or []
    )
    recorded = set(records)
    others = recorded - {first}
    for p_index, phase in enumerate(phases):
        # the fleet's notes (robot None), the lowest id's robot's, and those about the dead
        notes = [f for f in phase["notes"] if f["robot"] not in others]
        dead_noted = {f["robot"] for f in notes} - recorded - {None}
        for i, rec in sorted(records.items()):
            if i == first or p_index >= len(rec["phases"]):
                continue
            other = rec["phases"][p_index]
            if other["name"] != phase["name"]:
                continue
            phase["sim_seconds"] = max(phase["sim_seconds"], other["sim_seconds"])
            notes += [f for f in other["notes"] if f["robot"] == i]
            # a dead robot no lower id noted (once: every agent notes it)
            new = {f["robot"] for f in other["notes"]} - recorded - dead_noted - {None}
            notes += [f for f in other["notes"] if f["robot"] in new]
            dead_noted |= new
        phase["notes"] = notes
        phase["summary"] = _merged_summary(
            phase["summary"],
            [
                r["phases"][p_index]["summary"]
                for i, r in sorted(records.items())
                if i != first and p_index < len(r["phases"])
            ],
            unrecorded.get(p_index, {}),
        )


# (``fleetform.mission``'s exchange of a whole observation's reports, not of searches again)
_ALL_REPORTS = re.compile(r"^\d+ reports?, one message each$")


def _unrecorded_searches(
    phases: list[dict[str, Any]], missing: list[int], reports: list[dict[str, Any]]
) -> dict[int, dict[int, int]]:
    """Phase index -> {robot: detections} for the ``missing`` robots (no record of their own),
    where their search is known from the mission's ``reports``: those the last observation
    exchanged came from its first search (the search phase just before that exchange), unless
    the robot searched again since (it saw nobody, and a new first report replaced its own).
    A report that saw nobody saw nobody in every search it replaced; one that saw someone is
    left out when searches again followed (whose it is is not known)."""
    if not missing or not reports:
        return {}
    ends = [
        k
        for k, p in enumerate(phases)
        if p["name"] == "exchange" and _ALL_REPORTS.match(str(p.get("summary") or ""))
    ]
    if not ends or ends[-1] == 0 or phases[ends[-1] - 1]["name"] != "search":
        return {}
    search = ends[-1] - 1
    again = any(p["name"] == "search" for p in phases[search + 1 :])
    count = {int(r["id"]): int(r["count"]) for r in reports}
    known = {j: count[j] for j in missing if j in count and (count[j] == 0 or not again)}
    return {search: known} if known else {}


def _merge_truth(
    truth: dict[str, Any],
    records: dict[int, dict[str, Any]],
    n: int,
    start: np.ndarray,
    final: np.ndarray,
) -> None:
    """Each robot's path from its own agent (start to final pose when it left none), and the
    common frame's offset from any agent that knew it."""
    from fleetform.mission._fleet import pose_row

    paths = []
    t_end = max((p[-1][0] for r in records.values() for p in r["truth"]["paths"] if p), default=0)
    for i in range(n):
        own = records[i]["truth"]["paths"][i] if i in records else []
        if not own:
            own = [[0.0, *pose_row(start[i])], [t_end, *pose_row(final[i])]]
        paths.append(own)
    truth["paths"] = paths
    truth["start"] = [p[0][1:] for p in paths]
    truth["final"] = [p[-1][1:] for p in paths]
    truth["common_to_world"] = next(
        (r["truth"]["common_to_world"] for r in records.values() if r["truth"]["common_to_world"]),
        truth.get("common_to_world"),
    )


# (``counted`` too: "1 detection (1: 1)" for one; an agent's search often finds one)
_DETECTIONS = re.compile(r"^(\d+) detections? \((.*)\)$")
# (``fleetform._text.counted``: "1 parent found, 1 correction walked" for one)
_CORRECTIONS = re.compile(r"^(\d+) parents? found, (\d+) corrections? walked(.*)$")


def _merged_summary(mine: str, others: list[str], unrecorded: dict[int, int] | None = None) -> str:
    """A search's and a correction's summary counts what every agent did with its own robot;
    a search's, also the ``unrecorded`` robots' detections (robot -> count: agents that left no
    record), in robot order."""
    every = [mine, *others]
    found = [_DETECTIONS.match(s) for s in every]
    if all(found):
        extra = unrecorded or {}
        parts = [part for m in found if m and m.group(2) for part in m.group(2).split(", ")]
        parts += [f"{j}: {c}" for j, c in extra.items()]
        parts.sort(key=lambda part: int(part.split(":")[0]))
        total = sum(int(m.group(1)) for m in found if m) + sum(extra.values())
        return f"{counted(total, 'detection')} ({', '.join(parts)})"
    walked = [_CORRECTIONS.match(s) for s in every]
    if all(walked):
        a = sum(int(m.group(1)) for m in walked if m)
        b = sum(int(m.group(2)) for m in walked if m)
        rest = walked[0].group(3) if walked[0] else ""
        return (
            f"{counted(a, 'parent found', 'parents found')}, "
            f"{counted(b, 'correction walked', 'corrections walked')}{rest}"
        )
    return mine
