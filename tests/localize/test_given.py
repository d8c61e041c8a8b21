"""Identification "given": robots that tell each other apart (a tag each, or a simulation's
ground truth, as the paper's own simulation assumes the common frame given, Section 5.1) name
the robots they saw, and the detections are paired by those ids."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fleetform.errors import InputError
from fleetform.localize import Report, localize, parse_reports, random_fleet, simulate_reports


def _given(n: int, seed: int) -> tuple[np.ndarray, list[Report]]:
    p = random_fleet(n, rng=seed)
    reports = simulate_reports(
        p, position_noise=0.2, orientation_noise_deg=1.0, rng=seed + 1, with_ids=True
    )
    return p, reports


@pytest.mark.parametrize("n", [3, 15, 120])
def test_the_ids_given_pair_every_detection_and_place_every_robot(n):
    p, reports = _given(n, 4)
    loc = localize(reports, identification="given")
    assert loc.ready and loc.identification == "given" and loc.must_search == ()
    # each detection is the robot its report names
    for r, seen in zip(reports, loc.neighbor_ids, strict=True):
        assert tuple(seen) == r.neighbor_ids
    truth = p - p[loc.common_frame_robot]
    assert np.hypot(*(loc.positions - truth).T).max() < 0.6  # the noise's few 0.2 m


def test_the_result_does_not_depend_on_the_order_of_the_neighbours():
    _, reports = _given(40, 2)
    rng = np.random.default_rng(0)
    shuffled = []
    for r in reports[::-1]:
        order = rng.permutation(r.count)
        ids = [r.neighbor_ids[k] for k in order] if r.neighbor_ids else []
        shuffled.append(Report(r.id, r.neighbors[order], neighbor_ids=ids))
    a = localize(reports, identification="given")
    b = localize(shuffled, identification="given")
    np.testing.assert_allclose(a.positions, b.positions, atol=1e-12)


def test_a_one_sided_detection_and_a_robot_without_a_report_stay_unpaired():
    """Robot 0 lists robot 1, which does not list it; robot 0 also names robot 9, which sent no
    report: neither is paired, and nothing is guessed."""
    reports = [
        Report(0, [[1.0, 0.0], [0.0, 1.0], [3.0, 3.0]], neighbor_ids=[1, 2, 9]),
        Report(1, [[-1.0, 1.0]], neighbor_ids=[2]),
        Report(2, [[0.0, -1.0], [1.0, -1.0]], neighbor_ids=[0, 1]),
    ]
    loc = localize(reports, identification="given", sensing_range=None)
    by = {
        r: dict(zip(ids, how, strict=True))
        for r, ids, how in zip(loc.ids, loc.neighbor_ids, loc.identified_by, strict=True)
    }
    assert by[0][2] == "neighbor-check" and by[2][0] == "neighbor-check"
    assert by[0][1] != "neighbor-check"  # robot 1 never said it saw robot 0
    assert loc.neighbor_ids[0][2] == -1  # robot 9 sent no report: not identified


def test_reports_without_ids_are_refused_for_given_naming_the_robots():
    p = random_fleet(5, rng=0)
    reports = simulate_reports(p, position_noise=0.2, orientation_noise_deg=1.0, rng=1)
    with pytest.raises(InputError, match=r"robot\(s\) 0, 1, 2, 3, 4 carry no neighbor_ids"):
        localize(reports, identification="given")


def test_neighbor_ids_go_through_json_and_bad_ones_are_refused_naming_the_robot():
    _, reports = _given(6, 1)
    docs = json.loads(json.dumps([r.to_json() for r in reports]))
    again = parse_reports(docs)
    assert [r.neighbor_ids for r in again] == [r.neighbor_ids for r in reports]
    assert "neighbor_ids" not in Report(0, [[1.0, 0.0]]).to_json()  # the paper's message
    bad = dict(docs[0], neighbor_ids=[docs[0]["id"], *docs[0]["neighbor_ids"][1:]])
    with pytest.raises(
        InputError, match=r"reports\[0\] \(robot 0\): field 'neighbor_ids': .*itself"
    ):
        parse_reports([bad, *docs[1:]])
    for ids, words in (([1], "1 neighbor_ids for 2 neighbors"), ([1, 1], "names robot 1 twice")):
        with pytest.raises(InputError, match=words):
            Report(0, [[1.0, 0.0], [0.0, 1.0]], neighbor_ids=ids)


def test_a_one_sided_detection_is_the_robot_its_report_names_not_the_nearest():
    """A detection of a robot that sent no report stays unidentified even with another robot
    standing near where it points (the prediction took that one, and moved the map), and the
    map check does not call the given ids wrong (a robot hidden behind another, unseen)."""
    reports = [
        Report(0, [[0.0, 1.0], [1.0, 0.0]], neighbor_ids=[1, 3]),  # 3 stands 0.4 m from 2
        Report(1, [[0.0, -1.0], [1.4, -1.0]], neighbor_ids=[0, 2]),
        Report(2, [[-1.4, 1.0]], neighbor_ids=[1]),
    ]
    loc = localize(reports, identification="given")
    assert loc.ready and loc.disagreements == 0 and not loc.unexplained
    assert loc.neighbor_ids[0] == (1, -1)
    truth = {0: (0.0, -1.0), 1: (0.0, 0.0), 2: (1.4, -1.0)}  # robot 1's frame, no noise
    np.testing.assert_allclose(loc.positions, [truth[i] for i in loc.ids], atol=1e-9)
    # a row whose middle robot hides the ends from each other: no "identities likely wrong"
    row = [
        Report(0, [[0.5, 0.0]], neighbor_ids=[1]),
        Report(1, [[-0.5, 0.0], [0.5, 0.0]], neighbor_ids=[0, 2]),
        Report(2, [[-0.5, 0.0], [0.5, 0.0]], neighbor_ids=[1, 3]),
        Report(3, [[-0.5, 0.0]], neighbor_ids=[2]),
    ]
    loc = localize(row, identification="given")
    assert loc.ready and loc.disagreements == 0 and loc.must_search == ()


def test_given_takes_no_rescans_and_no_set_of_ids():
    _, reports = _given(5, 0)
    with pytest.raises(InputError, match="takes no rescans"):
        localize(reports, identification="given", rescans=reports[:1])
    with pytest.raises(InputError, match="list of robot ids"):
        Report(0, [[1.0, 0.0], [0.0, 1.0]], neighbor_ids={1, 2})


def test_robots_that_find_each_other_by_camera_cannot_be_given_ids():
    """NAOs look alike: a mission of robots with cameras is refused "given" before any robot
    moves (it failed at the localize phase, after every robot had searched)."""
    from fleetform.mission import LocalizeSettings, run_mission

    with pytest.raises(InputError, match="identification must be one of"):
        LocalizeSettings(0.3, 1.45, None, identification="tags")
    settings = LocalizeSettings(0.3, 1.45, None, identification="given")
    with pytest.raises(InputError, match="robots that find each other by camera send none"):
        run_mission([object(), object()], localize=settings)
