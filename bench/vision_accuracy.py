"""Vision accuracy and speed on rendered scenes (issue 6).

Scenes from the simulated world with this script's own seeds: one observer NAO, a target NAO at
0.5-1.45 m with any orientation and a bearing inside the centre part, sometimes a second NAO in
front partly hiding it, orange distractor cubes, varied light and sensor noise. Prints recall,
precision, distance error (median, 95th percentile), orientation error, and milliseconds per frame
for the fast and the paper methods (the paper method on every ``--paper-every``-th frame and on
every cluttered frame only: it is slow), the speed ratio on cluttered frames (8 or more tuples),
and whether fast, paper and the unpruned tuple groups make the same decisions. Fast-method times
are the best of 3 runs per frame (the paper method's a single run).

    python bench/vision_accuracy.py [--seed 7] [--worlds 12] [--per-world 40] [--paper-every 8]
                                    [--set NAME=VALUE ...]   # VisionParams overrides (ablations)
"""

from __future__ import annotations

import argparse
import math
import os
import time
from dataclasses import replace

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core: no BLAS threads either
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import cv2
import numpy as np

from fleetform.errors import InputError
from fleetform.sim import World, WorldConfig
from fleetform.vision import (
    Recognizer,
    VisionParams,
    default_dbase,
    neighbour_polar,
    segment,
)

SEED = 7  # the reported runs; 20261213 was the tuning run of VisionParams.score_threshold
CENTRE_BEARING_DEG = 10.0  # well inside the centre part (+-16.4 deg at 320 x 240)
MATCH_BEARING_DEG = 4.0
NAO_HALF_WIDTH_M = 0.14  # half the span of the shoulder caps
REPEATS = 3  # timings of the fast method: best of 3 runs per frame


def _wrap(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


def _direction(angle_deg: float) -> np.ndarray:
    t = math.radians(angle_deg)
    return np.array([-math.sin(t), math.cos(t)])


def _place_scene(world: World, rng: np.random.Generator, occlude: bool) -> list[dict]:
    """Move the observer (robot 0), the target (1) and the occluder (2); return the ground truth."""
    for _ in range(200):
        obs_xy = rng.uniform(-2.5, 2.5, 2)
        obs_t = float(rng.uniform(0, 360))
        d = float(rng.uniform(0.5, 1.45))
        b = float(rng.uniform(-CENTRE_BEARING_DEG, CENTRE_BEARING_DEG))
        tgt_xy = obs_xy + d * _direction(obs_t + b)
        tgt_t = float(rng.uniform(0, 360))
        truth = [
            dict(d=d, bearing=b, rel=_wrap(tgt_t - (obs_t + b)) % 360.0, required=True, occ=False)
        ]
        occ_xy = np.array([4.3, -4.3])  # parked in a corner, out of view
        occ_t = 0.0
        if occlude and d > 0.9:
            # A nearer NAO hiding 10-35 % of the target's width (partial occlusion).
            d2 = float(rng.uniform(0.5, d - 0.35))
            covered = float(rng.uniform(0.10, 0.35))
            half_near = math.degrees(math.atan(NAO_HALF_WIDTH_M / d2))
            half_far = math.degrees(math.atan(NAO_HALF_WIDTH_M / d))
            sep = half_near + half_far * (1.0 - 2.0 * covered)
            b2 = b + float(rng.choice([-1, 1])) * sep
            truth[0]["occ"] = True
            occ_xy = obs_xy + d2 * _direction(obs_t + b2)
            occ_t = float(rng.uniform(0, 360))
            # Required only well inside the centre part; a detection of it counts as true anyway.
            truth.append(
                dict(
                    d=d2,
                    bearing=b2,
                    rel=_wrap(occ_t - (obs_t + b2)) % 360,
                    required=abs(b2) <= CENTRE_BEARING_DEG + 2,
                    occ=False,
                )
            )
        try:
            world.set_pose(2, 4.3, 4.3, 0.0)
            world.set_pose(1, -4.3, 4.3, 0.0)
            world.set_pose(0, float(obs_xy[0]), float(obs_xy[1]), obs_t)
            world.set_pose(1, float(tgt_xy[0]), float(tgt_xy[1]), tgt_t)
            world.set_pose(2, float(occ_xy[0]), float(occ_xy[1]), occ_t)
        except InputError:
            continue
        return truth
    raise RuntimeError("could not place a scene")


def _override(params: VisionParams, item: str) -> tuple[str, object]:
    """``NAME=VALUE`` -> (name, value typed like the field's default)."""
    name, _, text = item.partition("=")
    if not hasattr(params, name):
        raise SystemExit(f"--set: VisionParams has no field {name!r}")
    old = getattr(params, name)
    if isinstance(old, bool):
        return name, text.lower() in ("1", "true", "yes", "on")
    if isinstance(old, int):
        return name, int(text)
    if isinstance(old, float):
        return name, float(text)
    return name, None if text.lower() == "none" else float(text)


def _decision(dets: list) -> list[tuple]:
    return [(d.mask_index, d.members, d.scale, d.box) for d in dets]


def _score(rows: list[dict], key: str, focal_px: float, dump: str = "") -> dict:
    """Match detections to the ground truth by bearing; count hits and errors."""
    db = default_dbase()
    n_truth = n_hit = n_det = n_true_det = 0
    occ_truth = occ_hit = 0
    d_err, o_err, hidden = [], [], []
    for row in rows:
        used = set()
        for det in row[key]:
            n_det += 1
            dist = db.distance(det.orientation_deg, det.scale, det.side)
            dist, bearing = neighbour_polar(dist, det.centre[0], 0.0, 320, focal_px)
            best = None
            for j, t in enumerate(row["truth"]):
                if j not in used and abs(t["bearing"] - bearing) < MATCH_BEARING_DEG:
                    if best is None or abs(t["bearing"] - bearing) < abs(
                        row["truth"][best]["bearing"] - bearing
                    ):
                        best = j
            if best is None:
                if dump:
                    print("FP", round(det.score, 3), round(det.confidence, 3), det.members)
                    cv2.imwrite(f"{dump}/fp{id(row)}.png", row["img"])
                continue
            used.add(best)
            n_true_det += 1
            t = row["truth"][best]
            d_err.append(abs(dist - t["d"]))
            o_err.append(abs(_wrap(det.orientation_deg - t["rel"])))
            hidden.append(bool(t.get("occ", False)))
            if dump and abs(_wrap(det.orientation_deg - t["rel"])) > 10:
                print(
                    "ORI",
                    round(t["rel"], 1),
                    det.orientation_deg,
                    det.side,
                    round(t["d"], 2),
                    t["occ"],
                )
            if dump and abs(dist - t["d"]) > 0.05:
                print("DIST", round(dist, 3), {k: round(float(v), 2) for k, v in t.items()}, det)
        if dump:
            for j, t in enumerate(row["truth"]):
                if t["required"] and j not in used:
                    tag = f"miss{len(used)}_{id(row)}"
                    print("MISS", tag, {k: round(v, 2) for k, v in t.items()}, row["tuples"])
                    cv2.imwrite(f"{dump}/{tag}.png", row["img"])
        occ_truth += sum(t["required"] and t["occ"] for t in row["truth"])
        occ_hit += sum(row["truth"][j]["required"] and row["truth"][j]["occ"] for j in used)
        n_truth += sum(t["required"] for t in row["truth"])
        n_hit += sum(row["truth"][j]["required"] for j in used)
    return dict(
        n_truth=n_truth,
        n_hit=n_hit,
        n_det=n_det,
        n_true_det=n_true_det,
        occ_truth=occ_truth,
        occ_hit=occ_hit,
        d_err=np.array(d_err),
        o_err=np.array(o_err),
        hidden=np.array(hidden, dtype=bool),
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seed", type=int, default=SEED)
    ap.add_argument("--worlds", type=int, default=12)
    ap.add_argument("--per-world", type=int, default=40)
    ap.add_argument("--paper-every", type=int, default=8, help="0: no paper method (timing runs)")
    ap.add_argument("--core", type=int, default=None, help="pin the process to this core")
    ap.add_argument(
        "--lossy-prune", action="store_true", help="add the old lossy pruning rules (faster)"
    )
    ap.add_argument("--dump", default="", help="folder to save frames with errors into")
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a VisionParams field, e.g. --set split_merged=false (repeatable)",
    )
    args = ap.parse_args()
    cv2.setNumThreads(1)
    if args.core is not None:
        os.sched_setaffinity(0, {args.core})
    rng = np.random.default_rng(args.seed)
    params = VisionParams()
    if args.lossy_prune:
        params = VisionParams(link_gap=1.5, aspect_limits=(0.42, 2.58), max_tuples=10)
    if args.set:
        params = replace(params, **dict(_override(params, item) for item in args.set))
        print("VisionParams overrides:", ", ".join(args.set))
    rec = Recognizer(params=params, dbase=default_dbase())
    rec.warm()
    rows = []
    for w in range(args.worlds):
        light = float(rng.uniform(0.6, 1.3))
        noise = float(rng.choice([0.0, 2.0, 4.0]))
        cfg = WorldConfig(light=light, noise=noise, walk_errors=False, texture_seed=w)
        with World(cfg, rng=args.seed + w) as world:
            world.add_robot(0.0, -4.0, 0.0)
            world.add_robot(-4.3, 4.3, 0.0)
            world.add_robot(4.3, 4.3, 0.0)
            for _ in range(int(rng.integers(3, 7))):
                try:
                    world.add_distractor(
                        float(rng.uniform(-3, 3)),
                        float(rng.uniform(-3, 3)),
                        float(rng.uniform(0.05, 0.4)),
                    )
                except InputError:
                    pass
            cam = world.robots[0].camera
            for s in range(args.per_world):
                truth = _place_scene(world, rng, occlude=bool(rng.random() < 0.35))
                img = world.robots[0].capture()
                # Best of REPEATS: the cores are shared, the minimum is what one core can do.
                t_fast = c_fast = t_seg = math.inf
                for _ in range(REPEATS):
                    t0, c0 = time.perf_counter(), time.process_time()
                    dets = rec.recognize(img, "fast")
                    t_fast = min(t_fast, time.perf_counter() - t0)
                    c_fast = min(c_fast, time.process_time() - c0)
                    t0 = time.perf_counter()
                    seg = segment(img)
                    t_seg = min(t_seg, time.perf_counter() - t0)
                row = dict(
                    truth=truth,
                    dets=dets,
                    t_fast=t_fast,
                    c_fast=c_fast,
                    t_seg=t_seg,
                    tuples=seg.count,
                )
                unpruned = rec.recognize(img, "fast", prune=False)
                row["unpruned_dets"] = unpruned
                row["unpruned"] = _decision(unpruned) == _decision(dets)
                if args.dump and not row["unpruned"]:
                    print("PRUNE differs", _decision(dets), "unpruned", _decision(unpruned))
                if args.paper_every > 0 and (s % args.paper_every == 0 or seg.count >= 8):
                    t0, c0 = time.perf_counter(), time.process_time()
                    pdets = rec.recognize(img, "paper")
                    row["t_paper"] = time.perf_counter() - t0
                    row["c_paper"] = time.process_time() - c0
                    row["agree"] = _decision(pdets) == _decision(dets)
                    row["paper_dets"] = pdets
                    if args.dump and not row["agree"]:
                        print("DISAGREE fast", _decision(dets), "paper", _decision(pdets))
                row["img"] = img if args.dump else None
                rows.append(row)
    sc = _score(rows, "dets", cam.focal_px, args.dump)
    n_truth, n_hit, n_det, n_true_det = sc["n_truth"], sc["n_hit"], sc["n_det"], sc["n_true_det"]
    occ_truth, occ_hit = sc["occ_truth"], sc["occ_hit"]
    d_err, o_err = sc["d_err"], sc["o_err"]
    d_err_a, o_err_a = np.array(d_err), np.array(o_err)
    t_fast = np.array([r["t_fast"] for r in rows]) * 1e3
    c_fast = np.array([r["c_fast"] for r in rows]) * 1e3
    t_seg = np.array([r["t_seg"] for r in rows]) * 1e3
    paper = [r for r in rows if "t_paper" in r]
    t_paper = np.array([r["t_paper"] for r in paper]) * 1e3
    c_paper = np.array([r["c_paper"] for r in paper]) * 1e3
    clutter = [r for r in paper if r["tuples"] >= 8]
    print(
        f"frames {len(rows)} (paper method on {len(paper)}), ground-truth NAOs {n_truth}, "
        f"detections {n_det}"
    )
    print()
    print("| metric | measured | target |")
    print("|---|---:|---:|")
    print(f"| recall | {100 * n_hit / n_truth:.1f} % | >= 98 % |")
    clear = n_truth - occ_truth
    print(f"| recall, NAOs not hidden ({clear}) | {100 * (n_hit - occ_hit) / clear:.1f} % | |")
    occ_pct = 100 * occ_hit / max(occ_truth, 1)
    print(f"| recall, NAOs 10-35 % hidden ({occ_truth}) | {occ_pct:.1f} % | |")
    print(f"| precision | {100 * n_true_det / max(n_det, 1):.1f} % | >= 99 % |")
    print(f"| distance error median | {np.median(d_err_a):.3f} m | |")
    print(f"| distance error p95 | {np.percentile(d_err_a, 95):.3f} m | <= 0.05 m |")
    vis = ~sc["hidden"]
    print(f"| distance error p95, NAOs not hidden | {np.percentile(d_err_a[vis], 95):.3f} m | |")
    print(
        f"| distance error p95, NAOs 10-35 % hidden | {np.percentile(d_err_a[~vis], 95):.3f} m | |"
    )
    o_vis = 100 * np.mean(o_err_a[vis] <= 10)
    print(f"| orientation within 10 deg, NAOs not hidden | {o_vis:.1f} % | |")
    print(f"| orientation error median | {np.median(o_err_a):.1f} deg | |")
    print(f"| orientation within 10 deg | {100 * np.mean(o_err_a <= 10):.1f} % | >= 90 % |")
    print(
        f"| orientation within 10 deg or 180 +- 10 | "
        f"{100 * np.mean((o_err_a <= 10) | (o_err_a >= 170)):.1f} % | |"
    )
    print(
        f"| fast: ms per frame (median / p95), incl. segmentation | {np.median(t_fast):.2f} / "
        f"{np.percentile(t_fast, 95):.2f} | |"
    )
    print(
        f"| fast: CPU ms per frame (median / p95) | {np.median(c_fast):.2f} / "
        f"{np.percentile(c_fast, 95):.2f} | |"
    )
    print(
        f"| fast: frames per second (median frame, CPU time) | {1e3 / np.median(c_fast):.0f} |"
        f" >= 200 |"
    )
    print(
        f"| fast: frames per second (mean over all frames, CPU time) |"
        f" {1e3 / np.mean(c_fast):.0f} | |"
    )
    print(f"| segmentation alone: ms per frame (median) | {np.median(t_seg):.2f} | |")
    if not paper:
        _prune_lines(rows, rec, cam.focal_px)
        return
    print(
        f"| paper: ms per frame (median / p95) | {np.median(t_paper):.1f} / "
        f"{np.percentile(t_paper, 95):.1f} | |"
    )
    print(
        f"| paper: CPU ms per frame (median / p95) | {np.median(c_paper):.1f} / "
        f"{np.percentile(c_paper, 95):.1f} | |"
    )
    if clutter:
        ratio = np.median([r["c_paper"] / max(r["c_fast"], 1e-6) for r in clutter])
        print(
            f"| cluttered frames (>= 8 tuples): paper / fast CPU time, median over {len(clutter)}"
            f" | {ratio:.1f}x | >= 10x |"
        )
    agree = sum(r["agree"] for r in paper)
    print(f"| fast and paper make the same decisions | {agree} / {len(paper)} frames | all |")
    _subset_line("paper method", "paper_dets", paper, cam.focal_px)
    _prune_lines(rows, rec, cam.focal_px)


def _subset_line(label: str, key: str, sub: list[dict], focal_px: float) -> None:
    o = _score(sub, key, focal_px)
    print(
        f"| {label}: recall / precision / distance p95 on its {len(sub)} frames |"
        f" {100 * o['n_hit'] / max(o['n_truth'], 1):.1f} % /"
        f" {100 * o['n_true_det'] / max(o['n_det'], 1):.1f} % /"
        f" {np.percentile(o['d_err'], 95) if o['d_err'].size else float('nan'):.3f} m | |"
    )


def _prune_lines(rows: list[dict], rec: Recognizer, focal_px: float) -> None:
    _subset_line("unpruned", "unpruned_dets", rows, focal_px)
    unpr = sum(r["unpruned"] for r in rows)
    print(f"| tuple-group pruning changes no decision | {unpr} / {len(rows)} frames | all |")
    print(
        f"| most tuples in one frame (the pruning's safety cap: {rec.params.max_tuples}) |"
        f" {max(r['tuples'] for r in rows)} | |"
    )


if __name__ == "__main__":
    main()
