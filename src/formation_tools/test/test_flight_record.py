"""The graph a flight record gives after each local decision, taken from every UAV's own rows."""

import pytest

from formation_core.fdi.agreement import Decision
from formation_core.fdi.monitor import AdjacencyRow
from formation_tools.flight_record import rows_after

pytestmark = pytest.mark.unit


def _row(uav, receive_from, t):
    return AdjacencyRow(uav=uav, receive_from=tuple(receive_from), epoch=0, failed=(), report=None, time_s=t)


# UAVs 2 and 7 are isolated at one step (5.0 s) by their own judges, far apart; UAV 9 at 8.0 s.
# UAV 1 rewires at once, UAV 3 (a judge of 2 as well) a step later, UAV 4 only after the third decision.
HISTORY = [Decision(failed=2, time_s=5.0, before=(), graph=()),
           Decision(failed=7, time_s=5.0, before=(2,), graph=()),
           Decision(failed=9, time_s=8.0, before=(2, 7), graph=())]
OWN_ROWS = {
    1: [_row(1, [2, 5], 0.0), _row(1, [5, 6], 5.0)],
    3: [_row(3, [2, 7], 0.0), _row(3, [4, 8], 5.05)],
    4: [_row(4, [7, 9], 0.0), _row(4, [8], 8.05)],
    5: [_row(5, [9], 0.0)],
}


def test_in_real_time_two_decisions_of_one_step_get_the_same_rows_held_until_the_next_later_decision():
    first, second = (rows_after(HISTORY, epoch, OWN_ROWS, realtime=True) for epoch in (1, 2))
    assert first == second
    # UAV 3's rewiring a step later is in; UAV 4's, after the decision at 8 s, is not; both isolated UAVs are out
    assert first == {1: [5, 6], 3: [4, 8], 4: [9], 5: [9]}


def test_in_real_time_the_last_decision_takes_the_rows_to_the_end():
    assert rows_after(HISTORY, 3, OWN_ROWS, realtime=True) == {1: [5, 6], 3: [4, 8], 4: [8], 5: []}


def test_in_lockstep_a_decision_takes_the_rows_of_its_own_step():
    rows = rows_after(HISTORY, 1, OWN_ROWS, realtime=False)
    # UAV 3 had not rewired at 5.0 s: its row then, without the UAVs isolated at that step
    assert rows == {1: [5, 6], 3: [], 4: [9], 5: [9]}
    assert rows_after(HISTORY, 2, OWN_ROWS, realtime=False) == rows
