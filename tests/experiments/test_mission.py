import csv
import dataclasses
import math

import numpy as np
import pytest

from fleetform.errors import InputError
from fleetform.experiments import MissionConfig, NoiseModel, simulate_mission
from fleetform.experiments._mission import _study_params
from fleetform.experiments._study import run_study

NOISELESS = NoiseModel(distance=0.0, trajectory=0.0, heading=0.0)


@pytest.mark.parametrize("n", range(3, 16))
def test_noiseless_run_reaches_the_exact_pyramid(n):
    r = simulate_mission(MissionConfig(robots=n, noise=NOISELESS), n)
    assert r.success and not r.contact.collided
    assert r.errors.r_d.size == n - 1
    np.testing.assert_allclose(r.errors.r_d, 0.0, atol=1e-9)
    np.testing.assert_allclose(r.errors.r_phi, 0.0, atol=1e-9)
    np.testing.assert_allclose(r.path.final, r.targets, atol=1e-9)


@pytest.mark.parametrize("method", ["lsq", "chain"])
def test_recorded_errors_equal_what_the_geometry_gives(method):
    cfg = MissionConfig(robots=10, method=method)
    r = simulate_mission(cfg, 11)
    q = r.path.final
    back = -np.array([math.cos(r.beta), math.sin(r.beta)])
    phi_e = math.radians(cfg.angle_deg)
    assert r.errors.r_d.size == 9
    for k, (i, j) in enumerate(zip(r.errors.follower, r.errors.parent, strict=True)):
        v = q[i] - q[j]
        d = float(np.hypot(*v))
        assert r.errors.r_d[k] == pytest.approx((d - cfg.spacing) / cfg.spacing, abs=1e-12)
        unsigned = math.acos(np.clip(np.dot(v, back) / d, -1, 1))
        assert abs(phi_e * (1 + r.errors.r_phi[k])) == pytest.approx(unsigned, abs=1e-9)
        # The parent is the robot in the parent slot of the follower's slot.
        assert r.parent_slot[r.slot_of_robot[i]] == r.slot_of_robot[j]
    # With noise the robots do not end exactly on their targets. How far off they may be is
    # bounded open loop and, against the parent, closed loop (the next tests).
    assert np.hypot(*(q - r.targets).T).min() > 0.0


@pytest.mark.parametrize("method", ["lsq", "chain"])
def test_open_loop_robots_miss_their_targets_by_their_own_errors_only(method):
    # Open loop, robot i walks slot - estimate from where it truly stands, so it ends off its
    # target (world frame, through the common-frame robot c) by its localization error relative
    # to c's, which ``localization_error`` records, plus its one walk's error: at most
    # trajectory x d_e along and 2 sin(heading x theta_e / 2) x the walk across.
    cfg = MissionConfig(robots=10, method=method, closed_loop=False)
    assert cfg.noise.orientation_deg == 0.0  # no compass term in either bound below
    turn = cfg.noise.heading * cfg.theta_e
    for seed in range(4):
        r = simulate_mission(cfg, seed)
        assert not r.failure
        walk = np.array([t.distance for t in sorted(r.plan.trajectories, key=lambda t: t.robot)])
        walk_bound = cfg.noise.trajectory * cfg.spacing + walk * 2.0 * math.sin(turn / 2.0)
        miss = np.hypot(*(r.path.final - r.targets).T)
        assert (miss <= r.localization_error + walk_bound + 1e-9).all()
        # ... and the localization error itself at most N - 1 measurements' errors of rho each:
        # the chain adds one per hop, least squares averages such path sums (robot by robot, the
        # bound is checked in tests/localize/test_localize.py::test_round_trip).
        rho = cfg.noise.distance * cfg.spacing
        assert (r.localization_error <= (cfg.robots - 1) * rho + 1e-9).all()


@pytest.mark.parametrize("gain", [None, 1.0, 0.5])
def test_closed_loop_followers_end_within_the_correction_bound_of_their_parents(gain):
    # Closed loop, one round: follower i measures its parent j (which has corrected already:
    # layers go from the front) as m = o + n, o = p_j - p_i, |n| <= rho (the mean of samples
    # within rho), and walks k (m - desired) with that walk's errors w, |w| <= k |m - desired|
    # (trajectory + 2 sin(heading x theta_e / 2)). Its offset error e0 = o - desired becomes
    # (1 - k) e0 - k n - w: at most (1 - k)|e0| + k rho + |w|, plus the deadband (no walk).
    cfg = MissionConfig(robots=12, correction_gain=gain)
    assert cfg.closed_loop and cfg.correction_rounds == 1 and cfg.noise.orientation_deg == 0.0
    k = cfg.resolved_correction_gain()
    rho = cfg.noise.distance * cfg.spacing
    walk = cfg.noise.trajectory + 2.0 * math.sin(cfg.noise.heading * cfg.theta_e / 2.0)
    deadband = _study_params(cfg).correction_deadband_m  # the study's
    worst = 0.0
    for seed in range(5):
        r = simulate_mission(cfg, seed)
        assert not r.failure
        path = r.path
        first = next(t0 for name, t0, _ in path.phases if name == "correction")
        before = path.positions[np.searchsorted(path.times, first, side="right") - 1]
        after = path.final
        slots = np.asarray(r.plan.slots, dtype=np.float64)
        robot_in = {int(s): i for i, s in enumerate(r.slot_of_robot)}
        for i, s in enumerate(r.slot_of_robot):
            parent = int(r.parent_slot[s])
            if parent < 0:
                continue
            j = robot_in[parent]
            desired = slots[parent] - slots[s]
            e0 = float(np.hypot(*(after[j] - before[i] - desired)))
            e1 = float(np.hypot(*(after[j] - after[i] - desired)))
            bound = (1 - k) * e0 + k * rho + k * (e0 + rho) * walk + deadband
            assert e1 <= bound + 1e-9
            worst = max(worst, e1 / bound)
    assert worst > 0.2  # the bound is not vacuous: some follower comes near it


def test_walking_noise_moves_robots_only_within_its_bounds():
    # Exact localization, walking errors only: every robot ends within the walking bounds.
    noise = NoiseModel(distance=0.0, trajectory=0.1, heading=0.05)
    cfg = MissionConfig(robots=10, noise=noise)
    r = simulate_mission(cfg, 5)
    dist = np.array([t.distance for t in r.plan.trajectories])
    miss = np.hypot(*(r.path.final - r.targets).T)
    bound = 0.1 * cfg.spacing + dist * math.sin(0.05) + 1e-9
    assert (miss <= bound).all()


def test_obstacle_runs_never_let_a_robot_overlap_an_obstacle():
    cfg = MissionConfig(robots=8, obstacles=7)
    built = 0
    for seed in range(6):
        r = simulate_mission(cfg, seed)
        assert r.contact.obstacle_collisions == []
        assert r.contact.min_robot_obstacle >= 2 * cfg.radius - 1e-9
        assert r.obstacle is not None
        if r.failure:
            continue  # (a run may fail, and say so; it must still never touch an obstacle)
        built += 1
        # The final pyramid holds N robots in the N-robot pattern, every slot once.
        assert sorted(r.slot_of_robot.tolist()) == list(range(8))
    assert built >= 5  # all six built when this was written


def test_noiseless_obstacle_run_builds_the_exact_pyramid_away_from_obstacles():
    cfg = MissionConfig(
        robots=8,
        obstacles=7,
        noise=dataclasses.replace(NOISELESS, translation_distance=0.0, translation_heading=0.0),
    )
    done = 0
    for seed in range(4):
        r = simulate_mission(cfg, seed)
        if r.failure:
            continue
        done += 1
        np.testing.assert_allclose(r.errors.r_d, 0.0, atol=1e-9)
        np.testing.assert_allclose(r.errors.r_phi, 0.0, atol=1e-9)
        gap = np.hypot(*(r.targets[:, None, :] - r.obstacles[None, :, :]).transpose(2, 0, 1))
        assert gap.min() >= 2 * cfg.radius
    assert done >= 3


def test_closed_loop_correction_shrinks_the_errors():
    cfg = MissionConfig(robots=10)
    assert cfg.closed_loop  # fleetform's default; the paper's method is open loop
    open_ = run_study(dataclasses.replace(cfg, closed_loop=False), 20, 3).summary()
    closed = run_study(cfg, 20, 3).summary()
    assert closed["r_d_abs_p95"] < 0.8 * open_["r_d_abs_p95"]
    assert closed["r_phi_abs_p95"] < 0.8 * open_["r_phi_abs_p95"]
    assert closed["collision_runs"] == 0


@pytest.mark.parametrize("sensing_range", [None, 6.0])
def test_closed_loop_correction_shrinks_the_errors_among_obstacles(sensing_range):
    # the correction's parents are observed within the study's range (everyone without one):
    # a range of 0 m once left every parent out of sight, and closed loop did nothing
    cfg = MissionConfig(robots=8, obstacles=7, sensing_range=sensing_range)
    open_ = run_study(dataclasses.replace(cfg, closed_loop=False), 20, 3).summary()
    closed = run_study(cfg, 20, 3).summary()
    assert closed["r_d_abs_p95"] < 0.5 * open_["r_d_abs_p95"]
    assert closed["r_phi_abs_p95"] < 0.5 * open_["r_phi_abs_p95"]
    assert closed["collision_runs"] == 0


def test_default_correction_gain_weighs_the_measurement_against_the_walks():
    # Kalman gain P / (P + R): near 0.9 with the paper's walking noise, a third without it (least
    # squares, 10 robots), so the correction does not add the measurement's noise to a precise
    # walk: closed loop is then better than open loop, and better than walking the whole offset.
    quiet = NoiseModel(distance=0.1, trajectory=0.0, heading=0.0)
    cfg = MissionConfig(robots=10, noise=quiet)
    assert cfg.resolved_correction_gain() == pytest.approx(1 / 3)
    assert 0.85 < MissionConfig(robots=10).resolved_correction_gain() < 0.95
    assert MissionConfig(correction_gain=0.5).resolved_correction_gain() == 0.5
    assert cfg.to_dict()["correction_gain_resolved"] == pytest.approx(1 / 3)
    summaries = {
        name: run_study(dataclasses.replace(cfg, **kw), 30, 5).summary()
        for name, kw in (
            ("open", {"closed_loop": False}),
            ("whole", {"correction_gain": 1.0}),
            ("kalman", {}),
        )
    }
    for key in ("r_d_abs_p95", "r_phi_abs_p95"):
        assert summaries["kalman"][key] < summaries["open"][key]
        assert summaries["kalman"][key] < summaries["whole"][key]
    with pytest.raises(InputError, match="correction gain"):
        MissionConfig(correction_gain=1.5)


def test_same_seed_same_summary_whatever_the_workers():
    cfg = MissionConfig(robots=6)
    one = run_study(cfg, 6, 42, workers=1)
    two = run_study(cfg, 6, 42, workers=2)
    assert one.summary() == two.summary()
    assert one.csv_text() == two.csv_text()
    other = run_study(cfg, 6, 43, workers=1)
    assert other.summary() != one.summary()


def test_run_success_needs_every_follower_within_the_threshold():
    # success_rate counts runs whose every follower is within 30 % (and nothing collided);
    # followers_within_threshold pools the followers, as the paper's "mainly within" does.
    study = run_study(MissionConfig(robots=10), runs=12, seed=4)
    s = study.summary()
    for rec in study.records:
        ok = bool((np.abs(rec.r_d) <= 0.3).all() and (np.abs(rec.r_phi) <= 0.3).all())
        assert rec.success == (ok and not rec.collided and not rec.failure)
    within = (np.abs(study.r_d) <= 0.3) & (np.abs(study.r_phi) <= 0.3)
    assert s["followers_within_threshold"] == pytest.approx(within.mean())
    assert s["followers_within_threshold"] >= s["success_rate"] - 1e-12


def _no_later_walk_noise(relocalize):
    # Noisy observations and noisy basic-pyramid walks; the translation and refill walks exact.
    return MissionConfig(
        robots=8,
        obstacles=7,
        noise=NoiseModel(
            distance=0.1,
            trajectory=0.1,
            heading=0.05,
            translation_distance=0.0,
            translation_heading=0.0,
        ),
        procedure=dataclasses.replace(
            MissionConfig().procedure, refill_noise="translation", relocalize=relocalize
        ),
        closed_loop=False,
    )


def test_relocalized_obstacle_walks_start_from_where_robots_are_seen():
    # Seen again before the translation, a robot walks from where it stands: the basic walks'
    # errors do not reach the final pattern, only the new observations' (lsq, a few cm). Planned
    # from dead reckoning (open loop) the same runs keep every basic walk's error.
    seen_worst, blind_worst, rounds = [], [], []
    for seed in range(3):
        seen = simulate_mission(_no_later_walk_noise(True), seed)
        blind = simulate_mission(_no_later_walk_noise(False), seed)
        assert not seen.failure and not blind.failure
        assert seen.obstacle.direction != "none"
        rounds.append(seen.obstacle.relocalized)
        assert blind.obstacle.relocalized == 0
        seen_worst.append(max(seen.errors.max_abs()))
        blind_worst.append(max(blind.errors.max_abs()))
        assert seen.contact.obstacle_collisions == []
    assert max(seen_worst) < 0.06
    assert max(seen_worst) < 0.5 * max(blind_worst)
    assert all(r >= 1 for r in rounds) and max(rounds) == 2


def test_relocalization_registers_on_the_obstacles():
    # The new common frame is another robot's fixed frame; the estimates come back in the first
    # one, within the observation noise of the truth moved by the first frame's offset.
    from fleetform.experiments._observe import observe_and_localize
    from fleetform.experiments._obstacles import relocalize

    cfg = MissionConfig(robots=8, obstacles=7)
    rng = np.random.default_rng(9)
    robots = rng.uniform(-4, 4, (8, 2)) + np.arange(8)[:, None] * [1.3, 0.0]
    obstacles = rng.uniform(-4, 4, (7, 2)) + np.arange(7)[:, None] * [0.0, 1.4]
    p_common, c = observe_and_localize(cfg, np.vstack([robots, obstacles]), rng)
    to_common = p_common[c] - np.vstack([robots, obstacles])[c]
    moved = robots + [0.7, -0.4]
    seen = relocalize(cfg, moved, obstacles, p_common[8:], rng)
    assert seen is not None
    miss = np.hypot(*(seen - (moved + to_common)).T)
    assert miss.max() < 0.2


def test_basic_plan_choice_weighs_robot_and_obstacle_clearance_alike():
    # A plan that keeps 1.0 m from the obstacle but lets two robots pass 0.43 m apart loses to
    # one whose every clearance is 0.9 m; among equally wide plans the shorter one wins.
    from types import SimpleNamespace as NS

    from fleetform.experiments._obstacles import choose_basic_plan

    def plan(paths, rr, length):
        trajs = [NS(start=np.array(a, float), goal=np.array(b, float)) for a, b in paths]
        return NS(
            trajectories=trajs, stats=NS(safe=rr >= 0.4, min_clearance=rr, total_distance=length)
        )

    obstacle = np.array([[0.0, 0.0]])
    far_but_tight = plan([((-1.0, 1.0), (1.0, 1.0))], 0.43, 10.0)
    wide = plan([((-1.0, 0.9), (1.0, 0.9))], 0.9, 12.0)
    wide_short = plan([((-1.0, 0.9), (1.0, 0.9))], 0.9, 11.0)
    unsafe = plan([((-1.0, 3.0), (1.0, 3.0))], 0.3, 5.0)
    assert choose_basic_plan([far_but_tight, wide, unsafe], obstacle) is wide
    assert choose_basic_plan([far_but_tight, wide, wide_short], obstacle) is wide_short


def test_a_run_is_plain_json_with_null_where_nothing_was_approached():
    import json

    run = simulate_mission(MissionConfig(robots=1, obstacles=2), 3)
    doc = run.to_json(seed=3)
    assert json.loads(json.dumps(doc, allow_nan=False)) == doc  # plain values, no inf or NaN
    assert doc["seed"] == 3 and doc["min_robot_robot"] is None  # one robot: nobody to approach
    assert doc["parameters"]["robots"] == 1


def test_a_study_run_of_150_robots_that_all_see_each_other_builds_the_pyramid():
    """The paper's setting (everyone sees everyone) at 150 robots: 22,350 detections. It took 71 s
    and 14 GB before the sound identification tested a bounded subset per pair, and 200 robots
    were killed for memory; now a few seconds."""
    run = simulate_mission(MissionConfig(robots=150), np.random.default_rng(3))
    assert not run.failure
    assert run.success and not run.contact.collided
    assert run.errors.r_d.size == 149


def test_a_sensing_range_limits_what_each_member_observes():
    """Beyond the paper: with ``sensing_range`` each member reports only those within it, and
    localization uses it as a sharp range; a dense enough fleet still builds the pyramid."""
    from fleetform.experiments._observe import study_localize_settings, study_reports
    from fleetform.geometry import distances

    config = MissionConfig(robots=120, sensing_range=6.0)
    rng = np.random.default_rng(3)
    everyone = rng.uniform(-10, 10, (120, 2))
    settings = study_localize_settings(config, everyone)
    assert settings.sensing_range == 6.0 and settings.noise.sharp_range
    reports = study_reports(config, everyone, settings.sensing_range, rng)
    d = distances(everyone, everyone)
    for r in reports:
        assert r.count == int(np.count_nonzero(d[r.id] <= 6.0)) - 1
    result = simulate_mission(config, np.random.default_rng(1))
    assert result.success and result.failure in (None, "")
    everyone_sees_all = simulate_mission(MissionConfig(robots=120), np.random.default_rng(1))
    assert everyone_sees_all.success


def test_a_range_too_short_to_see_anybody_fails_the_run_with_its_reason():
    result = simulate_mission(MissionConfig(robots=30, sensing_range=0.5), np.random.default_rng(0))
    assert not result.success
    assert result.failure == (
        "localization: nobody sees anybody (30 robots, 1 search): every robot has no neighbour "
        "within its range"
    )


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf, 1e7])
def test_a_sensing_range_must_be_a_positive_length(bad):
    with pytest.raises(InputError, match="sensing range"):
        MissionConfig(sensing_range=bad)


@pytest.mark.parametrize(
    ("failure", "kind"),
    [
        (
            "localization: nobody sees anybody (10 robots, 1 search): every robot has no "
            "neighbour within its range",
            "localization: nobody sees anybody",
        ),
        (
            "localization (members 0..7 robots, 8..14 obstacles): the fleet is not connected: "
            "robot(s) 4 have no identified neighbour; pair graph in 2 pieces",
            "localization: the fleet is not connected",
        ),
        ("refill: no robot can reach a free slot", "refill: no robot can reach a free slot"),
        (
            "localization: the identification disagrees with its map in 15 place(s), some "
            "identities are likely wrong",
            "localization: the identification disagrees with its map in N place(s), some "
            "identities are likely wrong",
        ),
        (
            "localization: 10 detection(s) fit two identifications and are left unidentified, "
            "the fleet in 6 pieces",
            "localization: N detection(s) fit two identifications and are left unidentified, "
            "the fleet in N pieces",
        ),
        ("an error beyond 30 %", "an error beyond 30 %"),
        (
            "no obstacle-free translation path to either side",
            "no obstacle-free translation path to either side",
        ),
    ],
)
def test_a_failure_is_counted_by_its_phase_and_cause_without_its_numbers(failure, kind):
    from fleetform.experiments._study import failure_kind

    assert failure_kind(failure) == kind


def test_a_study_counts_why_its_runs_failed_most_common_first():
    from fleetform.experiments._study import RunRecord, StudyResult

    def record(run, *, success=False, collided=False, failure=""):
        return RunRecord(
            run=run,
            success=success,
            collided=collided,
            robot_collisions=int(collided),
            obstacle_collisions=0,
            min_robot_robot=1.0,
            min_robot_obstacle=math.inf,
            r_d=np.zeros(0) if failure else np.array([0.5]),
            r_phi=np.zeros(0) if failure else np.array([0.1]),
            localization_error_max=math.nan,
            guard_stops=0,
            direction="",
            strategy="",
            total_distance=math.nan,
            failure=failure,
        )

    cut = "localization: the fleet is not connected: robot(s) {} have no identified neighbour"
    records = [
        record(0, success=True),
        record(1),  # ran to its end, an error beyond the threshold
        record(2, failure=cut.format(4)),
        record(3, collided=True),
        record(4, failure=cut.format(7)),
    ]
    study = StudyResult(config=MissionConfig(robots=2), seed=0, records=records)
    assert study.failure_counts() == [
        ("localization: the fleet is not connected", 2),
        ("an error beyond 30 %", 1),
        ("a contact", 1),
    ]
    assert study.summary()["failure_kinds"] == dict(study.failure_counts())
    rows = list(csv.DictReader(study.csv_text().splitlines()))
    columns = ("r_d_abs_max", "r_phi_abs_max", "r_d_abs_mean", "r_phi_abs_mean")
    assert [rows[1][c] for c in columns] == ["0.5", "0.1", "0.5", "0.1"]  # measured
    assert [rows[2][c] for c in columns] == ["", "", "", ""]  # not measured: empty, never 0


def test_the_paper_frame_method_has_nothing_to_identify_as_the_papers_simulation():
    """The paper's simulation assumes the common frame given (Section 5.1): `paper-frame` (the
    paper's method with the members' ids known) never fails at localization, where the `paper`
    method's Algorithm 2 is refused by the map check in some runs; the same noise draws, run for
    run (the ids are given with the numbers, not drawn)."""
    from fleetform.experiments import PAPER_METHODS, PAPER_SETTINGS, run_study

    noise = PAPER_SETTINGS["setting1"]
    framed = run_study(MissionConfig(noise=noise, **PAPER_METHODS["paper-frame"]), runs=40, seed=3)
    paper = run_study(MissionConfig(noise=noise, **PAPER_METHODS["paper"]), runs=40, seed=3)
    assert not any(r.failure.startswith("localization") for r in framed.records)
    assert any(r.failure.startswith("localization") for r in paper.records)
    # everyone sees everyone: the chain places each member in one hop from the root, within
    # the observation's disc of 0.1 d_e = 0.2 m
    assert max(r.localization_error_max for r in framed.records) <= 0.2 + 1e-9
