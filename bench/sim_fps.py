"""Frames per second of the simulated NAO world, on one core.

Usage: python bench/sim_fps.py [--frames 300] [--core 0]

fps is frames over the process's CPU time (time.process_time), so other jobs sharing the core do
not count (the frame is rendered in this process: PyBullet DIRECT mode); fps (wall) is over
wall-clock time, which other jobs on the same core lower.

Scenes: "fleet" is a fleet as the paper starts it (``random_scene``: each NAO 0.6-1.2 m from
another, all facing north), every frame taken by the next robot in turn with a random head yaw in
[-119.5, 119.5] degrees; "spread" scatters the robots over the whole 10 m room; "M-base" is the
worst case, NAO-j at 0.6 m filling a quarter of NAO-i's picture (Section 3.1.2), 15 robots in all.
A frame is one ``SimRobot.capture()``: PyBullet TinyRenderer for the robots, the room drawn per
face, composited into a BGR image.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numpy as np

from fleetform.sim import RobotSpec, Scene, World, random_scene


def spread_scene(n: int, seed: int) -> Scene:
    rng = np.random.default_rng(seed)
    pts: list[tuple[float, float]] = []
    while len(pts) < n:
        p = (float(rng.uniform(-4.5, 4.5)), float(rng.uniform(-4.5, 4.5)))
        if all(np.hypot(p[0] - q[0], p[1] - q[1]) > 0.6 for q in pts):
            pts.append(p)
    thetas = rng.uniform(-180, 180, n)
    return Scene(
        robots=[RobotSpec(x=x, y=y, theta_deg=t) for (x, y), t in zip(pts, thetas, strict=True)]
    )


def mbase_scene(n: int) -> Scene:
    robots = [RobotSpec(x=0.0, y=0.0), RobotSpec(x=0.0, y=0.6, theta_deg=180.0)]
    k = 0
    while len(robots) < n:  # the others behind NAO-i, out of its view
        robots.append(RobotSpec(x=-2.8 + 0.8 * (k % 8), y=-1.5 - 0.8 * (k // 8)))
        k += 1
    return Scene(robots=robots)


def measure(scene: Scene, resolution: str, frames: int, mbase: bool) -> tuple[float, float, float]:
    scene = scene.model_copy(update={"resolution": resolution})
    rng = np.random.default_rng(0)
    with World.from_scene(scene, rng=0) as world:
        n = len(world.robots)
        world.robots[0].capture()  # warm up
        times = []
        wall = 0.0
        for f in range(frames):
            i = 0 if mbase else f % n
            if not mbase:
                world.robots[i].set_head_yaw(float(rng.uniform(-119.5, 119.5)))
            t0, w0 = time.process_time(), time.perf_counter()
            world.robots[i].capture()
            times.append(time.process_time() - t0)
            wall += time.perf_counter() - w0
    return frames / sum(times), 1000 * statistics.median(times), frames / wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--core", type=int, default=0)
    args = ap.parse_args()
    os.sched_setaffinity(0, {args.core})
    print(
        f"# one core (cpu {args.core}), {platform.machine()}, Python {platform.python_version()}, "
        f"{args.frames} frames per row"
    )
    print()
    print("| scene | robots | resolution | fps (CPU time) | median CPU ms/frame | fps (wall) |")
    print("|---|---:|---|---:|---:|---:|")
    for res in ("320x240", "640x480"):
        for n in (3, 15):
            for name in ("fleet", "spread", "M-base"):
                if name == "fleet":
                    sc = random_scene(n, seed=1)
                elif name == "spread":
                    sc = spread_scene(n, seed=1)
                else:
                    sc = mbase_scene(n)
                fps, ms, fps_wall = measure(sc, res, args.frames, mbase=name == "M-base")
                print(
                    f"| {name} | {n} | {res} | {fps:.0f} | {ms:.1f} | {fps_wall:.0f} |", flush=True
                )


if __name__ == "__main__":
    main()
