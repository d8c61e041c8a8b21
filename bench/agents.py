"""One process per robot over Zenoh (issue 14): lost messages, parity, deaths, message counts.

    python bench/agents.py --sections drops,parity,kill --robots 5 --seeds 20

drops   N agents, each losing --drop of its outgoing messages: identical plans in every agent,
        missions completed (target: >= 95 % of the seeds)
parity  the same seeds without drops, against the in-process mission (``fleetform mission``):
        the same identification and plan, the same outcome, the final errors compared
kill    one agent killed (SIGKILL) at its first walking step: how soon every other agent saw it
        and stopped its robot, whether any robot moved 2 s after the death (target: all
        stopped within 2 s, none walks blind)
rejoin  the killed agent started again 1 s later (``--on-death rejoin``): the fleet begins
        again from where it stands (half the seeds)
Messages and bytes each robot sent per mission are tabled from the parity runs (no drops) and
the drop runs.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from fleetform.agent import fleet_up
from fleetform.experiments._sim_mission import mission_scene


def _plan_digest(plan: dict[str, Any] | None) -> str | None:
    if plan is None:
        return None
    plan = json.loads(json.dumps(plan))
    plan.get("stats", {}).pop("plan_seconds", None)
    return hashlib.sha256(json.dumps(plan, sort_keys=True).encode()).hexdigest()[:12]


def _run(n: int, seed: int, **kw: Any) -> tuple[dict[str, Any], list[dict[str, Any]], float]:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        run = fleet_up(mission_scene(n, seed=seed), seed=seed, folder=Path(tmp), **kw)
        wall = time.perf_counter() - t0
        own = []
        for i in range(n):
            p = Path(tmp) / f"agent-{i}.json"
            own.append(json.loads(p.read_text()) if p.exists() else {})
    return run.record, own, wall


def _messages(records: list[dict[str, Any]]) -> dict[str, float]:
    per_robot = [a for r in records for a in r["agents"] if "messages" in a]
    kinds = sorted({k for a in per_robot for k in a["messages"]})
    out = {k: statistics.mean(a["messages"].get(k, 0) for a in per_robot) for k in kinds}
    out["all"] = statistics.mean(sum(a["messages"].values()) for a in per_robot)
    out["bytes"] = statistics.mean(sum(a["bytes"].values()) for a in per_robot)
    out["mission"] = statistics.mean(
        sum(a["messages"].get(k, 0) for k in ("reports", "rescans", "plan-digest"))
        for a in per_robot
    )
    out["dropped"] = statistics.mean(a.get("dropped", 0) for a in per_robot)
    return out


def drops(n: int, seeds: list[int], drop: float) -> list[dict[str, Any]]:
    print(
        f"\n## {n} agents, {drop:.0%} of outgoing messages dropped, seeds {seeds[0]}..{seeds[-1]}"
    )
    print("| seed | success | plans identical | max error cm | dropped | messages/robot | wall s |")
    print("|---|---|---|---|---|---|---|")
    records = []
    ok = same = 0
    for seed in seeds:
        rec, own, wall = _run(n, seed, drop=drop)
        digests = {_plan_digest(r.get("plan")) for r in own}
        identical = len(digests) == 1 and None not in digests
        ok += bool(rec["success"])
        same += identical
        records.append(rec)
        err = rec.get("max_error_m")
        msgs = statistics.mean(sum(a.get("messages", {}).values()) for a in rec["agents"])
        print(
            f"| {seed} | {rec['success']} | {identical} | "
            f"{'-' if err is None else f'{err * 100:.1f}'} | "
            f"{sum(a.get('dropped', 0) for a in rec['agents'])} | {msgs:.0f} | {wall:.1f} |"
            + ("" if rec["success"] else f" {rec['failure']}")
        )
    print(
        f"\ncompleted {ok}/{len(seeds)} ({100 * ok / len(seeds):.0f} %), plans identical {same}/{len(seeds)}"
    )
    return records


def _naoqi_in_process(n: int, seed: int) -> dict[str, Any]:
    """The in-process mission (``fleetform mission --naoqi``) on the same virtual NAOs."""
    import numpy as np

    from fleetform.mission import MissionParams, run_mission
    from fleetform.naoqi import NaoqiRobot
    from fleetform.sim import save_scene
    from fleetform.sim._serve import spawn_server

    with tempfile.TemporaryDirectory() as tmp:
        save_scene(mission_scene(n, seed=seed), Path(tmp) / "scene.json")
        proc, urls = spawn_server(n, seed, scene=Path(tmp) / "scene.json")
        robots: list[NaoqiRobot] = []
        try:
            robots = [NaoqiRobot(u, name=str(k)) for k, u in enumerate(urls)]
            for r in robots:
                r.settle_s = 0.0
            result = run_mission(
                robots,
                profile="nao",
                params=MissionParams(frames_per_robot=0),
                truth=lambda: np.array([r.true_pose() for r in robots]),
                clock=lambda k: robots[k].sim_clock(),
            )
            return result.to_json(seed=seed)
        finally:
            for r in robots:
                r.close()
            proc.terminate()
            proc.wait(timeout=10)
            if proc.stdout is not None:
                proc.stdout.close()


def _final_difference(a: dict[str, Any], b: dict[str, Any]) -> float | None:
    if not (a.get("truth") and b.get("truth")):
        return None
    return max(
        ((p[0] - q[0]) ** 2 + (p[1] - q[1]) ** 2) ** 0.5
        for p, q in zip(a["truth"]["final"], b["truth"]["final"], strict=True)
    )


def parity(n: int, seeds: list[int]) -> list[dict[str, Any]]:
    from fleetform.experiments._sim_mission import simulate_nao_mission

    print(
        f"\n## {n} agents without drops against the in-process mission, seeds {seeds[0]}..{seeds[-1]}"
    )
    print(
        "The in-process mission on the same virtual NAOs over NAOqi (`mission --naoqi`), and on "
        "the simulated NAOs directly (`mission --robots`, where joint angles are not rounded to "
        "NAOqi's 32-bit floats)."
    )
    print()
    print(
        "| seed | success: agents / --naoqi / --robots | plan identical to --naoqi (digest) | assignment and common frame as --robots | max error cm: agents / --naoqi / --robots | final positions vs --naoqi, max cm | wall s: agents / --naoqi |"
    )
    print("|---|---|---|---|---|---|---|")
    records = []
    same_plan = same_assign = same_outcome = 0
    diffs = []
    for seed in seeds:
        rec, _own, wall = _run(n, seed)
        t0 = time.perf_counter()
        qi_rec = _naoqi_in_process(n, seed)
        wall_qi = time.perf_counter() - t0
        alone, _ = simulate_nao_mission(n, seed=seed)
        ref = alone.to_json(seed=seed)
        plan_eq = _plan_digest(rec.get("plan")) == _plan_digest(qi_rec.get("plan"))
        assign_eq = (
            rec.get("plan") is not None
            and ref.get("plan") is not None
            and rec["plan"]["assignment"] == ref["plan"]["assignment"]
            and rec.get("common_frame_robot") == ref.get("common_frame_robot")
        )
        same_plan += plan_eq
        same_assign += assign_eq
        same_outcome += rec["success"] == qi_rec["success"] == ref["success"]
        d = _final_difference(rec, qi_rec)
        if d is not None:
            diffs.append(d)

        def cm(r: dict[str, Any]) -> str:
            e = r.get("max_error_m")
            return "-" if e is None else f"{e * 100:.1f}"

        print(
            f"| {seed} | {rec['success']} / {qi_rec['success']} / {ref['success']} | {plan_eq} | "
            f"{assign_eq} | {cm(rec)} / {cm(qi_rec)} / {cm(ref)} | "
            f"{'-' if d is None else f'{d * 100:.1f}'} | {wall:.1f} / {wall_qi:.1f} |"
        )
        records.append(rec)
    print(
        f"\nplan identical to the in-process mission on the same virtual NAOs {same_plan}/{len(seeds)}; "
        f"assignment and common frame as on the simulated NAOs {same_assign}/{len(seeds)}; same "
        f"outcome {same_outcome}/{len(seeds)}; final positions vs --naoqi: median "
        f"{statistics.median(diffs) * 100:.1f} cm, max {max(diffs) * 100:.1f} cm"
    )
    return records


def kill(n: int, seeds: list[int], on_death: str) -> None:
    print(
        f"\n## {n} agents, one killed at its first walking step (on-death {on_death}), seeds {seeds[0]}..{seeds[-1]}"
    )
    print(
        "| seed | killed | named in the failure | death seen, s after (max) | robots stopped, s after (max) | moved after 2 s, mm (max) | outcome |"
    )
    print("|---|---|---|---|---|---|---|")
    safe = 0
    for seed in seeds:
        victim = seed % n
        rec, _own, _wall = _run(n, seed, kill=(victim, "walk"), on_death=on_death)
        k = rec["faults"]["kill"]
        if k is None:
            print(
                f"| {seed} | {victim} | - | - | - | - | not killed (the walk ended first): {rec['failure']} |"
            )
            continue
        others = [a for a in rec["agents"] if a["id"] != victim]
        seen = [
            a["deaths"].get(str(victim), float("inf")) - k["at"] for a in others if "deaths" in a
        ]
        stopped = [
            (a["stopped_at"] - k["at"]) if a.get("stopped_at") else float("nan") for a in others
        ]
        moved = max(k["others_moved_after_2s_m"].values()) * 1000
        named = f"robot {victim}" in (rec["failure"] or "")
        ok = moved < 1.0 and (on_death == "continue" or (all(s < 2.0 for s in stopped) and named))
        safe += ok
        print(
            f"| {seed} | {victim} | {named} | {max(seen):.3f} | "
            f"{max(stopped):.3f} | {moved:.2f} | {rec['failure'] or 'finished'} |"
        )
    print(f"\nsafe {safe}/{len(seeds)}")


def rejoin(n: int, seeds: list[int]) -> None:
    print(
        f"\n## {n} agents, one killed at its first walking step and started again 1 s later (on-death rejoin), seeds {seeds[0]}..{seeds[-1]}"
    )
    print("| seed | killed | rejoined at attempt | success | max error cm | wall s |")
    print("|---|---|---|---|---|---|")
    ok = 0
    for seed in seeds:
        victim = seed % n
        rec, _own, wall = _run(
            n, seed, kill=(victim, "walk"), restart_after_s=1.0, on_death="rejoin"
        )
        k = rec["faults"]["kill"]
        if k is None:
            print(
                f"| {seed} | {victim} | - | {rec['success']} | - | {wall:.1f} | not killed (no walking step) |"
            )
            continue
        a = {x["id"]: x for x in rec["agents"]}
        err = rec.get("max_error_m")
        ok += bool(rec["success"])
        print(
            f"| {seed} | {victim} | {a[victim].get('attempt')} | {rec['success']} | "
            f"{'-' if err is None else f'{err * 100:.1f}'} | {wall:.1f} |"
            + ("" if rec["success"] else f" {rec['failure']}")
        )
    print(f"\nrejoined and built the pyramid {ok}/{len(seeds)}")


def table_messages(title: str, records: list[dict[str, Any]]) -> None:
    m = _messages(records)
    print(f"\n## Messages per robot per mission: {title} ({len(records)} missions)")
    print("| kind | messages per robot |")
    print("|---|---|")
    for k, v in m.items():
        if k not in ("all", "bytes", "mission", "dropped"):
            print(f"| {k} | {v:.1f} |")
    print(f"| all sent | {m['all']:.1f} ({m['bytes']:.0f} bytes) |")
    print(f"| the mission's own (reports, rescans, plan digests) | {m['mission']:.2f} |")
    print(f"| dropped on purpose | {m['dropped']:.1f} |")
    print("| the paper (Section 4.1.2) | 1 report |")


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--sections", default="drops,parity,kill")
    ap.add_argument("--robots", type=int, default=5)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--drop", type=float, default=0.2)
    ap.add_argument("--on-death", default="stop")
    args = ap.parse_args()
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    sections = args.sections.split(",")
    print(
        f"# bench/agents.py {time.strftime('%Y-%m-%d %H:%M')}: {args.robots} agents, seeds {seeds[0]}..{seeds[-1]}"
    )
    if "drops" in sections:
        table_messages(f"{args.drop:.0%} dropped", drops(args.robots, seeds, args.drop))
    if "parity" in sections:
        table_messages("no drops", parity(args.robots, seeds))
    if "kill" in sections:
        kill(args.robots, seeds, args.on_death)
    if "rejoin" in sections:
        rejoin(args.robots, seeds[: max(1, len(seeds) // 2)])


if __name__ == "__main__":
    main()
