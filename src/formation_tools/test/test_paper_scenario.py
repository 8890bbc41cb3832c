"""What the paper scenario must show, flown in-process (Sec. 6, Fig. 5 to 11)."""

import numpy as np
import pytest
from reference_runs import reference_run

from formation_core import batch
from formation_core import scenario as S
from formation_core.dynamics import Failure
from formation_tools import results

pytestmark = pytest.mark.slow
EQ26 = {"1": [1, 2, 3], "2": [1, 2, 4], "3": [1, 3, 6], "4": [2, 4, 5], "5": [4, 5, 6], "6": [3, 5, 6]}
EQ30 = {"2": [2, 3, 4], "3": [2, 3, 6], "4": [2, 4, 5], "5": [4, 5, 6], "6": [3, 5, 6]}
EQ31 = {"2": [2, 3, 4], "3": [2, 3, 6], "4": [2, 4], "6": [3, 6]}


@pytest.fixture(scope="module")
def with_fdi():
    rec = reference_run(S.load("paper"))  # the lockstep flight's test compares with the same run
    return rec, results.summarise(rec)


@pytest.fixture(scope="module")
def without_fdi():
    rec = batch.run(S.load("paper").with_overrides(fdi=False))
    return rec, results.summarise(rec)


def test_uav_1_and_5_are_isolated_within_the_buffer_plus_two_seconds(with_fdi):
    _, s = with_fdi
    buffer_s = 5.0
    assert [d["uav"] for d in s["detections"]] == [1, 5]
    for d in s["detections"]:
        assert buffer_s <= d["delay_s"] <= buffer_s + 2
    assert s["false_alarms"] == [] and s["missed"] == []


def test_index_sets_are_eq_26_then_30_then_31(with_fdi):
    _, s = with_fdi
    assert [e["sets"] for e in s["index_sets"]] == [EQ26, EQ30, EQ31]
    assert s["index_sets"][0]["time_s"] == 0.0
    assert [e["time_s"] for e in s["index_sets"][1:]] == [d["time_s"] for d in s["detections"]]
    assert all(t["stable"] and t["margin"] < 0 for t in s["topology"])


def test_with_detection_the_survivors_re_form(with_fdi):
    _, s = with_fdi
    assert s["formation_error_m"]["final"] < 0.1


def test_without_detection_the_neighbours_are_dragged_away(without_fdi, with_fdi):
    rec, s = without_fdi
    assert s["detections"] == [] and s["false_alarms"] == []
    assert s["missed"] == [1, 5]
    assert s["formation_error_m"]["final"] > 10.0
    # Fig. 7: distances between UAVs that never failed degrade without detection, and recover with it
    healthy = [2, 3, 4, 6]
    slots = S.load("paper").slot_positions()

    def worst_pair_error(states, k):
        return max(abs(np.linalg.norm(states[k, a - 1, :2] - states[k, b - 1, :2])
                       - np.linalg.norm(slots[a] - slots[b])) for a in healthy for b in healthy if a < b)

    assert max(worst_pair_error(rec.states, k) for k in range(0, len(rec.times), 20)) > 5.0
    assert worst_pair_error(with_fdi[0].states, -1) < 0.1


def test_runs_are_deterministic_and_the_seed_matters():
    # through a failure and its isolation, with noise (UAV 1 at 20 s: the paper's 85 s, in straight flight too, cost
    # three flights 65 s more each)
    sc = S.load("paper").with_overrides(noise_sigma_m=0.1, failures=[Failure(1, 20.0)], duration_s=30.0)
    a, b = batch.run(sc), batch.run(sc)
    assert [i.failed for i in a.isolations] == [1]
    assert np.array_equal(a.states, b.states) and a.isolations == b.isolations
    c = batch.run(sc.with_overrides(seed=2))
    assert not np.array_equal(a.states, c.states)


def test_the_summary_says_how_fast_the_run_went(with_fdi):
    # how fast is a figure `scripts/formation sim` prints, not a claim a loaded machine could fail
    # (this test asserted x5 and failed at x4.3 with the suite's two workers on a slow day)
    _, s = with_fdi
    assert s["wall_time_s"] > 0
    assert s["real_time_factor"] == pytest.approx(s["duration_s"] / s["wall_time_s"], rel=1e-3)
