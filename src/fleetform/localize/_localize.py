"""From the fleet's reports to one common frame (Section 4.1): who is who, and where everyone is."""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from fleetform._arrays import unique_ints
from fleetform._fields import is_real, plan_option_fault
from fleetform._text import listed
from fleetform.errors import DisconnectedFleetError, InputError
from fleetform.geometry import as_points, segment_point_distance
from fleetform.localize._check import consistent_check, edges_from, eq9_candidates, paper_pairs
from fleetform.localize._feasible import DEFAULT_NOISE, ExtraScans, NoiseBounds, possible
from fleetform.localize._frame import (
    chain_positions,
    lsq_positions_pieces,
    robust_positions_pieces,
)
from fleetform.localize._grow import grow_pairs
from fleetform.localize._report import (
    DEFAULT_SENSING_RANGE,
    Report,
    check_sensing_range,
    neighbour_fault,
    parse_reports,
)
from fleetform.localize._search import map_residual, search_maps
from fleetform.localize._sound import sound_pairs

__all__ = [
    "DEFAULT_EPSILON",
    "IDENTIFICATIONS",
    "METHODS",
    "Localization",
    "eq9_bound",
    "localize",
    "positions_to_json",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


def eq9_bound(position_noise: float, orientation_noise_deg: float, reach: float) -> float:
    """Metres a true pair's Eq. (9) error ``|X_ik + X_ki|`` may reach: the two opposite
    measurements each err by at most ``position_noise``, and a compass error of theta turns a
    vector of length ``reach`` by at most ``2 reach sin(theta / 2)``. Metres >= 0, degrees in
    [0, 180] (a bound beyond half a turn is one within it the other way round)."""
    for name, value, top in (
        ("position_noise", position_noise, math.inf),
        ("orientation_noise_deg", orientation_noise_deg, 180.0),
        ("reach", reach, math.inf),
    ):
        if not (is_real(value) and math.isfinite(value) and 0 <= value <= top):
            span = "in [0, 180] degrees" if top == 180.0 else "a finite number >= 0"
            raise InputError(f"eq9_bound: {name} must be {span}, got {value!r}")
    rot = 2.0 * reach * math.sin(math.radians(orientation_noise_deg) / 2.0)
    return 2.0 * (position_noise + rot)


#: Eq. (9) threshold, metres, for the planner's scale (d_e = 2.0 m) and the paper's noise:
#: ``eq9_bound(0.2, 1.0, 3.625)`` = 0.4 m from the position errors (2 x 0.1 d_e) plus 0.13 m from
#: +-1 degree compass errors at the full sensing range, 0.53 m; 0.6 m keeps every true pair.
DEFAULT_EPSILON = 0.6
METHODS = ("lsq", "chain", "robust")
IDENTIFICATIONS = ("auto", "search", "sound", "grow", "consistent", "paper", "given")

#: How a detection was identified (``Localization.identified_by``).
BY_PAIR = "neighbor-check"
BY_PREDICTION = "predicted"
NOT_IDENTIFIED = "none"
# Map check: pairs left out one by one before the rest that do not fit go at once.
_MAX_SINGLE_DROPS = 50
# ... and at most this work / N such single drops in all (each a least-squares solve over N robots),
# so that the map check stays linear in N: all 4 x 50 up to 1,000 robots, 20 for 10,000.
_REFINE_WORK = 200_000
_MAX_SINGLE_MISFITS = 10
# Method "robust": the smallest bound a misfit is counted in, metres (bounds of 0 would divide).
_ROBUST_MIN_BOUND_M = 1e-3
# ``Localization.far_off``: misfits beyond this many bounds (clean fleets' maps reach about 1.4).
_FAR_OFF_BOUNDS = 2.0
# Swap search: rounds, and worst-fitting pairs looked at per round.
_MAX_SWAP_ROUNDS = 40
_MAX_SWAP_PAIRS = 30
# Swap trials in all (each a least-squares solve over N robots): this work / N.
_SWAP_WORK = 100_000
_AMBIGUITY_WORK = 5_000
# Swaps of two bridges tried in all (work / N); beyond, their pairs are left unidentified.
_BRIDGE_WORK = 500_000
# Map search (``_search.search_maps``): placements tried, and the largest fleet "auto" searches.
_SEARCH_BUDGET = 3_000
_SEARCH_MAX_ROBOTS = 40
# ``auto``'s fallbacks (the paper's result, "consistent") are held to the noise model up to this
# fleet size (one linear programme: ~0.1 s at 40 robots); beyond, by the map check alone.
_FALLBACK_CHECK_MAX_ROBOTS = 200
_SEARCH_MAX_SOLUTIONS = 64
# Robots hidden from each other are let explain an unseen pair only when the map search shows the
# identification unique; it lists those with up to this many one-sided detections.
_HIDDEN_MAX_FAULTS = 3
# Identifications found by the search that are checked against the noise model (linear programmes,
# ~0.1-1 s each for 15 robots); beyond, the looser epsilon rule alone.
_MAX_FEASIBILITY_CHECKS = 16
# Processes the sound identification may use (fork, Linux; one inside a worker process).
_SOUND_WORKERS = min(2, os.cpu_count() or 1)
# Robot ids an error message lists (the exception carries them all): per list (``listed``'s 40),
# per piece of the pair graph, and pieces.
_LISTED_IN_PIECE = 10
_LISTED_PIECES = 20


@dataclass(frozen=True, slots=True)
class Localization:
    """The result of ``localize``: identities of the detections and the common frame.

    Attributes
    ----------
    ids : (N,) int array
        Robot ids in increasing order; rows of ``positions`` follow it.
    common_frame_robot : int
        Id of the robot whose fixed frame is the common frame (most identified neighbours, ties to
        the lowest id; Section 4.1.3); it sits at the origin.
    neighbor_ids : tuple of tuples of int
        For each robot (``ids`` order), for each neighbour in its report's order, the id of the
        robot that neighbour is, or -1 if unidentified.
    identified_by : tuple of tuples of str
        Same layout: ``"neighbor-check"`` (a two-sided neighbour pair, Eq. 9), ``"predicted"`` (seen
        from one side only, identified afterwards as the only robot near its predicted position) or
        ``"none"``.
    pairs : (P, 2) int array
        Identified neighbour pairs as robot ids ``(i, k)``, ``i < k``, sorted.
    unidentified : tuple of (robot id, neighbour index)
        Detections left unidentified (ambiguous or matching no robot); never guessed.
    must_search : tuple of int
        Robots that must search for neighbours again (the paper's step (2)): those without any
        identified neighbour, those outside the common frame robot's piece of the pair graph, and
        (beyond the paper) those with an ``ambiguous`` detection: a search made again from the same
        spot, passed back as ``localize(..., rescans=...)``, measures the neighbours once more
        with fresh noise, which rules the wrong identification out.
    components : tuple of tuples of int
        Robot ids of each connected piece of the pair graph, largest first.
    method, identification : str
        The common-frame method (``"lsq"``, ``"chain"`` or ``"robust"``) and neighbour-check
        used.
    epsilon : float
        Eq. (9) threshold used, metres.
    disagreements : int
        How far the identification is from agreeing with its own least-squares map: pairs that do
        not fit within epsilon plus robots the map puts in each other's sight that did not see each
        other. 0 normally; more means some identities are likely wrong (the searches could not make
        the map agree): the fleet is then not ``ready`` and the robots involved must search again.
    ambiguous : tuple of (robot id, neighbour index)
        Detections left unidentified because the reports fit two identifications that differ
        about them (a subset of ``unidentified``).
    rescans_used : int
        Searches made again (``rescans``) whose detections were matched to the robot's report.
    rescans_unmatched : tuple of int
        Robot ids of rescans left out: their detections could not be matched one to one, each
        within epsilon, with the robot's report (a neighbour missed, or two too close to tell).
    unseen : tuple of (robot id, robot id, metres)
        Part of ``disagreements``: robot pairs the map puts within the sensing range of each
        other (less epsilon) that did not see each other, with their distance in the map, the
        nearest first. When they are all the disagreement, the reports were likely made with a
        shorter sensing range than the one localization was given.
    unexplained : bool
        True when ``auto`` (or ``search``) had to fall back to the paper's or the
        ``"consistent"`` identification (the map search found none) and the noise bounds cannot
        explain that one at all (``_feasible.possible``: a proof): some identities are wrong.
        The usual cause is a robot that was seen but sent no report, or something two or more
        robots took for a robot; noise beyond the bounds is another. The fleet is not ``ready``
        and every robot must search again. Checked up to 200 robots, and only with bounds of a
        sharp range (``noise.sharp_range``: simulated noise, every error within its bound): a
        camera's errors pass the ``nao`` profile's bounds at times, and the fallback is there
        for those.
    far_off : tuple of (robot id, neighbour index, metres, metres)
        Identified detections (neighbour index: in the robot's own report) whose measurement the
        map (the method's) leaves more than twice its bound off: the misfit and the bound, the
        worst (misfit over bound) first; empty without ``noise``. The bound is one
        measurement's (position_noise plus the compass's turn of the measured vector). A map
        leaves measurements within the noise model up to about 1.4 bounds off (the largest of 40
        clean fleets of 6-50 robots, ``lsq`` and ``robust`` alike): beyond twice, the
        measurement is not what the noise model says; with a camera, most often a box that took
        in a second robot's orange. The robust method leaves such a measurement off, where least
        squares spreads its error over its neighbours (and may then list none). Empty with
        method ``"chain"``: a chain places each robot by one measurement and piles the errors
        up along it, so its misfits say nothing about a measurement.
    """

    ids: IntArray
    common_frame_robot: int
    neighbor_ids: tuple[tuple[int, ...], ...]
    identified_by: tuple[tuple[str, ...], ...]
    pairs: IntArray
    unidentified: tuple[tuple[int, int], ...]
    must_search: tuple[int, ...]
    components: tuple[tuple[int, ...], ...]
    method: str
    identification: str
    epsilon: float
    disagreements: int
    ambiguous: tuple[tuple[int, int], ...]
    _positions: FloatArray = field(repr=False)
    rescans_used: int = 0
    rescans_unmatched: tuple[int, ...] = ()
    unseen: tuple[tuple[int, int, float], ...] = ()
    unexplained: bool = False
    far_off: tuple[tuple[int, int, float, float], ...] = ()

    @property
    def ready(self) -> bool:
        """True when every robot has an identified neighbour, the pair graph is in one piece,
        the identification agrees with its map (``disagreements == 0``) and the noise bounds
        can explain it (not ``unexplained``)."""
        return (
            not self.must_search
            and len(self.components) == 1
            and self.disagreements == 0
            and not self.unexplained
        )

    def unseen_text(self, near_m: float | None = None) -> str:
        """``unseen`` for a message: "" when empty, else the nearest such pair, how many there
        are, and, when they are all the disagreement, the likely cause: robots closer than
        ``near_m`` (metres: where the cameras stop recognising a robot, when known; then a robot
        standing between them is named too), or a shorter sensing range."""
        if not self.unseen:
            return ""
        a, b, d = self.unseen[0]
        more = len(self.unseen) - 1
        text = (
            f"; the map puts robots {a} and {b} {d:.2f} m apart, within the sensing range, and "
            "neither saw the other" + (f" (so do {more} more pair(s))" if more else "")
        )
        between = self._between(a, b) if near_m is not None else None  # cameras: bodies hide
        if near_m is not None and d < near_m:
            text += (
                f": closer than a camera recognises a robot ({near_m:g} m), they cannot see "
                "each other"
            )
        elif between is not None:
            text += (
                f": robot {between} stands between them and may hide one from the other, and "
                "the map search could not show that no other identification explains it"
            )
        elif near_m is None and len(self.unseen) == self.disagreements:
            text += ": were the reports made with a shorter sensing range than this one?"
        return text

    def _between(self, a: int, b: int, reach: float = 0.3) -> int | None:
        """A robot of the map within ``reach`` metres of the segment from robot a to robot b
        (strictly between them), or None."""
        ids = self.ids.tolist()
        if a not in ids or b not in ids:
            return None
        pos = self._positions
        pa, pb = pos[ids.index(a)], pos[ids.index(b)]
        d, u = segment_point_distance(pa, pb, pos)  # (NaN for robots off the map: never near)
        near = (u > 0.0) & (u < 1.0) & (d <= reach)
        return next(
            (int(r) for r, hit in zip(ids, near, strict=True) if hit and r not in (a, b)), None
        )

    def unexplained_text(self) -> str:
        """``unexplained`` for a message: "" when False, else what it means and its likely
        cause."""
        if not self.unexplained:
            return ""
        return (
            f"the identification ({self.identification}, the map search found none) is one the "
            "noise bounds cannot explain, some identities are wrong: was a robot seen that sent "
            "no report, or something taken for a robot by two or more?"
        )

    @property
    def positions(self) -> FloatArray:
        """(N, 2) array, metres, common frame; rows in ``ids`` order.

        Raises
        ------
        fleetform.errors.DisconnectedFleetError
            If the fleet is not ready; it names the pieces and who must search again.
        """
        text = self.not_ready_text()
        if text:
            raise DisconnectedFleetError(
                text,
                components=[list(c) for c in self.components],
                must_search=list(self.must_search),
            )
        return self._positions.copy()

    def not_ready_text(self, then: str | None = None) -> str:
        """Why ``positions`` is refused, as its DisconnectedFleetError says it, ending with who
        must search again, or with ``then`` instead (a mission with no search left says what
        became of them); "" when the positions are there to take."""
        then = then or f"robots {listed(self.must_search)} must search again"
        if self.disagreements and len(self.components) == 1:
            return (
                f"the identification disagrees with its map in {self.disagreements} place(s), "
                f"some identities are likely wrong: {then}{self.unseen_text()}"
            )
        if self.unexplained:
            return f"{self.unexplained_text()} {then}"
        if not self.ready and self.ambiguous:
            # (a symmetric layout: every detection ambiguous leaves every robot without an
            # identified neighbour, which said "not connected" rather than why)
            pieces = (
                f", the fleet in {len(self.components)} pieces" if len(self.components) > 1 else ""
            )
            return (
                f"{len(self.ambiguous)} detection(s) fit two identifications and are left "
                f"unidentified{pieces}: {then}"
            )
        if not self.ready:
            shown = self.components[:_LISTED_PIECES]
            pieces = "; ".join("{" + listed(c, _LISTED_IN_PIECE) + "}" for c in shown)
            if len(self.components) > len(shown):
                pieces += f"; ... ({len(self.components) - len(shown)} more)"
            lonely = [c[0] for c in self.components if len(c) == 1]
            what = f"robot(s) {listed(lonely)} have no identified neighbour; " if lonely else ""
            return (
                f"the fleet is not connected: {what}pair graph in {len(self.components)} pieces "
                f"{pieces}; {then}"
            )
        return ""

    def partial_positions(self) -> FloatArray:
        """(N, 2) positions of the common frame robot's piece, NaN for everyone else, metres."""
        return self._positions.copy()

    @property
    def one_sided(self) -> tuple[tuple[int, int, int], ...]:
        """Detections identified from predicted positions: (robot id, neighbour index, id seen)."""
        out = []
        for r, (ids, how) in enumerate(zip(self.neighbor_ids, self.identified_by, strict=True)):
            for j, (k, h) in enumerate(zip(ids, how, strict=True)):
                if h == BY_PREDICTION:
                    out.append((int(self.ids[r]), j, k))
        return tuple(out)


def _as_reports(
    reports: Sequence[Report] | Sequence[dict[str, Any]],
    sensing_range: float | None,
    position_noise: float,
) -> list[Report]:
    if isinstance(reports, str | bytes | dict) or not isinstance(reports, Iterable):
        raise InputError(
            f"reports: a list of Report (or of the paper's JSON dicts), got {type(reports).__name__}"
        )
    items = list(reports)
    if not items:
        raise InputError("reports: the list is empty, at least one report is needed")
    if all(isinstance(r, Report) for r in items):
        out = [r for r in items if isinstance(r, Report)]
        seen: set[int] = set()
        for r in out:
            if r.id in seen:
                raise InputError(f"reports: robot id {r.id} appears twice")
            seen.add(r.id)
        _check_neighbours(
            out, [f"report of robot {r.id}" for r in out], sensing_range, position_noise
        )
        return out
    # a list of both: each Report as its JSON (it was "expected an object with id, count,
    # neighbors" of a Report), checked with the dicts
    items = [r.to_json() if isinstance(r, Report) else r for r in items]
    return parse_reports(items, sensing_range=sensing_range, position_noise=position_noise)


def _check_neighbours(
    reports: Sequence[Report], whos: Sequence[str], sensing_range: float | None, rho: float
) -> None:
    """Reports built in Python skip parse_reports; hold their neighbours to its checks (finite,
    not at (0, 0), within the range), all reports' in one pass."""
    if not reports:
        return
    stacked = np.concatenate([r.neighbors for r in reports])
    fault = neighbour_fault(stacked, sensing_range, rho)
    if fault is not None:
        row, why, error = fault
        ends = np.cumsum([r.count for r in reports])
        k = int(np.searchsorted(ends, row, side="right"))
        j = row - (int(ends[k - 1]) if k else 0)
        raise error(f"{whos[k]}: field 'neighbors.{j}': {why}")


def localize(
    reports: Sequence[Report] | Sequence[dict[str, Any]],
    *,
    epsilon: float = DEFAULT_EPSILON,
    method: str = "lsq",
    identification: str = "auto",
    sensing_range: float | None = DEFAULT_SENSING_RANGE,
    noise: NoiseBounds | None = DEFAULT_NOISE,
    rescans: Sequence[Report] | Sequence[dict[str, Any]] | None = (),
) -> Localization:
    """Identify every robot's neighbours and build the common frame (Section 4.1).

    Every robot runs this on the same messages and gets the same answer: the result does not depend
    on the order of the reports nor of the neighbours inside a report.

    Parameters
    ----------
    reports : sequence of Report (or of the paper's JSON dicts)
        One per robot; neighbours in metres, each in its robot's fixed frame.
    epsilon : float, metres
        Eq. (9) threshold (default for the planner's scale and the paper's noise).
    method : {"lsq", "chain", "robust"}
        ``"chain"``: the paper's breadth-first translation along neighbour pairs, Eq. (10).
        ``"lsq"``: linear least squares over every measurement of the pair graph.
        ``"robust"`` (beyond the paper; the NAO mission's): the same measurements, each misfit
        counted in units of its noise bound (``noise``: position_noise plus the compass's turn
        of the measured vector; without ``noise``, epsilon / 2) by Huber's loss, its threshold
        from the measurements' own misfits (``_frame.robust_positions_pieces``), so that one
        measurement far off the rest moves the map little: a camera whose box took in another
        NAO's orange measured a robot 0.6 m short, both ways, and least squares put the robot
        0.35 m off. Noise within its bounds costs a little accuracy (the worst error of fleets
        of 6-50 robots under the paper's noise 2-3 % larger than ``"lsq"``'s) and time (a few
        to 30 solves). The identification is the same as with ``"lsq"``; only the positions
        differ.
    identification : {"auto", "search", "sound", "consistent", "paper", "grow", "given"}
        ``"given"`` (beyond the paper): robots that tell each other apart send
        ``Report.neighbor_ids``; the detections are paired by them, both ways (a detection of a
        robot that does not list the observer, or that sent no report, stays unpaired), and no
        neighbour check is made. Every report must carry them. The work per robot does not grow
        with the fleet. The 2D study's ``paper-frame`` method uses it: the paper's simulation
        assumes the common frame given (Section 5.1).
        ``"sound"`` (beyond the paper; large fleets): a detection is identified only when the
        noise bounds (``noise``: both directions of every pair, one compass error per robot, the
        sensing range, what was not seen) rule every other robot out (``_sound.sound_pairs``),
        so under the bounds no identity is wrong; what the bounds leave open stays unidentified
        and its robots are named in ``must_search``. Rescans are held to the bounds search by
        search. Needs ``sensing_range`` and ``noise`` with a sharp range.
        ``"search"``: the map grown robot by robot with backtracking (``_search.search_maps``);
        every identification consistent with the reports is found, and what they disagree about is
        left unidentified (``Localization.ambiguous``). Falls back to ``"consistent"`` when it
        runs out of budget or finds nothing.
        ``"grow"`` (experimental, only when asked for): for large noisy fleets, the map grown
        robot by robot (``_grow.grow_pairs``): a robot is placed only when it is the one robot
        whose whole view agrees with the map within fixed tolerances; robots never forced stay
        unidentified. Needs ``sensing_range``. Its tolerances do not cover the whole noise
        model: with errors at the edge of the bounds it can force wrong identities that the map
        check does not flag, so ``"auto"`` does not use it.
        ``"paper"``: Algorithm 2 and its re-check pass (mutual minimum Eq. 9 error).
        ``"consistent"``: Eq. (9) candidates checked against the two robots' neighbourhoods,
        chosen by one-to-one matching, then checked against the least-squares map (beyond the
        paper; far fewer wrong identities, slower).
        ``"auto"``: ``"search"`` for fleets of up to 40 robots, ``"sound"`` beyond (given a
        sensing range and noise bounds with a sharp range); when the search runs out of budget
        or finds nothing, ``"sound"`` if it pairs every detection (given those); otherwise, the
        paper's result when it passes the map check (every detection paired, every
        pair fits the least-squares map within epsilon, and every two robots the map puts within
        ``sensing_range - epsilon`` of each other are a pair), else ``"consistent"``.
        ``Localization.identification`` says which one gave the result.
    sensing_range : float or None, metres
        Range within which robots see each other; used as evidence (a robot should see what is
        within its range). None: not used.
    noise : NoiseBounds or None
        Bounds of the measurement noise (default: the paper's, 0.2 m and 1 degree at the planner's
        scale). When the search finds several identifications, those the noise model cannot
        explain at all (``_feasible.possible``: no fleet and compass errors within the bounds
        produce the reports) are ruled out before what the rest disagree about is left
        unidentified. None: the older, looser rule (a map within epsilon / 2 of every detection).
    rescans : sequence of Report (or of the paper's JSON dicts)
        Beyond the paper: reports of searches made again, from the same spots, by robots listed
        in ``must_search`` (any robot, any number of times). Each is matched to its robot's report
        detection by detection (one to one, within epsilon; otherwise it is left out and listed in
        ``rescans_unmatched``). The neighbour-check and the common frame use every detection's
        mean measurement; where the map search decides (identification ``"search"``, or
        ``"auto"`` up to 40 robots), the noise-model check (``noise``) holds every measurement to
        the bounds, with one compass error per search, so a wrong identification that one search
        could not rule out is ruled out once the measurements disagree with it (the other
        neighbour-checks only use the means). This relies on the noise of
        two searches being independent (true of the simulation; a camera whose error repeats
        from the same spot gains little).

    Returns
    -------
    Localization

    Raises
    ------
    fleetform.errors.InputError
        No reports, a robot id twice, a malformed report or rescan, a rescan of a robot without a
        report, bad parameters, or a fleet of two or more robots where nobody saw anybody.

    Examples
    --------
    >>> from fleetform.localize import localize, random_fleet, simulate_reports
    >>> fleet = random_fleet(6, rng=0)  # (6, 2) metres, world frame
    >>> reports = simulate_reports(fleet, position_noise=0.2, orientation_noise_deg=1.0, rng=1)
    >>> loc = localize(reports)
    >>> loc.ready, loc.identification, loc.positions.shape
    (True, 'search', (6, 2))
    """
    _check_options(epsilon, method, identification, sensing_range)
    if noise is not None and not isinstance(noise, NoiseBounds):
        raise InputError(f"noise: a NoiseBounds or None, got {noise!r}")
    rho = noise.position_noise if noise is not None else 0.0
    items = sorted(_as_reports(reports, sensing_range, rho), key=lambda r: r.id)
    n = len(items)
    ids = np.array([r.id for r in items], dtype=np.int64)
    counts = np.array([r.count for r in items], dtype=np.int64)
    if n >= 2 and counts.sum() == 0:
        raise InputError(f"reports: nobody saw anybody ({n} robots, no neighbour in any report)")
    owner, orig, X_first = _canonical(items, counts)
    if identification == "given":
        seen = _seen_robots(items, ids, owner, orig)
        if rescans:
            raise InputError(
                "identification 'given' takes no rescans: the ids settle every detection, "
                "nothing is searched again"
            )
    sound_possible = sensing_range is not None and noise is not None and noise.sharp_range
    sound = identification == "sound" or (
        identification == "auto" and n > _SEARCH_MAX_ROBOTS and sound_possible
    )

    def context(sound: bool) -> tuple[_Context, int, tuple[int, ...]]:
        match_eps = epsilon
        if sound and noise is not None and sensing_range is not None:
            # two measurements of one neighbour differ by up to this under the bounds: matching
            # within less could pair a rescan with the wrong detection
            match_eps = max(epsilon, noise.spread(sensing_range) + 1e-9)
        more, used, unmatched = _match_rescans(
            rescans, items, X_first, match_eps, sensing_range, rho
        )
        X = _mean_measurements(X_first, more)
        return _Context(X, X_first, owner, n, epsilon, sensing_range, noise, more), used, unmatched

    # Who is who (step 3): an identification strategy, then the map check, then never a guess.
    ctx, rescans_used, rescans_unmatched = context(sound)
    # "auto" up to 40 robots, given the bounds: the search, else the sound identification when it
    # pairs every detection (the fallbacks after guarantee nothing: "consistent" left 20-40 robot
    # lattices not ready with wrong identities), else those fallbacks (a robot seen that sent no
    # report leaves its detections to them: the sound one pairs none of them)
    search_first = identification == "auto" and sound_possible
    if identification == "given":
        found: _Identified | None = _by_given(seen, owner)
    else:
        found = (
            _by_sound(ctx)
            if sound
            else _identify(ctx, identification, slice(0, 1) if search_first else slice(None))
        )
    if found is None:  # "auto": the search ran out of budget or found nothing
        sound_ctx, s_used, s_unmatched = context(True)
        sound_found = _by_sound(sound_ctx)
        if _pairs_every_detection(sound_found, sound_ctx):
            ctx, rescans_used, rescans_unmatched = sound_ctx, s_used, s_unmatched
            found = sound_found
        else:
            found = _identify(ctx, "auto", slice(1, None))
    assert found is not None  # "consistent", the last strategy, always returns
    X = ctx.X
    if identification == "given":  # the ids say who is who: nothing for the map to rule out
        unseen: tuple[tuple[int, int, float], ...] = ()
        det_pairs, disagreements = found.pairs, 0
        doubtful = np.zeros(n, dtype=bool)
        unexplained = False
    else:
        det_pairs, disagreements, doubtful, unseen = _checked_by_the_map(ctx, found)
        unexplained = _unexplained(ctx, found, det_pairs, identification)

    # The common frame (Eq. 10), then the detections seen from one side only.
    ident = np.full(X.shape[0], -1, dtype=np.int64)
    how = np.zeros(X.shape[0], dtype=np.int8)  # 0 none, 1 pair, 2 predicted
    a, b = det_pairs[:, 0], det_pairs[:, 1]
    ident[a], ident[b] = owner[b], owner[a]
    how[a] = how[b] = 1
    inner = "lsq" if method == "robust" else method  # (the identification's own map)
    frame = _common_frame(n, X, owner, det_pairs, inner, ctx.cache)
    ambiguous_det = found.ambiguous
    pos = _one_sided(
        frame,
        X,
        owner,
        n,
        ident,
        how,
        ambiguous_det,
        epsilon,
        method,
        seen if identification == "given" else None,
    )
    if method == "robust":
        pos = _robust_positions(frame, X, owner, n, ident, how, epsilon, noise)
    far_off = (
        _far_off(X, owner, ident, pos, frame.label, noise, ids, orig) if method != "chain" else ()
    )
    root = frame.root
    root_piece = frame.members[[root in set(m.tolist()) for m in frame.members].index(True)]
    pos_common = np.full((n, 2), np.nan)
    pos_common[root_piece] = pos[root_piece] - pos[root]

    # Back to each report's own neighbour order.
    neighbor_ids, identified_by, unidentified, ambiguous = _in_report_order(
        items, ids, orig, ident, how, ambiguous_det
    )
    in_root = np.zeros(n, dtype=bool)
    in_root[root_piece] = True
    unsure = np.zeros(n, dtype=bool)  # robots with a detection the reports could not settle
    unsure[owner[ambiguous_det & (how == 0)]] = True
    lonely = frame.n_neigh == 0
    must = lonely | ~in_root | doubtful | unsure if n >= 2 else np.zeros(n, dtype=bool)
    if unexplained:
        must[:] = True  # which identities are wrong is not known
    return Localization(
        ids=ids,
        common_frame_robot=int(ids[root]),
        neighbor_ids=neighbor_ids,
        identified_by=identified_by,
        pairs=_pair_ids(ids, frame),
        unidentified=unidentified,
        must_search=tuple(int(ids[i]) for i in np.flatnonzero(must)),
        components=tuple(tuple(int(ids[i]) for i in m) for m in frame.members),
        method=method,
        identification=found.used,
        epsilon=float(epsilon),
        disagreements=disagreements,
        ambiguous=ambiguous,
        _positions=pos_common,
        rescans_used=rescans_used,
        rescans_unmatched=rescans_unmatched,
        unseen=tuple((int(ids[i]), int(ids[k]), d) for i, k, d in unseen),
        unexplained=unexplained,
        far_off=far_off,
    )


def _unexplained(ctx: _Context, found: _Identified, det_pairs: IntArray, asked: str) -> bool:
    """Whether ``auto``'s (or ``search``'s) fallback identification is one the noise bounds
    cannot explain (``possible``'s proof). A robot seen by two or more that sent no report makes
    the search find nothing (two one-sided detections: more faults than it allows); "consistent"
    then matched its detections to other robots in 6 of 262 such fleets of 5-11 robots and its
    map agreed, while none of the 203 right ones was ruled out. Only under sharp bounds: on
    NAOs the camera passes them at times, and a mission of 6 NAOs (leader-first, seed 168)
    whose "consistent" was right failed when it was ruled out."""
    if asked not in ("auto", "search") or found.used not in ("consistent", "paper"):
        return False
    if ctx.noise is None or not ctx.noise.sharp_range:
        # Bounds of a camera (the nao profile: a soft range) are passed at times: the fallback
        # is there for those, and a mission of 6 NAOs whose "consistent" was right failed.
        return False
    if ctx.n > _FALLBACK_CHECK_MAX_ROBOTS or not det_pairs.shape[0]:
        return False
    return not possible(
        ctx.X_first, ctx.owner, ctx.n, det_pairs, ctx.noise, ctx.sensing_range, ctx.more
    )


def _check_options(
    epsilon: float, method: str, identification: str, sensing_range: float | None
) -> None:
    if not (is_real(epsilon) and math.isfinite(epsilon) and epsilon > 0):
        raise InputError(f"epsilon: must be a positive number of metres, got {epsilon!r}")
    check_sensing_range(sensing_range)
    if method not in METHODS:
        raise InputError(f"method: must be one of {', '.join(METHODS)}, got {method!r}")
    if identification not in IDENTIFICATIONS:
        raise InputError(
            f"identification: must be one of {', '.join(IDENTIFICATIONS)}, got {identification!r}"
        )


def _mean_measurements(X_first: FloatArray, more: ExtraScans | None) -> FloatArray:
    """Each detection's mean over its searches (the first, and its rescans in ``more``): what
    the neighbour-check and the frame use."""
    if more is None:
        return X_first
    total = X_first.copy()
    np.add.at(total, more.det, more.Y)
    out: FloatArray = total / (1.0 + np.bincount(more.det, minlength=X_first.shape[0]))[:, None]
    return out


def _checked_by_the_map(
    ctx: _Context, found: _Identified
) -> tuple[IntArray, int, NDArray[np.bool_], tuple[tuple[int, int, float], ...]]:
    """The pairs ``found`` against the least-squares map: how many disagree with it, their
    robots (``doubtful``), and the robots it puts in each other's sight that did not see each
    other (robot indices and their distance in the map, the nearest first); with
    ``found.guard``, pairs that could be swapped crosswise with an equally consistent map are
    left out (their detections marked ambiguous in ``found``)."""
    X, owner, n, epsilon = ctx.X, ctx.owner, ctx.n, ctx.epsilon
    det_pairs = found.pairs
    disagreements = 0
    doubtful = np.zeros(n, dtype=bool)
    unseen: tuple[tuple[int, int, float], ...] = ()
    occluder = ctx.occluder
    if occluder > 0.0 and det_pairs.shape[0] and ctx.sensing_range is not None:
        det_pairs, occluder = _unique_when_hidden(ctx, found, det_pairs)
    if det_pairs.shape[0]:
        (bad, _), rank = _map_cost(
            n,
            X,
            owner,
            det_pairs,
            epsilon,
            ctx.sensing_range,
            ctx.cache,
            _memo(ctx, occluder),
            occluder,
        )
        disagreements = int(bad)
        if bad:
            doubtful[owner[det_pairs[rank > epsilon].ravel()]] = True
        if bad and ctx.sensing_range is not None:
            pos, label, _res = _pair_positions(n, X, owner, det_pairs, ctx.cache)
            links = _unseen_links(
                n, X, owner, det_pairs, epsilon, ctx.sensing_range, pos, label, occluder
            )
            d = np.hypot(*(pos[links[:, 0]] - pos[links[:, 1]]).T)
            unseen = tuple((int(links[j, 0]), int(links[j, 1]), float(d[j])) for j in np.argsort(d))
    if found.guard:
        cand = ctx.eq9[0] if ctx.eq9 is not None else np.zeros((0, 1), dtype=np.int64)
        amb = _ambiguous(
            X,
            owner,
            n,
            det_pairs,
            cand,
            epsilon,
            ctx.sensing_range,
            ctx.cache,
            ctx.memo,
            ctx.occluder,
        )
        found.ambiguous[det_pairs[amb].ravel()] = True
        det_pairs = det_pairs[~amb]
    return det_pairs, disagreements, doubtful, unseen


def _memo(ctx: _Context, occluder: float) -> _CostMemo | None:
    """``ctx.memo`` for map costs with ``ctx.occluder`` (every cost it holds is one), else
    None (the check without the exemption, ``_unique_when_hidden`` having withdrawn it)."""
    return ctx.memo if occluder == ctx.occluder else None


def _mates(pairs: IntArray, n_det: int) -> IntArray:
    """Each detection's partner in ``pairs`` (-1: none)."""
    mate = np.full(n_det, -1, dtype=np.int64)
    mate[pairs[:, 0]], mate[pairs[:, 1]] = pairs[:, 1], pairs[:, 0]
    return mate


def _unique_when_hidden(
    ctx: _Context, found: _Identified, det_pairs: IntArray
) -> tuple[IntArray, float]:
    """The pairs, and the occluder radius the map check then uses, when robots hidden from each
    other explain what the map check would otherwise call a disagreement.

    Letting a body hide a robot also lets other maps pass: a chain of robots about as far apart
    as one another, the views along it hidden, fits several orders. So the exemption stands only
    when the map search, without the sensing range, finds every identification of the reports
    (within its budget, up to ``_SEARCH_MAX_SOLUTIONS``), this one among them, and no other
    passes the occlusion-aware map check; the detections another passing one pairs otherwise are marked ambiguous in
    ``found`` and their pairs left out. When that cannot be shown (too many robots or
    identifications, the budget spent), the check runs as without the exemption (0)."""
    X, owner, n, epsilon, R = ctx.X, ctx.owner, ctx.n, ctx.epsilon, ctx.sensing_range
    (bad, _), _ = _map_cost(n, X, owner, det_pairs, epsilon, R, ctx.cache, ctx.memo, ctx.occluder)
    if bad:
        return det_pairs, ctx.occluder  # a disagreement either way
    (plain, _), _ = _map_cost(n, X, owner, det_pairs, epsilon, R, ctx.cache)  # (memo: occluder's)
    if not plain:
        return det_pairs, ctx.occluder  # nothing hidden was needed
    # this identification's one-sided detections are the search's faults: every one with up to
    # as many is listed
    faults = X.shape[0] - 2 * det_pairs.shape[0]
    if n > _SEARCH_MAX_ROBOTS or ctx.eq9 is None or faults > _HIDDEN_MAX_FAULTS:
        return det_pairs, 0.0
    every = search_maps(
        X,
        owner,
        n,
        edges_from(ctx.eq9[0]),
        epsilon,
        None,
        max_solutions=_SEARCH_MAX_SOLUTIONS,
        budget=_SEARCH_BUDGET,
        max_faults=faults,
        faults_from=faults,
    )
    if not every.complete or len(every.solutions) >= _SEARCH_MAX_SOLUTIONS:
        return det_pairs, 0.0
    mine = _mates(det_pairs, X.shape[0])
    if not any((_mates(other, X.shape[0]) == mine).all() for other in every.solutions):
        # the search did not find this identification (it lists those with the fewest faults,
        # or none): nothing shows that no other one passes
        return det_pairs, 0.0
    amb = np.zeros(X.shape[0], dtype=bool)
    for other in every.solutions:
        (other_bad, _), _ = _map_cost(
            n, X, owner, other, epsilon, R, ctx.cache, ctx.memo, ctx.occluder
        )
        if not other_bad:
            amb |= _mates(other, X.shape[0]) != mine
    if not amb.any():
        return det_pairs, ctx.occluder
    found.ambiguous[amb] = True
    return det_pairs[~(amb[det_pairs[:, 0]] | amb[det_pairs[:, 1]])], ctx.occluder


def _pair_ids(ids: IntArray, frame: _Frame) -> IntArray:
    """The pairs of robot ids of the common frame, sorted."""
    lo, hi = frame.pair_robots
    pair_ids = np.column_stack([ids[lo], ids[hi]]).astype(np.int64).reshape(-1, 2)
    if pair_ids.shape[0]:
        pair_ids = pair_ids[np.lexsort((pair_ids[:, 1], pair_ids[:, 0]))]
    return pair_ids


def _canonical(items: list[Report], counts: IntArray) -> tuple[IntArray, IntArray, FloatArray]:
    """Canonical order: robots by id, each robot's neighbours by (x, y). The owner of every
    detection, where it sat in its report (``orig``), and the detections (D, 2)."""
    owner = np.repeat(np.arange(len(items), dtype=np.int64), counts)
    orig = np.zeros(owner.shape[0], dtype=np.int64)
    X = np.zeros((owner.shape[0], 2))
    pos_in = 0
    for r in items:
        nb = r.neighbors
        order = np.lexsort((nb[:, 1], nb[:, 0])) if r.count else np.zeros(0, dtype=np.int64)
        X[pos_in : pos_in + r.count] = nb[order]
        orig[pos_in : pos_in + r.count] = order
        pos_in += r.count
    return owner, orig, X


@dataclass
class _Context:
    """What every identification strategy works from: the detections (each one's mean over its
    searches, and the first search), who made them, the parameters, and the map caches."""

    X: FloatArray
    X_first: FloatArray
    owner: IntArray
    n: int
    epsilon: float
    sensing_range: float | None
    noise: NoiseBounds | None
    more: ExtraScans | None
    cache: _MapCache = field(default_factory=dict)
    memo: _CostMemo = field(default_factory=dict)

    @property
    def occluder(self) -> float:
        """``NoiseBounds.occluder_radius`` where it applies (a soft range), else 0."""
        if self.noise is None or self.noise.sharp_range:
            return 0.0
        return float(self.noise.occluder_radius)

    @cached_property
    def eq9(self) -> tuple[IntArray, FloatArray] | None:
        """Eq. (9)'s candidates of every detection (computed once; None below two detections)."""
        return eq9_candidates(self.X, self.owner, self.epsilon) if self.X.shape[0] >= 2 else None


@dataclass(frozen=True)
class _Identified:
    """An identification's detection pairs and the detections it left open as ambiguous;
    ``used``: its name (``Localization.identification``); ``guard``: whether the pairs still need
    the never-guess pass (pairs swappable crosswise with an equally consistent map left out)."""

    pairs: IntArray
    ambiguous: NDArray[np.bool_]
    used: str
    guard: bool


def _seen_robots(items: list[Report], ids: IntArray, owner: IntArray, orig: IntArray) -> IntArray:
    """The robot (its index among ``items``) each detection, in canonical order, is of, by the
    reports' ``neighbor_ids``; -1 for an id that sent no report. InputError when a report
    carries none."""
    missing = [r.id for r in items if r.neighbor_ids is None and r.count]
    if missing:
        raise InputError(
            f"identification 'given': the reports of robot(s) {listed(missing)} carry no "
            "neighbor_ids (the ids of the robots they saw)"
        )
    given = np.array([v for r in items for v in (r.neighbor_ids or ())], dtype=np.int64).reshape(-1)
    start = np.concatenate([[0], np.cumsum([r.count for r in items])])[:-1]
    named = given[start[owner] + orig]  # (each report's ids, in canonical order)
    where = np.searchsorted(ids, named)
    where[where >= ids.size] = 0
    return np.where(ids[where] == named, where, -1).astype(np.int64)


def _by_given(seen: IntArray, owner: IntArray) -> _Identified:
    """``"given"``: detection a of robot i of robot k pairs with k's detection of i (both ways;
    a one-sided detection stays unpaired and is placed from its one side, as any other)."""
    d = np.arange(seen.size, dtype=np.int64)
    ok = seen >= 0
    n = int(max(owner.max(initial=-1), seen.max(initial=-1))) + 1
    key = owner[ok] * n + seen[ok]  # (observer, seen)
    back = seen[ok] * n + owner[ok]  # (seen, observer): the other side's key
    order = np.argsort(key)
    sorted_keys = key[order]
    at = np.searchsorted(sorted_keys, back)
    at[at >= sorted_keys.size] = 0
    hit = sorted_keys[at] == back if sorted_keys.size else np.zeros(0, dtype=bool)
    a = d[ok][hit]
    b = d[ok][order[at[hit]]]
    pairs = np.column_stack([a, b])[a < b].astype(np.int64).reshape(-1, 2)
    return _Identified(pairs, np.zeros(seen.size, dtype=bool), "given", guard=False)


def _none_found(ctx: _Context, used: str, guard: bool) -> _Identified:
    z = np.zeros((0, 2), dtype=np.int64)
    return _Identified(z, np.zeros(ctx.X.shape[0], dtype=bool), used, guard)


def _by_sound(ctx: _Context) -> _Identified:
    """``"sound"``: only what the noise bounds leave no alternative to (``_sound``)."""
    if ctx.sensing_range is None or ctx.noise is None or not ctx.noise.sharp_range:
        raise InputError(
            "identification 'sound' needs a sensing range and noise bounds with a sharp range"
        )
    # (it needs no Eq. 9 candidates: at 10,000 robots they are 10^8)
    found = sound_pairs(
        ctx.X_first, ctx.owner, ctx.n, ctx.noise, ctx.sensing_range, ctx.more, _SOUND_WORKERS
    )
    return _Identified(found.pairs, found.ambiguous, "sound", guard=False)


def _by_search(ctx: _Context) -> _Identified | None:
    """``"search"``: every identification the reports allow (None when out of budget)."""
    eq9 = ctx.eq9
    assert eq9 is not None
    found = _identify_by_search(
        ctx.X,
        ctx.owner,
        ctx.n,
        edges_from(eq9[0]),
        ctx.epsilon,
        ctx.sensing_range,
        ctx.noise,
        ctx.X_first,
        ctx.more,
    )
    if found is None:
        return None
    return _Identified(found[0], found[1], "search", guard=False)


def _by_search_when_small(ctx: _Context) -> _Identified | None:
    return _by_search(ctx) if ctx.n <= _SEARCH_MAX_ROBOTS else None


def _by_paper(ctx: _Context) -> _Identified:
    """``"paper"``: Algorithm 2 as the paper has it, nothing checked or left out."""
    eq9 = ctx.eq9
    assert eq9 is not None
    return _Identified(
        paper_pairs(eq9[0], ctx.owner), np.zeros(ctx.X.shape[0], dtype=bool), "paper", False
    )


def _by_paper_when_verified(ctx: _Context) -> _Identified | None:
    """The paper's result when it passes the map check (then never a guess), else None."""
    found = _by_paper(ctx)
    c = ctx
    if not _verified(
        c.X, c.owner, c.n, found.pairs, c.epsilon, c.sensing_range, c.cache, c.memo, c.occluder
    ):
        return None
    return _Identified(found.pairs, found.ambiguous, "paper", guard=True)


def _by_consistency(ctx: _Context) -> _Identified:
    """``"consistent"``: mutual nearest candidates agreeing with each other, refined and swapped
    until the map agrees."""
    c, eq9 = ctx, ctx.eq9
    assert eq9 is not None
    pairs = consistent_check(c.X, c.owner, c.epsilon, sensing_range=c.sensing_range, candidates=eq9)
    pairs = _refine(c.X, c.owner, c.n, pairs, c.epsilon)
    pairs = _swap_search(
        c.X, c.owner, c.n, pairs, edges_from(eq9[0]), c.epsilon, c.sensing_range, c.occluder
    )
    return _Identified(pairs, np.zeros(c.X.shape[0], dtype=bool), "consistent", guard=True)


def _by_growth(ctx: _Context) -> _Identified:
    """``"grow"`` (experimental): the map grown outward from the most certain pairs."""
    if ctx.sensing_range is None:
        raise InputError("identification 'grow' needs a sensing range")
    pairs, _ = grow_pairs(ctx.X, ctx.owner, ctx.n, ctx.epsilon, ctx.sensing_range)
    return _Identified(pairs, np.zeros(ctx.X.shape[0], dtype=bool), "grow", guard=True)


#: Each identification tries these strategies in turn; the first that returns a result is used.
_STRATEGIES: dict[str, tuple[Callable[[_Context], _Identified | None], ...]] = {
    "auto": (_by_search_when_small, _by_paper_when_verified, _by_consistency),
    "search": (_by_search, _by_consistency),
    "paper": (_by_paper,),
    "consistent": (_by_consistency,),
    "grow": (_by_growth,),
}


def _identify(ctx: _Context, identification: str, part: slice = slice(None)) -> _Identified | None:
    """Who is who, by the strategies of ``identification`` (``_STRATEGIES``, the ``part`` of
    them), first come first; None when none of that part returned one."""
    if ctx.eq9 is None:  # fewer than two detections: no pair to find
        return _none_found(ctx, identification, guard=identification != "paper")
    for strategy in _STRATEGIES[identification][part]:
        found = strategy(ctx)
        if found is not None:
            return found
    return None


def _pairs_every_detection(found: _Identified, ctx: _Context) -> bool:
    """Whether an identification pairs each detection with one of the other robot's."""
    paired = np.zeros(ctx.X.shape[0], dtype=bool)
    paired[found.pairs.reshape(-1)] = True
    return bool(paired.all())


@dataclass(frozen=True)
class _Frame:
    """The common frame's pieces: ``members`` of each piece of the pair graph (largest first),
    ``roots`` (Eq. 10: in every piece the robot with the most identified neighbours, lowest id),
    ``root`` the common frame robot, ``pos`` (n, 2) positions of each piece from its root,
    ``label`` each robot's piece, the pairs as robot indices (``pair_robots``, lo < hi) and as
    directed measurements (``src``, ``dst``, ``meas``), ``n_neigh`` identified neighbours."""

    members: list[IntArray]
    roots: list[int]
    root: int
    pos: FloatArray
    label: IntArray
    pair_robots: tuple[IntArray, IntArray]
    src: IntArray
    dst: IntArray
    meas: FloatArray
    n_neigh: IntArray


def _common_frame(
    n: int, X: FloatArray, owner: IntArray, det_pairs: IntArray, method: str, cache: _MapCache
) -> _Frame:
    """Eq. (10): every piece of the pair graph placed from its root, by least squares or by the
    paper's breadth-first chain."""
    a, b = det_pairs[:, 0], det_pairs[:, 1]
    ri, rk = owner[a], owner[b]
    lo, hi = np.minimum(ri, rk), np.maximum(ri, rk)
    n_neigh = np.bincount(np.concatenate([lo, hi]), minlength=n)
    graph = coo_matrix((np.ones(lo.shape[0]), (lo, hi)), shape=(n, n))
    n_comp, label = connected_components(graph, directed=False)
    by_label = np.argsort(label, kind="stable")
    members = np.split(by_label, np.searchsorted(label[by_label], np.arange(1, n_comp)))
    members.sort(key=lambda m: (-m.shape[0], int(m[0])))

    src = np.concatenate([ri, rk])
    dst = np.concatenate([rk, ri])
    meas = np.concatenate([X[a], X[b]]).reshape(-1, 2)
    roots = [int(m[np.argmax(n_neigh[m])]) for m in members]
    root = int(np.argmax(n_neigh))
    pos = np.full((n, 2), np.nan)
    if method == "lsq" and det_pairs.shape[0]:
        # Same least squares as the map checks (already solved there), shifted to each root.
        p_all, _, _ = _pair_positions(n, X, owner, det_pairs, cache)
        for m, r0 in zip(members, roots, strict=True):
            pos[m] = p_all[m] - p_all[r0]
    else:
        for m, r0 in zip(members, roots, strict=True):
            if m.shape[0] == 1:
                pos[m] = 0.0
                continue
            p, _ = chain_positions(n, src, dst, meas, r0)
            pos[m] = p[m] - p[r0]
    return _Frame(members, roots, root, pos, label, (lo, hi), src, dst, meas, n_neigh)


def _measurement_bounds(meas: FloatArray, noise: NoiseBounds) -> FloatArray:
    """The most one measurement (E, 2) may be off under ``noise``: position_noise, plus a compass
    error of theta turning the measured vector by 2 |X| sin(theta / 2) (half Eq. (9)'s bound)."""
    turn = 2.0 * math.sin(math.radians(noise.orientation_noise_deg) / 2.0)
    return np.asarray(noise.position_noise + turn * np.hypot(*meas.T), dtype=np.float64)


def _far_off(
    X: FloatArray,
    owner: IntArray,
    ident: IntArray,
    pos: FloatArray,
    label: IntArray,
    noise: NoiseBounds | None,
    ids: IntArray,
    orig: IntArray,
) -> tuple[tuple[int, int, float, float], ...]:
    """``Localization.far_off``: identified detections the map leaves beyond twice their
    bound."""
    if noise is None:
        return ()
    det = np.flatnonzero(ident >= 0)
    det = det[label[owner[det]] == label[ident[det]]]
    if det.shape[0] == 0:
        return ()
    misfit = np.hypot(*(pos[ident[det]] - pos[owner[det]] - X[det]).T)
    bound = np.maximum(_measurement_bounds(X[det], noise), _ROBUST_MIN_BOUND_M)
    beyond = np.flatnonzero(misfit > _FAR_OFF_BOUNDS * bound + 1e-9)
    order = beyond[np.argsort(-(misfit[beyond] / bound[beyond]), kind="stable")]
    return tuple(
        (int(ids[owner[det[j]]]), int(orig[det[j]]), float(misfit[j]), float(bound[j]))
        for j in order
    )


def _with_one_sided(
    frame: _Frame, X: FloatArray, owner: IntArray, ident: IntArray, extra: IntArray
) -> tuple[IntArray, IntArray, FloatArray]:
    """The pairs' measurements (both detections of each) and the one-sided detections
    ``extra``, as (src, dst, meas) for the common frame's solvers."""
    src = np.concatenate([frame.src, owner[extra]])
    dst = np.concatenate([frame.dst, ident[extra]])
    meas = np.concatenate([frame.meas, X[extra]]).reshape(-1, 2)
    return src, dst, meas


def _robust_positions(
    frame: _Frame,
    X: FloatArray,
    owner: IntArray,
    n: int,
    ident: IntArray,
    how: NDArray[np.int8],
    epsilon: float,
    noise: NoiseBounds | None,
) -> FloatArray:
    """Method "robust": the positions from every measurement the least squares used (both
    detections of each pair, and those seen from one side only that join a robot of the same
    piece), each misfit in units of its bound: ``position_noise + 2 |X| sin(theta / 2)`` for a
    compass bound theta (Eq. (9)'s bound is twice that), or epsilon / 2 without ``noise``."""
    extra = np.flatnonzero(how == 2)
    extra = extra[frame.label[owner[extra]] == frame.label[ident[extra]]]
    src, dst, meas = _with_one_sided(frame, X, owner, ident, extra)
    if noise is None:
        bounds = np.full(src.shape[0], 0.5 * epsilon)
    else:
        bounds = _measurement_bounds(meas, noise)
    bounds = np.maximum(bounds, _ROBUST_MIN_BOUND_M)  # (bounds of 0: no division by 0)
    roots = np.array(frame.roots, dtype=np.int64)
    return robust_positions_pieces(n, src, dst, meas, roots, bounds)


def _one_sided(
    frame: _Frame,
    X: FloatArray,
    owner: IntArray,
    n: int,
    ident: IntArray,
    how: NDArray[np.int8],
    ambiguous_det: NDArray[np.bool_],
    epsilon: float,
    method: str,
    given: IntArray | None = None,
) -> FloatArray:
    """Detections seen from one side only, identified as the only robot of the piece within
    epsilon of the predicted position (``ident``, ``how`` updated in place); the positions,
    re-solved with them by least squares (method "lsq"; the robust method solves its own map
    from the same measurements, ``_robust_positions``). With ``given`` (identification "given": the robot
    each detection is of, -1 for none of the fleet's) a one-sided detection is the robot its
    report names, nothing predicted; it places that robot only within its own piece."""
    pos = frame.pos
    label = frame.label
    free = np.flatnonzero((how == 0) & ~ambiguous_det)
    if not (free.shape[0] and n >= 2):
        return pos
    if given is not None:
        named = free[given[free] >= 0]
        ident[named] = given[named]
        how[named] = 2
        inside = named[label[owner[named]] == label[given[named]]]
        if method == "lsq" and inside.size:
            src2, dst2, meas2 = _with_one_sided(frame, X, owner, ident, inside)
            pos = lsq_positions_pieces(n, src2, dst2, meas2, np.array(frame.roots, dtype=np.int64))
        return pos
    near = _only_robot_near(pos, label, owner[free], pos[owner[free]] + X[free], epsilon)
    taken = {(int(owner[x]), int(ident[x])) for x in np.flatnonzero(how == 1)}
    proposals: dict[tuple[int, int], list[int]] = {}
    for det, k in zip(free.tolist(), near.tolist(), strict=True):
        i = int(owner[det])
        if k < 0 or (i, k) in taken:
            continue  # no robot there, or two (ambiguous), or already seen by a pair
        proposals.setdefault((i, k), []).append(det)
    for (_, k), dets in proposals.items():
        if len(dets) == 1:
            ident[dets[0]] = k
            how[dets[0]] = 2
    if method == "lsq" and (how == 2).any():
        extra = np.flatnonzero(how == 2)
        src2, dst2, meas2 = _with_one_sided(frame, X, owner, ident, extra)
        # One-sided detections join robots of one piece only: the pieces stay the same.
        pos = lsq_positions_pieces(n, src2, dst2, meas2, np.array(frame.roots, dtype=np.int64))
    return pos


def _in_report_order(
    items: list[Report],
    ids: IntArray,
    orig: IntArray,
    ident: IntArray,
    how: NDArray[np.int8],
    ambiguous_det: NDArray[np.bool_],
) -> tuple[
    tuple[tuple[int, ...], ...],
    tuple[tuple[str, ...], ...],
    tuple[tuple[int, int], ...],
    tuple[tuple[int, int], ...],
]:
    """Each report's neighbours in its own order: ids seen, how identified, and the (robot id,
    neighbour index) of the unidentified and of the ambiguous detections."""
    neighbor_ids: list[tuple[int, ...]] = []
    identified_by: list[tuple[str, ...]] = []
    unidentified: list[tuple[int, int]] = []
    ambiguous: list[tuple[int, int]] = []
    labels = (NOT_IDENTIFIED, BY_PAIR, BY_PREDICTION)
    start = 0
    for r_idx, r in enumerate(items):
        seg = slice(start, start + r.count)
        nid = np.full(r.count, -1, dtype=np.int64)
        nhow = np.zeros(r.count, dtype=np.int8)
        nid[orig[seg]] = np.where(ident[seg] >= 0, ids[np.maximum(ident[seg], 0)], -1)
        nhow[orig[seg]] = how[seg]
        neighbor_ids.append(tuple(int(v) for v in nid))
        identified_by.append(tuple(labels[int(h)] for h in nhow))
        unidentified.extend((int(ids[r_idx]), int(j)) for j in np.flatnonzero(nhow == 0))
        namb = np.zeros(r.count, dtype=bool)
        namb[orig[seg]] = ambiguous_det[seg]
        ambiguous.extend((int(ids[r_idx]), int(j)) for j in np.flatnonzero(namb & (nhow == 0)))
        start += r.count
    return tuple(neighbor_ids), tuple(identified_by), tuple(unidentified), tuple(ambiguous)


def _match_rescans(
    rescans: Sequence[Report] | Sequence[dict[str, Any]] | None,
    items: list[Report],
    X: FloatArray,
    epsilon: float,
    sensing_range: float | None,
    position_noise: float,
) -> tuple[ExtraScans | None, int, tuple[int, ...]]:
    """Match every rescan's detections to its robot's canonical detections (rows of X).

    Two measurements of one neighbour by one robot differ by at most what two of a pair do
    (Eq. 9), so a detection is matched when it is the only one within epsilon of a rescan's
    detection and the one-to-one matching pairs them; a rescan that cannot be matched so, or
    with another number of detections, is left out.
    """
    if rescans is None:
        return None, 0, ()
    if isinstance(rescans, Report | dict | str | bytes):
        raise InputError("rescans: expected a list of reports, got a single one")
    items_r = list(rescans)
    if not items_r:
        return None, 0, ()
    parsed: list[Report] = []
    for index, item in enumerate(items_r):
        if isinstance(item, Report):
            _check_neighbours(
                [item], [f"rescans[{index}] (robot {item.id})"], sensing_range, position_noise
            )
            parsed.append(item)
        else:
            try:
                parsed.extend(
                    parse_reports(
                        [item], sensing_range=sensing_range, position_noise=position_noise
                    )
                )
            except InputError as err:
                # parse_reports names the item "reports[0]": name it in the rescans list.
                msg, head = str(err), "reports[0]"
                raise InputError(
                    f"rescans[{index}]{msg[len(head) :]}"
                    if msg.startswith(head)
                    else f"rescans[{index}]: {msg}"
                ) from None
    index_of = {r.id: k for k, r in enumerate(items)}
    start = np.concatenate([[0], np.cumsum([r.count for r in items])]).astype(np.int64)
    dets: list[IntArray] = []
    ys: list[FloatArray] = []
    views: list[IntArray] = []
    unmatched: list[int] = []
    # Canonical order of rescans (by id, then content) so the result does not depend on it.
    parsed.sort(key=lambda r: (r.id, r.neighbors.round(9).tobytes()))
    for rep in parsed:
        if rep.id not in index_of:
            raise InputError(f"rescans: robot {rep.id} has no report")
        k = index_of[rep.id]
        c = items[k].count
        if rep.count == c == 0:
            continue  # saw nothing again: nothing to add
        if rep.count != c:
            unmatched.append(rep.id)
            continue
        mine = X[start[k] : start[k] + c]
        d = np.hypot(
            mine[:, None, 0] - rep.neighbors[None, :, 0],
            mine[:, None, 1] - rep.neighbors[None, :, 1],
        )
        rows, cols = linear_sum_assignment(d)
        close = d < epsilon
        if (
            not (d[rows, cols] < epsilon).all()
            or (close.sum(axis=0) > 1).any()
            or (close.sum(axis=1) > 1).any()
        ):
            unmatched.append(rep.id)
            continue
        dets.append(start[k] + rows.astype(np.int64))
        ys.append(rep.neighbors[cols])
        views.append(np.full(c, len(dets) - 1, dtype=np.int64))
    if not dets:
        return None, 0, tuple(sorted(unmatched))
    extra = ExtraScans(det=np.concatenate(dets), Y=np.concatenate(ys), view=np.concatenate(views))
    return extra, len(dets), tuple(sorted(unmatched))


_MapCache = dict[bytes, tuple[FloatArray, IntArray, FloatArray]]
# ``_map_cost`` results of pair sets within one ``localize`` call (epsilon and range fixed there).
_CostMemo = dict[bytes, tuple[tuple[int, float], FloatArray]]


def _identify_by_search(
    X: FloatArray,
    owner: IntArray,
    n: int,
    edges: IntArray,
    epsilon: float,
    sensing_range: float | None,
    noise: NoiseBounds | None = None,
    X_first: FloatArray | None = None,
    extra: ExtraScans | None = None,
) -> tuple[IntArray, NDArray[np.bool_]] | None:
    """Identification by map search (``search_maps``), never guessing between equals.

    Returns the pairs every consistent identification agrees on and a mask of the detections left
    out because the identifications found disagree about them; None when the search ran out of
    budget or found nothing (the caller falls back to the other neighbour-checks).

    When the search finds more than one identification, those the noise model cannot explain are
    ruled out (``possible``: a proof that no fleet and compass errors within ``noise`` give these
    reports with that identification). Without ``noise``, or when the search needed faults (the
    reports break the model), or when the model rules out every one of them, the older rule
    applies: an identification is consistent when some map puts every paired detection within
    epsilon / 2 of the robot it is identified as (``map_residual``), and if none is, all are
    compared. With further searches (``extra``), X holds each detection's mean, ``X_first`` the
    first search's measurements, and the noise model holds all of them to the bounds.
    """
    found = search_maps(
        X,
        owner,
        n,
        edges,
        epsilon,
        sensing_range,
        max_solutions=_SEARCH_MAX_SOLUTIONS,
        budget=_SEARCH_BUDGET,
    )
    if not found.complete or not found.solutions:
        return None
    sols = found.solutions
    if len(sols) > 1:
        kept: list[IntArray] = []
        if noise is not None and found.faults == 0 and len(sols) <= _MAX_FEASIBILITY_CHECKS:
            Xm = X if X_first is None else X_first
            kept = [s for s in sols if possible(Xm, owner, n, s, noise, sensing_range, extra)]
        if not kept:
            kept = [s for s in sols if map_residual(X, owner, n, s) <= 0.5 * epsilon] or sols
        sols = kept
    common = set(map(tuple, sols[0].tolist()))
    for s in sols[1:]:
        common &= set(map(tuple, s.tolist()))
    ambiguous = np.zeros(X.shape[0], dtype=bool)
    for s in sols:
        for a, b in s.tolist():
            if (a, b) not in common:
                ambiguous[a] = ambiguous[b] = True
    pairs = np.array(sorted(common), dtype=np.int64).reshape(-1, 2)
    return pairs, ambiguous


def _pair_positions(
    n: int, X: FloatArray, owner: IntArray, det_pairs: IntArray, cache: _MapCache | None = None
) -> tuple[FloatArray, IntArray, FloatArray]:
    """Least-squares positions of every piece of the pair graph (each in its own frame).

    Returns positions (n, 2), the piece label of each robot, and each pair's residual (metres, the
    larger of its two measurements'). ``cache`` remembers solved pair sets within one call.
    """
    key = np.ascontiguousarray(det_pairs, dtype=np.int64).tobytes()
    if cache is not None and key in cache:
        return cache[key]
    out = _solve_pairs(n, X, owner, det_pairs)
    if cache is not None:
        cache[key] = out
    return out


def _solve_pairs(
    n: int, X: FloatArray, owner: IntArray, det_pairs: IntArray
) -> tuple[FloatArray, IntArray, FloatArray]:
    a, b = det_pairs[:, 0], det_pairs[:, 1]
    ri, rk = owner[a], owner[b]
    graph = coo_matrix((np.ones(a.shape[0]), (ri, rk)), shape=(n, n))
    n_comp, label = connected_components(graph, directed=False)
    src = np.concatenate([ri, rk])
    dst = np.concatenate([rk, ri])
    meas = np.concatenate([X[a], X[b]]).reshape(-1, 2)
    # Every piece at once, its lowest-index robot at its origin (one factorisation for all pieces).
    first = np.unique(label, return_index=True)[1]
    pos = lsq_positions_pieces(n, src, dst, meas, np.asarray(first, dtype=np.int64))
    r1 = np.hypot(*(pos[rk] - pos[ri] - X[a]).T)
    r2 = np.hypot(*(pos[ri] - pos[rk] - X[b]).T)
    return pos, np.asarray(label, dtype=np.int64), np.maximum(r1, r2)


def _only_robot_near(
    pos: FloatArray, label: IntArray, observer: IntArray, predicted: FloatArray, epsilon: float
) -> IntArray:
    """For each position ``predicted`` for a detection by robot ``observer``: the only robot of the
    observer's piece (``label``), other than the observer, within epsilon of it; -1 for none or
    two. ``pos`` (n, 2), n >= 2."""
    n, m = pos.shape[0], predicted.shape[0]
    kq = min(3, n)
    dist, idx = cKDTree(pos).query(predicted, k=kq)
    dist = np.asarray(dist).reshape(m, kq)
    idx = np.asarray(idx, dtype=np.int64).reshape(m, kq)
    # (the tree names a missing neighbour n, at an infinite distance)
    ok = (idx < n) & (idx != observer[:, None])
    ok &= label[np.minimum(idx, n - 1)] == label[observer][:, None]
    dist = np.where(ok, dist, np.inf)
    order = np.argsort(dist, axis=1, kind="stable")
    dist = np.take_along_axis(dist, order, axis=1)
    idx = np.take_along_axis(idx, order, axis=1)
    unique = dist[:, 0] < epsilon
    if kq > 1:
        unique &= dist[:, 1] >= epsilon
    out: IntArray = np.where(unique, idx[:, 0], -1)
    return out


def _pairs_from_map(
    X: FloatArray, owner: IntArray, pos: FloatArray, label: IntArray, epsilon: float
) -> IntArray:
    """Re-identify every detection as the only robot near its predicted position; mutual pairs."""
    n = pos.shape[0]
    n_det = X.shape[0]
    if n < 2 or n_det == 0:
        return np.zeros((0, 2), dtype=np.int64)
    ident = _only_robot_near(pos, label, owner, pos[owner] + X, epsilon)
    # One detection per (observer, observed); duplicates are ambiguous.
    key = owner * n + ident
    valid = ident >= 0
    _, inv, cnt = np.unique(key[valid], return_inverse=True, return_counts=True)
    dup = np.zeros(n_det, dtype=bool)
    dup[np.flatnonzero(valid)] = cnt[inv] > 1
    ident[dup] = -1
    dets = np.flatnonzero(ident >= 0)
    keys = owner[dets] * n + ident[dets]
    order = np.argsort(keys)
    keys, dets = keys[order], dets[order]
    back = ident[dets] * n + owner[dets]
    j = np.minimum(np.searchsorted(keys, back), max(keys.shape[0] - 1, 0))
    hit = keys[j] == back if keys.shape[0] else np.zeros(0, dtype=bool)
    a, b = dets[hit], dets[j[hit]]
    mine = a < b
    pairs = np.column_stack([a[mine], b[mine]]).astype(np.int64).reshape(-1, 2)
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))] if pairs.shape[0] else pairs


def _verified(
    X: FloatArray,
    owner: IntArray,
    n: int,
    det_pairs: IntArray,
    epsilon: float,
    sensing_range: float | None,
    cache: _MapCache | None = None,
    memo: _CostMemo | None = None,
    occluder: float = 0.0,
) -> bool:
    """Whether an identification is fully consistent with its own least-squares map."""
    if n < 2:
        return True
    if 2 * det_pairs.shape[0] != X.shape[0]:
        return False
    pos, label, res = _pair_positions(n, X, owner, det_pairs, cache)
    if res.max() > epsilon or int(label.max()) != 0:
        return False
    # Every detection is paired: no misfit and no missing link is exactly ``_map_cost``'s bad == 0.
    (bad, _), _ = _map_cost(n, X, owner, det_pairs, epsilon, sensing_range, cache, memo, occluder)
    return bad == 0


def _most_detections(owner: IntArray) -> int:
    return int(np.bincount(owner).max()) if owner.shape[0] else 0


def _close_pairs(pos: FloatArray, reach: float, most: int) -> IntArray:
    """Robot pairs (i < k) that ``pos`` puts within ``reach``, at most ``most + 8`` per robot.

    A map that agrees with the reports has at most ``most`` (the largest detection count) robots
    within reach of any robot, so nothing is cut off there; a map folded onto itself (a wrong
    identification) would have O(N^2) such pairs, and listing them all would cost that much.
    """
    n = pos.shape[0]
    k = min(n, most + 9)
    if n < 2 or reach <= 0.0:
        return np.zeros((0, 2), dtype=np.int64)
    dist, idx = cKDTree(pos).query(pos, k=k, distance_upper_bound=reach * (1.0 + 1e-12) + 1e-12)
    dist = np.asarray(dist).reshape(n, k)
    idx = np.asarray(idx, dtype=np.int64).reshape(n, k)
    i = np.repeat(np.arange(n, dtype=np.int64), k).reshape(n, k)
    ok = np.isfinite(dist) & (idx != i) & (dist <= reach)  # as query_pairs(reach)
    a, b = i[ok], idx[ok]
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    key = unique_ints(lo * n + hi)
    return np.column_stack([key // n, key % n]).astype(np.int64).reshape(-1, 2)


def _refine(
    X: FloatArray, owner: IntArray, n: int, det_pairs: IntArray, epsilon: float
) -> IntArray:
    """Map check of the identification (beyond the paper).

    A wrong pair (two near-parallel robot pairs swapped) bends the least-squares map where the pair
    graph has cycles. The pairs that do not fit the map within epsilon are left out (the worst one
    at a time), the map is solved again, and every detection is identified anew as the only robot
    near its predicted position. A new identification replaces the old one only if it pairs more
    detections, or as many with a smaller sum of squared residuals.
    """
    if det_pairs.shape[0] == 0:
        return det_pairs
    current = det_pairs
    pos, label, res = _pair_positions(n, X, owner, current)
    best, best_q = current, (int(current.shape[0]), -float(np.sum(res**2)))
    singles_left = _REFINE_WORK // max(n, 1)
    for _ in range(4):
        fitting = current
        drops = 0
        while fitting.shape[0] and res.max() > epsilon:
            misfit = res > epsilon
            if (
                drops < _MAX_SINGLE_DROPS
                and singles_left > 0
                and int(misfit.sum()) <= _MAX_SINGLE_MISFITS
            ):
                keep = np.ones(fitting.shape[0], dtype=bool)
                keep[int(np.argmax(res))] = False
                singles_left -= 1
            else:
                keep = ~misfit
            fitting = fitting[keep]
            drops += 1
            pos, label, res = _pair_positions(n, X, owner, fitting)
        new = _pairs_from_map(X, owner, pos, label, epsilon)
        if new.shape == current.shape and np.array_equal(new, current):
            break
        if new.shape[0] == 0:
            break
        pos, label, res = _pair_positions(n, X, owner, new)
        q = (int(new.shape[0]), -float(np.sum(res**2)))
        if q > best_q:
            best, best_q = new, q
        current = new
    return best


def _map_cost(
    n: int,
    X: FloatArray,
    owner: IntArray,
    pairs: IntArray,
    epsilon: float,
    sensing_range: float | None,
    cache: _MapCache | None = None,
    memo: _CostMemo | None = None,
    occluder: float = 0.0,
) -> tuple[tuple[int, float], FloatArray]:
    """How badly an identification disagrees with its own least-squares map.

    Returns ``(bad, ssr)`` -- ``bad`` counts the pairs that do not fit the map within epsilon plus
    the robot pairs the map puts within ``sensing_range - epsilon`` that are neither a pair nor
    seen by a one-sided (unpaired) detection; ``ssr``
    the sum of squared residuals -- and each pair's badness (residual, metres, plus ``sensing_range``
    for each missing link of its robots) to rank the pairs worth swapping.
    """
    if pairs.shape[0] == 0:
        return (0, 0.0), np.zeros(0)
    key = np.ascontiguousarray(pairs, dtype=np.int64).tobytes()
    if memo is not None and key in memo:
        return memo[key]
    out = _map_cost_of(n, X, owner, pairs, epsilon, sensing_range, cache, occluder)
    if memo is not None:
        memo[key] = out
    return out


def _map_cost_of(
    n: int,
    X: FloatArray,
    owner: IntArray,
    pairs: IntArray,
    epsilon: float,
    sensing_range: float | None,
    cache: _MapCache | None,
    occluder: float = 0.0,
) -> tuple[tuple[int, float], FloatArray]:
    pos, label, res = _pair_positions(n, X, owner, pairs, cache)
    bad = int((res > epsilon).sum())
    rank = res.copy()
    if sensing_range is not None:
        missing = _unseen_links(n, X, owner, pairs, epsilon, sensing_range, pos, label, occluder)
        bad += int(missing.shape[0])
        if missing.shape[0]:
            rp = np.sort(owner[pairs], axis=1)
            lonely = np.bincount(missing.ravel(), minlength=n)
            rank = rank + sensing_range * (lonely[rp[:, 0]] + lonely[rp[:, 1]])
    return (bad, float(np.sum(res**2))), rank


def _unseen_links(
    n: int,
    X: FloatArray,
    owner: IntArray,
    pairs: IntArray,
    epsilon: float,
    sensing_range: float,
    pos: FloatArray,
    label: IntArray,
    occluder: float = 0.0,
) -> IntArray:
    """The robot pairs (i < k) that the map ``pos`` (pieces ``label``) puts within
    ``sensing_range - epsilon`` of each other, but that are neither a pair nor seen by a
    one-sided (unpaired) detection: robots that should have seen each other and did not. With
    ``occluder`` > 0 (cameras), a pair with a third robot within ``occluder`` metres of the line
    between them in the map is left out: that robot hid one from the other."""
    close = _close_pairs(pos, max(sensing_range - epsilon, 0.0), _most_detections(owner))
    if not close.shape[0]:
        return np.zeros((0, 2), dtype=np.int64)
    close = close[label[close[:, 0]] == label[close[:, 1]]]
    rp = np.sort(owner[pairs], axis=1)
    # A link is explained by a pair, or by a one-sided detection pointing at the robot.
    dist, near = cKDTree(pos).query(pos[owner] + X, k=1)
    unpaired = np.ones(X.shape[0], dtype=bool)
    unpaired[pairs.ravel()] = False
    seen = (dist < epsilon) & (near != owner) & unpaired
    one = np.sort(np.column_stack([owner[seen], near[seen]]), axis=1)
    have = np.unique(np.concatenate([rp[:, 0] * n + rp[:, 1], one[:, 0] * n + one[:, 1]]))
    want = np.sort(close, axis=1)
    missing: IntArray = want[~np.isin(want[:, 0] * n + want[:, 1], have)]
    if occluder > 0.0 and missing.shape[0]:
        missing = missing[~_hidden(pos, missing, occluder, label)]
    return missing


_HIDDEN_CHUNK = 4_000_000  # (link, robot) distances computed at once


def _hidden(
    pos: FloatArray, links: IntArray, occluder: float, label: IntArray | None = None
) -> NDArray[np.bool_]:
    """For each robot pair (i, k) of ``links``: whether a third robot of the map ``pos`` stands
    within ``occluder`` metres of the segment between them, strictly between their ends; with
    ``label`` (the map's pieces, each in a frame of its own), a robot of the pair's piece."""
    out = np.zeros(links.shape[0], dtype=bool)
    n = pos.shape[0]
    step = max(1, _HIDDEN_CHUNK // max(n, 1))
    for s0 in range(0, links.shape[0], step):
        li = links[s0 : s0 + step]
        a, b = pos[li[:, 0]], pos[li[:, 1]]
        ab = b - a
        length2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18)
        ap = pos[None, :, :] - a[:, None, :]  # (L, n, 2)
        t = np.einsum("lnj,lj->ln", ap, ab) / length2[:, None]
        foot = a[:, None, :] + np.clip(t, 0.0, 1.0)[:, :, None] * ab[:, None, :]
        near = np.hypot(*(pos[None, :, :] - foot).transpose(2, 0, 1)) < occluder
        between = (t > 0.0) & (t < 1.0)
        between[np.arange(li.shape[0]), li[:, 0]] = False
        between[np.arange(li.shape[0]), li[:, 1]] = False
        if label is not None:
            between &= label[None, :] == label[li[:, 0]][:, None]
        out[s0 : s0 + step] = (near & between).any(axis=1)
    return out


def _swap_search(
    X: FloatArray,
    owner: IntArray,
    n: int,
    det_pairs: IntArray,
    edges: IntArray,
    epsilon: float,
    sensing_range: float | None,
    occluder: float = 0.0,
) -> IntArray:
    """Swap two pairs for the other two Eq. (9) candidates among their four detections.

    Two near-parallel robot pairs (a parallelogram) can be matched crosswise: both matchings pair
    the same four detections and meet Eq. (9). While the identification disagrees with its map
    (``_map_cost``), try the swaps that involve the worst pairs and keep the one that lowers the
    cost most (beyond the paper).
    """
    if det_pairs.shape[0] < 2 or edges.shape[0] == 0:
        return det_pairs
    cost, rank = _map_cost(n, X, owner, det_pairs, epsilon, sensing_range, occluder=occluder)
    if cost[0] == 0:
        return det_pairs
    by_det: dict[int, list[int]] = {}
    cand: set[tuple[int, int]] = set()
    for a, b in edges.tolist():
        cand.add((a, b))
        by_det.setdefault(a, []).append(b)
        by_det.setdefault(b, []).append(a)
    budget = _SWAP_WORK // max(n, 1)
    tried = 0
    current = det_pairs
    for _ in range(_MAX_SWAP_ROUNDS):
        if cost[0] == 0:
            break
        mate = {}
        for idx, (a, b) in enumerate(current.tolist()):
            mate[a] = (b, idx)
            mate[b] = (a, idx)
        best: tuple[tuple[int, float], IntArray, FloatArray] | None = None
        for p in np.argsort(-rank, kind="stable")[:_MAX_SWAP_PAIRS].tolist():
            if rank[p] <= epsilon:
                break
            a, b = int(current[p, 0]), int(current[p, 1])
            for x, y in ((a, b), (b, a)):
                for c in by_det.get(x, []):
                    if c not in mate or mate[c][1] == p or tried >= budget:
                        continue
                    d, q = mate[c]
                    if (min(y, d), max(y, d)) not in cand or owner[y] == owner[d]:
                        continue
                    trial = current.copy()
                    trial[p] = sorted((x, c))
                    trial[q] = sorted((y, d))
                    rp = np.sort(owner[trial], axis=1)
                    if np.unique(rp, axis=0).shape[0] != rp.shape[0]:
                        continue
                    tried += 1
                    t_cost, t_rank = _map_cost(
                        n, X, owner, trial, epsilon, sensing_range, occluder=occluder
                    )
                    if t_cost < cost and (best is None or t_cost < best[0]):
                        best = (t_cost, trial, t_rank)
        if best is None:
            break
        cost, current, rank = best
    return current[np.lexsort((current[:, 1], current[:, 0]))]


def _bridges(n: int, ri: IntArray, rk: IntArray) -> NDArray[np.bool_]:
    """Which edges (ri[e], rk[e]) of an undirected graph on n nodes are bridges (Tarjan)."""
    m = ri.shape[0]
    adj: list[list[tuple[int, int]]] = [[] for _ in range(n)]
    for e, (u, v) in enumerate(zip(ri.tolist(), rk.tolist(), strict=True)):
        adj[u].append((v, e))
        adj[v].append((u, e))
    disc = [-1] * n
    low = [0] * n
    bridge = np.zeros(m, dtype=bool)
    t = 0
    for root in range(n):
        if disc[root] >= 0:
            continue
        disc[root] = low[root] = t
        t += 1
        stack = [(root, -1, 0)]
        while stack:
            u, pe, i = stack[-1]
            if i < len(adj[u]):
                stack[-1] = (u, pe, i + 1)
                v, e = adj[u][i]
                if e == pe:
                    continue
                if disc[v] < 0:
                    disc[v] = low[v] = t
                    t += 1
                    stack.append((v, e, 0))
                else:
                    low[u] = min(low[u], disc[v])
            else:
                stack.pop()
                if stack:
                    p = stack[-1][0]
                    low[p] = min(low[p], low[u])
                    if low[u] > disc[p]:
                        bridge[pe] = True
    return bridge


def _ambiguous(
    X: FloatArray,
    owner: IntArray,
    n: int,
    det_pairs: IntArray,
    cand: IntArray,
    epsilon: float,
    sensing_range: float | None,
    cache: _MapCache | None = None,
    memo: _CostMemo | None = None,
    occluder: float = 0.0,
) -> NDArray[np.bool_]:
    """Pairs (mask) that a crosswise swap turns into another identification just as consistent.

    When two near-parallel robot pairs can be matched either way and both maps fit every
    measurement with sums of squared residuals within (epsilon / 4)^2 of each other, the reports
    cannot tell the two apart: both pairs are ambiguous. A swap can only fit when removing its two
    pairs cuts the pair graph (else the rest of the graph holds the robots where they are, at least
    the robots' separation away from where the new pairs would put them): swaps of two bridges are
    tried up to ``_BRIDGE_WORK / N`` of them (all for fleets of up to a few thousand robots; the
    pairs of those not tried are left out as ambiguous, never guessed), the others within a budget
    of least-squares solves.
    """
    n_pairs = det_pairs.shape[0]
    amb = np.zeros(n_pairs, dtype=bool)
    n_det = X.shape[0]
    if n_pairs < 2 or cand.shape[0] == 0:
        return amb
    cost, _ = _map_cost(n, X, owner, det_pairs, epsilon, sensing_range, cache, memo, occluder)
    if cost[0] != 0:
        return amb
    rp = np.sort(owner[det_pairs], axis=1)
    # A swap fits only if each new pair joins two pieces that removing p and q separates: p and q
    # both bridges, or (neither a bridge) together a cut of the graph (tried within a budget). A
    # bridge with a non-bridge cannot: the non-bridge lies inside one piece, so does a new pair.
    bridge = _bridges(n, rp[:, 0], rp[:, 1])
    budget = _AMBIGUITY_WORK // max(n, 1)
    mate = np.full(n_det, -1, dtype=np.int64)
    pidx = np.full(n_det, -1, dtype=np.int64)
    mate[det_pairs[:, 0]], mate[det_pairs[:, 1]] = det_pairs[:, 1], det_pairs[:, 0]
    pidx[det_pairs[:, 0]] = pidx[det_pairs[:, 1]] = np.arange(n_pairs)
    active = np.ones(n_pairs, dtype=bool) if budget > 0 else bridge
    # Every swap: pair p = (x, y), pair q = (c, d), candidates (x, c) and (y, d).
    rows = det_pairs[active].ravel()
    width = cand.shape[1]
    x = np.repeat(rows, width)
    c = cand[rows].ravel()
    ok = c >= 0
    x, c = x[ok], c[ok]
    ok = mate[c] >= 0
    x, c = x[ok], c[ok]
    p, q = pidx[x], pidx[c]
    ok = (p < q) & active[q] & (bridge[p] == bridge[q])
    x, c, p, q = x[ok], c[ok], p[ok], q[ok]
    y, d = mate[x], mate[c]
    is_edge = (cand[y] == d[:, None]).any(axis=1) | (cand[d] == y[:, None]).any(axis=1)
    ok = is_edge & (owner[y] != owner[d])
    x, c, y, d, p, q = x[ok], c[ok], y[ok], d[ok], p[ok], q[ok]
    if x.shape[0] == 0:
        return amb
    rkey = rp[:, 0] * n + rp[:, 1]
    n1 = np.sort(np.column_stack([owner[x], owner[c]]), axis=1)
    n2 = np.sort(np.column_stack([owner[y], owner[d]]), axis=1)
    k1, k2 = n1[:, 0] * n + n1[:, 1], n2[:, 0] * n + n2[:, 1]
    ok = ~np.isin(k1, rkey) & ~np.isin(k2, rkey) & (k1 != k2)
    x, c, y, d, p, q = x[ok], c[ok], y[ok], d[ok], p[ok], q[ok]
    if x.shape[0] == 0:
        return amb
    both = bridge[p] & bridge[q]
    order = np.argsort(~both, kind="stable")
    bridge_budget = max(_BRIDGE_WORK // max(n, 1), 1)
    for j, s_idx in enumerate(order.tolist()):
        if not both[s_idx] and j >= budget:
            break
        if both[s_idx] and j >= bridge_budget:
            # Not tried (the fleet is too large to try every one): never guess, leave both out.
            amb[p[s_idx]] = amb[q[s_idx]] = True
            continue
        trial = det_pairs.copy()
        trial[p[s_idx]] = sorted((int(x[s_idx]), int(c[s_idx])))
        trial[q[s_idx]] = sorted((int(y[s_idx]), int(d[s_idx])))
        t_cost, _ = _map_cost(n, X, owner, trial, epsilon, sensing_range, occluder=occluder)
        if t_cost[0] == 0 and t_cost[1] < cost[1] + (epsilon / 4.0) ** 2:
            amb[p[s_idx]] = amb[q[s_idx]] = True
    return amb


def positions_to_json(
    loc: Localization,
    *,
    spacing: float = 2.0,
    angle_deg: float = 30.0,
    radius: float = 0.2,
    obstacles: ArrayLike | None = None,
) -> dict[str, Any]:
    """POSITIONS.json: the planner's INPUT.json plus the common frame robot, ids and pairs.

    ``{"positions": [[x, y], ...], "spacing": ..., "angle_deg": ..., "radius": ...,
    "obstacles": [...] (if any), "common_frame_robot": id, "ids": [...], "pairs": [[i, k], ...]}``,
    positions in metres in the common frame, rows in ``ids`` order. Raises DisconnectedFleetError
    if the fleet is not ready, InputError for options or obstacles ``fleetform.plan``'s
    ``parse_plan_input`` would refuse (the file is its input; NaN would make it invalid JSON).
    """
    for name, value in (("spacing", spacing), ("angle_deg", angle_deg), ("radius", radius)):
        fault = plan_option_fault(name, value)
        if fault is not None:
            raise InputError(f"{name}: {fault}, got {value!r}")
    obs = None if obstacles is None else as_points(obstacles, "obstacles", allow_empty=True)
    p_common = loc.positions
    out: dict[str, Any] = {
        "positions": [[float(x), float(y)] for x, y in p_common],
        "spacing": float(spacing),
        "angle_deg": float(angle_deg),
        "radius": float(radius),
    }
    if obs is not None:
        out["obstacles"] = [[float(x), float(y)] for x, y in obs]
    out["common_frame_robot"] = int(loc.common_frame_robot)
    out["ids"] = [int(i) for i in loc.ids]
    out["pairs"] = [[int(i), int(k)] for i, k in loc.pairs]
    out["method"] = loc.method
    out["epsilon"] = loc.epsilon
    return out
