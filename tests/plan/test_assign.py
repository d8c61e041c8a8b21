import itertools
import math
import warnings

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

import fleetform.plan._assign as assign_module
from fleetform.geometry import jittered_fleet
from fleetform.plan import (
    PlanSafetyWarning,
    assign_fast,
    assign_min_length,
    assign_min_squared,
    assign_paper,
    assign_swap_stable,
    capt_bound,
    crossing_pairs,
    min_clearance,
    plan_formation,
    pyramid_frame,
    pyramid_pattern,
)
from fleetform.plan._assign import (
    _left_right,
    _top_bottom_left_right,
    lemma1_pair,  # an internal, checked here
)

STRATEGIES = ["paper", "min-length", "min-squared", "swap-stable", "fast"]

coord = st.floats(-20, 20, allow_nan=False, allow_infinity=False)


@st.composite
def fleets(draw, min_n=1, max_n=15, sep=0.5):
    n = draw(st.integers(min_n, max_n))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    pts: list[np.ndarray] = []
    while len(pts) < n:
        q = rng.uniform(-3 * math.sqrt(n), 3 * math.sqrt(n), 2)
        if all(np.hypot(*(q - r)) >= sep for r in pts):
            pts.append(q)
    return np.array(pts)


def _slots(p):
    f = pyramid_frame(p)
    pat = pyramid_pattern(len(p))
    return f, f.to_common(pat.slots - pat.slots.mean(axis=0))


@settings(max_examples=60, deadline=None)
@given(fleets(), st.sampled_from(STRATEGIES))
def test_assignment_is_a_permutation(p, strategy):
    plan = plan_formation(p, strategy=strategy, radius=0.0)
    assert sorted(plan.assignment.tolist()) == list(range(len(p)))
    assert plan.leader == int(np.flatnonzero(plan.assignment == 0)[0])


@settings(max_examples=40, deadline=None)
@given(fleets(min_n=2, max_n=12), st.sampled_from(STRATEGIES), st.integers(0, 2**31))
def test_relabelling_robots_relabels_the_plan(p, strategy, seed):
    perm = np.random.default_rng(seed).permutation(len(p))
    a = plan_formation(p, strategy=strategy, radius=0.0)
    b = plan_formation(p[perm], strategy=strategy, radius=0.0)
    assert_allclose(b.slots, a.slots, atol=1e-9)
    assert_allclose(b.assignment, a.assignment[perm])
    assert b.stats.total_distance == pytest.approx(a.stats.total_distance)


def _well_posed(p):
    # The pyramid frame is defined up to the documented degenerate cases (isotropic covariance,
    # vanishing third moment); equivariance is a property of well-posed fleets.
    q = p - p.mean(axis=0)
    w, v = np.linalg.eigh(q.T @ q / len(p))
    skew = np.mean((q @ v[:, 1]) ** 3)
    return w[1] - w[0] > 1e-3 * w[1] and abs(skew) > 1e-3 * w[1] ** 1.5


@settings(max_examples=40, deadline=None)
@given(
    fleets(min_n=3, max_n=12),
    st.sampled_from(STRATEGIES),
    st.floats(-math.pi, math.pi),
    coord,
    coord,
)
def test_rotating_and_translating_the_fleet_moves_the_plan(p, strategy, angle, tx, ty):
    assume(_well_posed(p))
    c, s = math.cos(angle), math.sin(angle)
    rot = np.array([[c, -s], [s, c]])
    t = np.array([tx, ty])
    a = plan_formation(p, strategy=strategy, radius=0.0)
    b = plan_formation(p @ rot.T + t, strategy=strategy, radius=0.0)
    assert_allclose(b.slots, a.slots @ rot.T + t, atol=1e-6)
    assert_allclose(b.assignment, a.assignment)
    assert_allclose(b.distances, a.distances, atol=1e-6)


@settings(max_examples=60, deadline=None)
@given(fleets(min_n=1, max_n=7, sep=0.2))
def test_min_length_equals_brute_force_and_never_crosses(p):
    _, slots = _slots(p)
    a = assign_min_length(p, slots)
    got = np.hypot(*(p - slots[a]).T).sum()
    best = min(
        np.hypot(*(p - slots[list(perm)]).T).sum() for perm in itertools.permutations(range(len(p)))
    )
    assert got == pytest.approx(best, rel=1e-12, abs=1e-12)
    assert len(crossing_pairs(p, slots[a])) == 0


@settings(max_examples=60, deadline=None)
@given(fleets(min_n=2, max_n=15, sep=2.0))
def test_min_squared_meets_the_capt_bound(p):
    # Starts at least Delta = 2 m apart, slots at least 2 m apart (spacing 2, 30 degrees): under the
    # synchronised schedule robots stay at least Delta / sqrt(2) apart.
    plan = plan_formation(p, strategy="min-squared", radius=0.0, schedule="synchronized")
    assert plan.stats.min_clearance >= 2.0 / math.sqrt(2) - 1e-9


@settings(max_examples=60, deadline=None)
@given(fleets(min_n=2, max_n=15, sep=0.1))
def test_paper_matches_each_combined_subgroup_by_lemma1(p):
    f, slots = _slots(p)
    sp = f.from_common(p)
    qp = f.from_common(slots)
    a = assign_paper(sp, qp)
    leader = int(np.argmin(np.hypot(*(sp - qp[0]).T)))
    assert a[leader] == 0
    members = np.delete(np.arange(len(p)), leader)
    rest = len(p) - 1
    inv = np.argsort(a)
    n_left = int(np.clip(np.count_nonzero(sp[members, 0] < 0), rest // 2, rest - rest // 2))
    ml, mr = _left_right(sp[members, 0], n_left)
    tl, tr = _left_right(qp[1:, 0], n_left)
    for mem, tgt in ((members[ml], 1 + tl), (members[mr], 1 + tr)):
        rm = _top_bottom_left_right(sp, mem)
        rs = _top_bottom_left_right(qp, tgt)
        for k in range(0, rm.size, 2):
            pm, ps = rm[k : k + 2], rs[k : k + 2]
            assert set(a[pm]) == set(ps)  # each combined sub-group matched inside itself
            if pm.size == 2:
                keep = lemma1_pair(sp[pm[0]], sp[pm[1]], qp[ps[0]], qp[ps[1]])
                assert (a[pm[0]] == ps[0]) == keep
    assert len(inv) == len(p)


def test_lemma1_prefers_shorter_then_smaller_max():
    p, q = np.array([0.0, 0.0]), np.array([1.0, 0.0])
    f, g = np.array([0.0, 1.0]), np.array([1.0, 1.0])
    assert lemma1_pair(p, q, f, g)
    assert not lemma1_pair(p, q, g, f)
    # aligned points (Fig. 12(b)): equal totals, the smaller longest edge wins
    p, q, f, g = (np.array([x, 0.0]) for x in (0.0, 1.0, 2.0, 3.0))
    assert lemma1_pair(p, q, f, g)  # edges 2 and 2 vs 3 and 1


@pytest.mark.parametrize("n", [800, 3000])
def test_fast_is_near_optimal_and_crossing_free(n):
    rng = np.random.default_rng(n)
    side = int(math.ceil(math.sqrt(n)))
    g = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n] * 1.5
    p = g + rng.uniform(-0.3, 0.3, g.shape)
    rng.shuffle(p)
    _, slots = _slots(p)
    a = assign_fast(p, slots)
    assert sorted(a.tolist()) == list(range(n))
    assert len(crossing_pairs(p, slots[a])) == 0
    exact = assign_min_length(p, slots)
    cost = np.hypot(*(p - slots[a]).T).sum()
    best = np.hypot(*(p - slots[exact]).T).sum()
    assert cost <= best * 1.01


@pytest.mark.parametrize("sampled", [False, True])
@pytest.mark.parametrize("kind", ["grid", "starts inside slots", "translated"])
def test_fast_cut_into_parts_stays_crossing_free_and_near_optimal(kind, sampled, monkeypatch):
    # Large fleets are cut into parts first; parts of 200 make a 1,200-robot fleet take that path
    # (several levels of cuts), including the ham-sandwich cut when every line off the middle has
    # more members than slots on one side (a translation the 16 directions do not line up with).
    # Sampled: directions are ranked on a sample, as for fleets above 2 * _CUT_SAMPLE.
    monkeypatch.setattr(assign_module, "_FAST_PART", 200)
    if sampled:
        monkeypatch.setattr(assign_module, "_CUT_SAMPLE", 100)
    rng = np.random.default_rng(7)
    n = 1200
    if kind == "grid":
        side = int(math.ceil(math.sqrt(n)))
        g = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n] * 1.5
        p = g + rng.uniform(-0.3, 0.3, g.shape)
        _, slots = _slots(p)
    elif kind == "translated":
        p = rng.uniform(0, 40, (n, 2))
        shift = 25.0 * np.array([np.cos(np.radians(37)), np.sin(np.radians(37))])
        slots = p + shift + rng.normal(0, 0.5, (n, 2))
    else:
        r = np.sqrt(rng.uniform(0, 1, n)) * 20.0
        th = rng.uniform(0, 2 * np.pi, n)
        inner = np.column_stack([r * np.cos(th), r * np.sin(th)])
        outer = np.column_stack([(r + 40.0) * np.cos(th + 1), (r + 40.0) * np.sin(th + 1)])
        p, slots = inner, outer
    parts: list = []
    guide = assign_module._coarse_flow(p, slots)
    assign_module._cut_into_parts(p, slots, guide, np.arange(n), np.arange(n), parts)
    assert len(parts) >= 4
    assert all(m.size == h.size for m, h in parts)
    a = assign_fast(p, slots)
    assert sorted(a.tolist()) == list(range(n))
    assert len(crossing_pairs(p, slots[a])) == 0
    best = np.hypot(*(p - slots[assign_min_length(p, slots)]).T).sum()
    assert np.hypot(*(p - slots[a]).T).sum() <= best * 1.03


def test_min_squared_is_the_exact_squared_optimum():
    rng = np.random.default_rng(0)
    p = rng.uniform(0, 6, (6, 2))
    _, slots = _slots(p)
    a = assign_min_squared(p, slots)
    got = ((p - slots[a]) ** 2).sum()
    best = min(((p - slots[list(q)]) ** 2).sum() for q in itertools.permutations(range(6)))
    assert got == pytest.approx(best)


@given(
    n=st.integers(0, 400),
    size=st.sampled_from([1, 3, 8, 64]),
    seed=st.integers(0, 2**31 - 1),
)
def test_clusters_partition_into_leaves_of_size_with_the_remainder_last(n, size, seed):
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(n, 2)) * rng.uniform(0.1, 10.0, 2)
    leaves = assign_module._clusters(p, size)
    assert sorted(np.concatenate(leaves).tolist()) == list(range(n))
    assert all(leaf.size == size for leaf in leaves[:-1])
    assert size <= leaves[-1].size < 2 * size or (n < size and leaves[-1].size == n)
    _, centroids = assign_module._clusters_and_centroids(p, size)
    expect = [p[leaf].mean(axis=0) for leaf in leaves[:-1]]
    assert np.allclose(centroids.reshape(-1, 2), np.reshape(expect, (-1, 2)))


@given(
    nx=st.integers(5, 40),
    ny=st.integers(2, 6),
    size=st.integers(3, 8),
    seed=st.integers(0, 2**31 - 1),
)
def test_clusters_split_tied_lattice_columns_in_one_piece(nx, ny, size, seed):
    # Wide lattice: the principal axis is x and every column ties along it. Where a split falls
    # inside a column, each side must take one run of it (in y), not a scattered subset.
    g = np.stack(np.meshgrid(np.arange(nx), np.arange(ny)), -1).reshape(-1, 2) * [1.0, 0.1]
    g = g[np.random.default_rng(seed).permutation(len(g))]
    for leaf in assign_module._clusters(g, size):
        for x in np.unique(g[leaf, 0]):
            ys = np.sort(g[leaf][g[leaf, 0] == x, 1])
            column = np.sort(g[g[:, 0] == x, 1])
            first = int(np.searchsorted(column, ys[0]))
            assert np.array_equal(column[first : first + ys.size], ys)


def _grid(n, rng):
    side = int(math.ceil(math.sqrt(n)))
    g = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n] * 1.5
    p = g + rng.uniform(-0.3, 0.3, g.shape)
    rng.shuffle(p)
    return p


def _unstable_close_pairs(p, goals, reach):
    # All pairs, brute force: closer than `reach` at some moment of the synchronized motion and
    # able to lower the sum of squared distances by swapping goals.
    i, j = np.triu_indices(len(p), 1)
    ds, dw = p[i] - p[j], (goals[i] - p[i]) - (goals[j] - p[j])
    den = np.einsum("ij,ij->i", dw, dw)
    u = np.clip(-np.einsum("ij,ij->i", ds, dw) / np.where(den > 0, den, 1.0), 0.0, 1.0)
    close = np.hypot(*(ds + u[:, None] * dw).T) < reach
    gain = -np.einsum("ij,ij->i", p[i] - p[j], goals[i] - goals[j])
    return int(np.count_nonzero(close & (gain > 0)))


@pytest.mark.parametrize("start", ["multilevel", "min-length", "random"])
def test_swap_stable_keeps_the_capt_bound_from_any_start(start, monkeypatch):
    # Above _FAST_EXACT_MAX the strategy starts from the multilevel scheme; here that start is also
    # replaced by a poor one (the min-length plan, whose robots pass within centimetres, or a
    # random permutation) with the neighbour swaps off, so that the exhaustive certificate loop
    # alone must leave no close pair that gains by a swap, and so CAPT's bound.
    monkeypatch.setattr(assign_module, "_FAST_EXACT_MAX", 50)
    rng = np.random.default_rng(3)
    p = _grid(400, rng)
    _, slots = _slots(p)
    if start != "multilevel":
        first = assign_min_length(p, slots) if start == "min-length" else rng.permutation(400)
        monkeypatch.setattr(assign_module, "_multilevel", lambda *_a, **_k: first.copy())
        monkeypatch.setattr(assign_module, "_neighbour_swaps", lambda *_a: None)
    a = assign_swap_stable(p, slots)
    assert sorted(a.tolist()) == list(range(400))
    bound = capt_bound(p, slots)
    assert bound > 0.6  # starts >= 0.9 m apart, slots 2 m
    assert _unstable_close_pairs(p, slots[a], bound) == 0
    z = np.zeros(400)
    clearance, _, _ = min_clearance(p, slots[a], z, z + 1.0)
    assert clearance >= bound
    if start != "random":  # from a random start the swaps only repair, they do not optimise
        exact = ((p - slots[assign_min_squared(p, slots)]) ** 2).sum()
        assert ((p - slots[a]) ** 2).sum() <= exact * (1.02 if start == "multilevel" else 1.1)


@pytest.mark.parametrize("n", [2000, pytest.param(3000, marks=pytest.mark.slow)])
def test_swap_stable_is_near_the_squared_optimum_and_safe(n):
    rng = np.random.default_rng(n)
    p = _grid(n, rng)
    _, slots = _slots(p)
    a = assign_swap_stable(p, slots)
    z = np.zeros(n)
    clearance, _, _ = min_clearance(p, slots[a], z, z + 1.0)
    assert clearance >= capt_bound(p, slots) > 0.4
    exact = ((p - slots[assign_min_squared(p, slots)]) ** 2).sum()
    assert ((p - slots[a]) ** 2).sum() <= exact * 1.01


def test_auto_above_the_exact_size_is_swap_stable_and_safe():
    p = jittered_fleet(1600, rng=4)
    plan = plan_formation(p)
    assert plan.strategy == "swap-stable"
    assert plan.stats.safe
    assert plan.stats.guaranteed_clearance is not None
    assert plan.stats.min_clearance >= plan.stats.guaranteed_clearance >= 2 * plan.radius


@pytest.mark.parametrize("n", [2, 40, 300])
def test_auto_up_to_the_exact_size_is_the_exact_capt_plan(n):
    p = jittered_fleet(n, rng=n)
    auto = plan_formation(p)
    assert auto.strategy == "min-squared"
    assert auto.assignment.tolist() == assign_min_squared(p, auto.slots).tolist()


@pytest.mark.parametrize(
    "kwargs",
    [
        {"strategy": "fast"},
        {"strategy": "paper"},
        {"strategy": "min-length"},
        {"schedule": "leader-first"},
        {"obstacles": [[40.0, 40.0]]},
    ],
)
def test_only_capt_plans_claim_a_guaranteed_clearance(kwargs):
    p = jittered_fleet(12, rng=5)
    assert plan_formation(p, **kwargs).stats.guaranteed_clearance is None
    assert plan_formation(p).stats.guaranteed_clearance == pytest.approx(
        capt_bound(p, _slots(p)[1])
    )


def test_a_lone_robot_claims_nothing_and_its_plan_is_json():
    import json

    from fleetform.plan import plan_to_json

    plan = plan_formation([[1.0, 2.0]])
    assert plan.stats.guaranteed_clearance is None
    json.dumps(plan_to_json(plan), allow_nan=False)


def test_a_certificate_cut_short_claims_no_guarantee(monkeypatch):
    # The round bound stops the loop before the min-length start is repaired: no bound is claimed
    # (whatever the exact check then finds).
    monkeypatch.setattr(assign_module, "_FAST_EXACT_MAX", 50)
    monkeypatch.setattr(assign_module, "_SWAP_ROUNDS_MAX", 0)
    p = _grid(400, np.random.default_rng(3))
    first = assign_min_length(p, _slots(p)[1])
    monkeypatch.setattr(assign_module, "_multilevel", lambda *_a, **_k: first.copy())
    monkeypatch.setattr(assign_module, "_neighbour_swaps", lambda *_a: None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PlanSafetyWarning)
        plan = plan_formation(p, strategy="swap-stable")
    assert plan.stats.guaranteed_clearance is None
    assert not assign_module.swap_stable(p, plan.slots)[1]
