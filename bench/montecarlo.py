"""Benchmark of the Monte-Carlo study (issue 4): the paper's two settings beside its numbers,
closed-loop correction, obstacle runs, and runs per second with 1 and 2 workers.

    MPLBACKEND=Agg python bench/montecarlo.py [--runs 1000] [--obstacle-seeds 100] [--workers 2]
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import time

from fleetform.experiments import (
    PAPER_ENVELOPES,
    PAPER_METHODS,
    PAPER_SETTINGS,
    MissionConfig,
    run_study,
)

SETTINGS = PAPER_SETTINGS
# The study's methods (``PAPER_METHODS``) under the labels of these tables; each table sets the loop.
_LABELS = {
    "paper": "paper: Alg. 2 + chain + Sec. 4.2 assignment",
    "chain-auto": "chain + auto (CAPT) assignment",
    "fleetform-open-loop": "fleetform: lsq + auto",
}
METHODS = {
    label: {k: v for k, v in PAPER_METHODS[key].items() if k != "closed_loop"}
    for key, label in _LABELS.items()
}


def pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f} %"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--obstacle-seeds", type=int, default=100)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=2019)
    ap.add_argument("--sections", default="paper,closed,readings,obstacles,speed")
    args = ap.parse_args()
    sections = set(args.sections.split(","))
    print(
        f"# {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {platform.machine()}, "
        f"python {platform.python_version()}, workers {args.workers}, seed {args.seed}"
    )

    if "paper" in sections or "closed" in sections:
        print(f"\n## Paper settings, 10 robots, {args.runs} runs each, open loop\n")
        print(
            "| setting | method | p90 abs r_d | p95 abs r_d | paper r_d | p90 abs r_phi | "
            "p95 abs r_phi | paper r_phi | success | collision runs | min clearance |"
        )
        print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
        open_p95 = {}
        for sname, noise in SETTINGS.items():
            for mname, how in METHODS.items():
                cfg = MissionConfig(robots=10, noise=noise, closed_loop=False, **how)
                s = run_study(cfg, args.runs, args.seed, workers=args.workers).summary()
                env = PAPER_ENVELOPES[sname]
                open_p95[(sname, mname)] = (s["r_d_abs_p95"], s["r_phi_abs_p95"])
                print(
                    f"| {sname} | {mname} | {pct(s['r_d_abs_p90'])} | {pct(s['r_d_abs_p95'])} | "
                    f"+-{100 * env['r_d']:.0f} % | {pct(s['r_phi_abs_p90'])} | "
                    f"{pct(s['r_phi_abs_p95'])} | +-{100 * env['r_phi']:.0f} % | "
                    f"{100 * s['success_rate']:.1f} % | {s['collision_runs']} | "
                    f"{s['min_clearance_robot_robot']:.3f} m |"
                )

    if "closed" in sections:
        print(
            f"\n## Closed-loop correction, 10 robots, {args.runs} runs each (the row 'fleetform: "
            "lsq + auto' is fleetform's defaults)\n"
        )
        print(
            "| setting | method | p95 abs r_d open -> closed | ratio | p95 abs r_phi open -> closed "
            "| ratio | success closed | collision runs |"
        )
        print("|---|---|---:|---:|---:|---:|---:|---:|")
        for sname, noise in SETTINGS.items():
            for mname, how in METHODS.items():
                cfg = MissionConfig(robots=10, noise=noise, closed_loop=True, **how)
                s = run_study(cfg, args.runs, args.seed, workers=args.workers).summary()
                od, op = open_p95[(sname, mname)]
                print(
                    f"| {sname} | {mname} | {pct(od)} -> {pct(s['r_d_abs_p95'])} | "
                    f"{s['r_d_abs_p95'] / od:.2f} | {pct(op)} -> {pct(s['r_phi_abs_p95'])} | "
                    f"{s['r_phi_abs_p95'] / op:.2f} | {100 * s['success_rate']:.1f} % | "
                    f"{s['collision_runs']} |"
                )

    if "readings" in sections:
        print(f"\n## Readings of the paper's noise, 10 robots, {args.runs} runs each, open loop\n")
        print(
            "| setting | method | delta_d_ij draw | theta_e | p90 abs r_d | p95 abs r_d | "
            "p90 abs r_phi | p95 abs r_phi | success |"
        )
        print("|---|---|---|---|---:|---:|---:|---:|---:|")
        readings = {
            "magnitude, phi_e (default)": {},
            "area, phi_e": {"distance_draw": "area"},
            "magnitude, 1 rad": {"theta_e": 1.0},
            "area, 1 rad (before)": {"distance_draw": "area", "theta_e": 1.0},
        }
        for sname, noise in SETTINGS.items():
            for mname in ("chain + auto (CAPT) assignment", "fleetform: lsq + auto"):
                for rname, change in readings.items():
                    if sname == "setting1" and "theta_e" in change:
                        continue  # no heading noise in setting 1
                    cfg = MissionConfig(
                        robots=10,
                        noise=dataclasses.replace(noise, **change),
                        closed_loop=False,
                        **METHODS[mname],
                    )
                    s = run_study(cfg, args.runs, args.seed, workers=args.workers).summary()
                    draw, theta = rname.split(", ", 1)
                    print(
                        f"| {sname} | {mname} | {draw} | {theta} | {pct(s['r_d_abs_p90'])} | "
                        f"{pct(s['r_d_abs_p95'])} | {pct(s['r_phi_abs_p90'])} | "
                        f"{pct(s['r_phi_abs_p95'])} | {100 * s['success_rate']:.1f} % |"
                    )

    if "obstacles" in sections:
        print(
            f"\n## Static obstacles, 8 robots + 7 obstacles, paper noises, {args.obstacle_seeds} "
            "seeds\n"
        )
        print(
            "| variant | success | failed procedure | robot-obstacle overlap runs | robot-robot "
            "collision runs | min robot-obstacle | guard-stop runs | p95 abs r_d | p95 abs r_phi |"
        )
        print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
        base = MissionConfig(robots=8, obstacles=7, noise=SETTINGS["setting2"], closed_loop=False)
        r = dataclasses.replace
        blind = r(base, procedure=r(base.procedure, relocalize=False))
        no_walk = {"trajectory": 0.0, "heading": 0.0}
        variants = {
            "fleetform defaults: closed loop, seen again, guard on": MissionConfig(
                robots=8, obstacles=7, noise=SETTINGS["setting2"]
            ),
            "open loop, seen again before translation and refill, guard on": base,
            "open loop, seen again, guard off": r(base, procedure=r(base.procedure, guard=False)),
            "open loop, dead reckoning (--no-relocalize; before 2026-12-13)": blind,
            "open loop, seen again, theta_e read as 1 rad": r(
                base, noise=r(base.noise, theta_e=1.0)
            ),
            "open loop, seen again, refill walks with the translation noise": r(
                base, procedure=r(base.procedure, refill_noise="translation")
            ),
            "open loop, dead reckoning, no walking noise at all (observations only)": r(
                blind,
                noise=r(base.noise, **no_walk, translation_distance=0.0, translation_heading=0.0),
            ),
        }
        for vname, cfg in variants.items():
            s = run_study(cfg, args.obstacle_seeds, args.seed, workers=args.workers).summary()
            print(
                f"| {vname} | {100 * s['success_rate']:.0f} % | {s['failed_runs']} | "
                f"{s['obstacle_collision_runs']} | {s['robot_collision_runs']} | "
                f"{s['min_clearance_robot_obstacle']:.3f} m | {s['guard_stop_runs']} | "
                f"{pct(s['r_d_abs_p95'])} | {pct(s['r_phi_abs_p95'])} |"
            )

    if "causes" in sections:
        # Why runs fail: switch the noises off one at a time (open loop, fleetform defaults).
        runs = min(args.runs, 300)
        print(
            f"\n## What fails: one noise at a time ({runs} free runs, {args.obstacle_seeds} "
            "obstacle runs)\n"
        )
        print(
            "| case | noises on | success | runs failing on r_phi | on r_d | collision | "
            "followers beyond 30 % | p95 abs r_phi |"
        )
        print("|---|---|---:|---:|---:|---:|---:|---:|")
        s2 = SETTINGS["setting2"]
        r = dataclasses.replace
        free = {
            "all (setting 2)": s2,
            "walking only (delta_d_i, delta_eta_i; perfect localization)": r(s2, distance=0.0),
            "walked distance only (delta_d_i)": r(s2, distance=0.0, heading=0.0),
            "heading only (delta_eta_i)": r(s2, distance=0.0, trajectory=0.0),
            "observations only (delta_d_ij)": r(s2, trajectory=0.0, heading=0.0),
        }
        off = {"translation_distance": 0.0, "translation_heading": 0.0}
        obst = {
            "all (paper's obstacle noises)": ({}, "trajectory"),
            "basic-pyramid walks only": ({"distance": 0.0, **off}, "translation"),
            "translation walks only": ({"distance": 0.0, "trajectory": 0.0, "heading": 0.0}, ""),
            "basic + refill walks": ({"distance": 0.0, **off}, "trajectory"),
        }
        cases = [
            (f"10 robots, {k}", MissionConfig(robots=10, noise=v, closed_loop=False), runs)
            for k, v in free.items()
        ]
        base = MissionConfig(robots=8, obstacles=7, noise=s2, closed_loop=False)
        for seen, how in ((False, "dead reckoning"), (True, "seen again")):
            for k, (change, refill) in obst.items():
                proc = r(base.procedure, refill_noise=refill or "trajectory", relocalize=seen)
                cfg = r(base, noise=r(base.noise, **change), procedure=proc)
                cases.append((f"8 robots + 7 obstacles ({how}), {k}", cfg, args.obstacle_seeds))
        for name, cfg, n_runs in cases:
            study = run_study(cfg, n_runs, args.seed, workers=args.workers)
            recs = study.records
            phi = sum(bool((abs(x.r_phi) > 0.3).any()) for x in recs)
            dd = sum(bool((abs(x.r_d) > 0.3).any()) for x in recs)
            su = study.summary()
            beyond = 1.0 - su["followers_within_threshold"]
            where, what = name.split(", ", 1)
            print(
                f"| {where} | {what} | {100 * su['success_rate']:.1f} % | {phi} | {dd} | "
                f"{su['collision_runs']} | {100 * beyond:.2f} % | {pct(su['r_phi_abs_p95'])} |"
            )

    if "speed" in sections:
        print("\n## Speed: 100 runs of 10 robots (setting 2, fleetform defaults)\n")
        print("| workers | seconds | runs per second | same summary as 1 worker |")
        print("|---:|---:|---:|---|")
        cfg = MissionConfig(robots=10)
        ref = None
        for w in (1, 2):
            t = time.perf_counter()
            s = run_study(cfg, 100, args.seed, workers=w).summary()
            dt = time.perf_counter() - t
            ref = ref or s
            print(f"| {w} | {dt:.2f} | {100 / dt:.1f} | {s == ref} |")


if __name__ == "__main__":
    main()
