"""The common frame (Section 4.1.3, Eq. (10)): positions from relative-position measurements.

Every fixed frame is parallel to every other, so a measurement ``m`` of robot k seen from robot i
says ``p_k - p_i = m`` (translations only). The common frame is the fixed frame of one robot
(``root``), whose position is the origin.

* ``chain_positions`` -- the paper: breadth-first from the root along neighbour pairs, Eq. (10)
  ``p_j = p_i + x_ij`` with the parent's own measurement x_ij.
* ``lsq_positions`` -- beyond the paper: every measurement at once, linear least squares over the
  pair graph (the normal equations are a graph Laplacian, solved as a sparse system).
* ``robust_positions_pieces`` -- beyond the paper: the same graph, each measurement's misfit counted
  in units of its noise bound and by Huber's loss, so that one measurement far off the rest (a
  camera's gross error) moves the map much less than it moves the least squares'.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.sparse.csgraph import breadth_first_order
from scipy.sparse.linalg import cg, splu

__all__ = ["chain_positions", "lsq_positions", "lsq_positions_pieces", "robust_positions_pieces"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

# Conjugate gradients in ``lsq_positions_pieces``: relative tolerance and steps before it gives up
# for a direct factorisation.
_CG_RTOL = 1e-12
_CG_MAXITER = 150
_CG_MIN_ROBOTS = 500
# ``robust_positions_pieces``: Huber's threshold is this many times the median misfit of the
# weighted least squares (in bounds), kept within [_HUBER_MIN, _HUBER_MAX] bounds; reweighted
# solves at most, and the change of every position, metres, below which they stop.
HUBER_MEDIANS = 1.5
_HUBER_MIN = 0.1
_HUBER_MAX = 1.0
_ROBUST_ITERATIONS = 100
_ROBUST_TOL_M = 1e-6


def chain_positions(
    n: int, src: IntArray, dst: IntArray, meas: FloatArray, root: int
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Breadth-first chain of Eq. (10).

    Parameters
    ----------
    n : number of robots (indices 0..n-1)
    src, dst : (E,) int arrays; measurement e is robot dst[e] seen from robot src[e]
    meas : (E, 2) array, metres, p_dst - p_src in src's fixed frame
    root : index of the robot whose fixed frame is the common frame

    Returns
    -------
    positions (n, 2) in the common frame (NaN where unreached) and the reached mask (n,).
    Neighbours are visited in increasing index order; a robot is reached through the first robot
    that reaches it, with that robot's own measurement.
    """
    pos = np.full((n, 2), np.nan)
    reached = np.zeros(n, dtype=bool)
    pos[root] = 0.0
    reached[root] = True
    if src.shape[0] == 0:
        return pos, reached
    graph = sp.csr_matrix((np.ones(src.shape[0]), (src, dst)), shape=(n, n))
    graph = (graph + graph.T).tocsr()
    graph.sort_indices()
    order, pred = breadth_first_order(graph, root, directed=False, return_predecessors=True)
    # The measurement each parent made of each child, first one per (src, dst).
    key = src.astype(np.int64) * n + dst
    uniq, first = np.unique(key, return_index=True)
    for child in order[1:]:
        parent = int(pred[child])
        j = np.searchsorted(uniq, parent * n + int(child))
        if j < uniq.shape[0] and uniq[j] == parent * n + child:
            step = meas[first[j]]
        else:
            # The pair was measured from the child's side only: invert that measurement.
            j = np.searchsorted(uniq, int(child) * n + parent)
            step = -meas[first[j]]
        pos[child] = pos[parent] + step  # Eq. (10)
        reached[child] = True
    return pos, reached


def _normal_equations(
    n: int, src: IntArray, dst: IntArray, meas: FloatArray, weights: FloatArray | None = None
) -> tuple[sp.csc_matrix, FloatArray]:
    """(A^T W A, A^T W meas) for the incidence matrix A (E x n) whose row e is p_dst - p_src and
    the diagonal W of ``weights`` (None: all 1): the normal equations of the (weighted)
    least-squares map, not yet grounded."""
    n_e = src.shape[0]
    rows = np.repeat(np.arange(n_e), 2)
    cols = np.column_stack([dst, src]).ravel()
    vals = np.tile([1.0, -1.0], n_e)
    A = sp.csr_matrix((vals, (rows, cols)), shape=(n_e, n))
    if weights is None:
        return (A.T @ A).tocsc(), np.asarray(A.T @ meas, dtype=np.float64)
    WA = sp.diags(weights) @ A
    return (A.T @ WA).tocsc(), np.asarray(WA.T @ meas, dtype=np.float64)


def lsq_positions(
    n: int, src: IntArray, dst: IntArray, meas: FloatArray, root: int
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Least-squares positions: minimise sum_e |p_dst - p_src - meas_e|^2 with p_root = 0.

    Same parameters and returns as ``chain_positions``. Only the root's connected piece is solved.
    """
    pos = np.full((n, 2), np.nan)
    reached = np.zeros(n, dtype=bool)
    pos[root] = 0.0
    reached[root] = True
    if src.shape[0] == 0:
        return pos, reached
    graph = sp.csr_matrix((np.ones(src.shape[0]), (src, dst)), shape=(n, n))
    order = breadth_first_order(graph, root, directed=False, return_predecessors=False)
    comp = np.sort(np.asarray(order, dtype=np.int64))
    reached[comp] = True
    if comp.shape[0] == 1:
        return pos, reached
    local = np.full(n, -1, dtype=np.int64)
    local[comp] = np.arange(comp.shape[0])
    inside = reached[src] & reached[dst]
    s, d, m = local[src[inside]], local[dst[inside]], meas[inside]
    n_c = comp.shape[0]
    L, rhs = _normal_equations(n_c, s, d, m)
    keep = np.flatnonzero(np.arange(n_c) != local[root])
    # The grounded Laplacian is symmetric positive definite: a symmetric fill-reducing order
    # (minimum degree on A^T + A) factorises it ~3x faster than spsolve's default for 10,000 robots.
    lu = splu(L[keep][:, keep].tocsc(), permc_spec="MMD_AT_PLUS_A", options={"SymmetricMode": True})
    sol = np.asarray(lu.solve(rhs[keep]), dtype=np.float64)
    sol = sol.reshape(-1, 2)
    p = np.zeros((n_c, 2))
    p[keep] = sol
    pos[comp] = p
    return pos, reached


def lsq_positions_pieces(
    n: int,
    src: IntArray,
    dst: IntArray,
    meas: FloatArray,
    roots: IntArray,
    weights: FloatArray | None = None,
) -> FloatArray:
    """Least-squares positions of every piece of the measurement graph at once.

    Same as ``lsq_positions`` for each piece, with ``roots`` (one robot of every piece, each at the
    origin of its piece's frame), but one sparse factorisation for all the pieces together (the
    Laplacian is block diagonal), so the cost does not grow with the number of pieces. Robots
    without any measurement must be among the roots. ``weights`` (E,) > 0 weigh each
    measurement's squared misfit (None: all 1). Returns (n, 2) positions, metres.
    """
    pos = np.zeros((n, 2))
    if src.shape[0] == 0:
        return pos
    L, rhs = _normal_equations(n, src, dst, meas, weights)
    grounded = np.zeros(n, dtype=bool)
    grounded[roots] = True
    keep = np.flatnonzero(~grounded)
    if keep.shape[0] == 0:
        return pos
    Lk = L[keep][:, keep].tocsr()
    b = rhs[keep]
    # A wrong identification pairs far-apart robots: its graph is no longer planar, a direct
    # factorisation fills in (0.7 s for 3,000 robots, more beyond) while conjugate gradients
    # converge in tens of steps on such a well-mixed graph. A right one is a planar mesh: the
    # factorisation is fast (0.09 s for 10,000) and CG slow. Try CG briefly, then factorise.
    # (Below _CG_MIN_ROBOTS even a dense factorisation is quick, and CG's steps cost more.)
    solved = False
    sol = np.zeros_like(b)
    if keep.shape[0] >= _CG_MIN_ROBOTS:
        jacobi = sp.diags(1.0 / Lk.diagonal())
        for j in range(2):
            x, info = cg(Lk, b[:, j], rtol=_CG_RTOL, atol=0.0, M=jacobi, maxiter=_CG_MAXITER)
            if info != 0:
                break
            sol[:, j] = x
        else:
            solved = True
    if not solved:
        lu = splu(Lk.tocsc(), permc_spec="MMD_AT_PLUS_A", options={"SymmetricMode": True})
        sol = np.asarray(lu.solve(b), dtype=np.float64)
    pos[keep] = sol.reshape(-1, 2)
    return pos


def robust_positions_pieces(
    n: int,
    src: IntArray,
    dst: IntArray,
    meas: FloatArray,
    roots: IntArray,
    bounds: FloatArray,
) -> FloatArray:
    """Positions of every piece that give way to a measurement far off the rest (beyond the paper).

    Minimises sum_e rho(|p_dst - p_src - meas_e| / bounds_e), with Huber's rho: quadratic up to a
    threshold k, linear beyond. Each misfit is counted in units of its measurement's noise bound
    ``bounds`` (E,) > 0, metres (a longer measurement, whose compass error turns it further, has
    the larger bound). k comes from the measurements, as Huber's M-estimator takes it from a
    robust scale: ``HUBER_MEDIANS`` (1.5) times the median misfit of the least squares weighted
    by bounds^-2, within [0.1, 1] bounds. Misfits like most of the others' count as in least
    squares (noise within its bounds gives nearly its map); one far beyond them counts linearly,
    so the map leaves it off rather than spread its error over every robot near it, and of two
    measurements that disagree with nothing else to decide, the one with the larger bound
    yields. The loss is convex (no local minimum but the best). Solved by iteratively
    reweighted least squares from that weighted map (the weights bounds_e^-2 min(1, k / u_e) for
    a misfit of u_e bounds) until no position moves by more than a micrometre, or after 100
    solves (the same answer for the same measurements either way). Same pieces and roots as
    ``lsq_positions_pieces``; returns (n, 2) positions, metres.
    """
    scale = np.asarray(bounds, dtype=np.float64)
    if scale.shape != (src.shape[0],) or not bool(np.all(scale > 0.0)):
        raise ValueError("robust_positions_pieces: bounds must be (E,) and > 0")
    base = 1.0 / scale**2
    pos = lsq_positions_pieces(n, src, dst, meas, roots, base)
    if src.shape[0] == 0:
        return pos
    u = np.hypot(*(pos[dst] - pos[src] - meas).T) / scale
    k = float(np.clip(HUBER_MEDIANS * np.median(u), _HUBER_MIN, _HUBER_MAX))
    for _ in range(_ROBUST_ITERATIONS):
        w = base * np.minimum(1.0, k / np.maximum(u, 1e-12))
        new = lsq_positions_pieces(n, src, dst, meas, roots, w)
        moved = float(np.abs(new - pos).max())
        pos = new
        if moved < _ROBUST_TOL_M:
            break
        u = np.hypot(*(pos[dst] - pos[src] - meas).T) / scale
    return pos
