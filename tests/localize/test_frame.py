"""localize: the least-squares common frame of many pieces at once, and the map's close pairs."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from scipy.spatial import cKDTree

import fleetform.localize._frame as frame
from fleetform.localize import random_fleet
from fleetform.localize._frame import lsq_positions, lsq_positions_pieces
from fleetform.localize._localize import _close_pairs


def _pieces(n, src, dst):
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    _, label = connected_components(
        coo_matrix((np.ones(src.shape[0]), (src, dst)), shape=(n, n)), directed=False
    )
    return label, np.unique(label, return_index=True)[1]


@settings(max_examples=30, deadline=None)
@given(
    n=st.integers(2, 60),
    n_edges=st.integers(0, 150),
    seed=st.integers(0, 10_000),
    mesh=st.booleans(),
)
def test_all_pieces_at_once_equal_one_piece_at_a_time(n, n_edges, seed, mesh):
    rng = np.random.default_rng(seed)
    if mesh:  # a planar mesh (a right identification): the direct factorisation
        p = random_fleet(n, rng=seed)
        close = cKDTree(p).query_pairs(3.0, output_type="ndarray")
        keep = rng.random(close.shape[0]) < 0.8
        src, dst = close[keep, 0], close[keep, 1]
    else:  # random far-apart pairs (a wrong identification): conjugate gradients
        src = rng.integers(0, n, n_edges)
        dst = rng.integers(0, n, n_edges)
        ok = src != dst
        src, dst = src[ok], dst[ok]
    src = np.concatenate([src, dst]).astype(np.int64)
    dst = np.concatenate([dst, src[: src.shape[0] // 2]]).astype(np.int64)
    meas = rng.normal(0.0, 2.0, (src.shape[0], 2))
    label, first = _pieces(n, src, dst)
    roots = np.asarray(first, dtype=np.int64)
    direct = lsq_positions_pieces(n, src, dst, meas, roots)  # small: the factorisation
    with pytest.MonkeyPatch.context() as mp:  # conjugate gradients first, as for large fleets
        mp.setattr(frame, "_CG_MIN_ROBOTS", 0)
        iterative = lsq_positions_pieces(n, src, dst, meas, roots)
    for root in first.tolist():
        want, reached = lsq_positions(n, src, dst, meas, root)
        piece = label == label[root]
        assert reached[piece].all()
        assert_allclose(direct[piece], want[piece], atol=1e-9)
        assert_allclose(iterative[piece], want[piece], atol=1e-8)


def test_close_pairs_are_the_kd_tree_pairs_for_a_spaced_map():
    p = random_fleet(200, rng=5)
    want = cKDTree(p).query_pairs(3.025, output_type="ndarray")
    want = np.unique(np.sort(want, axis=1), axis=0)
    got = _close_pairs(p, 3.025, most=12)
    assert np.array_equal(got, want)
    # A map folded onto itself: at most most + 8 partners per robot are listed, not N^2 / 2.
    folded = np.random.default_rng(0).normal(0.0, 0.5, (2000, 2))
    assert _close_pairs(folded, 3.025, most=12).shape[0] <= 2000 * 20


def test_direct_factorisation_when_conjugate_gradients_give_up(monkeypatch):
    p = random_fleet(80, rng=2)
    close = cKDTree(p).query_pairs(3.0, output_type="ndarray")
    src = np.concatenate([close[:, 0], close[:, 1]]).astype(np.int64)
    dst = np.concatenate([close[:, 1], close[:, 0]]).astype(np.int64)
    meas = p[dst] - p[src] + np.random.default_rng(1).normal(0.0, 0.1, (src.shape[0], 2))
    roots = np.array([0], dtype=np.int64)
    monkeypatch.setattr(frame, "_CG_MIN_ROBOTS", 0)
    by_cg = lsq_positions_pieces(80, src, dst, meas, roots)
    monkeypatch.setattr(frame, "_CG_MAXITER", 1)
    by_lu = lsq_positions_pieces(80, src, dst, meas, roots)
    want, _ = lsq_positions(80, src, dst, meas, 0)
    assert_allclose(by_cg, want, atol=1e-8)
    assert_allclose(by_lu, want, atol=1e-10)
