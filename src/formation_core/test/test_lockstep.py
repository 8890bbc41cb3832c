"""The lockstep protocol without ROS: inboxes, the agent's and the monitor's step rules, the barrier.

The barrier's clock is injected, so late, duplicate, out-of-order and missing answers, a lost
participant and one that comes back within the grace are exercised in microseconds.
"""

from collections import Counter

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formation_core.health import Health
from formation_core.lockstep import DUPLICATE, GONE_GRACE_S, KEPT, OLD, AgentSteps, Barrier, MonitorSteps, StepInbox

pytestmark = pytest.mark.unit


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


# -- StepInbox ----------------------------------------------------------------------------------
def test_an_inbox_keeps_the_first_input_of_a_step_and_counts_duplicates_and_history():
    h = Health("n")
    box = StepInbox(h, "odom")
    assert box.add(1, 5, "a", next_step=5) == KEPT
    assert box.add(1, 5, "b", next_step=5) == DUPLICATE
    assert box.add(1, 4, "c", next_step=5) == OLD
    assert box.get(1, 5) == "a"
    assert h.counters == {"odom_duplicate": 1, "odom_history": 1}


_OPS = st.lists(st.one_of(
    st.tuples(st.just("add"), st.integers(0, 5), st.integers(0, 4), st.integers(0, 3)),
    st.tuples(st.just("add_step"), st.integers(0, 4), st.lists(st.integers(0, 5), unique=True), st.integers(0, 3)),
    st.tuples(st.just("prune"), st.integers(0, 5)),
    st.tuples(st.just("prune_sources"), st.dictionaries(st.integers(0, 5), st.integers(0, 5)), st.integers(0, 5)),
    st.tuples(st.just("lose"), st.integers(0, 5)),
), max_size=40)


@settings(max_examples=300, deadline=None)
@given(_OPS, st.lists(st.integers(0, 5), unique=True), st.integers(0, 4))
def test_an_inbox_step_answers_as_a_look_at_every_source_whatever_came_and_went(ops, sources, k):
    """``step`` answers "not yet" from its count of the inputs kept at the step, without a look at any source
    (a pod's monitors ask several times a step): the same answer as a look at each, after any adds, prunes and
    losses; and the count is that of the inputs held."""
    box = StepInbox()
    for op in ops:
        if op[0] == "add":
            box.add(op[1], op[2], f"{op[1]}@{op[2]}", next_step=op[3])
        elif op[0] == "add_step":
            box.add_step(op[1], {u: f"{u}@{op[1]}" for u in op[2]}, next_step=op[3])
        elif op[0] == "prune":
            box.prune(op[1])
        elif op[0] == "prune_sources":
            box.prune_sources(op[1], op[2])
        else:
            box.lost.add(op[1])
        assert box._kept == Counter(m for _u, m in box.by_step)
    needed = [u for u in sources if u not in box.lost]
    looked = ({u: box.by_step[(u, k)] for u in needed} if all((u, k) in box.by_step for u in needed) else None)
    assert box.step(sources, k) == looked


def test_an_inbox_step_is_complete_only_when_every_source_not_lost_is_in():
    box = StepInbox()
    box.add(1, 0, "x1")
    assert box.step([1, 2], 0) is None and box.missing([1, 2], 0) == [2]
    box.lost.add(2)
    assert box.step([1, 2], 0) == {1: "x1"} and box.missing([1, 2], 0) == []


def test_a_late_input_is_not_kept_by_step_but_is_the_latest_when_it_is_the_newest():
    # real time: the node is at step 10, a command of step 8 arrives late: it is what is held
    box = StepInbox()
    assert box.add(4, 8, "late", next_step=10) == OLD
    assert box.latest[4] == (8, "late") and box.get(4, 8) is None
    assert box.add(4, 7, "later still", next_step=10) == OLD
    assert box.latest[4] == (8, "late")  # an older one does not replace it


def test_an_inbox_latest_is_the_newest_step_whatever_the_arrival_order():
    box = StepInbox()
    box.add(3, 7, "new")
    box.add(3, 6, "old")  # out of order: kept by step, but not the latest
    assert box.latest[3] == (7, "new")
    box.prune(7)
    assert box.get(3, 6) is None and box.get(3, 7) == "new"


# -- AgentSteps ---------------------------------------------------------------------------------
class Agent:
    """A stand-in for AgentCore's neighbour bookkeeping."""

    def __init__(self, uav: int, row) -> None:
        self.uav, self.row, self.epoch, self.adopted = uav, list(row), 0, []

    def needed(self):
        return (self.uav, *self.row)

    def adopt(self, epoch, row) -> None:
        self.epoch, self.row = epoch, list(row)
        self.adopted.append((epoch, list(row)))


def agent_steps(uav=2, row=(1, 4)):
    a = Agent(uav, row)
    return a, AgentSteps(uav, a.needed, lambda: a.epoch, a.adopt, Health("a"))


def feed_odometry(steps, uavs, k):
    for u in uavs:
        steps.add_odometry(u, k, np.full(5, float(u)))


def test_an_agent_step_waits_for_every_needed_odometry_whatever_the_order():
    a, s = agent_steps()
    s.add_odometry(4, 0, np.zeros(5))
    s.add_odometry(2, 0, np.zeros(5))
    assert list(s.due()) == [] and s.waiting_for() == [("odom", 1)]
    s.add_odometry(1, 0, np.zeros(5))
    (k, states), = list(s.due())
    assert k == 0 and sorted(states) == [1, 2, 4] and s.k == 1


def test_an_agent_step_after_the_first_waits_for_its_monitors_epoch():
    a, s = agent_steps()
    feed_odometry(s, (1, 2, 4), 0)
    assert [k for k, _ in s.due()] == [0]
    feed_odometry(s, (1, 2, 4), 1)
    assert list(s.due()) == [] and s.waiting_for() == [("fdi_index", 2)]
    s.add_monitor_epoch(0, 0)
    assert [k for k, _ in s.due()] == [1]


def test_a_new_epoch_is_adopted_at_the_step_after_the_decision_and_only_with_its_row():
    a, s = agent_steps()
    for k in range(3):
        feed_odometry(s, (1, 2, 4), k)
    s.add_monitor_epoch(0, 0)
    s.add_monitor_epoch(1, 1)  # the monitor isolated UAV 1 at step 1
    assert [k for k, _ in s.due()] == [0, 1]
    assert s.waiting_for() == [("adjacency", 2)]  # step 2 needs the row of epoch 1
    s.add_row(1, [3, 4])
    assert list(s.due()) == [] and a.adopted == [(1, [3, 4])]
    assert s.waiting_for() == [("odom", 3)]  # the new neighbour's odometry
    s.add_odometry(3, 2, np.zeros(5))
    (k, states), = list(s.due())
    assert k == 2 and sorted(states) == [2, 3, 4]


def test_an_agent_whose_monitor_is_lost_keeps_its_graph_and_goes_on():
    a, s = agent_steps()
    feed_odometry(s, (1, 2, 4), 0)
    feed_odometry(s, (1, 2, 4), 1)
    assert [k for k, _ in s.due()] == [0]
    s.monitor_lost = True
    assert [k for k, _ in s.due()] == [1] and a.adopted == []


def test_history_replayed_to_an_agent_is_ignored_and_counted():
    a, s = agent_steps()
    feed_odometry(s, (1, 2, 4), 0)
    feed_odometry(s, (1, 2, 4), 1)
    s.add_monitor_epoch(0, 0)
    assert [k for k, _ in s.due()] == [0, 1]
    # a neighbour's newest sample is kept a step longer (a radio-silence notice may still come:
    # formation_core.links); older ones are history
    assert not s.add_odometry(1, 0, np.zeros(5)) and not s.add_odometry(2, 0, np.zeros(5))
    assert s.odometry.health.counters["odom_history"] == 2


# -- MonitorSteps -------------------------------------------------------------------------------
def test_a_monitor_step_needs_every_odometry_and_last_steps_shared_indices():
    s = MonitorSteps([1, 2, 3], [1, 2, 3], Health("m"))
    feed_odometry(s, (1, 2, 3), 0)
    (k, states, shared), = list(s.due())
    assert k == 0 and shared == {}
    s.add_shared(1, 0, "own")
    feed_odometry(s, (1, 2, 3), 1)
    s.add_shared(3, 0, "three")
    assert list(s.due()) == [] and s.waiting_for() == [("fdi_index", 2)]
    assert s.lose(2) and not s.lose(2)
    (k, states, shared), = list(s.due())
    assert k == 1 and shared == {1: "own", 3: "three"}


def test_a_monitor_ignores_indices_older_than_the_step_before_its_own():
    s = MonitorSteps([1], [1, 2], Health("m"))
    for k in range(3):
        s.add_odometry(1, k, np.zeros(5))
    s.add_shared(1, 0, "a")
    s.add_shared(2, 0, "b")
    s.add_shared(1, 1, "a")
    s.add_shared(2, 1, "b")
    assert [k for k, *_ in s.due()] == [0, 1, 2]
    assert not s.add_shared(2, 0, "late")
    assert s.shared.health.counters["index_history"] == 1


# -- Barrier ------------------------------------------------------------------------------------
def barrier(timeout_s=20.0):
    clock = FakeClock()
    return clock, Barrier(["a", "m"], timeout_s=timeout_s, clock=clock, health=Health("sim"))


def test_the_barrier_owes_a_step_until_every_participant_answered_it():
    clock, b = barrier()
    b.begin(0)
    assert b.owing() == ["a", "m"]
    assert b.answer("m", 0)
    assert b.owing() == ["a"]
    assert b.answer("a", 0)
    assert b.owing() == [] and b.poll() == []


def test_late_duplicate_unknown_and_early_answers():
    clock, b = barrier()
    b.begin(3)
    assert not b.answer("a", 2)          # late: a step already integrated
    assert b.answer("a", 3) and not b.answer("a", 3)  # duplicate
    assert not b.answer("stranger", 3)   # not a participant
    assert b.answer("m", 4)              # early (out of order): kept for the next step
    assert b.owing() == ["m"]
    b.begin(4)
    assert b.owing() == ["a"]
    assert b.health.counters == {"answer_history": 1, "answer_duplicate": 1, "answer_unknown": 1}


def test_a_silent_live_participant_is_lost_only_after_the_timeout():
    clock, b = barrier(timeout_s=20.0)
    b.begin(0)
    b.answer("m", 0)
    clock.t += 19.9
    assert b.poll() == []
    clock.t += 0.2
    (name, why), = b.poll()
    assert name == "a" and "did not answer step 0 within 20 s" in why
    assert b.lost == {"a"} and b.owing() == []
    b.begin(1)
    assert b.owing() == ["m"]  # a lost participant is never waited for again


def test_a_gone_writer_is_lost_after_the_grace_and_one_back_within_it_is_kept():
    clock, b = barrier()
    b.begin(0)
    b.writer_gone("a")
    clock.t += GONE_GRACE_S - 0.1
    assert b.poll() == []
    b.writer_alive("a")  # a starved process that missed a lease
    clock.t += 1.0
    assert b.poll() == []
    b.writer_gone("m")
    clock.t += GONE_GRACE_S + 0.1
    (name, why), = b.poll()
    assert name == "m" and "is gone" in why and "at step 0" in why
    assert b.owing() == ["a"]


def test_a_gone_participant_that_already_answered_is_not_lost_for_that_step():
    clock, b = barrier()
    b.begin(0)
    b.answer("a", 0)
    b.writer_gone("a")
    clock.t += GONE_GRACE_S + 1
    assert [n for n, _ in b.poll()] == []
    b.begin(1)
    assert [n for n, _ in b.poll()] == ["a"]


def test_a_slow_step_is_reported_once_with_whom_it_waits_for():
    clock, b = barrier()
    b.begin(0)
    b.answer("a", 0)
    assert b.slow() is None
    clock.t += 1.5
    assert b.slow() == ["m"]
    assert b.slow() is None
    b.begin(1)
    clock.t += 1.5
    assert b.slow() == ["a", "m"]


def test_real_time_commands_on_the_newest_step_whose_odometry_is_all_in():
    _, steps = agent_steps(uav=1, row=(2,))
    for u in (1, 2):
        steps.add_odometry(u, 0, f"{u}@0")
    assert steps.realtime_snapshot(10) == (0, {1: "1@0", 2: "2@0"})
    assert steps.realtime_snapshot(10) is None  # nothing newer: the simulator holds the command
    steps.add_odometry(1, 1, "1@1")  # its own of step 1 first: the command waits for 2's
    assert steps.realtime_snapshot(10) is None
    steps.add_odometry(1, 2, "1@2")
    steps.add_odometry(2, 1, "2@1")  # 2's of step 1 comes late, after 1's of step 2: kept, and step 1 is whole
    assert steps.realtime_snapshot(10) == (1, {1: "1@1", 2: "2@1"})
    steps.add_odometry(2, 2, "2@2")
    assert steps.realtime_snapshot(10) == (2, {1: "1@2", 2: "2@2"})
    # 2 sends no more: once no step of the last 10 is whole, the newest of each (zero-order hold)
    for m in range(3, 12):
        steps.add_odometry(1, m, f"1@{m}")
        assert steps.realtime_snapshot(10) is None
    steps.add_odometry(1, 12, "1@12")  # steps 3 to 12 lack 2's
    assert steps.realtime_snapshot(10) == (12, {1: "1@12", 2: "2@2"})
    assert len(steps.odometry.by_step) <= 10  # and nothing older than the last 10 steps is kept


def test_real_time_holds_a_neighbour_known_silent_at_its_last_state():
    _, steps = agent_steps(uav=1, row=(2,))
    for u in (1, 2):
        steps.add_odometry(u, 0, f"{u}@0")
    steps.realtime_snapshot(10)
    steps.add_silence(2, 1)
    steps.add_odometry(1, 1, "1@1")
    assert steps.realtime_snapshot(10) == (1, {1: "1@1", 2: "2@0"})
