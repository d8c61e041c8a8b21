"""Whether the noise model can explain an identification at all (beyond the paper).

Two identifications of the same reports can both meet Eq. (9) everywhere and still not be equally
possible. The noise model of the paper's simulation (footnote 2; ``_simulate``) is bounded:

* robot i's compass is off by one angle ``c_i`` with ``|c_i| <= orientation_noise_deg``, which turns
  all of its detections (Eq. 8): ``X_a = R(c_i) (p_k - p_i + n_a)``;
* every relative position is off by ``n_a`` with ``|n_a| <= position_noise`` (a disc);
* robot i sees robot k exactly when ``|p_k - p_i| <= sensing_range`` (true distance), from both
  sides.

An identification is *possible* when some fleet ``p`` and compass errors ``c`` within the bounds
produce every detection as identified, every identified pair within the range and every pair of
robots nobody identified beyond it. Under uniform noise every possible identification has the same
likelihood density wherever it is possible, and an impossible one has likelihood zero: the reports
rule it out for certain. ``possible`` decides this by linear programmes over relaxations of the
problem (each contains every true solution), so ``False`` is a proof that the identification is
impossible (up to floating point); ``True`` means no proof was found:

* ``R(-c) X = cos(c) X + sin(c) J X``: the variable ``s_i = sin(c_i)`` enters linearly, and
  ``|(cos(c) - 1) X| <= (1 - cos(c_max)) |X|`` is added to the disc's radius;
* a disc ``|v| <= r`` is replaced by the regular polygon of ``_N_DIRECTIONS`` sides around it;
* a pair nobody identified must be farther apart than the range (``|d| > R``, not convex): where the
  polytope above holds ``d`` inside a wedge of half-angle beta around a direction u (found by three
  linear programmes), every ``d`` of it with ``|d| > R`` has ``u . d > R cos(beta)``, a valid cut.
  Cuts are added lazily, for the pairs the last solution puts within the range, round by round;
  when a solution has none (or no cut can be made) the answer is True.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.optimize import linprog
from scipy.sparse.csgraph import connected_components

from fleetform._fields import is_real
from fleetform.errors import InputError

__all__ = ["DEFAULT_NOISE", "ExtraScans", "NoiseBounds", "possible", "required_noise"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

# Sides of the polygon that stands in for a disc (its inscribed circle is the disc).
_N_DIRECTIONS = 32
# Rounds of cuts: each round cuts the pairs nobody identified that the last solution puts within
# the range (their wedges measured in the polytope cut by the rounds before).
_CUT_ROUNDS = 6
# Slack for floating point, metres.
_TOL = 1e-7


@dataclass(frozen=True, slots=True)
class NoiseBounds:
    """Bounds of the measurement noise, used to rule identifications out (``possible``).

    Attributes
    ----------
    position_noise : float, metres
        Radius of the disc every relative position's error lies in (the paper's 0.1 d_e; 0.2 m at
        the planner's d_e = 2.0 m).
    orientation_noise_deg : float, degrees
        Largest compass error of a robot (the same for all its detections), 0..180.
    sharp_range : bool
        True: a robot sees every robot within the sensing range and none beyond (the simulation;
        no occlusion), so a pair of robots nobody identified is farther apart than the range.
    occluder_radius : float, metres
        With ``sharp_range`` False (cameras): two robots that the map puts within the sensing
        range of each other and that did not see each other are explained, not a disagreement,
        when a third robot stands within this distance of the line between them in the map (a
        body hides what is behind it). 0: never; ignored with a sharp range.
    """

    position_noise: float = 0.2
    orientation_noise_deg: float = 1.0
    sharp_range: bool = True
    occluder_radius: float = 0.0

    def __post_init__(self) -> None:
        for name in ("position_noise", "orientation_noise_deg", "occluder_radius"):
            value = getattr(self, name)
            if not is_real(value):
                raise InputError(f"noise bounds: {name} must be a number, got {value!r}")
            if not math.isfinite(value) or value < 0:
                raise InputError(f"noise bounds: {name} must be finite and >= 0, got {value!r}")
            object.__setattr__(self, name, float(value))  # (frozen) a float in every output
        if self.orientation_noise_deg > 180.0:
            # a compass off by more than half a turn is off by less the other way round
            raise InputError(
                "noise bounds: orientation_noise_deg must be at most 180 degrees, got "
                f"{self.orientation_noise_deg!r}"
            )
        if not isinstance(self.sharp_range, bool | np.bool_):
            raise InputError(
                f"noise bounds: sharp_range must be True or False, got {self.sharp_range!r}"
            )

    def spread(self, sensing_range: float) -> float:
        """Metres two measurements of one vector within ``sensing_range`` may differ by: each is
        off by ``rho`` and turned by its compass, two compasses at most 2 gamma apart (a turn of at
        most 180 degrees): ``2 rho + 2 sin(min(gamma, 90 deg)) (R + rho)``."""
        rho = float(self.position_noise)
        s = math.sin(min(math.radians(float(self.orientation_noise_deg)), math.pi / 2))
        return 2 * rho + 2 * s * (float(sensing_range) + rho)


#: The paper's noise at the planner's scale (d_e = 2.0 m): 0.1 d_e and 1 degree.
DEFAULT_NOISE = NoiseBounds()


@dataclass(frozen=True, slots=True)
class ExtraScans:
    """Further measurements of detections, from searches made again from the same spot.

    Attributes
    ----------
    det : (E,) int array
        The detection (row of X) each measurement is another measurement of.
    Y : (E, 2) array, metres
        The measurements, in their observer's fixed frame.
    view : (E,) int array
        The search each measurement comes from, 0..V-1: one compass error per search (a search
        reads the compass again, so its error may differ from the first search's).
    """

    det: IntArray
    Y: FloatArray
    view: IntArray

    @property
    def n_views(self) -> int:
        return int(self.view.max()) + 1 if self.view.shape[0] else 0


class _Program:
    """The linear constraints of one identification: variables p_0x, p_0y, ..., s_0, ..., [t].

    One compass variable s per robot's first search, then one per further search (``extra``).
    """

    def __init__(
        self,
        X: FloatArray,
        owner: IntArray,
        n: int,
        pairs: IntArray,
        orientation_noise_deg: float,
        sensing_range: float | None,
        extra: ExtraScans | None = None,
    ) -> None:
        self.n = n
        a = np.concatenate([pairs[:, 0], pairs[:, 1]])
        b = np.concatenate([pairs[:, 1], pairs[:, 0]])
        src, dst = owner[a], owner[b]
        xa = X[a]
        svar = src.copy()  # compass variable of each row, 0..n-1 first searches
        n_views = 0
        if extra is not None and extra.det.shape[0]:
            n_views = extra.n_views
            # A further measurement of a paired detection is one more row of that direction.
            row_of = np.full(X.shape[0], -1, dtype=np.int64)
            row_of[a] = np.arange(a.shape[0])
            hit = row_of[extra.det]
            keep = hit >= 0
            rows_x = hit[keep]
            src = np.concatenate([src, src[rows_x]])
            dst = np.concatenate([dst, dst[rows_x]])
            xa = np.concatenate([xa, extra.Y[keep]])
            svar = np.concatenate([svar, n + extra.view[keep]])
        gamma = math.radians(orientation_noise_deg)
        m = _N_DIRECTIONS
        ang = 2.0 * np.pi * np.arange(m) / m
        self.u = np.column_stack([np.cos(ang), np.sin(ang)])
        e = np.repeat(np.arange(xa.shape[0]), m)
        ux, uy = np.tile(self.u[:, 0], xa.shape[0]), np.tile(self.u[:, 1], xa.shape[0])
        n_rows = e.shape[0]
        rows = np.arange(n_rows)
        # u . (X + s J X - p_dst + p_src) <= r + delta, with J X = (X_y, -X_x).
        ujx = ux * xa[e, 1] - uy * xa[e, 0]
        cols = [2 * dst[e], 2 * dst[e] + 1, 2 * src[e], 2 * src[e] + 1, 2 * n + svar[e]]
        vals = [-ux, -uy, ux, uy, ujx]
        r_list = [rows] * 5
        self.delta = (1.0 - math.cos(gamma)) * np.hypot(xa[e, 0], xa[e, 1]) + _TOL
        self.ux_dot = ux * xa[e, 0] + uy * xa[e, 1]
        self.noise_rows = n_rows
        if sensing_range is not None:
            # Every identified pair is within the range: u . (p_k - p_i) <= R.
            rp = np.unique(np.sort(np.column_stack([src, dst]), axis=1), axis=0)
            f = np.repeat(np.arange(rp.shape[0]), m)
            fx, fy = np.tile(self.u[:, 0], rp.shape[0]), np.tile(self.u[:, 1], rp.shape[0])
            rows2 = n_rows + np.arange(f.shape[0])
            cols += [2 * rp[f, 1], 2 * rp[f, 1] + 1, 2 * rp[f, 0], 2 * rp[f, 0] + 1]
            vals += [fx, fy, -fx, -fy]
            r_list += [rows2] * 4
            self.range_rhs = np.full(f.shape[0], float(sensing_range) + _TOL)
        else:
            self.range_rhs = np.zeros(0)
        self.n_rows = n_rows + self.range_rhs.shape[0]
        self.n_vars = 3 * n + n_views
        self.A = sp.coo_matrix(
            (np.concatenate(vals), (np.concatenate(r_list), np.concatenate(cols))),
            shape=(self.n_rows, self.n_vars),
        ).tocsr()
        graph = sp.coo_matrix((np.ones(src.shape[0]), (src, dst)), shape=(n, n))
        _, self.label = connected_components(graph, directed=False)
        s_max = math.sin(gamma)
        self.bounds: list[tuple[float | None, float | None]] = [(None, None)] * (2 * n) + [
            (-s_max, s_max)
        ] * (n + n_views)
        first = np.unique(self.label, return_index=True)[1]
        for robot in first.tolist():  # one robot of every piece at its origin
            self.bounds[2 * robot] = self.bounds[2 * robot + 1] = (0.0, 0.0)
        self.cuts: list[tuple[int, int, FloatArray, float]] = []

    def _system(
        self, radius: float | None
    ) -> tuple[sp.csr_matrix, FloatArray, list[tuple[float | None, float | None]]]:
        """A_ub, b_ub, bounds; with ``radius`` None the last variable t is the radius."""
        noise_rhs = self.delta - self.ux_dot
        A = self.A
        bounds = list(self.bounds)
        if radius is None:
            t_col = sp.coo_matrix(
                (
                    -np.ones(self.noise_rows),
                    (np.arange(self.noise_rows), np.zeros(self.noise_rows)),
                ),
                shape=(self.n_rows, 1),
            )
            A = sp.hstack([A, t_col]).tocsr()
            bounds.append((0.0, None))
        else:
            noise_rhs = noise_rhs + radius
        rhs = np.concatenate([noise_rhs, self.range_rhs])
        if self.cuts:
            width = A.shape[1]
            rows, cols, vals, cut_rhs = [], [], [], []
            for t, (i, k, u, level) in enumerate(self.cuts):
                # u . (p_k - p_i) >= level  ->  -u . p_k + u . p_i <= -level
                rows += [t] * 4
                cols += [2 * k, 2 * k + 1, 2 * i, 2 * i + 1]
                vals += [-u[0], -u[1], u[0], u[1]]
                cut_rhs.append(-level)
            C = sp.coo_matrix((vals, (rows, cols)), shape=(len(self.cuts), width))
            A = sp.vstack([A, C]).tocsr()
            rhs = np.concatenate([rhs, np.array(cut_rhs)])
        return A, rhs, bounds

    def solve(
        self, cost: FloatArray | None, radius: float | None
    ) -> tuple[int, FloatArray | None, float]:
        """linprog status (0 solved, 2 infeasible, ...), the solution and the objective."""
        A, rhs, bounds = self._system(radius)
        c = np.zeros(A.shape[1]) if cost is None else cost
        if c.shape[0] < A.shape[1]:
            c = np.concatenate([c, np.zeros(A.shape[1] - c.shape[0])])
        res = linprog(c, A_ub=A, b_ub=rhs, bounds=bounds, method="highs")
        if res.status != 0:
            return int(res.status), None, math.inf
        return 0, np.asarray(res.x, dtype=np.float64), float(res.fun)

    def central(self, radius: float) -> tuple[int, FloatArray | None]:
        """The point of the polytope with the smallest noise radius (status 2 if that is above
        ``radius``): away from the polytope's edges, so a good point to test the range at."""
        c = np.zeros(self.n_vars + 1)
        c[-1] = 1.0
        status, sol, fun = self.solve(c, None)
        if status == 0 and fun > radius:
            return 2, None
        return status, None if sol is None else sol[: self.n_vars]

    def along(self, i: int, k: int, u: FloatArray, radius: float, sense: int) -> float | None:
        """min (sense=1) or max (sense=-1) of u . (p_k - p_i) over the polytope; None if none."""
        c = np.zeros(self.n_vars)
        c[2 * k], c[2 * k + 1] = sense * u[0], sense * u[1]
        c[2 * i], c[2 * i + 1] = -sense * u[0], -sense * u[1]
        status, _, fun = self.solve(c, radius)
        if status != 0:
            return None
        return sense * fun


def _unseen_close(
    p: FloatArray, label: IntArray, seen: set[tuple[int, int]], reach: float
) -> list[tuple[int, int]]:
    n = p.shape[0]
    out = []
    for i in range(n):
        d = np.hypot(*(p - p[i]).T)
        for k in np.flatnonzero((d <= reach) & (np.arange(n) > i)).tolist():
            if label[i] == label[k] and (i, k) not in seen:
                out.append((i, k))
    return out


def possible(
    X: FloatArray,
    owner: IntArray,
    n: int,
    pairs: IntArray,
    noise: NoiseBounds,
    sensing_range: float | None,
    extra: ExtraScans | None = None,
) -> bool:
    """Whether the noise model might explain an identification; False is a proof that it cannot.

    Parameters
    ----------
    X : (D, 2) array, metres
        Every detection in its observer's fixed frame.
    owner : (D,) int array
        Observer index (0..n-1) of each detection.
    n : int
        Number of robots.
    pairs : (P, 2) int array
        Detection index pairs of the identification (each pair: i saw k and k saw i).
    noise : NoiseBounds
    sensing_range : float or None, metres
        None: the range is not used.
    extra : ExtraScans or None
        Further measurements of the detections (searches made again); each must also be within
        the noise bounds.
    """
    if pairs.shape[0] == 0:
        return True
    prog = _Program(X, owner, n, pairs, noise.orientation_noise_deg, sensing_range, extra)
    r = float(noise.position_noise)
    status, sol = prog.central(r)
    if status == 2:
        return False
    if status != 0 or sol is None or sensing_range is None or not noise.sharp_range:
        return True
    rp = np.sort(owner[pairs], axis=1)
    seen = {(int(i), int(k)) for i, k in rp.tolist()}
    R = float(sensing_range)
    for _ in range(_CUT_ROUNDS):
        # Pairs nobody identified that the current solution puts within the range: if there are
        # none, it is a fleet (of the relaxed problem) that explains everything, no proof.
        p = sol[: 2 * n].reshape(n, 2)
        close = _unseen_close(p, prog.label, seen, R)
        new_cuts = []
        for i, k in close:
            d = p[k] - p[i]
            length = float(np.hypot(*d))
            if length == 0.0:
                continue
            u = d / length
            w = np.array([-u[1], u[0]])
            lo = prog.along(i, k, u, r, 1)
            if lo is None:
                return False
            if lo <= 0.0:
                continue
            w_hi = prog.along(i, k, w, r, -1)
            w_lo = prog.along(i, k, w, r, 1)
            if w_hi is None or w_lo is None:
                return False
            spread = max(abs(w_hi), abs(w_lo))
            level = R * lo / math.hypot(lo, spread) - _TOL
            new_cuts.append((i, k, u, level))
        if not new_cuts:
            return True
        prog.cuts = new_cuts + prog.cuts
        status, sol = prog.central(r)
        if status == 2:
            return False
        if status != 0 or sol is None:
            return True
    return True


def required_noise(
    X: FloatArray,
    owner: IntArray,
    n: int,
    pairs: IntArray,
    orientation_noise_deg: float,
    sensing_range: float | None = None,
) -> float:
    """Smallest position-noise radius (metres) that could explain an identification: a lower bound.

    min over fleets p and compass errors within ``orientation_noise_deg`` of the largest position
    error ``|R(-c_i) X_a - (p_k - p_i)|``, with every identified pair within ``sensing_range``
    (None: not used). The polygon relaxation makes the value at most the true one and at least
    ``cos(pi / 32)`` (99.5 %) of it. Pairs nobody identified are not used here (see ``possible``).
    """
    if pairs.shape[0] == 0:
        return 0.0
    prog = _Program(X, owner, n, pairs, orientation_noise_deg, sensing_range)
    c = np.zeros(prog.n_vars + 1)
    c[-1] = 1.0
    status, _, fun = prog.solve(c, None)
    return fun if status == 0 else math.inf
