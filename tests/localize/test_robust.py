"""The common frame by the robust method: one measurement far off the rest moves the map little."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fleetform.localize import (
    NoiseBounds,
    Report,
    localize,
    neighbours_in_range,
    random_fleet,
    simulate_reports,
)
from fleetform.localize._frame import lsq_positions_pieces, robust_positions_pieces
from fleetform.profile import get_profile

# The first search of `fleetform mission --robots 6 --seed 103` (simulated NAOs, 2026-12-25):
# robot 3 sees robot 2 at 0.90 m and robot 1, 1.87 m away behind robot 2, at 1.29 m (its box
# took in robot 2's orange), and robot 1 measures robot 3 as short. Robot 3 sees nobody else.
SEED_103_REPORTS = [
    (0, [(1.3004, -0.7779), (1.2517, -0.0905), (0.1020, -1.1959), (0.4532, -0.5358)]),
    (1, [(0.8332, 0.4596), (0.8269, -0.2126), (-0.3043, -0.9481), (-0.4465, 0.5422),
         (-0.2455, -1.2765)]),
    (2, [(-0.0411, -0.8960), (1.1163, 0.7463), (-0.1481, 1.5152), (0.3058, 0.9730)]),
    (3, [(0.0606, 0.8963), (0.2387, 1.2665)]),
    (4, [(-1.3094, 0.7619), (-0.0144, 0.6658), (-1.1308, -0.7157), (-0.8284, 0.2082)]),
    (5, [(-0.8322, -0.4613), (-1.2546, 0.0624), (0.0309, -0.6658)]),
]  # fmt: skip
SEED_103_TRUTH = np.array(
    [
        (-0.1873, -0.2757),
        (0.2654, -0.8216),
        (-0.035, -1.7723),
        (-0.0909, -2.6593),
        (1.1014, -1.037),
        (1.0879, -0.3701),
    ]
)
NOISE = NoiseBounds(position_noise=0.1, orientation_noise_deg=1.0)


def _nao_localize(method: str):
    prof = get_profile("nao")
    reports = [Report(id=i, neighbors=np.array(v)) for i, v in SEED_103_REPORTS]
    return localize(
        reports,
        epsilon=prof.epsilon,
        sensing_range=prof.sensing_range,
        noise=prof.noise_bounds(),
        method=method,
    )


def _worst_error(loc, truth: np.ndarray) -> float:
    ref = truth - truth[loc.common_frame_robot]
    return float(np.hypot(*(loc.positions - ref).T).max())


def test_a_box_that_took_in_another_nao_moves_the_robust_map_little():
    lsq, robust = _nao_localize("lsq"), _nao_localize("robust")
    assert lsq.ready and robust.ready
    # the same identification: only the positions differ
    assert robust.neighbor_ids == lsq.neighbor_ids and robust.pairs.tolist() == lsq.pairs.tolist()
    assert robust.method == "robust"
    # least squares spread the 0.57 m the loop 1-2-3 stays open over robot 3's two pairs and put
    # it (the mission's leader) 0.35 m off; the robust map trusts the shorter pair, 3-2 (0.086
    # m off: within the followers' 0.32 m gate, and the mission succeeds)
    assert _worst_error(lsq, SEED_103_TRUTH) > 0.3
    assert _worst_error(robust, SEED_103_TRUTH) < 0.1
    # the pair measured short both ways is far off the robust map, and only it
    assert {(r, j) for r, j, _, _ in robust.far_off} == {(3, 1), (1, 4)}
    assert all(m > 2 * b for _, _, m, b in robust.far_off)
    assert lsq.far_off == ()  # (least squares spread it: nothing stands out)


def test_the_mission_localizes_by_the_robust_method():
    from fleetform.mission import LocalizeSettings

    settings_ = LocalizeSettings.from_profile(get_profile("nao"))
    assert settings_.method == "robust"
    assert LocalizeSettings(0.3, 1.45, None).method == "lsq"  # (the 2D study gives its own)


@pytest.mark.parametrize("seed", range(8))
def test_one_pair_measured_short_both_ways_moves_the_robust_map_far_less(seed):
    # The longest pair of two robots that each see 4 or more: both its measurements 20 % short
    # (0.6-0.7 m), as a camera whose box takes in a nearer robot's orange measures. The noise
    # elsewhere is within the bounds. How far each map moves from its own uncorrupted map:
    # the robust one by less than half of what least squares does (0.10-0.44 of it, 20 seeds).
    n = 12
    p = random_fleet(n, rng=seed)
    reports = sorted(
        simulate_reports(p, position_noise=0.1, orientation_noise_deg=1.0, rng=seed + 50),
        key=lambda r: r.id,
    )
    truth = neighbours_in_range(p, 3.625)
    pairs = [
        (i, k)
        for i in range(n)
        for k in truth[i]
        if i < k and len(truth[i]) >= 4 and len(truth[k]) >= 4
    ]
    i, k = max(pairs, key=lambda t: float(np.hypot(*(p[t[1]] - p[t[0]]))))
    X = [r.neighbors.copy() for r in reports]
    X[i][list(truth[i]).index(k)] *= 0.8
    X[k][list(truth[k]).index(i)] *= 0.8
    short = [Report(id=r.id, neighbors=X[r.id]) for r in reports]
    moved = {}
    for method in ("lsq", "robust"):
        before = localize(reports, method=method, noise=NOISE)
        after = localize(short, method=method, noise=NOISE)
        assert after.ready and after.neighbor_ids == before.neighbor_ids
        moved[method] = float(np.hypot(*(after.positions - before.positions).T).max())
    assert moved["robust"] < 0.5 * moved["lsq"], moved


@pytest.mark.parametrize("n", [6, 10, 20, 50])
def test_noise_within_its_bounds_is_never_far_off(n):
    # The paper's noise, every error within its bound: the maps leave measurements up to about
    # 1.4 bounds off, never twice (40 fleets of 6-50 robots when written).
    for seed in range(5):
        p = random_fleet(n, rng=3000 + seed)
        reports = simulate_reports(p, position_noise=0.2, orientation_noise_deg=1.0, rng=seed)
        for method in ("lsq", "robust"):
            assert localize(reports, method=method).far_off == ()


def test_robust_keeps_what_localize_keeps():
    # a single robot; a fleet in two pieces; no noise bounds (misfits in epsilon / 2; no far_off)
    one = localize([Report(id=7, neighbors=np.zeros((0, 2)))], method="robust")
    assert one.ready and one.positions.tolist() == [[0.0, 0.0]]
    a = random_fleet(5, rng=1)
    b = random_fleet(5, rng=2) + 100.0
    reports = simulate_reports(np.vstack([a, b]), position_noise=0.1, rng=3)
    for noise in (NOISE, None):
        robust = localize(reports, method="robust", noise=noise)
        lsq = localize(reports, method="lsq", noise=noise)
        assert robust.components == lsq.components and len(robust.components) == 2
        got, want = robust.partial_positions(), lsq.partial_positions()
        assert np.array_equal(np.isnan(got), np.isnan(want))
        assert np.nanmax(np.abs(got - want)) < 0.2
    assert localize(reports, method="robust", noise=None).far_off == ()


def test_robust_with_the_ids_given():
    # identification "given": robot 9's report leaves out one robot it saw (that robot's
    # detection of 9 is one-sided, placed from its side); the pair i-k measured 20 % short both
    # ways moves the robust map less than least squares
    p = random_fleet(10, rng=4)
    reports = simulate_reports(
        p, position_noise=0.05, orientation_noise_deg=1.0, rng=5, with_ids=True
    )
    X = {r.id: r.neighbors.copy() for r in reports}
    ids = {r.id: list(r.neighbor_ids) for r in reports}
    X[9], ids[9] = X[9][1:], ids[9][1:]
    truth = neighbours_in_range(p, 3.625)
    i = max(range(10), key=lambda j: len(truth[j]))
    k = max(truth[i], key=lambda j: len(truth[j]))
    X[i][ids[i].index(k)] *= 0.8
    X[k][ids[k].index(i)] *= 0.8
    short = [Report(id=r, neighbors=X[r], neighbor_ids=tuple(ids[r])) for r in range(10)]
    err = {}
    for method in ("lsq", "robust"):
        loc = localize(short, method=method, identification="given", noise=NOISE)
        assert loc.ready and any(by == "predicted" for row in loc.identified_by for by in row)
        ref = p - p[loc.common_frame_robot]
        err[method] = float(np.hypot(*(loc.positions - ref).T).max())
    assert err["robust"] < err["lsq"], err


@pytest.mark.parametrize("n", [2, 3, 6, 20])
def test_exact_measurements_give_the_fleet_itself(n):
    p = random_fleet(n, rng=n)
    loc = localize(simulate_reports(p), method="robust", noise=NOISE)
    assert loc.ready
    ref = p - p[loc.common_frame_robot]
    assert np.hypot(*(loc.positions - ref).T).max() < 1e-6


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(3, 15))
def test_the_answer_does_not_depend_on_the_order_of_reports_or_neighbours(seed, n):
    p = random_fleet(n, rng=seed)
    reports = simulate_reports(p, position_noise=0.1, orientation_noise_deg=1.0, rng=seed + 1)
    a = localize(reports, method="robust", noise=NOISE)
    rng = np.random.default_rng(seed)
    shuffled = []
    for r in reversed(reports):
        order = rng.permutation(r.count)
        shuffled.append(Report(id=r.id, neighbors=r.neighbors[order]))
    b = localize(shuffled, method="robust", noise=NOISE)
    np.testing.assert_allclose(a.partial_positions(), b.partial_positions(), atol=1e-5)
    # far_off names each detection by its index in its own report
    for (ra, ja, ma, _), (rb, jb, mb, _) in zip(a.far_off, b.far_off, strict=True):
        assert ra == rb and abs(ma - mb) < 1e-5
        moved = next(s for s in shuffled if s.id == rb).neighbors[jb]
        assert np.allclose(moved, next(r for r in reports if r.id == ra).neighbors[ja])


def test_misfits_within_a_tenth_of_their_bound_give_the_weighted_least_squares():
    # Huber's loss is quadratic up to a tenth of each bound: measurements that agree that well
    # weigh 1 / bound^2 each, as the weighted least squares does.
    rng = np.random.default_rng(0)
    n = 5
    p = rng.uniform(0, 2, size=(n, 2))
    src = np.array([0, 1, 2, 3, 0, 1], dtype=np.int64)
    dst = np.array([1, 2, 3, 4, 2, 4], dtype=np.int64)
    meas = p[dst] - p[src] + rng.uniform(-1e-4, 1e-4, size=(6, 2))
    bounds = np.full(6, 0.1)
    roots = np.array([0], dtype=np.int64)
    got = robust_positions_pieces(n, src, dst, meas, roots, bounds)
    want = lsq_positions_pieces(n, src, dst, meas, roots, 1.0 / bounds**2)
    np.testing.assert_allclose(got, want, atol=1e-9)


def test_bounds_must_be_positive_one_per_measurement():
    src = np.array([0], dtype=np.int64)
    dst = np.array([1], dtype=np.int64)
    meas = np.array([[1.0, 0.0]])
    roots = np.array([0], dtype=np.int64)
    for bad in (np.array([0.0]), np.array([0.1, 0.1])):
        with pytest.raises(ValueError, match="bounds"):
            robust_positions_pieces(2, src, dst, meas, roots, bad)


def test_the_command_line_lists_the_far_off_measurements(tmp_path, capsys):
    from fleetform.cli import main

    src = tmp_path / "r.json"
    src.write_text(
        json.dumps(
            [
                {"id": i, "count": len(v), "neighbors": [list(x) for x in v]}
                for i, v in SEED_103_REPORTS
            ]
        )
    )
    argv = ["localize", str(src), "--json", "--profile", "nao", "--method", "robust"]
    try:
        main(argv)
    except SystemExit as exc:
        assert exc.code in (0, None)
    doc = json.loads(capsys.readouterr().out)
    assert doc["ready"]
    # [robot, neighbour index in its report, misfit, bound]: robot 3's second detection (robot 1)
    # and robot 1's fifth (robot 3) are the pair measured short both ways
    worst = {(r, j) for r, j, _, _ in doc["far_off"][:2]}
    assert worst == {(3, 1), (1, 4)}
    assert all(m > b for _, _, m, b in doc["far_off"])


def test_far_off_is_empty_with_the_chain_and_without_division_by_zero_bounds():
    # the chain piles errors up along itself (clean fleets of 40 robots listed 19): nothing said
    p = random_fleet(40, rng=3)
    reports = simulate_reports(p, position_noise=0.2, orientation_noise_deg=1.0, rng=3)
    assert localize(reports, method="chain").far_off == ()
    # noise bounds of 0 m and 0 degrees: the misfits are compared without dividing by zero
    # (pytest turns the warning into an error)
    two = [
        {"id": 0, "count": 1, "neighbors": [[1.0, 0.0]]},
        {"id": 1, "count": 1, "neighbors": [[-1.01, 0.0]]},
        {"id": 2, "count": 0, "neighbors": []},
    ]
    for method in ("lsq", "robust"):
        loc = localize(two, method=method, noise=NoiseBounds(0.0, 0.0), sensing_range=None)
        assert len(loc.far_off) <= 2
