"""Indices, thresholds, persistence, isolation and reconnection (Eq. 26 to 32)."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from formation_core.fdi.indices import IndexEntry, index_members, index_sets, paper_index, perimeter
from formation_core.fdi.isolation import Persistence, isolate
from formation_core.fdi.reconnect import default_degrees, reachable_topologies, reconnect
from formation_core.fdi.thresholds import PaperThreshold, ScheduledThreshold

pytestmark = pytest.mark.unit
S3 = 7 * math.sqrt(3)
SLOTS = {1: (0.0, S3), 2: (-7.0, 0.0), 3: (7.0, 0.0), 4: (-14.0, -S3), 5: (0.0, -S3), 6: (14.0, -S3)}
PAPER = {1: [2, 3], 2: [1, 4], 3: [1, 6], 4: [2, 5], 5: [4, 6], 6: [3, 5]}
EQ26 = {1: (1, 2, 3), 2: (1, 2, 4), 3: (1, 3, 6), 4: (2, 4, 5), 5: (4, 5, 6), 6: (3, 5, 6)}
EQ30 = {2: (2, 3, 4), 3: (2, 3, 6), 4: (2, 4, 5), 5: (4, 5, 6), 6: (3, 5, 6)}
EQ31 = {2: (2, 3, 4), 3: (2, 3, 6), 4: (2, 4), 6: (3, 6)}
POS = {u: np.array(p) for u, p in SLOTS.items()}


def test_index_sets_are_eq_26_then_eq_30_then_eq_31_under_eq_32():
    assert index_sets(PAPER) == EQ26
    k_def = default_degrees(PAPER)
    after1 = reconnect(PAPER, 1, k_def, POS, 20.0)
    assert index_sets(after1) == EQ30  # UAV 2 and 3 (14 m apart) now hear each other
    after5 = reconnect(after1, 5, k_def, POS, 20.0)
    assert index_sets(after5) == EQ31  # UAV 4 and 6 find nobody within 20 m and keep one link


@given(st.dictionaries(st.integers(1, 9), st.sets(st.integers(1, 9), max_size=4), min_size=1))
def test_index_members_are_i_and_its_receive_from_set(rf):
    for i, nbrs in rf.items():
        assert index_members(i, rf) == tuple(sorted({i} | nbrs))


@given(st.floats(-math.pi, math.pi), st.floats(-100, 100), st.floats(-100, 100))
def test_paper_index_is_zero_for_the_desired_shape_under_any_rigid_motion(theta, tx, ty):
    r = np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
    # put the output points (d = 0 here) on the rotated, shifted slots
    states = {u: np.array([*(r @ np.array(p) + [tx, ty]), 0.0, 0.0, 0.0]) for u, p in SLOTS.items()}
    slots0 = {u: np.array(p) for u, p in SLOTS.items()}
    for members in EQ26.values():
        assert paper_index(members, states, slots0, 0.0) == pytest.approx(0.0, abs=1e-9)


def test_perimeter_of_three_two_and_one_members():
    tri = np.array([[0, 0], [3, 0], [0, 4]])
    assert perimeter(tri) == pytest.approx(12.0)
    assert perimeter(tri[:2]) == pytest.approx(3.0)
    assert perimeter(tri[:1]) == 0.0


def test_persistence_counts_continuous_time_over_and_restarts_when_under():
    p = Persistence()
    assert p.update("a", True, 10.0) == 0.0
    assert p.update("a", True, 13.5) == pytest.approx(3.5)
    assert p.update("a", False, 14.0) == 0.0
    assert p.update("a", True, 15.0) == 0.0
    p.reset()
    assert p.update("a", True, 20.0) == 0.0



@given(flags=st.lists(st.booleans(), min_size=1, max_size=60), bridge_steps=st.integers(0, 5))
def test_a_bridged_timer_restarts_only_after_a_dip_longer_than_the_bridge(flags, bridge_steps):
    # the reference: the time since the first step of the current run of overs, where a run survives
    # at most ``bridge_steps`` steps under (and a bridge of 0 is the paper's strict rule)
    dt = 0.05
    p = Persistence()
    start = last = None
    for k, over in enumerate(flags):
        now = k * dt
        if over:
            start = now if start is None else start
            last = now
        elif start is not None and k - round(last / dt) > bridge_steps:
            start = last = None
        want = 0.0 if start is None else now - start
        assert p.update("a", over, now, bridge_steps * dt) == pytest.approx(want)
    assert (p.update("a", False, len(flags) * dt + (bridge_steps + 1) * dt, bridge_steps * dt)) == 0.0


def entries_for(over_owners, sets=EQ26, secs=5.0):
    return [IndexEntry(owner=o, members=m, value_m=1.0, normalised_m=1.0 if o in over_owners else 0.0,
                       threshold_m=0.5, over=o in over_owners, seconds_over_s=secs if o in over_owners else 0.0)
            for o, m in sets.items()]


@pytest.mark.parametrize("failed", [1, 2, 3, 4, 5, 6])
def test_the_orthogonal_index_sets_isolate_every_single_failure(failed):
    over = {o for o, m in EQ26.items() if failed in m}
    assert isolate(entries_for(over), 5.0) == failed
    assert isolate(entries_for(over, secs=4.9), 5.0) is None  # T_buffer not reached yet


def test_a_uav_in_an_index_under_threshold_is_exonerated():
    over = {o for o, m in EQ26.items() if 1 in m} - {3}  # index 3 {1, 3, 6} is under: 1 is exonerated
    assert isolate(entries_for(over), 5.0) is None


def test_of_two_confirmed_candidates_the_one_furthest_over_is_isolated():
    e = [IndexEntry(1, (1,), 3.0, 3.0, 0.3, True, 6.0), IndexEntry(2, (2,), 0.9, 0.9, 0.3, True, 5.5)]
    assert isolate(e, 5.0) == 1
    assert isolate(e, 5.0, excluded=[1]) == 2


@given(st.permutations([1, 2, 3, 4, 5, 6]))
def test_reconnection_does_not_depend_on_the_order_uavs_decide(order):
    shuffled = {u: PAPER[u] for u in order}
    k_def = default_degrees(PAPER)
    for f in PAPER:
        assert reconnect(shuffled, f, k_def, POS, 20.0) == reconnect(PAPER, f, k_def, POS, 20.0)


@pytest.mark.parametrize("range_m", [5.0, 14.5, 20.0, 40.0])
def test_every_renewed_link_follows_eq_32(range_m):
    k_def = default_degrees(PAPER)
    for seq, rows in reachable_topologies(PAPER, POS, range_m, depth=1)[1:]:
        f = seq[0]
        after = {i: [j for j in v if j != f] for i, v in PAPER.items() if i != f}
        k_after = {j: len(v) for j, v in after.items()}
        for a, row in rows.items():
            added = set(row) - set(after[a])
            assert len(added) <= 1 and (not added or f in PAPER[a])
            cands = [j for j in after if j != a and j not in after[a]
                     and np.linalg.norm(POS[j] - POS[a]) <= range_m and k_after[j] < k_def[j]]
            if f in PAPER[a]:
                assert bool(added) == bool(cands)
            if added:
                j = added.pop()
                assert k_after[j] == min(k_after[c] for c in cands)


def test_paper_threshold_is_eq_28_between_its_ends_and_clamped():
    t = PaperThreshold("heading", t_min=0.0, t_max=2.0, x_min=-1.0, x_max=1.0)
    assert t.value(-1.0, 0.0) == 0.0 and t.value(1.0, 0.0) == 2.0 and t.value(0.0, 0.0) == 1.0
    assert t.value(5.0, 0.0) == 2.0 and t.value(-5.0, 0.0) == 0.0
    v = PaperThreshold("speed", t_min=1.0, t_max=3.0, x_min=0.0, x_max=4.0)
    assert v.value(0.0, 2.0) == 2.0  # Eq. 29 uses the speed


def test_scheduled_threshold_interpolates_its_turn_envelope():
    t = ScheduledThreshold(straight_m=0.3, turn=((0.0, 0.3), (1.0, 1.3), (2.0, 0.3)))
    assert t.value(None) == 0.3 and t.value(0.5) == pytest.approx(0.8) and t.value(9.0) == 0.3


def test_twin_pools_of_the_same_formation_have_one_signature_and_others_differ():
    from formation_core.consensus import Gains
    from formation_core.fdi.twin import TwinPool
    from formation_core.scenario import load

    def pool(sc, gains=None):  # each monitor of a pod builds its own reference from its parameters
        return TwinPool(sc.reference(), gains or sc.gains, sc.vehicle, sc.dt_s, sc.substeps)

    sc = load("paper")
    assert pool(sc).signature() == pool(load("paper")).signature()
    assert pool(sc).signature() != pool(sc, Gains(alpha=3.0)).signature()
    assert pool(sc).signature() == pool(sc.with_overrides(duration_s=10.0)).signature()  # the same motion
    other = load("paper")
    other_ref = other.reference()
    other_ref.speed += 1.0
    assert pool(sc).signature() != TwinPool(other_ref, sc.gains, sc.vehicle, sc.dt_s, sc.substeps).signature()


@given(st.lists(st.lists(st.booleans(), min_size=4, max_size=4), min_size=1, max_size=40))
def test_updating_many_timers_at_once_gives_what_updating_them_one_by_one_gives(steps):
    """``update_many`` skips the keys under their threshold with no timer running: the seconds it returns, and
    the timers it leaves, must be those of ``update`` called for every key."""
    keys = [("ranging", u) for u in range(4)]
    one, many = Persistence(), Persistence()
    for k, flags in enumerate(steps):
        now = 0.05 * k
        expected = [one.update(key, over, now) for key, over in zip(keys, flags)]
        assert many.update_many(keys, flags, now) == expected
        assert many.running == any(key in one._since for key in keys)  # a monitor skips the update when not
    assert one._since == many._since and one._last == many._last
