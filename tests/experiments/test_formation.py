import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from fleetform.experiments import formation_errors
from fleetform.geometry import rot2

D_E = 2.0
PHI_E = math.radians(30.0)
# Three slots in the pyramid frame: leader, its left and right children.
SLOTS_P = np.array(
    [
        [0.0, 0.0],
        [-D_E * math.sin(PHI_E), -D_E * math.cos(PHI_E)],
        [D_E * math.sin(PHI_E), -D_E * math.cos(PHI_E)],
    ]
)
PARENT = np.array([-1, 0, 0])


def _to_common(p: np.ndarray, beta: float, origin: np.ndarray) -> np.ndarray:
    # Eq. (13): common = [[sin b, cos b], [-cos b, sin b]] @ pyramid + origin.
    r = np.array([[math.sin(beta), math.cos(beta)], [-math.cos(beta), math.sin(beta)]])
    return p @ r.T + origin


@pytest.mark.parametrize("beta", [0.0, 0.7, math.pi / 2, -2.5])
def test_exact_pyramid_has_zero_errors(beta):
    by_slot = _to_common(SLOTS_P, beta, np.array([3.0, -1.0]))
    slot_of_robot = np.array([2, 0, 1])
    pos = by_slot[slot_of_robot]
    e = formation_errors(pos, slot_of_robot, PARENT, SLOTS_P, beta, D_E, PHI_E)
    assert_allclose(e.r_d, 0.0, atol=1e-12)
    assert_allclose(e.r_phi, 0.0, atol=1e-12)
    assert set(e.parent.tolist()) == {1}


def test_errors_follow_the_geometry():
    beta = 0.4
    pos = _to_common(SLOTS_P, beta, np.zeros(2))
    # Stretch the left child's offset by 10 % and turn it 3 degrees further from the axis.
    lead = pos[0]
    v = pos[1] - lead
    turn = math.radians(3.0)
    # The left child lies at -x in the pyramid frame; further from the axis is clockwise there
    # when the backward axis points "down" (check by recomputing the unsigned angle).
    for sign in (1.0, -1.0):
        moved = lead + 1.1 * rot2(sign * turn) @ v
        p = pos.copy()
        p[1] = moved
        e = formation_errors(p, np.arange(3), PARENT, SLOTS_P, beta, D_E, PHI_E)
        back = -np.array([math.cos(beta), math.sin(beta)])
        unsigned = math.acos(np.dot(moved - lead, back) / np.linalg.norm(moved - lead))
        k = int(np.flatnonzero(e.follower == 1)[0])
        assert e.r_d[k] == pytest.approx(0.1)
        assert e.r_phi[k] == pytest.approx((unsigned - PHI_E) / PHI_E)
        assert abs(e.r_phi[k]) == pytest.approx(turn / PHI_E)


def test_follower_on_the_wrong_side_is_far_off():
    pos = _to_common(SLOTS_P, 0.0, np.zeros(2))
    p = pos.copy()
    p[1], p[2] = pos[2], pos[1]  # the children swapped places
    e = formation_errors(p, np.arange(3), PARENT, SLOTS_P, 0.0, D_E, PHI_E)
    assert_allclose(e.r_phi, -2.0, atol=1e-12)
    assert not e.within(0.3)
