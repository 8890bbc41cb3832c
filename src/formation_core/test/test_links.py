"""Communication faults in the core: the link model (delay, loss, hold), radio loss and a graceful leave.

The link model is a pure function of (seed, link, step), so the properties are checked directly;
the in-process runs check what the monitors and agents do with it (the lockstep flight equals them:
test/test_comm_faults_system.py).
"""

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formation_core import batch
from formation_core import scenario as S
from formation_core.dynamics import Failure
from formation_core.errors import ConfigError
from formation_core.health import Health
from formation_core.leave import Leave, departure_command
from formation_core.links import MAX_LOSS, LinkModel, LinkReceiver
from formation_core.lockstep import AgentSteps, Barrier, MonitorSteps

pytestmark = pytest.mark.unit

links = st.builds(LinkModel, delay_steps=st.integers(0, 5), loss=st.floats(0.0, MAX_LOSS),
                  seed=st.integers(0, 2**31 - 1))
uav = st.integers(1, 12)


@pytest.fixture(scope="module")
def paper():
    return S.load("paper")


# -- the link model ---------------------------------------------------------------------------------
@given(st.integers(0, 10_000), uav, uav, st.integers(0, 2**31 - 1))
def test_without_delay_and_loss_every_neighbour_sample_is_the_one_of_the_step(k, src, dst, seed):
    assert LinkModel(seed=seed).source_step(src, dst, k) == k
    assert not LinkModel(seed=seed).active


@settings(max_examples=200)
@given(links, uav, uav, st.integers(0, 3000))
def test_the_sample_held_is_the_last_one_delivered(model, src, dst, k):
    m = model.source_step(src, dst, k)
    assert 0 <= m <= max(0, k - model.delay_steps)
    assert m == 0 or not model.lost(src, dst, m)  # it was delivered (step 0 always is) ...
    assert all(model.lost(src, dst, j) for j in range(m + 1, k - model.delay_steps + 1))  # ... and the last one


@settings(max_examples=100)
@given(links, uav, uav, st.integers(1, 500), st.integers(0, 600))
def test_a_silent_source_is_held_at_its_last_sample_before_the_silence(model, src, dst, silent_from, k):
    m = model.source_step(src, dst, k, silent_from)
    assert m < silent_from or m == 0
    assert m == model.source_step(src, dst, min(k, silent_from - 1 + model.delay_steps), silent_from)


@given(uav, uav, st.integers(1, 10_000), st.integers(0, 2**31 - 1))
def test_a_loss_depends_on_its_link_step_and_seed_only(src, dst, m, seed):
    model = LinkModel(delay_steps=1, loss=0.3, seed=seed)
    first = model.lost(src, dst, m)
    # asked again, in another order, after other links, with another delay: the same draw
    for other in range(1, 7):
        model.lost(other, dst, m + other)
    assert LinkModel(delay_steps=4, loss=0.3, seed=seed).lost(src, dst, m) == first == model.lost(src, dst, m)


def test_losses_are_drawn_per_link_at_the_rate_asked():
    model = LinkModel(loss=0.2, seed=7)
    steps = range(1, 5001)
    a = np.array([model.lost(1, 2, m) for m in steps])
    b = np.array([model.lost(2, 1, m) for m in steps])
    c = np.array([replace(model, seed=8).lost(1, 2, m) for m in steps])
    for draws in (a, b, c):
        assert abs(draws.mean() - 0.2) < 0.03
    # the links (and seeds) are not copies of one another: about P^2 of the steps lose on both
    assert abs((a & b).mean() - 0.04) < 0.02 and abs((a & c).mean() - 0.04) < 0.02


def test_bad_link_values_are_refused_naming_the_key():
    with pytest.raises(ValueError, match="links.delay_steps"):
        LinkModel(delay_steps=-1)
    with pytest.raises(ValueError, match="links.loss"):
        LinkModel(loss=1.0)


def test_a_scenario_refuses_bad_links_and_leave_keys(paper):
    raw = {"uavs": [{"id": 1, "slot": [0, 0]}, {"id": 2, "slot": [5, 0]}, {"id": 3, "slot": [0, 5]}],
           "graph": {"receive_from": {1: [2], 2: [1], 3: [1]}}}
    with pytest.raises(ConfigError, match="links.loss"):
        S.from_dict({**raw, "links": {"loss": 2}}, require_thresholds=False)
    with pytest.raises(ConfigError, match="links.delay_steps"):
        S.from_dict({**raw, "links": {"delay_steps": 0.5}}, require_thresholds=False)
    with pytest.raises(ConfigError, match="links"):
        S.from_dict({**raw, "links": {"jitter": 1}}, require_thresholds=False)
    with pytest.raises(ConfigError, match="leave"):
        S.from_dict({**raw, "leave": [{"uav": 9, "time_s": 1}]}, require_thresholds=False)
    with pytest.raises(ConfigError, match="--leave 2"):
        S.parse_leave_option("2", paper.ids)
    with pytest.raises(ConfigError, match="radio_loss"):
        paper.with_overrides(failures=[Failure(3, 0.0, "radio_loss")])
    sc = S.from_dict({**raw, "links": {"delay_steps": 2, "loss": 0.1}, "leave": [{"uav": 3, "time_s": 4}],
                      "noise": {"seed": 5}}, require_thresholds=False)
    assert sc.links == LinkModel(2, 0.1, 5) and sc.leaves == (Leave(3, 4.0),)
    assert sc.with_overrides(seed=6).links.seed == 6


def test_a_receiver_counts_its_losses_deliveries_and_silent_steps():
    rx = LinkReceiver(1, LinkModel(delay_steps=1, loss=0.5, seed=3))
    for k in range(200):
        rx.count(k, (1, 2, 3), {3: 100})
    c = rx.counts
    assert c.silent == 99 and c.lost + c.delivered == 198 + 99  # m = k - 1 from 1 to 198; UAV 3 silent from 100
    assert c.lost == sum(rx.model.lost(src, 1, m) for src in (2, 3) for m in range(1, 199) if src == 2 or m < 100)


# -- the lockstep rules ---------------------------------------------------------------------------
def test_an_agent_holds_a_silent_neighbour_whatever_order_the_notice_comes_in():
    model = LinkModel(delay_steps=1, loss=0.0)
    agent = AgentSteps(1, lambda: (1, 2), lambda: 0, lambda e, r: None, Health("a"), link=LinkReceiver(1, model))
    done = []
    for k in range(5):
        agent.add_monitor_epoch(k - 1, 0)
        agent.add_odometry(1, k, f"own{k}")
        if k < 3:
            agent.add_odometry(2, k, f"nb{k}")  # UAV 2 is silent from step 3
        done += list(agent.due())
    # step 3 used UAV 2's sample of step 2 (delay 1); step 4 waits: sample 3 of UAV 2 never comes ...
    assert [k for k, _ in done] == [0, 1, 2, 3] and done[3][1][2] == "nb2"
    agent.add_silence(2, 3)  # ... until the notice says so, after the step that pruned
    more = list(agent.due())
    assert [(k, s[2]) for k, s in more] == [(4, "nb2")]


@settings(max_examples=50)
@given(links, st.integers(0, 3))
def test_in_real_time_the_agent_picks_what_its_link_gives_else_the_newest_sample_before_it(model, late):
    # every sample arrives, UAV 2's ``late`` steps after UAV 1's: each command uses UAV 2's sample of the
    # step its link gives (as in lockstep) when it has arrived, else the newest one before it
    agent = AgentSteps(1, lambda: (1, 2), lambda: 0, lambda e, r: None, Health("a"), link=LinkReceiver(1, model))
    for k in range(40):
        agent.add_odometry(1, k, ("own", k))
        if k - late >= 0:
            agent.add_odometry(2, k - late, ("nb", k - late))
        picked = agent.realtime_links()
        if k - late < 0:
            assert picked is None  # no sample of UAV 2 yet
            continue
        assert picked is not None
        step, states, steps = picked
        assert step == k and states[1] == ("own", k) and steps[1] == k
        want = model.source_step(2, 1, k)
        assert steps[2] == min(want, k - late) and states[2] == ("nb", steps[2])
        assert agent.realtime_links() is None  # nothing newer since
    assert agent.link.counts.delivered + agent.link.counts.lost > 0


def test_an_agent_whose_own_radio_is_lost_computes_nothing():
    agent = AgentSteps(1, lambda: (1,), lambda: 0, lambda e, r: None)
    agent.add_silence(1, 1)
    agent.add_odometry(1, 0, "s0")
    agent.add_odometry(1, 1, "s1")
    agent.add_monitor_epoch(0, 0)
    assert [k for k, _ in agent.due()] == [0]


def test_an_agent_leaves_when_its_monitor_announced_it():
    left = []
    agent = AgentSteps(1, lambda: (1,) if left else (1, 2), lambda: 0, lambda e, r: None, leave=lambda: left.append(1))
    agent.add_odometry(1, 0, "a")
    agent.add_odometry(2, 0, "b")
    agent.add_monitor_epoch(0, 0, leaving=True)
    agent.add_odometry(1, 1, "c")
    assert [k for k, _ in agent.due()] == [0, 1] and left == [1]


def test_a_monitor_waits_neither_for_a_silent_uav_nor_for_its_monitor():
    steps = MonitorSteps((1, 2), (1, 2), own=1)
    steps.add_odometry(1, 0, "a")
    steps.add_odometry(2, 0, "b")
    assert [k for k, *_ in steps.due()] == [0]
    steps.add_shared(1, 0, "i1")
    steps.mark_absent(2, 1)
    steps.add_odometry(1, 1, "c")
    got = list(steps.due())  # the index array of monitor 2 of step 0 is still owed
    assert got == [] and steps.waiting_for() == [("fdi_index", 2)]
    steps.add_shared(2, 0, "i2")
    steps.add_shared(1, 1, "j1")
    steps.add_odometry(1, 2, "d")
    steps.mark_absent(2, 2)
    assert [(k, set(s), set(sh)) for k, s, sh in steps.due()] == [(1, {1}, {1, 2}), (2, {1}, {1})]


def test_a_barrier_does_not_wait_for_an_excused_participant():
    b = Barrier(["a", "b"], timeout_s=1.0, clock=lambda: 0.0)
    b.begin(0)
    b.excuse("b")
    b.answer("a", 0)
    assert b.owing() == [] and b.lost == set()


# -- in-process flights ---------------------------------------------------------------------------
def short(paper, **kw):
    return paper.with_overrides(duration_s=kw.pop("duration_s", 30.0), **kw)


def test_no_delay_and_no_loss_is_exactly_the_flight_without_the_link_model(paper):
    sc = short(paper, duration_s=12.0, failures=[Failure(3, 5.0)])
    base = batch.run(sc)
    other_seed = batch.run(replace(sc, links=LinkModel(0, 0.0, seed=99)))
    assert np.array_equal(base.states, other_seed.states) and np.array_equal(base.commands, other_seed.commands)
    assert base.links == {} and base.leaves == []


def test_losses_change_the_flight_and_are_seeded(paper):
    sc = short(paper, duration_s=8.0, failures=[], loss=0.2, fdi=False)
    a, b = batch.run(sc), batch.run(sc)
    c = batch.run(sc.with_overrides(seed=sc.seed + 1))
    assert np.array_equal(a.states, b.states) and a.links == b.links
    assert not np.array_equal(a.states, c.states)
    assert all(v["lost"] > 0 and v["delivered"] > v["lost"] for v in a.links.values())


def test_a_radio_loss_is_isolated_by_the_silence_deadline_and_the_others_re_form(paper):
    onset = 10.0
    sc = short(paper, duration_s=20.0, failures=[Failure(3, onset, "radio_loss")])
    rec = batch.run(sc)
    assert [(i.failed, i.cause) for i in rec.isolations] == [(3, "silence")]
    delay = rec.isolations[0].time_s - onset
    assert sc.fdi.silence_s - sc.dt_s - 1e-9 <= delay <= sc.fdi.silence_s + sc.dt_s + 1e-9
    assert all(3 not in row for row in rec.topology[-1].receive_from.values())
    k = int(round(onset / sc.dt_s))
    assert np.isnan(rec.commands[k:, sc.ids.index(3)]).all()  # its agent sent nothing more


def test_a_leave_rewires_the_graph_without_an_alarm_and_the_uav_flies_away(paper):
    sc = short(paper, duration_s=25.0, failures=[], leaves=[Leave(4, 10.0)])
    rec = batch.run(sc)
    assert rec.isolations == [] and rec.leaves == [Leave(4, 10.0)]
    assert len(rec.topology) == 2 and 4 not in rec.topology[1].receive_from
    assert rec.topology[1].time_s == pytest.approx(10.0 + sc.dt_s)
    ref = sc.reference()
    r = sc.ids.index(4)
    dist = [np.linalg.norm(rec.states[k, r, :2] - ref.sample(float(t)).centre) for k, t in enumerate(rec.times)]
    assert dist[-1] > 4 * dist[int(round(10.0 / sc.dt_s))]


@pytest.mark.parametrize("leaver, leave_s", [(5, 8.0), (1, 6.0), (2, 9.0)])
def test_a_failure_before_a_leave_keeps_its_timer_over_it(paper, leaver, leave_s):
    # a leave changes no UAV's obedience to its law: UAV 3, stopped at 4 s, is still isolated T_buffer on
    # (before: its timer restarted at the leave, +9.1 s for a leave at 8 s)
    sc = short(paper, duration_s=16.0, failures=[S.Failure(3, 4.0)], leaves=[Leave(leaver, leave_s)])
    rec = batch.run(sc)
    assert [i.failed for i in rec.isolations] == [3]
    assert sc.fdi.buffer_s <= rec.isolations[0].time_s - 4.0 <= sc.fdi.buffer_s + 2.0


def test_a_departure_heads_away_from_the_centre_at_full_speed(paper):
    v = paper.vehicle
    u = departure_command(np.array([10.0, 0.0, 0.0, 2.0, 0.0]), np.zeros(2), v)
    assert u[0] == v.v_c_max_m_s and u[1] == 0.0
    u = departure_command(np.array([0.0, 10.0, 0.0, 2.0, 0.0]), np.zeros(2), v)
    assert u[1] > 0  # turns left, towards +y


def test_a_neighbours_old_sample_is_judged_against_the_reference_of_its_time(paper):
    """On its slot, a neighbour seen 0.1 s late is still on its slot then: no pull backwards."""
    from formation_core.consensus import AgentCore
    from formation_core.dynamics import initial_states

    ref = paper.reference()

    def on_slots(t):
        s = ref.sample(t)
        pts = np.array([s.centre + s.slots[k] for k in range(len(paper.ids))])
        return {u: row for u, row in zip(paper.ids, initial_states(paper.ids, pts, paper.initial_heading_rad,
                                                                   paper.speed_m_s, paper.vehicle.d_m))}

    agent = AgentCore(1, paper.receive_from[1], ref, paper.gains, paper.vehicle)
    t, old = 20.0, 19.9  # straight flight: the slots move at the formation's speed
    now, before = on_slots(t), on_slots(old)
    late = {1: now[1], **{j: before[j] for j in agent.neighbours}}
    exact = agent.command(t, now)
    assert np.allclose(agent.command(t, late, {j: old for j in agent.neighbours}), exact, atol=1e-12)
    assert not np.allclose(agent.command(t, late), exact, atol=1e-6)  # today's slot would pull it back
