"""Visual compass accuracy in the simulated textured room (issue 6).

A NAO turns 180 degrees in 12 steps of 15 degrees (the rotation control's step, Section 5.2.2(iii))
with the walking model's errors on (turn errors, sway outliers; the gyro drifts and has a scale
error). Each step's turn is measured by the visual compass (fused with the gyro), by vision alone
and by the gyro alone, against the true turn from the world. Prints the error per 15 degree step and
after the whole 180 degree turn.

    python bench/compass_accuracy.py [--turns 20] [--seed 11] [--room 10]
"""

from __future__ import annotations

import argparse
import math
import time

import cv2
import numpy as np

from fleetform.sim import World, WorldConfig
from fleetform.vision import CompassParams, VisualCompass


def _wrap(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


def run(
    turns: int, seed: int, params: CompassParams, room_size: float = 10.0
) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    step_fused, step_vis, step_gyro, tot_fused, tot_vis, tot_gyro = [], [], [], [], [], []
    refused = 0
    ms = []
    for t in range(turns):
        cfg = WorldConfig(
            walk_errors=True,
            light=float(rng.uniform(0.7, 1.2)),
            texture_seed=t,
            room_size=room_size,
        )
        with World(cfg, rng=seed * 1000 + t) as world:
            # anywhere at least 0.75 m from the walls (3 m in from them at most: the 10 m room's)
            reach = min(3.0, room_size / 2 - 0.75)
            x, y = rng.uniform(-reach, reach, 2)
            robot = world.add_robot(float(x), float(y), float(rng.uniform(0, 360)))
            compass = VisualCompass(focal_px=robot.camera.focal_px, params=params)
            compass.reset(robot.capture(), robot.imu_yaw())
            vis_sum = 0.0
            gyro_sum = 0.0
            start = world.true_pose(0)[2]
            for _ in range(12):
                before = world.true_pose(0)[2]
                imu0 = robot.imu_yaw()
                robot.rotate(15.0)
                img = robot.capture()
                t0 = time.perf_counter()
                r = compass.update(img, robot.imu_yaw())
                ms.append(1e3 * (time.perf_counter() - t0))
                true = _wrap(world.true_pose(0)[2] - before)
                gyro = _wrap(robot.imu_yaw() - imu0)
                refused += not r.accepted
                step_fused.append(r.delta_deg - true)
                if r.visual_deg is not None:
                    step_vis.append(r.visual_deg - true)
                    vis_sum += r.visual_deg
                else:
                    vis_sum += gyro
                step_gyro.append(gyro - true)
                gyro_sum += gyro
            total = world.true_pose(0)[2] - start
            total = total if total > 0 else total + 360.0
            tot_fused.append(_wrap(compass.orientation_deg - total))
            tot_vis.append(_wrap(vis_sum - total))
            tot_gyro.append(_wrap(gyro_sum - total))
    return dict(
        step_fused=np.abs(step_fused),
        step_vis=np.abs(step_vis),
        step_gyro=np.abs(step_gyro),
        tot_fused=np.abs(tot_fused),
        tot_vis=np.abs(tot_vis),
        tot_gyro=np.abs(tot_gyro),
        signed_step_vis=np.array(step_vis),
        refused=np.array([refused]),
        ms=np.array(ms),
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--turns", type=int, default=20)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--room", type=float, default=10.0, help="room size, metres (default 10)")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    res = run(args.turns, args.seed, CompassParams(), room_size=args.room)
    n = len(res["step_fused"])
    print(
        f"{args.turns} half turns of 12 x 15 deg ({n} steps), walking errors on, seed {args.seed}, "
        f"room {args.room:g} m"
    )
    print()
    print("| error (abs, deg) | compass (fused) | vision alone | gyro alone | target |")
    print("|---|---:|---:|---:|---:|")
    for name, f in (("median", np.median), ("95th percentile", lambda a: np.percentile(a, 95))):
        print(
            f"| per 15 deg step, {name} | {f(res['step_fused']):.3f} | {f(res['step_vis']):.3f} |"
            f" {f(res['step_gyro']):.3f} | {'<= 0.3' if name == 'median' else ''} |"
        )
    for name, f in (
        ("median", np.median),
        ("95th percentile", lambda a: np.percentile(a, 95)),
        ("max", np.max),
    ):
        print(
            f"| after 180 deg, {name} | {f(res['tot_fused']):.2f} | {f(res['tot_vis']):.2f} |"
            f" {f(res['tot_gyro']):.2f} | {'<= 2' if name != 'median' else ''} |"
        )
    print()
    print(
        f"steps refused (fell back on the gyro): {int(res['refused'][0])} of {n}; "
        f"vision bias per step {np.mean(res['signed_step_vis']):+.3f} deg; "
        f"ms per update (median) {np.median(res['ms']):.1f}"
    )
    _ = math


if __name__ == "__main__":
    main()
