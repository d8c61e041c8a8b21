"""NAOqi backend: the protocol's overhead, the mission through virtual NAOs, a server killed.

    python bench/naoqi.py --seeds 20 --kills 10

1. Overhead per camera frame (``capture``) and per 20 cm step (``walk(0.2)``) of ``NaoqiRobot`` on a
   virtual NAO served on loopback, against the in-process ``SimRobot`` (the same world).
2. The 3-NAO mission through virtual NAOs over qi on ``--seeds`` seeds, against the in-process
   mission on the same scenes (success, errors).
3. ``--kills`` trials: a ``fleetform sim serve`` process killed (SIGKILL) in the middle of a mission;
   the time from the kill to the mission's end (every robot told to stop), and whether the failure
   names the lost robot.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import re
import signal
import subprocess
import threading
import time

import numpy as np


def overhead(frames: int, steps: int) -> None:
    from fleetform.experiments._sim_mission import mission_scene
    from fleetform.naoqi import NaoqiRobot
    from fleetform.sim import World
    from fleetform.sim._serve import serve_world

    scene = mission_scene(3, seed=1)
    with World.from_scene(scene) as world, serve_world(world, base_port=0) as served:
        nao = NaoqiRobot(served.urls[0], settle_s=0.0)
        sim = world.robots[0]
        rows = []
        for name, robot in (("in-process SimRobot", sim), ("NaoqiRobot over qi", nao)):
            t_frame = []
            for _ in range(frames):
                t0 = time.perf_counter()
                robot.capture()
                t_frame.append(time.perf_counter() - t0)
            t_step = []
            for k in range(steps):
                t0 = time.perf_counter()
                robot.walk(0.2 if k % 2 == 0 else -0.2)
                t_step.append(time.perf_counter() - t0)
            rows.append((name, np.median(t_frame) * 1e3, np.median(t_step) * 1e3))
        nao.close()
    print("| robot | camera frame, median ms | 20 cm step, median ms |")
    print("|---|---:|---:|")
    for name, f, s in rows:
        print(f"| {name} | {f:.2f} | {s:.2f} |")
    print(
        f"| overhead of the protocol | {rows[1][1] - rows[0][1]:+.2f} | "
        f"{rows[1][2] - rows[0][2]:+.2f} |"
    )


def missions(seeds: int) -> None:
    from fleetform.experiments._sim_mission import mission_scene, simulate_nao_mission
    from fleetform.mission import run_mission
    from fleetform.naoqi import NaoqiRobot
    from fleetform.sim import World
    from fleetform.sim._serve import serve_world

    rows = []
    for seed in range(seeds):
        scene = mission_scene(3, seed=seed)
        t0 = time.perf_counter()
        ref, _ = simulate_nao_mission(scene=scene, seed=seed)
        t1 = time.perf_counter()
        with World.from_scene(scene) as world, serve_world(world, base_port=0) as served:
            robots = [NaoqiRobot(u, name=str(k), settle_s=0.0) for k, u in enumerate(served.urls)]
            try:
                res = run_mission(
                    robots,
                    truth=lambda robots=robots: np.array([r.true_pose() for r in robots]),
                    clock=lambda k, robots=robots: robots[k].sim_clock(),
                )
            finally:
                for r in robots:
                    r.close()
        t2 = time.perf_counter()
        rows.append((seed, ref, res, t1 - t0, t2 - t1))
    print(
        "| seed | in-process: success, max error (m) | over qi: success, max error (m) | wall s in-process / qi |"
    )
    print("|---:|---|---|---|")
    for seed, ref, res, a, b in rows:
        print(
            f"| {seed} | {ref.success}, {ref.max_error_m or float('nan'):.4f} | "
            f"{res.success}, {res.max_error_m or float('nan'):.4f}"
            f"{' (' + res.failure + ')' if res.failure else ''} | {a:.1f} / {b:.1f} |"
        )
    both = [r for r in rows if r[1].success]
    ok = sum(r[2].success for r in both)
    errs = np.array([e["error_m"] for r in rows for e in r[2].errors])
    print(
        f"\nover qi: {sum(r[2].success for r in rows)}/{len(rows)} succeed; on the "
        f"{len(both)} seeds where in-process succeeds: {ok}/{len(both)}; follower errors "
        f"median {np.median(errs):.4f} m, max {errs.max():.4f} m; contacts "
        f"{sum(len(r[2].contacts) for r in rows)}"
    )


def _kill_later(server: subprocess.Popen[str], delay: float, killed_at: list[float]) -> None:
    time.sleep(delay)
    server.send_signal(signal.SIGKILL)
    killed_at.append(time.perf_counter())


def kills(trials: int, seed0: int) -> None:
    from fleetform.mission import run_mission
    from fleetform.naoqi import NaoqiRobot
    from fleetform.sim._serve import spawn_server

    rng = np.random.default_rng(seed0)
    rows = []
    attempts = 0
    while sum(r[3] == r[3] for r in rows) < trials and attempts < 3 * trials:
        trial = attempts
        attempts += 1
        server, urls = spawn_server(3, trial)
        try:
            robots = [NaoqiRobot(u, name=f"{k} ({u})", settle_s=0.0) for k, u in enumerate(urls)]
            delay = float(rng.uniform(0.3, 4.0))  # a 3-NAO mission takes about 5 s here
            killed_at: list[float] = []

            threading.Thread(
                target=_kill_later, args=(server, delay, killed_at), daemon=True
            ).start()
            try:
                res = run_mission(robots)
            finally:
                for r in robots:
                    r.close()
            ended = time.perf_counter()
            server.wait(timeout=30)
            # A mission that ended before the kill is not a trial (nan, not counted).
            stop_s = ended - killed_at[0] if killed_at and killed_at[0] < ended else float("nan")
            named = bool(res.failure and re.search(r"robot \d+ \(tcp://", res.failure))
            rows.append((trial, delay, res.failure or "(ended before the kill)", stop_s, named))
        finally:
            if server.poll() is None:
                server.kill()
                server.wait(timeout=10)
            if server.stdout:
                server.stdout.close()
    print(
        "| trial | killed after (s) | mission ended after the kill (s) | failure | names the robot |"
    )
    print("|---:|---:|---:|---|---|")
    for trial, delay, failure, stop_s, named in rows:
        print(f"| {trial} | {delay:.1f} | {stop_s:.3f} | {failure} | {named} |")
    times = np.array([r[3] for r in rows])
    valid = times[np.isfinite(times)]
    named = sum(r[4] for r in rows if np.isfinite(r[3]))
    print(
        f"\n{valid.size} trials killed mid-mission: ended within worst {valid.max():.3f} s, "
        f"median {np.median(valid):.3f} s after the kill; the lost robot named in {named}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--kills", type=int, default=10)
    ap.add_argument("--sections", default="overhead,missions,kills")
    ns = ap.parse_args()
    now = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    print(
        f"# naoqi  {now}  {platform.machine()}, {platform.python_version()}, {os.cpu_count()} cores"
    )
    sections = ns.sections.split(",")
    if "overhead" in sections:
        print("\n## Overhead of the protocol (virtual NAO on loopback)\n")
        overhead(ns.frames, ns.steps)
    if "missions" in sections:
        print(f"\n## The 3-NAO mission through virtual NAOs, {ns.seeds} seeds\n")
        missions(ns.seeds)
    if "kills" in sections:
        print(f"\n## The virtual-NAO server killed mid-mission, {ns.kills} trials\n")
        kills(ns.kills, 7)


if __name__ == "__main__":
    main()
