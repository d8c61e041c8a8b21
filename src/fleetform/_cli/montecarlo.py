"""``fleetform montecarlo`` and ``fleetform obstacles``: the simulation study of Section 5.1."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any

import typer

from fleetform._cli import NOISE_OF_D_E, NOISE_OF_THETA_E, OUT_HELP, check_noise
from fleetform._text import counted
from fleetform.errors import InputError


def _check_noise(distance: float, trajectory: float, heading: float, theta_e: float | None) -> None:
    """The noise options, each named when out of its range (as `localize --simulate`'s)."""
    check_noise("--noise-distance", distance, NOISE_OF_D_E, "a fraction of d_e")
    check_noise("--noise-trajectory", trajectory, NOISE_OF_D_E, "a fraction of d_e")
    check_noise("--noise-heading", heading, NOISE_OF_THETA_E, "a fraction of theta_e")
    if theta_e is not None and not math.isfinite(theta_e):
        raise InputError(f"--theta-e: must be a finite number, got {theta_e}")


def _config(**kw: Any) -> Any:
    from fleetform.experiments import MissionConfig, NoiseModel, ObstacleProcedure

    procedure = ObstacleProcedure(relocalize=kw.pop("relocalize", True))
    noise = NoiseModel(
        distance=kw.pop("noise_distance"),
        trajectory=kw.pop("noise_trajectory"),
        heading=kw.pop("noise_heading"),
        theta_e=kw.pop("theta_e"),
        distance_draw=kw.pop("distance_draw", "magnitude"),
    )
    return MissionConfig(noise=noise, procedure=procedure, **kw)


def _run_with_progress(config: Any, runs: int, seed: int, workers: int, label: str) -> Any:
    from rich.progress import BarColumn, MofNCompleteColumn, TimeElapsedColumn

    from fleetform._cli import progress_bar
    from fleetform.experiments import run_study

    with progress_bar(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
    ) as bar:
        task = bar.add_task(label, total=runs)
        return run_study(
            config, runs, seed, workers=workers, progress=lambda k: bar.update(task, completed=k)
        )


def _write_study(folder: Path, study: Any, envelope: dict[str, float] | None, title: str) -> None:
    from fleetform._io import write_bytes_atomic, write_json_atomic
    from fleetform.experiments import plot_errors

    folder.mkdir(parents=True, exist_ok=True)
    summary = study.summary()
    if envelope is not None:
        summary["paper_envelope"] = envelope
    write_json_atomic(folder / "summary.json", summary)
    write_bytes_atomic(folder / "runs.csv", study.csv_text().encode())
    plot_errors(study, envelope, title).savefig(folder / "errors.png", dpi=110)


def _how(config: Any) -> str:
    """The method of ``config``, as --paper's table names it: "auto ids, lsq, auto, closed
    loop"."""
    loop = "closed" if config.closed_loop else "open"
    return f"{config.identification} ids, {config.method}, {config.strategy}, {loop} loop"


def _examples_title(config: Any, setting: str | None = None, *, obstacles: bool = True) -> str:
    """What examples.png shows (and errors.png, under its fleet): the method (--paper's name for
    it when it is one of ``PAPER_METHODS``) and the noise (the paper's setting when
    ``setting``); the obstacles too unless ``obstacles`` is False (a line above names them)."""
    from fleetform.experiments import PAPER_METHODS

    named = [
        label
        for label, fields in PAPER_METHODS.items()
        if all(getattr(config, k) == v for k, v in fields.items())
    ]
    method = f"method {named[0]} ({_how(config)})" if named else f"method: {_how(config)}"
    n = config.noise
    noise = f"delta_d_ij {n.distance:g}, delta_d_i {n.trajectory:g}, delta_eta_i {n.heading:g}"
    # what else differs from the defaults (a 0 % figure at --sensing-range 1.9 said not why)
    if n.theta_e is not None:
        noise += f", theta_e {n.theta_e:g} rad"
    if n.orientation_deg:
        noise += f", compass +-{n.orientation_deg:g} deg"
    if n.distance_draw != "magnitude":
        noise += f", drawn {n.distance_draw}"
    more = []
    if config.obstacles and obstacles:
        more.append(counted(config.obstacles, "obstacle"))
    if config.sensing_range is not None:
        more.append(f"sensing range {config.sensing_range:g} m")
    tail = "".join(f", {m}" for m in more)
    return f"{setting + ' ' if setting else ''}noise ({noise}), {method}{tail}"


def _errors_title(config: Any, runs: int, seed: int, setting: str | None = None) -> str:
    """What errors.png shows: the fleet, the runs and the seed, then the noise and the method as
    examples.png names them (``_examples_title``); without them fleetform's closed-loop
    histograms read as the paper's Fig. 15."""
    head = f"{_fleet(config)}, {counted(runs, 'run')}, seed {seed}"
    return f"{head}\n{_examples_title(config, setting, obstacles=False)}"


def _write_examples(path: Path, config: Any, seed: int, title: str) -> None:
    import dataclasses

    import numpy as np

    from fleetform.experiments import plot_examples, simulate_mission

    results = []
    for n, child in zip((6, 10, 15), np.random.SeedSequence([seed, 16]).spawn(3), strict=True):
        cfg = dataclasses.replace(config, robots=n)
        results.append(simulate_mission(cfg, np.random.default_rng(child)))
    plot_examples(results, title).savefig(path, dpi=110)


def _fleet(config: Any) -> str:
    """ "8 robots", "8 robots among 7 obstacles": the fleet of a study, for its console line and
    its figure."""
    among = f" among {counted(config.obstacles, 'obstacle')}" if config.obstacles else ""
    return counted(config.robots, "robot") + among


def _one_study(
    out: Path, config: Any, runs: int, seed: int, workers: int
) -> tuple[dict[str, Any], float]:
    """One study into ``out``: summary.json, runs.csv, errors.png, examples.png; its summary and
    the seconds its runs took (the figures and the three example missions not counted)."""
    import time

    from fleetform._io import atomic_dir

    with atomic_dir(out) as tmp:
        t0 = time.perf_counter()
        study = _run_with_progress(config, runs, seed, workers, "montecarlo")
        seconds = time.perf_counter() - t0
        _write_study(tmp, study, None, _errors_title(config, runs, seed))
        _write_examples(tmp / "examples.png", config, seed, _examples_title(config))
    summary: dict[str, Any] = study.summary()
    return summary, seconds


#: What --paper's settings and methods fix (``PAPER_SETTINGS``, ``PAPER_METHODS``): parameter
#: names and the options that give them.
_PAPER_FIXES = {
    "noise_distance": "--noise-distance",
    "noise_trajectory": "--noise-trajectory",
    "noise_heading": "--noise-heading",
    "method": "--method",
    "identification": "--identification",
    "strategy": "--strategy",
    "schedule": "--schedule",
    "closed_loop": "--closed-loop/--open-loop",
}


def _check_paper_options(ctx: typer.Context) -> None:
    """Refuse, with --paper, the options its settings and methods fix (they were ignored)."""

    def given_(name: str) -> bool:
        source = ctx.get_parameter_source(name)
        return source is not None and source.name != "DEFAULT"

    given = [opt for name, opt in _PAPER_FIXES.items() if given_(name)]
    if given:
        raise InputError(
            f"--paper fixes {', '.join(given)} (its two settings and five methods; "
            "docs/montecarlo.md): give them without --paper"
        )


def _paper_studies(
    out: Path, base: Any, runs: int, seed: int, workers: int
) -> tuple[str, list[str]]:
    """Every paper setting with every method (``fleetform.experiments.paper_configs``), one
    folder each, and the table beside the paper's envelopes; returns the table and the lines
    saying why runs failed (``failure_lines``)."""
    import dataclasses

    from fleetform._io import atomic_dir, write_bytes_atomic, write_json_atomic
    from fleetform.experiments import PAPER_ENVELOPES, PAPER_METHODS, paper_configs, paper_noise

    rows = []
    failures: list[str] = []
    with atomic_dir(out) as tmp:
        for setting, label, cfg in paper_configs(base):
            study = _run_with_progress(cfg, runs, seed, workers, f"{setting} {label}")
            env = PAPER_ENVELOPES[setting]
            _write_study(
                tmp / f"{setting}-{label}", study, env, _errors_title(cfg, runs, seed, setting)
            )
            rows.append(
                {
                    "setting": setting,
                    "method": f"{label} ({_how(cfg)})",
                    "envelope": env,
                    "summary": study.summary(),
                }
            )
            failures += failure_lines(study.failure_counts(), f"{setting} {label}: why runs failed")
        table = paper_table(rows)
        write_bytes_atomic(tmp / "paper_table.md", table.encode())
        write_json_atomic(tmp / "paper.json", rows)
        # Fig. 16 drawn with fleetform's method, and again with the paper's (the paper's figure
        # shows the paper's): each title says which
        setting2 = dataclasses.replace(base, noise=paper_noise(base.noise, "setting2"))
        _write_examples(tmp / "examples.png", setting2, seed, _examples_title(setting2, "setting2"))
        theirs = dataclasses.replace(setting2, **PAPER_METHODS["paper"])
        title = _examples_title(theirs, "setting2")
        _write_examples(tmp / "examples-paper.png", theirs, seed, title)
    return table, failures


#: How many kinds of failure the console names; the rest are counted in one line.
_FAILURE_KINDS_SHOWN = 5


def failure_lines(
    counts: list[tuple[str, int]],
    title: str = "why runs failed (runs.csv's failure column has each run's)",
) -> list[str]:
    """The console's lines saying why runs failed, most common first: ``"  2  localization:
    nobody sees anybody"`` (``StudyResult.failure_counts``); none when every run succeeded."""
    if not counts:
        return []
    lines = [f"{title}:"]
    # a single kind past the limit is shown, not counted as "1 other kinds"
    shown = counts if len(counts) <= _FAILURE_KINDS_SHOWN + 1 else counts[:_FAILURE_KINDS_SHOWN]
    lines += [f"  {n:>4}  {kind}" for kind, n in shown]
    rest = counts[len(shown) :]
    if rest:
        lines.append(f"  {sum(n for _, n in rest):>4}  {len(rest)} other kinds")
    return lines


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100.0 * x:.1f} %"


def paper_table(rows: list[dict[str, Any]]) -> str:
    """Markdown table of the --paper studies beside the paper's envelopes. The percentiles pool
    the followers of the runs that reached a formation ("runs measured": a run that failed
    before, e.g. its Algorithm 2 result refused by the map check, has no errors), so the table
    says how many those were beside the runs made."""
    lines = [
        "| setting | method | runs | runs measured | p90 abs r_d | p95 abs r_d | paper r_d "
        "| p90 abs r_phi | p95 abs r_phi | paper r_phi | success | collision runs |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        s = r["summary"]
        env = r["envelope"]
        measured = s["runs"] - s["failed_runs"]
        lines.append(
            f"| {r['setting']} | {r['method']} | {s['runs']} | {measured} | "
            f"{_pct(s['r_d_abs_p90'])} | "
            f"{_pct(s['r_d_abs_p95'])} | +-{100 * env['r_d']:.0f} % | {_pct(s['r_phi_abs_p90'])} | "
            f"{_pct(s['r_phi_abs_p95'])} | +-{100 * env['r_phi']:.0f} % | "
            f"{100 * s['success_rate']:.1f} % | {s['collision_runs']} |"
        )
    return "\n".join(lines) + "\n"


# The same options on `montecarlo` and `obstacles`.
_Robots = Annotated[
    int,
    # a mission needs a leader and a follower (one robot alone builds nothing to measure), so
    # the CLI refuses one robot even among obstacles, which MissionConfig allows; the upper
    # bound is MissionConfig's (experiments.MAX_MEMBERS), named here so that --robots 1001 is
    # not told "1 only among obstacles"
    typer.Option("--robots", min=2, max=1000, help="Fleet size N (2-1000)."),
]

_NoiseDistance = Annotated[
    float,
    typer.Option(
        "--noise-distance",
        help="delta_d_ij: each observed relative position errs by up to this fraction of d_e, "
        "in any direction (a disc, Section 5.1, footnote 2).",
    ),
]

_NoiseTrajectory = Annotated[
    float,
    typer.Option(
        "--noise-trajectory",
        help="delta_d_i: each walk's distance errs uniformly in +- this fraction of d_e.",
    ),
]

_NoiseHeading = Annotated[
    float,
    typer.Option(
        "--noise-heading",
        help="delta_eta_i: each walk's heading errs uniformly in +- this fraction of theta_e "
        "(the paper: half of --noise-trajectory).",
    ),
]

_ThetaE = Annotated[
    float | None,
    typer.Option(
        "--theta-e",
        help="theta_e, radians, which --noise-heading is a fraction of (the paper does not "
        "define it; default: read as phi_e, 30 degrees).",
    ),
]

_Method = Annotated[
    str,
    typer.Option(
        "--method",
        help="Localization: lsq (least squares over every identified pair), robust (the same, "
        "a measurement far off the rest moving the map little) or chain (the paper's Eq. (10): "
        "breadth-first from the common frame robot).",
    ),
]

_Relocalize = Annotated[
    bool,
    typer.Option(
        "--relocalize/--no-relocalize",
        help="Among obstacles: observe and localize again before the translation and the "
        "refill (default) or plan them from dead reckoning.",
    ),
]


_Identification = Annotated[
    str,
    typer.Option(
        "--identification",
        help="Neighbour-check (as `fleetform localize`): auto, search, sound, consistent, paper "
        "or grow; given: the members' ids known (the paper's simulation: the common frame given).",
    ),
]


_SensingRange = Annotated[
    float | None,
    typer.Option(
        "--sensing-range",
        help="Each robot observes only those within this many metres (beyond the paper; "
        "default: every robot sees every other one, as in the paper).",
    ),
]


_ClosedLoop = Annotated[
    bool,
    typer.Option(
        "--closed-loop/--open-loop",
        help="After arriving, followers measure their parent again and correct (default, beyond "
        "the paper), or not (the paper's open loop).",
    ),
]


def register(app: typer.Typer) -> None:
    """Add ``montecarlo`` and ``obstacles`` to ``app``."""

    @app.command("montecarlo")
    def montecarlo(
        ctx: typer.Context,
        out: Annotated[Path, typer.Option("--out", "-o", help=OUT_HELP)],
        robots: _Robots = 10,
        runs: Annotated[
            int, typer.Option("--runs", help="Random initial distributions per study.")
        ] = 100,
        seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of the whole study.")] = 0,
        noise_distance: _NoiseDistance = 0.1,
        noise_trajectory: _NoiseTrajectory = 0.1,
        noise_heading: _NoiseHeading = 0.05,
        theta_e: _ThetaE = None,
        distance_draw: Annotated[
            str,
            typer.Option(
                "--distance-draw",
                help="delta_d_ij in its disc: magnitude (|error| uniform, default) or area.",
            ),
        ] = "magnitude",
        obstacles: Annotated[int, typer.Option("--obstacles", help="Static obstacles K.")] = 0,
        closed_loop: _ClosedLoop = True,
        method: _Method = "lsq",
        identification: _Identification = "auto",
        sensing_range: _SensingRange = None,
        relocalize: _Relocalize = True,
        strategy: Annotated[
            str,
            typer.Option(
                "--strategy",
                help=(
                    "Planner assignment strategy. Among obstacles (--obstacles K) it is one of "
                    "those tried: the safe plan with the widest clearance is walked, and runs.csv's "
                    "strategy column names it."
                ),
            ),
        ] = "auto",
        schedule: Annotated[
            str, typer.Option("--schedule", help="Planner schedule.")
        ] = "synchronized",
        workers: Annotated[int, typer.Option("--workers", help="Worker processes.")] = 1,
        paper: Annotated[
            bool,
            typer.Option(
                "--paper", help="Both paper settings, paper method and fleetform's, + table."
            ),
        ] = False,
    ) -> None:
        """Monte-Carlo study of the whole method on random fleets (paper Section 5.1, Figs. 15-16).

        Writes summary.json, runs.csv, errors.png and examples.png to OUT. With --paper: a
        folder of summary.json, runs.csv and errors.png per study, paper_table.md, paper.json,
        examples.png (fleetform's method) and examples-paper.png (the paper's).
        """
        import time

        from fleetform._io import check_out_dir

        if runs < 1:
            raise InputError(f"--runs: must be at least 1, got {runs}")
        if runs > 1_000_000:
            raise InputError(f"--runs: at most 1000000, got {runs}")
        if not 1 <= workers <= 256:
            raise InputError(f"--workers: must be within 1..256, got {workers}")
        if not 0 <= seed < 2**63:
            raise InputError(f"--seed: must be within 0..2**63-1, got {seed}")
        _check_noise(noise_distance, noise_trajectory, noise_heading, theta_e)
        if paper:
            _check_paper_options(ctx)
        if not relocalize and obstacles == 0:
            raise InputError(
                "--no-relocalize: only with --obstacles K (it changes how the robots go around "
                "obstacles)"
            )
        base = _config(
            robots=robots,
            obstacles=obstacles,
            noise_distance=noise_distance,
            noise_trajectory=noise_trajectory,
            noise_heading=noise_heading,
            theta_e=theta_e,
            distance_draw=distance_draw,
            closed_loop=closed_loop,
            method=method,
            identification=identification,
            relocalize=relocalize,
            strategy=strategy,
            schedule=schedule,
            sensing_range=sensing_range,
        )
        check_out_dir(out)
        started = time.perf_counter()
        if paper:
            table, failures = _paper_studies(out, base, runs, seed, workers)
            typer.echo(table, nl=False)
            for line in failures:
                typer.echo(line)
            typer.echo(f"({time.perf_counter() - started:.1f} s) -> {out}")
            return
        s, seconds = _one_study(out, base, runs, seed, workers)
        typer.echo(
            f"{counted(runs, 'run')} of {_fleet(base)} in {seconds:.1f} s (with the figures "
            f"{time.perf_counter() - started:.1f} s): success {100 * s['success_rate']:.1f} %, collision runs {s['collision_runs']}, "
            f"|r_d| p50/p95 {_pct(s['r_d_abs_p50'])}/{_pct(s['r_d_abs_p95'])}, "
            f"|r_phi| p50/p95 {_pct(s['r_phi_abs_p50'])}/{_pct(s['r_phi_abs_p95'])} -> {out}"
        )
        for line in failure_lines(list(s["failure_kinds"].items())):
            typer.echo(line)

    @app.command("obstacles")
    def obstacles_cmd(
        out: Annotated[Path, typer.Option("--out", "-o", help=OUT_HELP)],
        robots: _Robots = 8,
        obstacles: Annotated[int, typer.Option("--obstacles", help="Static obstacles K.")] = 7,
        seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of the mission.")] = 0,
        noise_distance: _NoiseDistance = 0.1,
        noise_trajectory: _NoiseTrajectory = 0.1,
        noise_heading: _NoiseHeading = 0.05,
        theta_e: _ThetaE = None,
        closed_loop: _ClosedLoop = True,
        method: _Method = "lsq",
        identification: _Identification = "auto",
        sensing_range: _SensingRange = None,
        relocalize: _Relocalize = True,
    ) -> None:
        """One mission among static obstacles, drawn as Fig. 17's six panels (Section 5.1.2).

        Writes obstacles.png and run.json to OUT.
        """
        import numpy as np

        from fleetform._io import atomic_dir, check_out_dir, write_json_atomic
        from fleetform.experiments import plot_obstacle_run, simulate_mission

        if obstacles < 1:
            raise InputError(f"--obstacles: must be at least 1, got {obstacles}")
        if not 0 <= seed < 2**63:
            raise InputError(f"--seed: must be within 0..2**63-1, got {seed}")
        _check_noise(noise_distance, noise_trajectory, noise_heading, theta_e)
        config = _config(
            robots=robots,
            obstacles=obstacles,
            noise_distance=noise_distance,
            noise_trajectory=noise_trajectory,
            noise_heading=noise_heading,
            theta_e=theta_e,
            closed_loop=closed_loop,
            method=method,
            identification=identification,
            relocalize=relocalize,
            sensing_range=sensing_range,
        )
        check_out_dir(out)
        result = simulate_mission(config, np.random.default_rng(seed))
        record = result.to_json(seed)
        md, mp = record["r_d_abs_max"] or 0.0, record["r_phi_abs_max"] or 0.0  # null: no follower
        with atomic_dir(out) as tmp:
            write_json_atomic(tmp / "run.json", record)
            title = f"{_fleet(config)}, seed {seed}\n{_examples_title(config, obstacles=False)}"
            plot_obstacle_run(result, title).savefig(tmp / "obstacles.png", dpi=110)
        head = f"{counted(robots, 'robot')}, {counted(obstacles, 'obstacle')}, seed {seed}"
        if result.failure:  # it ended early: no errors to show
            typer.echo(f"{head}: failed: {result.failure} -> {out}")
            raise typer.Exit(1)
        outcome = "success" if result.success else "failed"
        if not result.success:
            beyond = f": an error beyond {100 * config.success_threshold:.0f} %"
            outcome += ": a contact" if result.contact.collided else beyond
        typer.echo(
            f"{head}: {outcome}; direction {record['direction']}, "
            f"max |r_d| {100 * md:.1f} %, max |r_phi| {100 * mp:.1f} %, closest robot-obstacle "
            f"{result.contact.min_robot_obstacle:.2f} m -> {out}"
        )
        if not result.success:
            raise typer.Exit(1)
