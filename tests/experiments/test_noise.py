"""How the simulation draws the paper's noises (Section 5.1, footnote 2) and reads theta_e."""

import dataclasses
import math

import numpy as np
import pytest

from fleetform.errors import InputError
from fleetform.experiments import MissionConfig, NoiseModel, simulate_mission
from fleetform.experiments._observe import disc_error, noisy_reports


def _errors(draw: str, radius: float = 0.2) -> np.ndarray:
    rng = np.random.default_rng(5)
    p = np.random.default_rng(1).uniform(-4, 4, size=(30, 2))
    reps = noisy_reports(
        p,
        sensing_range=100.0,
        position_noise=radius,
        orientation_noise_deg=0.0,
        draw=draw,
        rng=rng,
    )
    out = []
    for r in reps:
        others = np.delete(np.arange(p.shape[0]), r.id)
        out.append(r.neighbors - (p[others] - p[r.id]))
    return np.vstack(out)


def test_relative_distance_error_is_uniform_in_plus_minus_radius_by_default():
    # delta_d_ij uniform in +-0.1 d_e, direction unlimited: the error's length is uniform in
    # [0, r], so its mean is r / 2 and a quarter of the errors are shorter than r / 4.
    e = _errors("magnitude")
    length = np.hypot(*e.T)
    assert length.size == 30 * 29
    assert length.max() <= 0.2 + 1e-12
    assert length.mean() == pytest.approx(0.1, abs=0.006)
    assert np.mean(length < 0.05) == pytest.approx(0.25, abs=0.03)
    # Directions are unlimited: both signs on both axes, no preferred direction.
    assert abs(e[:, 0].mean()) < 0.01 and abs(e[:, 1].mean()) < 0.01


def test_area_draw_is_uniform_over_the_disc():
    length = np.hypot(*_errors("area").T)
    assert length.max() <= 0.2 + 1e-12
    assert length.mean() == pytest.approx(2 * 0.2 / 3, abs=0.006)
    assert np.mean(length < 0.1) == pytest.approx(0.25, abs=0.03)


def test_area_draw_is_exactly_the_localize_simulation():
    from fleetform.localize import simulate_reports

    p = np.random.default_rng(2).uniform(-3, 3, size=(8, 2))
    kw = dict(sensing_range=50.0, position_noise=0.2, orientation_noise_deg=3.0)
    a = noisy_reports(p, draw="area", rng=np.random.default_rng(9), **kw)
    b = simulate_reports(p, rng=np.random.default_rng(9), **kw)
    for ra, rb in zip(a, b, strict=True):
        np.testing.assert_array_equal(ra.neighbors, rb.neighbors)


def test_compass_error_turns_every_observation_of_one_robot_alike():
    p = np.array([[0.0, 0.0], [0.0, 3.0], [3.0, 0.0]])
    reps = noisy_reports(
        p,
        sensing_range=10.0,
        position_noise=0.0,
        orientation_noise_deg=10.0,
        draw="magnitude",
        rng=np.random.default_rng(0),
    )
    for r in reps:
        true = p[np.delete(np.arange(3), r.id)] - p[r.id]
        turn = [
            math.atan2(t[0] * m[1] - t[1] * m[0], np.dot(t, m))
            for t, m in zip(true, r.neighbors, strict=True)
        ]
        assert turn[0] == pytest.approx(turn[1], abs=1e-12)
        assert abs(math.degrees(turn[0])) <= 10.0
        np.testing.assert_allclose(np.hypot(*r.neighbors.T), np.hypot(*true.T))


@pytest.mark.parametrize("draw", ["magnitude", "area"])
def test_disc_error_stays_in_the_disc(draw):
    rng = np.random.default_rng(3)
    e = np.array([disc_error(rng, 0.3, draw) for _ in range(2000)])
    assert np.hypot(*e.T).max() <= 0.3 + 1e-12


def test_theta_e_defaults_to_phi_e_and_is_recorded():
    cfg = MissionConfig()
    assert cfg.theta_e == pytest.approx(math.radians(30.0))
    assert MissionConfig(angle_deg=20.0).theta_e == pytest.approx(math.radians(20.0))
    one_rad = MissionConfig(noise=NoiseModel(theta_e=1.0))
    assert one_rad.theta_e == 1.0
    assert cfg.to_dict()["theta_e_rad"] == pytest.approx(math.radians(30.0))
    assert cfg.to_dict()["noise"]["distance_draw"] == "magnitude"


def test_heading_error_is_bounded_by_the_fraction_of_theta_e():
    # One robot walks a long way with heading noise only: its lateral miss is at most
    # walk * tan(0.05 theta_e) with theta_e = phi_e.
    noise = NoiseModel(distance=0.0, trajectory=0.0, heading=0.05)
    cfg = MissionConfig(robots=3, noise=noise, closed_loop=False)
    start = np.array([[-20.0, 0.0], [-20.0, 3.0], [-23.0, 0.0]])
    bound = math.radians(1.5)
    for seed in range(10):
        r = simulate_mission(cfg, seed, initial=start)
        walked = np.hypot(*(r.targets - start).T)
        miss = np.hypot(*(r.path.final - r.targets).T)
        assert (miss <= walked * math.tan(bound) + 1e-9).all()


@pytest.mark.parametrize("bad", [{"distance_draw": "gauss"}, {"theta_e": 0.0}, {"theta_e": 7.0}])
def test_bad_noise_draw_or_theta_e_is_refused(bad):
    with pytest.raises(InputError):
        dataclasses.replace(NoiseModel(), **bad)
