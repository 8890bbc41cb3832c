"""One isolation history for every monitor (formation_core.fdi.agreement)."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from formation_core.fdi.agreement import Agreement, Decision, freeze_graph, rank, settle

pytestmark = pytest.mark.unit


def d(failed, t, before=(), stale=(), graph=None):
    return Decision(failed=failed, time_s=t, before=tuple(before),
                    graph=graph or freeze_graph({u: [] for u in range(1, 7) if u != failed}), stale=tuple(stale))


def test_a_lone_decision_is_taken_and_a_later_one_on_it_extends_the_history():
    a = Agreement()
    assert a.offer([d(6, 10.0)]) == 1
    assert a.offer([d(1, 20.0, before=(6,))]) == 2
    assert a.isolated == [6, 1]
    assert a.offer([d(6, 10.0)]) is None  # heard twice: nothing changes


def test_of_two_decisions_at_one_epoch_the_earlier_wins_and_what_was_built_on_the_loser_goes():
    a = Agreement()
    a.offer([d(6, 10.2)])
    a.offer([d(2, 15.0, before=(6,))])
    assert a.offer([d(1, 10.1)]) == 1  # a peer isolated 1 earlier: 6, and 2 on top of it, are dropped
    assert a.isolated == [1]


def test_a_decision_on_fresh_data_beats_an_earlier_one_taken_on_stale_peers():
    assert settle([d(6, 10.0, stale=(3,)), d(1, 11.0)])[0].failed == 1
    assert rank(d(6, 10.0, stale=(3,))) > rank(d(1, 11.0))


def test_a_decision_on_another_history_waits_until_that_history_is_held():
    a = Agreement()
    assert a.offer([d(5, 30.0, before=(1,))]) is None  # built on "1 isolated", not held yet
    assert a.isolated == []
    assert a.offer([d(1, 20.0)]) == 1
    assert a.isolated == [1, 5]


decisions = st.lists(st.builds(lambda f, t, b, s: d(f, t, before=b, stale=s),
                               st.integers(1, 6), st.sampled_from([10.0, 10.05, 11.0, 20.0]),
                               st.sampled_from([(), (1,), (6,), (1, 5), (6, 1)]),
                               st.sampled_from([(), (3,)])),
                     max_size=12)


@given(decisions, st.randoms())
def test_monitors_that_hear_the_same_decisions_in_any_order_end_on_one_history(ds, rnd):
    """The convergence claim: every monitor hears every announcement, in its own order and in its
    own batches; all end with the same history, and that history is a chain of heard decisions."""
    ends = []
    for _monitor in range(3):
        order = list(ds)
        rnd.shuffle(order)
        a = Agreement()
        while order:
            n = rnd.randint(1, len(order))
            a.offer(order[:n])
            order = order[n:]
        ends.append(a.history)
    assert ends[0] == ends[1] == ends[2] == settle(ds)
    ids: tuple = ()
    for step in ends[0]:
        assert step in ds and step.before == ids
        ids = step.history


def test_a_monitor_that_hears_an_earlier_conflicting_isolation_follows_it_with_its_graph():
    from formation_core import batch
    from formation_core import scenario as S
    from formation_core.fdi.monitor import FailureNotice

    sc = S.load("paper")
    m = batch.make_monitors(sc)[4]
    graph6 = freeze_graph({1: [2, 3], 2: [1, 4], 3: [1], 4: [2, 5], 5: [4]})
    graph1 = freeze_graph({2: [4, 3], 3: [2, 6], 4: [2, 5], 5: [4, 6], 6: [3, 5]})
    m.persistence.update((4, 5), True, 9.0)
    assert m.hear([FailureNotice(failed=6, time_s=10.2, epoch=1, reporters=(5,), before=(), receive_from=graph6)])
    assert (m.isolated, m.epoch, m.neighbours) == ([6], 1, [2, 5])
    assert m.persistence.update((4, 5), True, 10.3) == 0.0  # timers restart on the new graph
    assert m.hear([FailureNotice(failed=1, time_s=10.1, epoch=1, reporters=(2,), before=(), receive_from=graph1)])
    assert (m.isolated, m.epoch, m.neighbours) == ([1], 1, [2, 5])
    assert m.rows == {u: list(r) for u, r in graph1}
    assert not m.hear([FailureNotice(failed=6, time_s=10.2, epoch=1, reporters=(5,), before=(), receive_from=graph6)])
