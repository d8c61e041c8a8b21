"""``fleetform localize``: reports to positions in the common frame (and on to a plan)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, NamedTuple

import typer

from fleetform._cli import NOISE_COMPASS_DEG, NOISE_OF_D_E, check_noise, profile_file
from fleetform._text import counted, listed
from fleetform.errors import DisconnectedFleetError, InputError, SensingRangeError


def _given(*options: tuple[str, object]) -> list[str]:
    """The names of the options given on the command line (their value not None)."""
    return [name for name, value in options if value is not None]


def _rescans_named(exc: Exception, rescans_path: Path | None) -> str:
    """A rescan's message ("rescans[0] (robot 0): field ...") with its file first, as a report's."""
    text = str(exc)
    if rescans_path is None or not text.startswith("rescans"):
        return text
    from fleetform._io import input_name

    return f"{input_name(rescans_path)}: {text}"


def summary_lines(loc: Any, n_reports: int) -> list[str]:
    """Human summary of a Localization (one line per fact)."""
    n_pred = len(loc.one_sided)
    lines = [
        f"robots: {n_reports}, neighbour pairs: {len(loc.pairs)}, "
        f"one-sided identified: {n_pred}, unidentified: {len(loc.unidentified)}",
        f"identification: {loc.identification}, epsilon {loc.epsilon:g} m; "
        f"common frame: {loc.method}, fixed frame of robot {loc.common_frame_robot}",
    ]
    if loc.unidentified:
        shown = ", ".join(f"robot {i} neighbour {j}" for i, j in loc.unidentified[:10])
        more = " ..." if len(loc.unidentified) > 10 else ""
        lines.append(f"left unidentified: {shown}{more}")
    if loc.ambiguous:
        lines.append(
            f"ambiguous: {len(loc.ambiguous)} detection(s) fit two identifications and are left "
            "unidentified (not guessed)"
        )
        if not len(loc.pairs) and len(loc.ambiguous) >= 0.9 * len(loc.unidentified):
            # (a lattice of 400 robots: 2,964 of 2,964 ambiguous, and the same after 800
            # searches made again; the user was told only to search again)
            lines.append(
                "  nobody was identified: within the noise bounds every neighbourhood looks like "
                "others, as in a lattice or a crowd, and searching again from the same spot "
                'measures the same geometry (docs/localize.md, "Regular layouts and crowds")'
            )
    if loc.rescans_used or loc.rescans_unmatched:
        lines.append(
            f"searches made again: {loc.rescans_used} used"
            + (
                f", left out (could not be matched to the report): robots "
                f"{listed(loc.rescans_unmatched)}"
                if loc.rescans_unmatched
                else ""
            )
        )
    if loc.far_off:
        shown = "; ".join(
            f"robot {r} neighbour {j}, {m:.2f} m off (bound {b:.2f} m)"
            for r, j, m, b in loc.far_off[:5]
        )
        more = " ..." if len(loc.far_off) > 5 else ""
        lines.append(
            "far off the map, beyond twice their noise bound: "
            f"{counted(len(loc.far_off), 'measurement')}: {shown}{more}"
        )
    if loc.unexplained:
        lines.append(f"WARNING: {loc.unexplained_text()}")
    if loc.disagreements:
        lines.append(
            f"WARNING: the identification disagrees with its map in {loc.disagreements} place(s); "
            f"some identities are likely wrong, search again{loc.unseen_text()}"
        )
    if not loc.ready:
        lines.append(f"NOT READY: robots {listed(loc.must_search)} must search again")
    return lines


def _result_json(loc: Any) -> dict[str, Any]:
    return {
        "ready": loc.ready,
        "common_frame_robot": int(loc.common_frame_robot),
        "ids": [int(i) for i in loc.ids],
        "pairs": [[int(i), int(k)] for i, k in loc.pairs],
        "neighbor_ids": [list(v) for v in loc.neighbor_ids],
        "identified_by": [list(v) for v in loc.identified_by],
        "unidentified": [list(v) for v in loc.unidentified],
        "must_search": list(loc.must_search),
        "components": [list(c) for c in loc.components],
        "identification": loc.identification,
        "disagreements": loc.disagreements,
        "ambiguous": [list(v) for v in loc.ambiguous],
        "rescans_used": loc.rescans_used,
        "rescans_unmatched": list(loc.rescans_unmatched),
        "unseen": [[a, b, round(d, 4)] for a, b, d in loc.unseen],
        "unexplained": loc.unexplained,
        "far_off": [[r, j, round(m, 4), round(b, 4)] for r, j, m, b in loc.far_off],
    }


def register(app: typer.Typer) -> None:
    """Add ``localize`` to ``app``."""

    @app.command("localize")
    def localize_cmd(
        reports_path: Path | None = typer.Argument(
            None,
            metavar="REPORTS.json",
            help="The fleet's reports: a list of {id, count, neighbors} (- for standard input).",
        ),
        output: Path | None = typer.Option(
            None,
            "-o",
            "--output",
            help="Write POSITIONS.json (or, with --simulate, REPORTS.json); - for standard output.",
        ),
        plan_path: Path | None = typer.Option(
            None, "--plan", help="Also plan the pyramid from the positions; write PLAN.json here."
        ),
        rescans_path: Path | None = typer.Option(
            None,
            "--rescans",
            help="Reports of searches made again from the same spot (a list; ids may repeat).",
        ),
        simulate: int | None = typer.Option(
            None, "--simulate", min=1, help="Write reports of a random spaced fleet of N robots."
        ),
        # None: not given (refused without --simulate); the defaults apply below
        seed: int | None = typer.Option(
            None, "--seed", min=0, show_default=False, help="Seed for --simulate (default 0)."
        ),
        noise: float | None = typer.Option(
            None,
            "--noise",
            show_default=False,
            help=(
                "--simulate: position error disc radius as a fraction of d_e (default the "
                "profile's position_noise, 0.1 without one); --search-again holds the fleet to "
                "it, localize REPORTS.json to the profile's."
            ),
        ),
        orientation_noise: float | None = typer.Option(
            None,
            "--orientation-noise",
            show_default=False,
            help="--simulate: compass error, +- degrees (default the profile's, 1 without one).",
        ),
        truth: Path | None = typer.Option(
            None, "--truth", help="--simulate: also write the true positions here (JSON)."
        ),
        with_ids: bool = typer.Option(
            False,
            "--with-ids",
            help="--simulate: each report also names the robots it saw (neighbor_ids, for "
            "--identification given: robots that tell each other apart).",
        ),
        search_again: bool = typer.Option(
            False,
            "--search-again",
            help="--simulate: localize the fleet, searching again as a fleet does (from the same "
            "spot, or stepping aside) while robots must; -o then writes POSITIONS.json.",
        ),
        # None: not given (refused with --simulate N alone, which localizes nothing)
        epsilon: float | None = typer.Option(
            None, "--epsilon", help="Eq. (9) threshold, metres (default 0.6 = 0.3 d_e)."
        ),
        method: str | None = typer.Option(
            None,
            "--method",
            show_default=False,
            help="Common frame: lsq (default), robust (a measurement far off the rest moves "
            "the map little; the NAO mission's) or chain (the paper's).",
        ),
        identification: str | None = typer.Option(
            None,
            "--identification",
            show_default=False,
            help="Neighbour-check: auto (default), search, sound, consistent, paper, grow "
            "(experimental) or given (the reports' neighbor_ids: robots that tell each other "
            "apart).",
        ),
        sensing_range: float | None = typer.Option(
            None,
            "--sensing-range",
            help="Metres; neighbours beyond it are rejected (default the profile's, 3.625 "
            "without one; --simulate scales it with --spacing: the profile's range x spacing / "
            "its spacing, 3.625 x spacing / 2.0 without one).",
        ),
        spacing: float | None = typer.Option(
            None,
            "--spacing",
            help="d_e in metres (POSITIONS.json; --simulate spaces its fleet, noise and range "
            "with it; default the profile's, 2.0 without one).",
        ),
        angle: float | None = typer.Option(
            None, "--angle", help="phi_e in degrees (POSITIONS.json; default 30)."
        ),
        radius: float | None = typer.Option(
            None, "--radius", help="Disc radius, metres (POSITIONS.json; default 0.2)."
        ),
        profile: str | None = typer.Option(
            None,
            "--profile",
            help="Fleet profile (nao, paper-sim or a file): epsilon, range, noise bounds, d_e.",
        ),
        as_json: bool = typer.Option(False, "--json", help="Print the result as JSON."),
    ) -> None:
        """Identify who is who from the reports and put every robot in the common frame."""
        from fleetform._io import check_not_an_input, check_one_from_stdin

        inputs = (reports_path, rescans_path, profile_file(profile))
        check_one_from_stdin(
            ("REPORTS.json", reports_path),
            ("--rescans", rescans_path),
            ("--profile", profile_file(profile)),
        )
        for option, path in (("-o", output), ("--plan", plan_path), ("--truth", truth)):
            check_not_an_input(option, path, *inputs)
        settings = _settings(
            profile, spacing, angle, radius, epsilon, sensing_range, simulate is not None
        )
        if simulate is None:
            given = _given(
                ("--seed", seed),
                ("--noise", noise),
                ("--orientation-noise", orientation_noise),
                ("--truth", truth),
                ("--with-ids", with_ids or None),
                ("--search-again", search_again or None),
            )
            if given:
                raise InputError(f"{', '.join(given)}: only with --simulate N")
            if reports_path is None:
                raise InputError("give REPORTS.json, or --simulate N")
            _localize_reports(
                settings,
                reports_path,
                rescans_path,
                method=method or "lsq",
                identification=identification or "auto",
                output=output,
                plan_path=plan_path,
                as_json=as_json,
            )
            return
        if simulate > 100_000:
            raise InputError(f"--simulate {simulate}: at most 100,000 robots")
        if reports_path is not None or plan_path is not None or rescans_path is not None:
            raise InputError(
                "--simulate makes its own reports: give no REPORTS.json, no --plan, no --rescans"
            )
        if noise is None:  # the profile's bound, as a fraction of its own d_e (--spacing scales it)
            noise = settings.noise.position_noise / settings.base_spacing
        if orientation_noise is None:
            orientation_noise = 1.0 if profile is None else settings.noise.orientation_noise_deg
        fleet = _SimulatedFleet(simulate, 0 if seed is None else seed, noise, orientation_noise)
        check_noise("--noise", fleet.noise, NOISE_OF_D_E, "a fraction of d_e")
        check_noise("--orientation-noise", fleet.orientation_noise, NOISE_COMPASS_DEG, "degrees")
        if not search_again:
            localizing = _given(
                ("--identification", identification),
                ("--method", method),
                ("--epsilon", epsilon),
                ("--angle", angle),
                ("--radius", radius),
            )
            if localizing:
                # (they were ignored: --simulate N alone writes reports and localizes nothing)
                raise InputError(
                    f"{', '.join(localizing)}: --simulate N alone only writes reports; localize "
                    "them (localize REPORTS.json ...), or add --search-again"
                )
            _simulate(settings, fleet, output, truth, as_json, with_ids=with_ids)
        elif with_ids:
            raise InputError(
                "--with-ids: not with --search-again, whose identification is auto (it reads no "
                "ids); write the reports with --simulate N --with-ids -o REPORTS.json and localize "
                "them with --identification given"
            )
        elif identification not in (None, "auto"):
            raise InputError("--search-again: the identification is auto")
        else:
            _search_again(settings, fleet, method or "lsq", output, truth, as_json)


#: Reports whose neighbours are a median this many d_e away (low, high) are at the profile's
#: scale: the built-in profiles' random fleets give 1.25-1.3 d_e.
_AT_SCALE = (0.7, 1.8)


class _Settings(NamedTuple):
    """What ``localize`` and its outputs need, from the options and the profile."""

    spacing: float
    angle: float
    radius: float
    epsilon: float
    sensing_range: float
    noise: Any  # fleetform.localize.NoiseBounds
    profile: str | None = None  # --profile as given (None: paper-sim's numbers)
    range_given: bool = False
    base_spacing: float = 2.0  # the profile's own d_e (paper-sim's without one)
    max_speed: float = 0.1  # --plan's, m/s: the profile's (paper-sim's without one)

    @property
    def source(self) -> str:
        """Whose the range and the noise bounds are, for messages."""
        return (
            "paper-sim's (no --profile given)"
            if self.profile is None
            else f"--profile {self.profile}'s"
        )

    def scale_hint(self, median_m: float | None = None) -> str:
        """Whose the range and the noise bounds are and how to give others, for a message about
        either: robots at another scale than the profile's hit both, and the library's message,
        which knows no profile, did not say what sets them. ``median_m``, the reports' median
        neighbour distance, when known: reports at a NAO fleet's scale given no profile (a
        mission's own) are told to give ``--profile nao``."""
        from fleetform.profile import get_profile

        nao = get_profile("nao").spacing
        if (
            median_m is not None
            and not self.range_given
            and self.profile is None
            and _AT_SCALE[0] <= median_m / nao <= _AT_SCALE[1]
        ):
            return (
                f"the reports' neighbours are a median {median_m:.2f} m away, a NAO fleet's "
                f"scale (d_e {nao:g} m), and the sensing range {self.sensing_range:g} m and "
                "the noise bounds are paper-sim's (no --profile given, d_e 2 m): give "
                "--profile nao (a mission's reports), or a --profile FILE of the robots' own"
            )
        bounds = (
            f"the noise bounds ({self.noise.position_noise:g} m, "
            f"+-{self.noise.orientation_noise_deg:g} deg)"
        )
        whose = (
            f"the sensing range {self.sensing_range:g} m is --sensing-range's, {bounds} are "
            f"{self.source}"
            if self.range_given
            else f"the sensing range {self.sensing_range:g} m and {bounds} are {self.source}"
        )
        return (
            f"{whose}: robots at another scale need their own, set by --profile FILE, e.g. "
            '{"base": "paper-sim", "spacing": 5, "sensing_range": 9.0625, "position_noise": 0.5}'
        )


def _settings(
    profile: str | None,
    spacing: float | None,
    angle: float | None,
    radius: float | None,
    epsilon: float | None,
    sensing_range: float | None,
    simulate: bool = False,
) -> _Settings:
    """The options, else the profile's values, else the planner's defaults; checked. With
    ``simulate`` (the fleet made at ``spacing``), the range not given is scaled with it."""
    from fleetform.localize import DEFAULT_EPSILON, DEFAULT_NOISE, DEFAULT_SENSING_RANGE
    from fleetform.plan import PyramidSpec
    from fleetform.profile import load_profile

    prof = load_profile(profile) if profile is not None else None
    base_range = DEFAULT_SENSING_RANGE if prof is None else prof.sensing_range
    spacing = spacing if spacing is not None else (2.0 if prof is None else prof.spacing)
    angle = angle if angle is not None else (30.0 if prof is None else prof.angle_deg)
    radius = radius if radius is not None else (0.2 if prof is None else prof.radius)
    if epsilon is None:
        epsilon = DEFAULT_EPSILON if prof is None else prof.epsilon
    rng_range = base_range if sensing_range is None else sensing_range
    base_spacing = 2.0 if prof is None else prof.spacing
    if sensing_range is None and simulate and spacing != base_spacing:
        # --simulate spaces its fleet and its noise with --spacing: the range goes with them, as
        # the profile's goes with its d_e (paper-sim: 3.625 m at 2.0 m). Unscaled, nobody saw
        # anybody at --spacing 5, and every report was empty.
        rng_range = base_range * spacing / base_spacing
    if not (math.isfinite(rng_range) and rng_range > 0):
        raise InputError(f"--sensing-range: must be a positive number, got {rng_range}")
    PyramidSpec(spacing=spacing, angle_deg=angle)  # the same checks as `fleetform plan`
    if not (math.isfinite(radius) and radius >= 0):
        raise InputError(f"--radius: must be a non-negative number of metres, got {radius}")
    noise = DEFAULT_NOISE if prof is None else prof.noise_bounds()
    return _Settings(
        spacing,
        angle,
        radius,
        epsilon,
        rng_range,
        noise,
        profile,
        sensing_range is not None,
        base_spacing,
        load_profile("paper-sim").max_speed if prof is None else prof.max_speed,
    )


def _simulate(
    settings: _Settings,
    fleet: _SimulatedFleet,
    output: Path | None,
    truth: Path | None,
    as_json: bool,
    *,
    with_ids: bool = False,
) -> None:
    """``--simulate``: reports of a random spaced fleet (``simulate_reports``), and the truth;
    ``with_ids``: each report names the robots it saw (``--with-ids``)."""
    from fleetform._io import check_one_on_stdout, check_outputs, is_stdout, write_json_atomic
    from fleetform.localize import reports_to_json, simulate_reports

    # standard output holds one document: the reports (without -o), or the one '-' names
    if is_stdout(truth) and output is None:
        raise InputError("--truth -: the reports go to standard output without -o; give -o FILE")
    quiet = check_one_on_stdout(o=output, truth=truth, json=as_json)
    check_outputs(output, truth)
    spacing = settings.spacing
    robots, seed, noise, orientation_noise = fleet
    p_world = fleet.positions(spacing)
    reps = simulate_reports(
        p_world,
        sensing_range=settings.sensing_range,
        position_noise=noise * spacing,
        orientation_noise_deg=orientation_noise,
        rng=seed + 1,
        with_ids=with_ids,
    )
    doc = reports_to_json(reps)
    if output is not None:
        write_json_atomic(output, doc)
    if truth is not None:
        write_json_atomic(
            truth, {"positions": [[float(x), float(y)] for x, y in p_world], "seed": seed}
        )
    if as_json or output is None:
        typer.echo(json.dumps(doc))
        return
    what = (
        f"reports of {robots} robots (seed {seed}, noise disc {noise * spacing:g} m, compass "
        f"+-{orientation_noise:g} deg)" + (", each naming the robots it saw" if with_ids else "")
    )
    if not is_stdout(output):
        typer.echo(f"wrote {output}: {what}", err=quiet)
    else:  # the summary a person reads, as the stages after it print theirs, on stderr
        typer.echo(f"wrote {what} to standard output", err=True)
    if truth is not None and not is_stdout(truth):
        typer.echo(f"wrote {truth}: the true positions", err=quiet)


class _SimulatedFleet(NamedTuple):
    """``--simulate``'s fleet: its size, seed and noise (a fraction of d_e; degrees)."""

    robots: int
    seed: int
    noise: float
    orientation_noise: float

    def positions(self, spacing: float) -> Any:
        from fleetform.localize import random_fleet

        return random_fleet(
            self.robots, min_separation=0.75 * spacing, max_nearest=1.5 * spacing, rng=self.seed
        )


def _search_again(
    settings: _Settings,
    fleet: _SimulatedFleet,
    method: str,
    output: Path | None,
    truth: Path | None,
    as_json: bool,
) -> None:
    """``--simulate N --search-again``: the fleet localized as it would localize itself, searching
    again while robots must (``simulate_searches``); POSITIONS.json, the truth, the summary."""
    from fleetform._io import check_one_on_stdout, check_outputs, is_stdout, write_json_atomic
    from fleetform.localize import NoiseBounds, eq9_bound, simulate_searches

    quiet = check_one_on_stdout(o=output, truth=truth, json=as_json)
    check_outputs(output, truth)
    spacing = settings.spacing
    # The fleet is held to the bounds it is simulated with (the profile's bounds were narrower
    # than --noise 0.2, and the sound identification then named wrong robots), and Eq. (9)'s
    # threshold widened to keep its true pairs.
    bounds = NoiseBounds(
        position_noise=fleet.noise * spacing,
        orientation_noise_deg=fleet.orientation_noise,
        sharp_range=settings.noise.sharp_range,
    )
    reach = settings.sensing_range * 1.1
    epsilon = max(
        settings.epsilon, eq9_bound(bounds.position_noise, bounds.orientation_noise_deg, reach)
    )
    found = simulate_searches(
        fleet.positions(spacing),
        position_noise=bounds.position_noise,
        orientation_noise_deg=bounds.orientation_noise_deg,
        sensing_range=settings.sensing_range,
        epsilon=epsilon,
        method=method,
        rng=fleet.seed + 1,  # the first search is --simulate's reports
        noise=bounds,
    )
    loc = found.localization
    positions_doc = _positions(loc, settings) if output is not None or loc.ready else None
    if output is not None and positions_doc is not None:
        write_json_atomic(output, positions_doc)
    if truth is not None:
        where = [[float(x), float(y)] for x, y in found.positions]
        write_json_atomic(truth, {"positions": where, "seed": fleet.seed})
    searched = {"rescans": found.rescans, "steps_aside": len(found.steps)}
    if as_json:
        out = _result_json(loc) | searched
        if positions_doc is not None:
            out["positions"] = positions_doc["positions"]
        typer.echo(json.dumps(out))
        return
    lines = [
        f"searched again: {found.rescans} search(es) from the same spot by robots that had to, "
        f"{len(found.steps)} robot(s) stepped aside"
        + (", then the whole fleet searched again" if found.steps else "")
    ]
    if loc.rescans_used + len(loc.rescans_unmatched) > found.rescans:
        # a large fleet keeps the searches of the robots that stayed as searches from the same
        # spot; a robot that saw one step cannot match its own earlier search
        lines.append(
            "  the searches made before a step by robots that stayed count as searches from the "
            "same spot; those of robots that saw a robot step no longer match and are left out"
        )
    lines += summary_lines(loc, fleet.robots)
    lines += [f"wrote {p}" for p in (output, truth) if p is not None and not is_stdout(p)]
    for line in lines:
        typer.echo(line, err=quiet)


def _localize_reports(
    settings: _Settings,
    reports_path: Path,
    rescans_path: Path | None,
    *,
    method: str,
    identification: str,
    output: Path | None,
    plan_path: Path | None,
    as_json: bool,
) -> None:
    """The reports (and rescans) to ``localize``; POSITIONS.json, PLAN.json, the summary."""
    from fleetform._io import (
        check_one_from_stdin,
        check_one_on_stdout,
        check_outputs,
        input_name,
        is_stdout,
        read_json,
        write_json_atomic,
    )
    from fleetform.localize import localize, parse_reports

    check_one_from_stdin(("REPORTS.json", reports_path), ("--rescans", rescans_path))
    quiet = check_one_on_stdout(o=output, plan=plan_path, json=as_json)
    check_outputs(output, plan_path)
    docs = read_json(reports_path)
    again: list[Any] = []
    if rescans_path is not None:
        raw = read_json(rescans_path)
        if not isinstance(raw, list):
            raise InputError(
                f"{rescans_path}: expected a JSON list of reports, got {type(raw).__name__}"
            )
        again = raw
    # (the reports' messages name the report and field, "reports[1] (robot 0): ...": and
    # first the file, as plan's do)
    source = input_name(reports_path)
    try:
        reps = parse_reports(
            docs, sensing_range=settings.sensing_range, position_noise=settings.noise.position_noise
        )
    except SensingRangeError as exc:
        raise SensingRangeError(f"{source}: {exc}; {settings.scale_hint()}") from None
    except InputError as exc:
        raise InputError(f"{source}: {exc}") from None
    try:
        loc = localize(
            reps,
            rescans=again,
            epsilon=settings.epsilon,
            method=method,
            identification=identification,
            sensing_range=settings.sensing_range,
            noise=settings.noise,
        )
    except SensingRangeError as exc:
        raise SensingRangeError(
            f"{_rescans_named(exc, rescans_path)}; {settings.scale_hint()}"
        ) from None
    except InputError as exc:
        raise InputError(_rescans_named(exc, rescans_path)) from None
    # Wrong bounds for the fleet's scale leave identifications unexplained or in disagreement;
    # so do robots that sent no report (the warnings say so). The hint is for the first only:
    # neighbours a median 0.7-1.8 d_e away are at the profile's scale (about 1.25-1.3 d_e in
    # either built-in profile's fleets), and sending those users to another profile misled them.
    import numpy as np

    seen = [r.neighbors for r in reps if len(r.neighbors)]
    median_m = float(np.median(np.hypot(*np.vstack(seen).T))) if seen else settings.spacing
    out_of_bounds = bool(loc.unexplained or loc.disagreements) and not (
        _AT_SCALE[0] <= median_m / settings.spacing <= _AT_SCALE[1]
    )
    positions_doc = None
    if output is not None or plan_path is not None or (as_json and loc.ready):
        try:
            positions_doc = _positions(loc, settings)
        except DisconnectedFleetError as exc:
            if not out_of_bounds:
                raise
            raise DisconnectedFleetError(
                f"{exc}; {settings.scale_hint(median_m)}", exc.components, exc.must_search
            ) from None
    plan = None
    if plan_path is not None:
        from fleetform._cli.plan import unsafe_warning, with_ids
        from fleetform.plan import plan_formation, plan_to_json

        # unsafe: reported below; no guarantee: the plan's check decides
        plan = plan_formation(
            loc.positions,
            spacing=settings.spacing,
            angle_deg=settings.angle,
            radius=settings.radius,
            max_speed=settings.max_speed,  # (as `fleetform plan --profile` plans)
            warn=False,
            ids=loc.ids,
        )
        plan_doc = with_ids(plan_to_json(plan), plan, loc.ids)
    if output is not None and positions_doc is not None:
        write_json_atomic(output, positions_doc)
    if plan_path is not None:
        write_json_atomic(plan_path, plan_doc)
    if as_json:
        out = _result_json(loc)
        if positions_doc is not None:
            out["positions"] = positions_doc["positions"]
        typer.echo(json.dumps(out))
    else:
        # With -o -, standard output holds POSITIONS.json alone and the summary goes to stderr.
        lines = summary_lines(loc, len(reps))
        if out_of_bounds:
            lines.append(f"note: {settings.scale_hint(median_m)}")
        for line in lines:
            typer.echo(line, err=quiet)
        for path in (output, plan_path):
            if path is not None and not is_stdout(path):
                typer.echo(f"wrote {path}", err=quiet)
    if plan is not None and not plan.stats.safe:
        typer.echo(unsafe_warning(plan, loc.ids), err=True)
        raise typer.Exit(1)  # written all the same, as `fleetform plan` does: not to be walked


def _positions(loc: Any, settings: _Settings) -> dict[str, Any]:
    """POSITIONS.json of a ready localization, its robots at least two radii apart. Raises
    DisconnectedFleetError (not ready) or InputError (too close): exit 2, nothing written."""
    from fleetform.geometry import check_separation
    from fleetform.localize import positions_to_json

    doc: dict[str, Any] = positions_to_json(
        loc, spacing=settings.spacing, angle_deg=settings.angle, radius=settings.radius
    )
    check_separation(
        loc.positions, 2 * settings.radius, [f"robot {int(i)} (localized)" for i in loc.ids]
    )
    return doc
