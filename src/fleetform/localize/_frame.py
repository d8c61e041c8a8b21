"""The common frame (Section 4.1.3, Eq. (10)): positions from relative-position measurements.

Every fixed frame is parallel to every other, so a measurement ``m`` of robot k seen from robot i
says ``p_k - p_i = m`` (translations only). The common frame is the fixed frame of one robot
(``root``), whose position is the origin.

* ``chain_positions`` -- the paper: breadth-first from the root along neighbour pairs, Eq. (10)
  ``p_j = p_i + x_ij`` with the parent's own measurement x_ij.
* ``lsq_positions`` -- beyond the paper: every measurement at once, linear least squares over the
  pair graph (the normal equations are a graph Laplacian, solved as a sparse system).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.sparse.csgraph import breadth_first_order
from scipy.sparse.linalg import spsolve

__all__ = ["chain_positions", "lsq_positions"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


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
    n_e = s.shape[0]
    # Incidence matrix A (E x n_c): row e is p_d - p_s; normal equations A^T A p = A^T m.
    rows = np.repeat(np.arange(n_e), 2)
    cols = np.column_stack([d, s]).ravel()
    vals = np.tile([1.0, -1.0], n_e)
    A = sp.csr_matrix((vals, (rows, cols)), shape=(n_e, n_c))
    L = (A.T @ A).tocsc()
    rhs = A.T @ m
    keep = np.flatnonzero(np.arange(n_c) != local[root])
    sol = spsolve(L[keep][:, keep].tocsc(), rhs[keep])
    sol = np.asarray(sol, dtype=np.float64).reshape(-1, 2)
    p = np.zeros((n_c, 2))
    p[keep] = sol
    pos[comp] = p
    return pos, reached
