"""The fleet's messages over Zenoh: lost, late, duplicated, foreign and dead."""

from __future__ import annotations

import time

import pytest

from fleetform.agent import ZenohLink, zenoh_config
from fleetform.mission._bus import REPORTS, RESCANS

from .conftest import endpoint, envelope, raw_session

pytestmark = pytest.mark.agent


def _pair(
    links: list[ZenohLink], size: int = 2, ep: str | None = None, **kw: object
) -> tuple[ZenohLink, ZenohLink]:
    ep = ep or endpoint()
    a = ZenohLink("t", 0, size, zenoh_config(listen=[ep]), wait_s=10.0, **kw)  # type: ignore[arg-type]
    links.append(a)
    b = ZenohLink("t", 1, size, zenoh_config(connect=[ep]), wait_s=10.0, **kw)  # type: ignore[arg-type]
    links.append(b)
    assert not a.wait_for([0, 1], 10.0) and not b.wait_for([0, 1], 10.0)
    return a, b


def _gather_at_once(
    fleet: str,
    size: int,
    joins: dict[str, tuple[ZenohLink, float]],
    leaving: frozenset[str] = frozenset(),
) -> dict[str, BaseException | int]:
    """Each agent's ``_gather`` (``joins``: name -> its link and join timeout), all at once in
    threads: what each returned or raised; the ``leaving`` close their link after (as their
    agents would on leaving)."""
    import threading

    from fleetform.agent._run import _gather

    outcomes: dict[str, BaseException | int] = {}

    def gather(name: str, link: ZenohLink, timeout_s: float) -> None:
        try:
            outcomes[name] = _gather(link, fleet, size, None, timeout_s)
        except BaseException as exc:  # noqa: BLE001 - the outcome is what the test reads
            outcomes[name] = exc
        if name in leaving:
            link.close()

    threads = [
        threading.Thread(target=gather, args=(name, *job), daemon=True)
        for name, job in joins.items()
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=30.0)
    return outcomes


def test_a_message_lost_or_sent_before_the_other_listened_is_fetched_again(links):
    a, b = _pair(links, drop=0.5, seed=3)
    for link in (a, b):
        link.clear(REPORTS)
    for k in range(3):
        a.publish(REPORTS, 0, {"id": 0, "count": 0, "neighbors": [], "k": k})
    got = b.receive(REPORTS, 1, expect={0: 3, 1: 0})
    assert [m.payload["k"] for m in got] == [0, 1, 2]
    # Asked again, received twice: still each message once.
    assert len(b.receive(REPORTS, 1, expect={0: 3})) == 3


def test_a_late_agent_fetches_what_was_published_before_it_came(links):
    ep = endpoint()
    a = ZenohLink("late", 0, 2, zenoh_config(listen=[ep]), wait_s=10.0)
    links.append(a)
    a.clear(RESCANS)
    for k in range(3):  # three searches made again: all three are fetched, not the last only
        a.publish(RESCANS, 0, {"id": 0, "k": k})
    time.sleep(0.2)
    b = ZenohLink("late", 1, 2, zenoh_config(connect=[ep]), wait_s=10.0)
    links.append(b)
    assert not b.wait_for([0, 1], 10.0)  # a receiver expects only senders it has seen alive
    b.clear(RESCANS)
    got = b.receive(RESCANS, 1, expect={0: 3})
    assert [(m.sender, m.payload["k"]) for m in got] == [(0, 0), (0, 1), (0, 2)]


def test_messages_of_the_next_epoch_wait_for_it(links):
    a, b = _pair(links)
    a.clear(REPORTS)
    a.clear(REPORTS)  # a is one observation ahead
    a.publish(REPORTS, 0, {"id": 0, "n": 2})
    b.clear(REPORTS)
    b.wait(0.3)
    assert b.receive(REPORTS, 1) == []  # not this observation's
    b.clear(REPORTS)
    assert [m.payload["n"] for m in b.receive(REPORTS, 1, expect={0: 1})] == [2]


def test_a_report_from_outside_the_roster_or_under_another_id_is_refused(links):
    ep = endpoint()
    a, b = _pair(links, ep=ep)
    a.clear(REPORTS)
    with raw_session(zenoh_config(connect=[ep])) as s:
        time.sleep(0.3)
        s.put("fleetform/t/reports/7", envelope(7, "reports", {"id": 7}))  # type: ignore[attr-defined]
        s.put("fleetform/t/reports/1", envelope(0, "reports", {"id": 0}))  # type: ignore[attr-defined]
        deadline = time.monotonic() + 5.0
        while a.refused < 2 and time.monotonic() < deadline:
            a.wait(0.05)
    assert a.refused >= 2
    assert a.receive(REPORTS, 0) == []


def test_a_dead_agent_is_seen_at_once(links):
    a, b = _pair(links)
    seen: list[tuple[int, float]] = []
    a.on_death(lambda j: seen.append((j, time.monotonic())))
    t0 = time.monotonic()
    b.close()
    deadline = t0 + 5.0
    while not seen and time.monotonic() < deadline:
        a.wait(0.05)
    assert seen and seen[0][0] == 1
    assert 1 not in a.alive()


def test_an_agent_publishes_only_its_own_messages(links):
    a, _b = _pair(links)
    with pytest.raises(Exception, match="cannot publish for robot 1"):
        a.publish(REPORTS, 1, {"id": 1})


def test_the_fleet_goes_on_without_a_dead_robot_only_when_its_trajectory_keeps_clear():
    from types import SimpleNamespace

    import numpy as np

    from fleetform.mission._agent import AgentFleet, _segment_distance

    assert _segment_distance(*map(np.array, ([0, 0], [1, 0], [0, 1], [1, 1]))) == 1.0
    assert _segment_distance(*map(np.array, ([0, 0], [1, 1], [0, 1], [1, 0]))) == 0.0
    fleet = AgentFleet.__new__(AgentFleet)
    fleet.on_death_policy, fleet.radius, fleet.gone = "continue", 0.2, set()
    fleet._plan_active = True  # walking under the agreed plan
    fleet.trajectories = {
        0: SimpleNamespace(start=(0.0, 0.0), goal=(0.0, 1.0)),
        1: SimpleNamespace(start=(2.0, 0.0), goal=(2.0, 1.0)),
        2: SimpleNamespace(start=(-1.0, 0.5), goal=(1.0, 0.5)),  # crosses robot 0's
    }
    assert not fleet._may_go_on(0)  # it may stand where robot 2 passes
    assert fleet._may_go_on(1)  # 1 m from robot 2's path at the closest
    assert not fleet._may_go_on(2)
    fleet.on_death_policy = "stop"
    assert not fleet._may_go_on(1)
    fleet.on_death_policy, fleet._plan_active = "continue", False  # a replan is under way
    assert not fleet._may_go_on(1)


def test_a_link_left_on_a_stop_does_not_wait_for_its_delayed_messages(links):
    """An agent told to stop (SIGTERM, at fleet up's --timeout) waited for every delayed message
    first: with --delay 1e9 it never ended, and fleet up waited 10 s for each agent in turn."""
    a, b = _pair(links, delay_s=5.0, seed=0)  # robot 0's first put waits 4.4 s (the seed's draw)
    with pytest.raises(KeyboardInterrupt), a:
        a.set_state({"attempt": 0, "seq": 1, "what": "start"})
        raise KeyboardInterrupt
    assert a._timers and all(t.is_alive() for t in a._timers)  # left, not waited for
    b.ask([0])
    b.wait(1.0)
    assert 0 not in b.states()  # nor sent after the link closed


def _mesh(links: list[ZenohLink], fleet: str, ids: list[int], size: int) -> list[ZenohLink]:
    """One link per id, each listening on its own endpoint and connecting to the earlier ones
    (as ``fleet up``'s agents do)."""
    eps: list[str] = []
    out = []
    for me in ids:
        eps.append(endpoint())
        config = zenoh_config(listen=[eps[-1]], connect=eps[:-1])
        out.append(ZenohLink(fleet, me, size, config, wait_s=10.0))
        links.append(out[-1])
    return out


def test_two_agents_with_one_id_both_leave_naming_it_and_the_others_are_told(links):
    """Two agents started as robot 0 (robot 2's given --id 0 by mistake): Zenoh merges their
    liveliness tokens, so the fleet saw one robot 0 and waited its whole --join-timeout for
    robot 2, saying only "robot(s) [2] did not join"."""
    from fleetform.errors import FleetformError, InputError

    first, other, twin = _mesh(links, "dup", [0, 1, 0], 3)
    t0 = time.monotonic()
    outcomes = _gather_at_once(
        "dup", 3, {"first": (first, 20.0), "twin": (twin, 20.0), "other": (other, 3.0)}
    )
    for name in ("first", "twin"):
        exc = outcomes[name]
        assert isinstance(exc, InputError), exc
        assert "another agent runs as robot 0 in fleet 'dup' too" in str(exc)
    assert time.monotonic() - t0 < 15.0  # the twins did not wait for robot 2's 20 s
    exc = outcomes["other"]
    assert isinstance(exc, FleetformError) and not isinstance(exc, InputError), exc
    assert "robot(s) [2] did not join" in str(exc)
    assert "robot(s) [0] were started in more than one agent" in str(exc)


def test_a_twin_whose_twin_left_first_still_leaves_naming_the_id(links):
    """Agents started as 0, 1, 0 by hand: the twin that found out first left, its token went,
    and the other waited out its whole --join-timeout, then said "robot(s) [0, 2] did not
    join", its own id among them."""
    from fleetform.agent._run import _gather
    from fleetform.errors import InputError

    first, _other, twin = _mesh(links, "left", [0, 1, 0], 3)
    deadline = time.monotonic() + 10.0
    saw = lambda link: 0 in link.ever_duplicated  # noqa: E731
    while not (saw(first) and saw(twin)) and time.monotonic() < deadline:
        twin.wait(0.05)
    assert saw(first) and saw(twin)  # the precondition: each saw the other
    with pytest.raises(InputError, match="another agent runs as robot 0 in fleet 'left'"):
        _gather(first, "left", 3, None, 20.0)
    first.close()
    while 0 in twin.duplicates() and time.monotonic() < deadline:  # its token gone
        twin.wait(0.05)
    t0 = time.monotonic()
    with pytest.raises(InputError, match="another agent runs as robot 0 in fleet 'left'"):
        _gather(twin, "left", 3, None, 20.0)
    assert time.monotonic() - t0 < 10.0  # at once, not after the 20 s join timeout


def test_agents_with_other_settings_leave_even_when_the_other_left_first(links):
    """The agent that found out first left, its settings token with it: the other, looking a
    moment later, found nothing to compare, woke its robot and failed at its first barrier."""
    from fleetform.agent._run import _check_settings
    from fleetform.errors import InputError

    a, b = _mesh(links, "set", [0, 1], 2)
    mine = {"profile": "p", "strategy": "auto", "schedule": "synchronized", "closed_loop": True}
    mine |= {"mission": "m", "localize": "l", "on_death": "stop"}
    theirs = {**mine, "closed_loop": False}
    a.announce_settings(mine)
    b.announce_settings(theirs)
    with pytest.raises(InputError, match=r"settings differ: robot\(s\) \[1\] started with anoth"):
        _check_settings(a, 2, mine)
    deadline = time.monotonic() + 10.0
    while not b.settings([0], 0.0)[0] and time.monotonic() < deadline:  # b heard a's token
        b.wait(0.05)
    a.close()  # the first to find out leaves
    while 0 in b.alive() and time.monotonic() < deadline:
        b.wait(0.05)
    with pytest.raises(InputError, match="closed/open loop than this robot's"):
        _check_settings(b, 2, theirs)


def test_an_agent_that_had_not_gathered_when_the_other_left_over_settings_names_them(links):
    """Agents started with other --on-death policies: the one that found out first left before
    the other had heard its size, and the other waited out its whole --join-timeout, then said
    "robot(s) [0] did not join ... (a missing robot's agent was not started ...)". Now the first
    says why it leaves, and the other names the settings at once."""
    from fleetform.agent._run import _check_settings, _gather
    from fleetform.errors import InputError

    a, b = _mesh(links, "late", [0, 1], 2)
    mine = {"profile": "p", "strategy": "auto", "schedule": "synchronized", "closed_loop": True}
    mine |= {"mission": "m", "localize": "l", "on_death": "stop"}
    theirs = {**mine, "on_death": "continue"}
    a.announce_settings(mine)
    b.announce_settings(theirs)
    with pytest.raises(InputError, match=r"settings differ: robot\(s\) \[1\] started with anoth"):
        _check_settings(a, 2, mine)
    a.close()  # it left before announcing its size: b cannot gather
    t0 = time.monotonic()
    with pytest.raises(InputError, match=r"robot\(s\) \[0\] started with another --on-death"):
        _gather(b, "late", 2, None, 20.0, theirs)
    assert time.monotonic() - t0 < 10.0  # at once, not after the 20 s join timeout


def test_an_agent_given_a_running_robots_id_leaves_and_the_fleet_goes_on(links):
    """The late twin leaves naming the id; the fleet it found still sees its robot 1 alive (the
    twin's token going did not look like robot 1's death)."""
    from fleetform.agent._run import _gather
    from fleetform.errors import InputError

    a, b, late = _mesh(links, "t", [0, 1, 1], 2)
    assert not a.wait_for([0, 1], 10.0) and not b.wait_for([0, 1], 10.0)
    deaths: list[int] = []
    a.on_death(deaths.append)
    with pytest.raises(InputError, match="another agent runs as robot 1"):
        _gather(late, "t", 2, None, 10.0)
    late.close()
    a.wait(0.5)
    assert deaths == [] and a.alive() == {0, 1}


def test_with_discovery_the_others_fail_naming_an_id_started_twice(links):
    """--discover S counted the twins' merged alive token as one robot: the others took a
    fleet of 2 and failed at their first barrier with "robot 0's agent is gone"."""
    import threading

    from fleetform.agent._run import _gather
    from fleetform.errors import FleetformError, InputError

    first, other, twin = _mesh(links, "disc", [0, 1, 0], 1000)
    outcomes: dict[str, BaseException | int] = {}

    def gather(name: str, link: ZenohLink) -> None:
        try:
            outcomes[name] = _gather(link, "disc", None, 1.0, 10.0)
        except BaseException as exc:  # noqa: BLE001 - the outcome is what the test reads
            outcomes[name] = exc

    threads = [
        threading.Thread(target=gather, args=(name, link), daemon=True)
        for name, link in (("first", first), ("other", other), ("twin", twin))
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=30.0)
    assert isinstance(outcomes["first"], InputError) and isinstance(outcomes["twin"], InputError)
    exc = outcomes["other"]
    assert isinstance(exc, FleetformError) and "robot(s) [0] were started in more than" in str(exc)


def test_agents_started_with_different_fleet_sizes_name_each_other_and_leave(links):
    """Robots 0 and 1 given --robots 3, robot 2 --robots 4: robot 2 waited for a robot 3, and
    after its join timeout robot 0 said "robot 1: its agent is gone", robot 1 "robot 2: its agent
    is gone"; only robot 2's log said why."""
    import threading

    from fleetform.agent._run import _gather
    from fleetform.errors import InputError

    eps: list[str] = []
    mesh = []
    for me, size in ((0, 3), (1, 3), (2, 4)):
        eps.append(endpoint())
        config = zenoh_config(listen=[eps[-1]], connect=eps[:-1])
        mesh.append(ZenohLink("sizes", me, size, config, wait_s=10.0))
        links.append(mesh[-1])
    outcomes: dict[int, BaseException | int] = {}

    def gather(link: ZenohLink) -> None:
        try:
            outcomes[link.me] = _gather(link, "sizes", link.size, None, 20.0)
        except BaseException as exc:  # noqa: BLE001 - the outcome is what the test reads
            outcomes[link.me] = exc

    threads = [threading.Thread(target=gather, args=(link,), daemon=True) for link in mesh]
    t0 = time.monotonic()
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=30.0)
    assert time.monotonic() - t0 < 15.0  # at once, not after the 20 s join timeout
    for me in (0, 1, 2):
        exc = outcomes[me]
        assert isinstance(exc, InputError), exc  # exit code 2
        assert "the agents were started with different fleet sizes" in str(exc)
        assert "give every agent the same --robots" in str(exc)
    assert (
        "this agent (robot 0) and robot(s) [1] with --robots 3, robot(s) [2] running a fleet of 4"
        in (str(outcomes[0]))
    )
    assert "this agent (robot 2) with --robots 4, robot(s) [0, 1] running a fleet of 3" in str(
        outcomes[2]
    )


def test_agents_of_one_fleet_size_gather(links):
    import threading

    from fleetform.agent._run import _gather

    a, b = _pair(links)
    sizes: list[int] = []
    other = threading.Thread(target=lambda: sizes.append(_gather(b, "t", 2, None, 10.0)))
    other.start()
    try:
        assert _gather(a, "t", 2, None, 10.0) == 2
    finally:
        other.join(timeout=15.0)
    assert sizes == [2]


def test_a_join_that_fails_names_the_connect_endpoints_and_the_peers_reached(links):
    """A typo in --connect (a wrong port, udp for tcp) only ended in "robot(s) [1] did not
    join": nothing said that this agent had reached nobody, nor where it had looked."""
    from fleetform.agent._run import _gather
    from fleetform.errors import FleetformError

    nobody = endpoint()  # free: nothing listens there
    lone = ZenohLink("t", 0, 2, zenoh_config(connect=[nobody]), wait_s=10.0)
    links.append(lone)
    with pytest.raises(FleetformError) as exc:
        _gather(lone, "t", 2, None, 0.5)
    assert "robot(s) [1] did not join fleet 't' within 0.5 s" in str(exc.value)
    assert f"this agent reached no other agent (--connect {nobody}: is each right" in str(exc.value)


def test_a_join_that_reached_its_peers_does_not_blame_the_network_and_names_other_fleets(links):
    """Robot 2's agent left at once (its NAO out of reach), or ran as --fleet Lab: the others
    waited and then asked whether their --connect endpoints were right, having reached them."""
    from fleetform.agent._run import _gather
    from fleetform.errors import FleetformError

    a, b = _mesh(links, "lab", [0, 1], 3)
    typo = ZenohLink("Lab", 2, 3, zenoh_config(connect=b.connect), wait_s=10.0)  # (a's)
    links.append(typo)
    b.announce_size(3)
    typo.announce_size(3)
    with pytest.raises(FleetformError) as exc:
        _gather(a, "lab", 3, None, 2.0)
    text = str(exc.value)
    assert "robot(s) [2] did not join fleet 'lab' within 2 s; this agent reached 2 Zenoh" in text
    assert "is each right" not in text and "its console says why" in text
    assert "agents of fleet 'Lab' are on this network (robots 2)" in text, text


def test_an_agent_that_leaves_before_the_fleet_gathers_says_why_and_nobody_waits(links):
    """Robot 1's agent could not reach its NAO and left at once: robot 0 waited its whole
    --join-timeout, then asked whether its --connect endpoints were right."""
    import threading

    from fleetform.agent._run import _gather
    from fleetform.errors import FleetformError

    a, b = _mesh(links, "gone", [0, 1], 2)
    why = "robot 1 (tcp://127.0.0.1:9): connect: Connection refused"
    leaving = threading.Thread(target=b.leave, args=(why,))
    t0 = time.monotonic()
    leaving.start()
    try:
        with pytest.raises(FleetformError) as exc:
            _gather(a, "gone", 2, None, 20.0)
    finally:
        leaving.join(timeout=10.0)
    assert time.monotonic() - t0 < 10.0  # not the 20 s join timeout
    assert str(exc.value) == (
        f"robot(s) [1] left fleet 'gone' before it gathered (their agents said why): {why}"
    )


def test_a_size_mismatch_does_not_say_how_the_others_got_their_size():
    """An agent whose fleet size came from --discover was said to run "with --robots 4": the
    others know only the size it announced."""
    from fleetform.agent._run import _check_sizes
    from fleetform.errors import InputError

    class Link:
        me = 0

        def other_sizes(self) -> dict[int, set[int]]:
            return {2: {4}}

        def sizes(self) -> dict[int, set[int]]:
            return {0: {3}, 1: {3}, 2: {4}}

    with pytest.raises(InputError) as caught:
        _check_sizes(Link(), 3, discovered=False)
    assert "robot(s) [2] running a fleet of 4" in str(caught.value)
    assert "--robots 4" not in str(caught.value)


def test_agents_given_one_robot_both_leave_naming_each_other(links):
    """Two agents given one --robot (or one NAO by two addresses) both drove it, and the
    mission ended with nonsense."""
    from fleetform.errors import FleetformError, InputError

    mesh = _mesh(links, "one", [0, 1, 2], 3)
    for link, identity in zip(mesh, ["nao A", "nao A", "nao B"], strict=True):
        link.announce_robot(identity, f"tcp://{identity[-1]}:9559")
    t0 = time.monotonic()
    joins = {str(link.me): (link, 20.0 if link.me != 2 else 4.0) for link in mesh}
    outcomes = _gather_at_once("one", 3, joins, leaving=frozenset({"0", "1"}))
    for me in (0, 1):
        exc = outcomes[str(me)]
        assert isinstance(exc, InputError), exc  # exit code 2
        assert str(exc).startswith("robots 0 and 1 were given one NAO"), exc
        assert f"(this agent, robot {me}, reaches it at tcp://A:9559)" in str(exc)
    assert time.monotonic() - t0 < 15.0  # at once, not after the 20 s join timeout
    exc = outcomes["2"]
    assert isinstance(exc, FleetformError) and not isinstance(exc, InputError), exc
    assert str(exc).startswith("robot(s) [0, 1] were given one NAO: their agents leave"), exc


def test_a_join_that_failed_after_twins_left_says_they_were_reached(links):
    """Agents 0, 0 and 1: the survivor said robot 0 "was started in more than one agent" and
    "this agent reached no other agent" in one line (it counted its peers after they left)."""
    from fleetform.errors import InputError

    first, twin, other = _mesh(links, "gone", [0, 0, 1], 3)
    outcomes = _gather_at_once(
        "gone",
        3,
        {"first": (first, 20.0), "twin": (twin, 20.0), "other": (other, 6.0)},
        leaving=frozenset({"first", "twin"}),
    )
    assert isinstance(outcomes["first"], InputError) and isinstance(outcomes["twin"], InputError)
    text = str(outcomes["other"])
    assert "robot(s) [0] were started in more than one agent" in text, text
    assert "reached no other agent" not in text
    assert "this agent had reached 2 other agents, none still connected" in text


def test_a_listen_port_in_use_is_one_clean_line(links):
    from fleetform.errors import FleetformError

    ep = endpoint()
    links.append(ZenohLink("t", 0, 2, zenoh_config(listen=[ep]), wait_s=10.0))
    with pytest.raises(FleetformError) as caught:
        links.append(ZenohLink("t", 1, 2, zenoh_config(listen=[ep]), wait_s=10.0))
    text = str(caught.value)
    assert text.startswith(f"zenoh: cannot open a session (--listen {ep}): ")
    assert "Address already in use" in text and " at /" not in text and "\n" not in text


def test_a_malformed_message_is_refused_and_counted_not_a_traceback(links, caplog):
    """A message without a payload, with an epoch of Infinity, nested 100,000 deep or with a
    state whose order is text ended in a traceback in Zenoh's callback, uncounted; one giving a
    key twice was taken with its last value (which one did its sender mean?)."""
    ep = endpoint()
    a, b = _pair(links, ep=ep)
    a.clear(REPORTS)
    b.clear(REPORTS)
    head = '{"id": 1, "kind": "reports", "index": 0'
    bad = {
        "reports": [
            head + ', "epoch": 1}',
            head + ', "epoch": Infinity, "payload": {}}',
            "[" * 100_000 + "]" * 100_000,
            head + ', "epoch": 1, "payload": {"id": 1}, "payload": {"id": 2}}',
        ],
        "state": ['{"id": 1, "kind": "state", "state": {"attempt": "x"}}'],
    }
    with raw_session(zenoh_config(connect=[ep])) as s:
        time.sleep(0.3)
        for kind, texts in bad.items():
            for text in texts:
                s.put(f"fleetform/t/{kind}/1", text.encode())  # type: ignore[attr-defined]
        deadline = time.monotonic() + 5.0
        while a.refused < 5 and time.monotonic() < deadline:
            a.wait(0.05)
    assert a.refused == 5
    assert "Traceback" not in caplog.text and "callback error" not in caplog.text
    assert "key 'payload' appears twice" in caplog.text
    b.publish(REPORTS, 1, {"id": 1, "k": 5})  # the link still takes what is well formed
    assert [m.payload for m in a.receive(REPORTS, 0, expect={1: 1})] == [{"id": 1, "k": 5}]
