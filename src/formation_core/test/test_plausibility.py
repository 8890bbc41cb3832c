"""Implausible states (formation_core.plausibility): named, counted, held; never met by a healthy flight."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formation_core import batch
from formation_core import scenario as S
from formation_core.health import Health
from formation_core.lockstep import AgentSteps, MonitorSteps
from formation_core.plausibility import FAR_M, FUTURE, OUT_OF_RANGE, SPEED_FACTOR, Plausibility, Screen, screen_step
from formation_core.reference import step_time

pytestmark = pytest.mark.unit

SC = S.load("paper")
REF = SC.reference()
BOUNDS = Plausibility(SC.vehicle, REF, SC.dt_s)


def at_slot(uav: int, k: int, v: float = 2.0, w: float = 0.0, dx: float = 0.0) -> np.ndarray:
    """UAV ``uav`` exactly on its slot at step ``k`` (plus ``dx`` metres east)."""
    ref = REF.sample(step_time(k, SC.dt_s))
    x, y = ref.centre + ref.slots[ref.row(uav)]
    return np.array([x + dx, y, ref.theta_rad, v, w])


@settings(max_examples=60, deadline=None)
@given(uav=st.sampled_from(SC.ids), k=st.integers(0, SC.n_steps),
       v=st.floats(-SPEED_FACTOR * 5.0, SPEED_FACTOR * 5.0), w=st.floats(-SPEED_FACTOR, SPEED_FACTOR),
       dx=st.floats(-FAR_M * 0.999, FAR_M * 0.999), ahead=st.integers(-50, 20))
def test_a_state_within_the_bounds_passes(uav, k, v, w, dx, ahead):
    assert BOUNDS.check(uav, k, at_slot(uav, k, v, w, dx), k - ahead) is None  # up to 1 s ahead, any age
    assert BOUNDS.failing(k, {uav: at_slot(uav, k, v, w, dx)}) == {}


@pytest.mark.parametrize("state, node_k, reason, words", [
    (at_slot(2, 100, v=50.1), 100, OUT_OF_RANGE, "UAV 2: speed 50.1 m/s; allowed: |v| <= 50 m/s"),
    (at_slot(2, 100, v=-60.0), 100, OUT_OF_RANGE, "speed -60 m/s"),
    (at_slot(2, 100, w=10.5), 100, OUT_OF_RANGE, "UAV 2: turn rate 10.5 rad/s; allowed: |omega| <= 10 rad/s"),
    (at_slot(2, 100, dx=1000.5), 100, OUT_OF_RANGE, "m from its slot"),
    (at_slot(2, 100), 79, FUTURE, "UAV 2: stamp 5.000 s is more than 1 s after this node's step 3.950 s"),
])
def test_an_implausible_state_is_named_with_its_value_and_what_is_allowed(state, node_k, reason, words):
    why = BOUNDS.check(2, 100, state, node_k)
    assert why is not None and why[0] == reason and words in why[1], why
    if reason == OUT_OF_RANGE:
        assert BOUNDS.failing(100, {1: at_slot(1, 100), 2: state}) == {2: why}


def test_the_distance_is_not_checked_for_a_uav_out_of_the_formation():
    far = at_slot(3, 10, dx=5000.0)
    assert BOUNDS.check(3, 10, far, 10)[0] == OUT_OF_RANGE
    assert BOUNDS.check(3, 10, far, 10, far=False) is None
    assert BOUNDS.check(3, 10, at_slot(3, 10, v=99.0, dx=5000.0), 10, far=False)[0] == OUT_OF_RANGE


def test_the_screen_holds_the_last_good_state_counts_the_bad_one_and_drops_a_future_one():
    health = Health("agent")
    screen = Screen(BOUNDS, health)
    first_bad = at_slot(1, 0, v=80.0)
    assert screen.take(1, 0, first_bad, 0) is first_bad  # nothing better yet: used, and said so
    assert "for want of a good one" in health.last_error
    good = at_slot(1, 1)
    assert screen.take(1, 1, good, 1) is good
    assert screen.take(1, 2, at_slot(1, 2, dx=2000.0), 2) is good
    assert "its last good state is held" in health.last_error
    assert screen.take(1, 200, at_slot(1, 200), 3) is None
    assert health.counters == {"dropped_odom_out_of_range": 2, "dropped_odom_future": 1}


def test_an_agent_steps_on_a_held_state_and_never_on_a_future_one():
    health = Health("agent")
    steps = AgentSteps(1, lambda: [1], lambda: 0, lambda e, r: None, health, screen=Screen(BOUNDS, health))
    assert steps.add_odometry(1, 0, at_slot(1, 0))
    assert [k for k, _ in steps.due()] == [0]
    steps.add_monitor_epoch(0, 0)
    assert not steps.add_odometry(1, 50, at_slot(1, 50))  # 2.5 s ahead of step 1: not this flight's now
    assert steps.add_odometry(1, 1, at_slot(1, 1, v=1e6))
    due = list(steps.due())
    assert [k for k, _ in due] == [1] and np.array_equal(due[0][1][1], at_slot(1, 0))
    assert health.counters["dropped_odom_future"] == 1 and health.counters["dropped_odom_out_of_range"] == 1


def test_a_monitor_does_not_check_the_distance_of_a_uav_it_removed():
    health = Health("monitor")
    removed = [4]
    steps = MonitorSteps([4], [], health, screen=Screen(BOUNDS, health), out=lambda: removed)
    assert steps.add_odometry(4, 0, at_slot(4, 0, dx=3000.0))
    assert health.dropped() == 0


def test_the_in_process_screen_holds_as_the_nodes_do():
    health = Health("sim")
    good: dict = {}
    first = {u: at_slot(u, 0) for u in SC.ids}
    assert screen_step(BOUNDS, 0, first, good) == first and good == first
    bad = {u: at_slot(u, 1, dx=1500.0 if u == 5 else 0.0) for u in SC.ids}
    used = screen_step(BOUNDS, 1, bad, good, health=health)
    assert np.array_equal(used[5], first[5]) and all(np.array_equal(used[u], bad[u]) for u in SC.ids if u != 5)
    assert health.counters == {"dropped_odom_out_of_range": 1}
    assert np.array_equal(screen_step(BOUNDS, 1, bad, {}, out=[5])[5], bad[5])  # out of the formation: kept


def test_a_healthy_flight_with_failures_and_noise_meets_no_bound():
    sc = SC.with_overrides(noise_sigma_m=0.1)
    record = batch.run(sc)
    assert "implausible" not in record.integrity
    assert [i.failed for i in record.isolations] == [f.uav for f in sc.failures]


def test_in_real_time_the_future_is_judged_by_the_clock_so_a_starved_node_catches_up():
    now = {"k": 0}
    health = Health("agent")
    steps = AgentSteps(1, lambda: [1], lambda: 0, lambda e, r: None, health, screen=Screen(BOUNDS, health),
                       clock_step=lambda: now["k"])
    assert not steps.add_odometry(1, 500, at_slot(1, 500))  # the clock says step 0: 25 s ahead
    now["k"] = 495  # the node slept through 24.75 s; its clock went on
    assert steps.add_odometry(1, 500, at_slot(1, 500)) and steps.odometry.latest[1][0] == 500
    assert health.counters == {"dropped_odom_future": 1}


@settings(max_examples=60, deadline=None)
@given(k=st.integers(0, SC.n_steps), node_ahead=st.integers(-30, 30),
       bad=st.dictionaries(st.sampled_from(SC.ids), st.sampled_from(["fast", "spin", "far", "ok"]), max_size=6),
       out=st.sets(st.sampled_from(SC.ids)))
def test_the_screen_given_the_broadcasts_verdict_takes_what_it_takes_without(k, node_ahead, bad, out):
    # the pod transport tests a broadcast once for the pod (Plausibility.failing) and each node's screen then checks
    # only the stamp of a UAV that passed: the states used and the drops counted are those of a check per UAV
    kinds = {"fast": {"v": 80.0}, "spin": {"w": 12.0}, "far": {"dx": 2500.0}, "ok": {}}
    first = {u: at_slot(u, max(0, k - 1)) for u in SC.ids}
    states = {u: at_slot(u, k, **kinds[bad.get(u, "ok")]) for u in SC.ids}
    failing = BOUNDS.failing(k, states)
    node_k = k - node_ahead
    screens = []
    for verdict in (None, failing):
        health = Health("node")
        screen = Screen(BOUNDS, health)
        for u in SC.ids:
            screen.take(u, k - 1, first[u], node_k)
        used = {u: screen.take(u, k, states[u], node_k, far=u not in out, failing=verdict) for u in SC.ids}
        screens.append((used, dict(health.counters), dict(screen.good)))
    (used_a, counted_a, good_a), (used_b, counted_b, good_b) = screens
    assert counted_a == counted_b and set(good_a) == set(good_b)
    for u in SC.ids:
        assert (used_a[u] is None) == (used_b[u] is None)
        if used_a[u] is not None:
            assert np.array_equal(used_a[u], used_b[u])
        if u in good_a:
            assert np.array_equal(good_a[u], good_b[u])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 30), st.sets(st.integers(1, 6), min_size=1),
                          st.sampled_from(["ok", "fast", "far"])), min_size=1, max_size=12),
       st.integers(0, 25))
def test_a_whole_broadcast_at_once_is_taken_as_its_states_one_by_one(broadcasts, node_k):
    # MonitorSteps.add_broadcast (a pod's monitors take a broadcast at once) against add_odometry of each UAV:
    # the same states kept, the same latest, last good states, absences and drop counts, whatever the stamps
    # (history, duplicates, the future) and the states (one too fast or too far names it in the verdict)
    def made():
        health = Health("m")
        steps = MonitorSteps([1, 2, 4, 6], [], health, screen=Screen(BOUNDS, health), out=lambda: [6])
        steps.k = node_k
        return steps, health

    one, h1 = made()
    whole, h2 = made()
    for k, present, kind in broadcasts:
        states = {u: at_slot(u, k, v=2.0 + u) for u in sorted(present)}
        if kind == "fast":
            states[min(present)] = at_slot(min(present), k, v=SPEED_FACTOR * SC.vehicle.v_c_max_m_s * 2)
        elif kind == "far":
            states[min(present)] = at_slot(min(present), k, dx=2 * FAR_M)
        failing = BOUNDS.failing(k, states)
        for u in one.observed:
            if u not in states:
                one.mark_absent(u, k)
        by_one = any([one.add_odometry(u, k, states[u], failing) for u in one.observed if u in states])
        assert whole.add_broadcast(k, states, failing) == by_one
    assert one.odometry.by_step.keys() == whole.odometry.by_step.keys()
    assert all(one.odometry.by_step[key] is whole.odometry.by_step[key] for key in one.odometry.by_step)
    assert {u: k for u, (k, _) in one.odometry.latest.items()} == {u: k for u, (k, _) in whole.odometry.latest.items()}
    assert one.screen.good.keys() == whole.screen.good.keys()
    assert all(one.screen.good[u] is whole.screen.good[u] for u in one.screen.good)
    assert one.silent_from == whole.silent_from
    assert (h1.counters, h1.last_error) == (h2.counters, h2.last_error)
