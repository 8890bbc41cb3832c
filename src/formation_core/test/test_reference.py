"""The formation reference: analytic derivatives, turn schedule, rigidity."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from formation_core.reference import FormationReference, Turn, rotation

pytestmark = pytest.mark.unit
SLOTS = {1: (0.0, 7 * math.sqrt(3)), 2: (-7.0, 0.0), 3: (7.0, 0.0), 4: (-14.0, -7 * math.sqrt(3)),
         5: (0.0, -7 * math.sqrt(3)), 6: (14.0, -7 * math.sqrt(3))}
TURNS = [Turn(s, math.pi / 2, math.pi / 15) for s in (50.0, 110.0, 170.0)]
REF = FormationReference(SLOTS, TURNS, 2.0)
KINKS = [t for tr in TURNS for t in (tr.start_s, tr.end_s)]


def test_paper_turns_last_7_5_s_and_end_facing_west():
    assert all(tr.duration_s == pytest.approx(7.5) for tr in TURNS)
    th, rate = REF.theta(200.0)
    assert th == pytest.approx(3 * math.pi / 2) and rate == 0.0
    # v_F^d = 2 R(Theta) [0, 1]: north, then east, south, west after the three clockwise turns
    for t, heading in ((10, (0, 2)), (80, (2, 0)), (140, (0, -2)), (200, (-2, 0))):
        assert np.allclose(REF.sample(t).velocity, heading, atol=1e-12)


@given(st.floats(1e-3, 220.0).filter(lambda t: all(abs(t - k) > 1e-3 for k in KINKS)))
def test_derivatives_match_finite_differences(t):
    h = 1e-5
    a, b, s = REF.sample(t - h), REF.sample(t + h), REF.sample(t)
    assert np.allclose((b.slots - a.slots) / (2 * h), s.slots_d, atol=1e-5)
    assert np.allclose((b.slots_d - a.slots_d) / (2 * h), s.slots_dd, atol=1e-4)
    assert np.allclose((b.centre - a.centre) / (2 * h), s.velocity, atol=1e-5)
    assert np.allclose((b.velocity - a.velocity) / (2 * h), s.acceleration, atol=1e-4)


@given(st.floats(0.0, 220.0))
def test_the_formation_is_rigid(t):
    s = REF.sample(t)
    d0 = np.linalg.norm(REF.slots0[:, None] - REF.slots0[None], axis=2)
    assert np.allclose(np.linalg.norm(s.slots[:, None] - s.slots[None], axis=2), d0)


def test_rotation_is_clockwise():
    assert np.allclose(rotation(math.pi / 2) @ [0.0, 1.0], [1.0, 0.0])


def test_centre_is_continuous_through_every_turn():
    for k in KINKS:
        assert np.allclose(REF.centre(k - 1e-9), REF.centre(k + 1e-9), atol=1e-6)


def test_manoeuvre_time_counts_from_the_turn_start_until_the_settle_time():
    assert REF.manoeuvre_time(49.0, 10.0) is None
    assert REF.manoeuvre_time(52.0, 10.0) == pytest.approx(2.0)
    assert REF.manoeuvre_time(57.5 + 9.9, 10.0) == pytest.approx(17.4)
    assert REF.manoeuvre_time(57.5 + 10.1, 10.0) is None


def test_overlapping_turns_are_rejected():
    with pytest.raises(ValueError, match="overlap"):
        FormationReference(SLOTS, [Turn(10, 1.0, 0.1), Turn(12, 1.0, 0.1)], 2.0)


def test_a_process_keeps_one_reference_per_formation_and_its_samples_read_only():
    import numpy as np

    from formation_core.reference import SAMPLES_KEPT, FormationReference, Turn, interned

    def make():
        return FormationReference({1: (0.0, 5.0), 2: (-5.0, 0.0)}, [Turn(10.0, 1.5, 0.2)], 2.0)

    a, b = interned(make()), interned(make())
    assert a is b  # the nodes of a pod each declare theirs: one object
    assert interned(FormationReference({1: (0.0, 6.0), 2: (-5.0, 0.0)}, [], 2.0)) is not a
    fresh = make()
    times = [0.05 * k for k in range(3 * SAMPLES_KEPT)]
    for t in times + times[::-1]:  # more times than it keeps, and back: every sample is the one of its time
        got = a.sample(t)
        want = fresh._sample(t)
        assert got.t_s == t and np.array_equal(got.slots, want.slots) and np.array_equal(got.centre, want.centre)
    s = a.sample(12.0)
    assert a.sample(12.0) is s  # kept
    for arr in (s.slots, s.slots_d, s.slots_dd, s.velocity, s.acceleration, s.centre):
        with pytest.raises(ValueError):
            arr[0] = 1.0  # shared by every law of that time
