"""``fleetform plan``: plan a pyramid formation from INPUT.json or a random fleet."""

from __future__ import annotations

import io
import json
import math
import warnings
from pathlib import Path
from typing import Any

import typer

from fleetform.errors import InputError

# Largest --random fleet: planned in minutes and in a few GiB; 10^11 robots would need TiB.
RANDOM_MAX = 1_000_000


def _f(x: float, nd: int) -> str:
    """``x`` with ``nd`` decimals, never "-0.000"."""
    return f"{round(float(x), nd) + 0.0:.{nd}f}"


def summary_lines(plan: object, ids: Any = None, pattern_from: str = "") -> list[str]:
    """Human summary of a plan (one line per fact), naming its robots by ``ids`` (the id of each
    row, POSITIONS.json's) when given; ``pattern_from`` says where the pattern's numbers came
    from, after them."""
    from fleetform.plan import Plan

    assert isinstance(plan, Plan)
    s = plan.stats
    n = len(plan.starts)
    k = len(plan.obstacle_slots)
    lines = [
        f"robots: {n}" + (f", obstacles: {k}" if k else ""),
        f"strategy: {plan.strategy}, schedule: {plan.schedule}",
        f"pattern: d_e {plan.spec.spacing:g} m, phi_e {plan.spec.angle_deg:g} deg, discs of "
        f"radius {plan.radius:g} m" + (f" ({pattern_from})" if pattern_from else ""),
        f"leader: robot {plan.leader if ids is None else int(ids[plan.leader])}"
        if plan.leader >= 0
        else "leader: slot held by an obstacle",
        f"pyramid frame: origin ({_f(plan.frame.origin[0], 3)}, {_f(plan.frame.origin[1], 3)}) m, "
        f"beta {_f(math.degrees(plan.frame.beta), 2)} deg",
        f"total distance: {s.total_distance:.3f} m, longest: {s.max_distance:.3f} m",
        f"crossings: {s.crossings:,}"
        + (
            " (straight paths that cross in the plane; robots pass a crossing at different "
            + ("times, and the clearance below is what keeps them apart)" if s.safe else "times)")
            if s.crossings
            else ""
        ),
        f"min clearance: {s.min_clearance:.3f} m (centre to centre; discs touch at "
        f"{2 * plan.radius:.3f} m) -> {'SAFE' if s.safe else 'NOT SAFE'}",
        "guaranteed clearance: "
        + (
            f"{s.guaranteed_clearance:.3f} m (CAPT's bound, proven by the strategy"
            + ("" if s.guaranteed_clearance >= 2 * plan.radius else "; less than 2 x radius")
            + ")"
            if s.guaranteed_clearance is not None
            else "none (this strategy, schedule or obstacles: verified only)"
        ),
        f"planned in {s.plan_seconds * 1e3:.2f} ms",
    ]
    return lines


def save_figure(fig: object, path: Path) -> None:
    """Save a matplotlib Figure atomically, in the format its suffix names (PNG without one)."""
    from fleetform._io import figure_format, write_bytes_atomic

    buf = io.BytesIO()
    fig.savefig(buf, format=figure_format(path))  # type: ignore[attr-defined]
    write_bytes_atomic(path, buf.getvalue())


def register(app: typer.Typer) -> None:
    """Add ``plan`` to ``app``."""

    @app.command("plan")
    def plan_cmd(
        input_path: Path | None = typer.Argument(
            None,
            metavar="INPUT.json",
            help="Positions (and options) in the common frame (- for standard input).",
        ),
        output: Path | None = typer.Option(
            None, "-o", "--output", help="Write PLAN.json here (- for standard output)."
        ),
        random: int | None = typer.Option(
            None,
            "--random",
            min=1,
            max=RANDOM_MAX,
            help=f"Plan a random fleet of this many robots instead (at most {RANDOM_MAX:,}).",
        ),
        seed: int = typer.Option(0, "--seed", min=0, help="Seed for --random."),
        strategy: str = typer.Option(
            "auto", "--strategy", help="auto, paper, min-length, min-squared, swap-stable or fast."
        ),
        schedule: str = typer.Option(
            "synchronized", "--schedule", help="synchronized or leader-first."
        ),
        spacing: float | None = typer.Option(
            None, "--spacing", help="d_e in metres (default 2.0)."
        ),
        angle: float | None = typer.Option(None, "--angle", help="phi_e in degrees (default 30)."),
        radius: float | None = typer.Option(None, "--radius", help="Disc radius, metres (0.2)."),
        max_speed: float | None = typer.Option(
            None, "--max-speed", help="Metres per second (0.1)."
        ),
        profile: str | None = typer.Option(
            None,
            "--profile",
            help="Fleet profile (nao, paper-sim or a file) for spacing, angle, radius, speed.",
        ),
        plot: Path | None = typer.Option(
            None, "--plot", help="Write a Fig. 16-style figure here (.png, .jpg, .pdf, .svg)."
        ),
        as_json: bool = typer.Option(False, "--json", help="Print PLAN.json to stdout."),
    ) -> None:
        """Plan a pyramid formation and straight, checked trajectories.

        INPUT.json's obstacles take part in the matching (the paper's Section 5.1.2 step 1): the slots they hold stay empty, and the trajectories are checked against them, not steered around; `fleetform obstacles` runs the whole method among obstacles (translation, refill).

        Exit code 0 when the plan is safe, 1 when it is not (two robots, or a robot and an obstacle, come within 2 x radius: PLAN.json is written all the same, "safe": false, and a warning line says which), 2 for bad input.
        """
        from fleetform._cli import profile_file
        from fleetform._io import (
            check_not_an_input,
            check_one_from_stdin,
            check_one_on_stdout,
            check_outputs,
            figure_format,
        )

        if (input_path is None) == (random is None):
            raise InputError("give either INPUT.json or --random N")
        check_one_from_stdin(("INPUT.json", input_path), ("--profile", profile_file(profile)))
        for option, path in (("-o", output), ("--plot", plot)):
            check_not_an_input(option, path, input_path, profile_file(profile))
        overrides = {
            "spacing": spacing,
            "angle_deg": angle,
            "radius": radius,
            "max_speed": max_speed,
        }
        positions, obstacles, opts, ids, pattern_from = _plan_inputs(
            input_path, random, seed, profile, overrides
        )
        if plot is not None:
            figure_format(plot)
        quiet = check_one_on_stdout(o=output, plot=plot, json=as_json)
        check_outputs(output, plot)
        plan = _plan_with_notes(positions, obstacles, strategy, schedule, opts, ids)
        _write_plan(plan, obstacles, output, plot, as_json, quiet, ids, pattern_from)
        if not plan.stats.safe:  # written all the same, and said: a script must not walk it
            raise typer.Exit(1)


def _plan_inputs(
    input_path: Path | None,
    random: int | None,
    seed: int,
    profile: str | None,
    overrides: dict[str, float | None],
) -> tuple[Any, Any, dict[str, Any], list[int] | None, str]:
    """Positions, obstacles (or None), the planner's options and the rows' robot ids (None:
    the rows are robots 0..N-1; POSITIONS.json names them). What the user typed wins: an
    option given, then ``--profile``, then INPUT.json's field, then paper-sim's value. A profile
    given that changes a field INPUT.json holds (POSITIONS.json always holds ``spacing``,
    ``angle_deg`` and ``radius``, from ``localize``'s profile) is said in one line on stderr.
    Last, where the pattern came from when it is paper-sim's default ("" otherwise)."""
    from fleetform._io import input_name, read_json
    from fleetform.geometry import jittered_fleet
    from fleetform.plan import parse_plan_input
    from fleetform.profile import load_profile

    opts: dict[str, Any] = load_profile("paper-sim").plan_kwargs()
    in_file: dict[str, float] = {}
    ids: list[int] | None = None
    if random is not None:
        positions, obstacles = jittered_fleet(random, rng=seed), None
    else:
        assert input_path is not None
        doc = parse_plan_input(read_json(input_path), str(input_path))
        positions = doc.positions_array()
        obstacles = doc.obstacles_array() if doc.obstacles else None
        ids = doc.ids
        in_file = {
            name: float(getattr(doc, name))
            for name in ("spacing", "angle_deg", "radius")
            if name in doc.model_fields_set
        }
        opts.update(in_file)
    if profile is not None:
        from_profile = load_profile(profile).plan_kwargs()
        changed = [
            name
            for name, value in in_file.items()
            if overrides.get(name) is None and not math.isclose(value, from_profile[name])
        ]
        if changed:
            assert input_path is not None
            typer.echo(
                "fleetform: note: "
                + ", ".join(f"{name} {from_profile[name]:g}" for name in changed)
                + f" from --profile {profile}, not {input_name(input_path)}'s "
                + ", ".join(f"{name} {in_file[name]:g}" for name in changed)
                + " (a profile given wins over the file's fields; --spacing, --angle, --radius"
                " over both)",
                err=True,
            )
        opts.update(from_profile)
    opts.update({name: value for name, value in overrides.items() if value is not None})
    pattern = ("spacing", "angle_deg", "radius")
    if profile is None and not in_file and all(overrides.get(k) is None for k in pattern):
        # NAO positions planned without --profile got a 2 m pyramid, and nothing said so
        return positions, obstacles, opts, ids, "paper-sim's, the default: --profile nao for NAOs"
    return positions, obstacles, opts, ids, ""


def _plan_with_notes(
    positions: Any,
    obstacles: Any,
    strategy: str,
    schedule: str,
    opts: dict[str, Any],
    ids: list[int] | None = None,
) -> Any:
    """``plan_formation``, its ``PlanGuaranteeWarning`` said on stderr as soon as it is known
    (before a large fleet's assignment runs); safety is reported after, from the plan's stats.
    Its messages name the robots by ``ids`` when given."""
    from fleetform.plan import PlanGuaranteeWarning, PlanSafetyWarning, plan_formation

    shown = warnings.showwarning

    def note(message: Any, category: type[Warning], *args: Any, **kwargs: Any) -> None:
        if issubclass(category, PlanGuaranteeWarning):
            typer.echo(f"fleetform: note: {message}", err=True)
        else:
            shown(message, category, *args, **kwargs)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PlanSafetyWarning)  # reported below, loudly
        warnings.simplefilter("always", PlanGuaranteeWarning)
        warnings.showwarning = note
        return plan_formation(
            positions,
            obstacles=obstacles,
            strategy=strategy,  # type: ignore[arg-type]  # checked by plan_formation
            schedule=schedule,  # type: ignore[arg-type]
            ids=ids,
            **opts,
        )


def with_ids(doc: dict[str, Any], plan: Any, ids: Any) -> dict[str, Any]:
    """PLAN.json ``doc`` naming the robot of each row by ``ids`` (POSITIONS.json's, or a
    localization's): ``ids``, ``leader_id``, each trajectory's ``id`` and the robots of
    ``stats.closest_pair_names``; as it is for None."""
    from fleetform.plan import closest_pair_names

    if ids is None:
        return doc
    ids = [int(i) for i in ids]
    doc["ids"] = ids
    doc["leader_id"] = ids[plan.leader] if plan.leader >= 0 else None
    for t in doc["trajectories"]:
        t["id"] = ids[t["robot"]]
    doc["stats"]["closest_pair_names"] = closest_pair_names(plan, ids)
    return doc


def unsafe_warning(plan: Any, ids: Any = None) -> str:
    """The warning line of a plan that is not safe, naming the closest pair (robots by ``ids``
    when given, obstacles as "obstacle k")."""
    from fleetform.plan import closest_pair_names

    names = closest_pair_names(plan, ids)
    pair = f"{names[0]} and {names[1]}" if names else "two members"
    return (
        f"fleetform: warning: plan is NOT safe: {pair} come within "
        f"{plan.stats.min_clearance:.3f} m < 2 x radius"
    )


def _write_plan(
    plan: Any,
    obstacles: Any,
    output: Path | None,
    plot: Path | None,
    as_json: bool,
    quiet: bool,
    ids: list[int] | None = None,
    pattern_from: str = "",
) -> None:
    """PLAN.json, the figure, the summary (on stderr when ``quiet``: PLAN.json or the figure is
    on stdout), and a warning when the plan is not safe. With ``ids`` (POSITIONS.json's),
    PLAN.json also names each row's robot: ``ids``, ``leader_id`` and each trajectory's ``id``."""
    from fleetform._io import is_stdout, write_json_atomic
    from fleetform.plan import plan_to_json

    doc_out = with_ids(plan_to_json(plan), plan, ids)
    if output is not None:
        write_json_atomic(output, doc_out)
    if plot is not None:
        from fleetform.plan import plot_plan

        save_figure(plot_plan(plan, obstacles), plot)
    if as_json:
        typer.echo(json.dumps(doc_out))
    else:
        for line in summary_lines(plan, ids, pattern_from):
            typer.echo(line, err=quiet)
        for path in (output, plot):
            if path is not None and not is_stdout(path):
                typer.echo(f"wrote {path}", err=quiet)
    if not plan.stats.safe:
        typer.echo(unsafe_warning(plan, ids), err=True)
