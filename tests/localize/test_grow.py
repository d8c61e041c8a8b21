"""localize: growing the map with forced moves for large noisy fleets (issue 3, beyond the paper)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fleetform.errors import InputError
from fleetform.localize import (
    DEFAULT_SENSING_RANGE,
    localize,
    neighbours_in_range,
    random_fleet,
    simulate_reports,
)
from fleetform.localize._grow import grow_pairs

PAPER_NOISE = {"position_noise": 0.2, "orientation_noise_deg": 1.0}


def test_a_large_noisy_fleet_is_identified_by_growing_the_map():
    # 150 robots at the paper's noise: a detection has dozens of Eq. (9) candidates and the
    # pairwise checks go wrong in places; the grown map (asked for: it is experimental) gets every
    # identity right here, and "auto" does not use it.
    p_world = random_fleet(150, rng=1)
    reps = simulate_reports(p_world, rng=2, **PAPER_NOISE)
    assert localize(reps).identification != "grow"
    loc = localize(reps, identification="grow")
    assert loc.identification == "grow"
    assert loc.ready and loc.disagreements == 0
    assert [list(g) for g in loc.neighbor_ids] == neighbours_in_range(p_world)
    ref = p_world - p_world[loc.common_frame_robot]
    assert np.hypot(*(loc.positions - ref).T).max() < 0.3


@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_forced_moves_are_right_at_the_simulations_typical_noise(seed):
    # With the simulation's noise every identity the grown map gives is right and robots it
    # cannot force stay unplaced (not proven for noise at the edge of the bounds: see _grow).
    p_world = random_fleet(60, rng=seed)
    reps = simulate_reports(p_world, rng=seed + 1, **PAPER_NOISE)
    owner = np.repeat(np.arange(60), [r.count for r in reps])
    X = np.concatenate([r.neighbors for r in reps])
    pairs, placed = grow_pairs(X, owner, 60, 0.6, DEFAULT_SENSING_RANGE)
    truth = np.concatenate([np.array(t, dtype=np.int64) for t in neighbours_in_range(p_world)])
    assert (truth[pairs[:, 0]] == owner[pairs[:, 1]]).all()
    assert (truth[pairs[:, 1]] == owner[pairs[:, 0]]).all()
    assert placed.sum() >= 50


def test_grow_needs_a_sensing_range():
    reps = simulate_reports(random_fleet(5, rng=3), rng=4)
    with pytest.raises(InputError, match="needs a sensing range"):
        localize(reps, identification="grow", sensing_range=None)
    assert localize(reps, identification="grow").ready
