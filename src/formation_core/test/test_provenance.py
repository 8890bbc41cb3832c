"""The accepted writer of a stream, followed by its sequence numbers (formation_core.provenance)."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from formation_core.provenance import ACCEPTED, FOREIGN, REPLAYED, WriterFilter

pytestmark = pytest.mark.unit


def feed(samples, writers=2):
    f = WriterFilter()
    return f, [(tag, f.admit(seq, lambda: writers)) for tag, seq in samples]


@given(st.integers(1, 10_000), st.integers(1, 10_000), st.lists(st.booleans(), min_size=1, max_size=200),
       st.booleans())
def test_a_second_writer_interleaved_with_the_first_is_never_accepted_once_the_first_is_followed(
        start_ours, start_theirs, order, ours_first):
    """Two writers, each numbering its samples 1, 2, 3, ... from its own start, interleaved in any
    order: once the first sample (ours) is accepted, every one of ours is accepted and every one of
    theirs is foreign, unless their counter happens to hit our next number first."""
    ours, theirs = iter(range(start_ours, start_ours + 1000)), iter(range(start_theirs, start_theirs + 1000))
    samples = [("ours", next(ours))]
    samples += [("ours", next(ours)) if o == ours_first else ("theirs", next(theirs)) for o in order]
    f, verdicts = feed(samples)
    expected_next = start_ours
    for (_tag, seq), (_tag, verdict) in zip(samples, verdicts):
        if verdict == ACCEPTED:  # whatever the order, the accepted numbers are one counter, 1 by 1
            assert seq == expected_next
            expected_next = seq + 1
    collisions = sum(1 for tag, seq in samples if tag == "theirs" and start_ours <= seq < start_ours + 1000)
    if collisions == 0:
        assert [v for t, v in verdicts if t == "ours"] == [ACCEPTED] * sum(t == "ours" for t, _ in samples)
        assert all(v == FOREIGN for t, v in verdicts if t == "theirs")


def test_a_sole_writer_with_a_gap_is_followed_across_it():
    f, verdicts = feed([("a", 1), ("a", 2), ("a", 7), ("a", 8)], writers=1)
    assert [v for _, v in verdicts] == [ACCEPTED] * 4
    assert f.gaps == 1 and f.last == 8


def test_with_several_writers_a_gap_is_foreign():
    f, verdicts = feed([("a", 1), ("a", 2), ("x", 40)], writers=2)
    assert [v for _, v in verdicts] == [ACCEPTED, ACCEPTED, FOREIGN]
    assert f.foreign == 1 and f.last == 2


def test_a_sole_writer_replaying_its_history_is_a_replay_not_a_foreign_writer():
    f, verdicts = feed([("a", 5), ("a", 6), ("a", 3), ("a", 6), ("a", 7)], writers=1)
    assert [v for _, v in verdicts] == [ACCEPTED, ACCEPTED, REPLAYED, REPLAYED, ACCEPTED]
    assert f.replayed == 2 and f.foreign == 0


def test_the_writer_count_is_asked_only_off_the_next_number():
    f, asked = WriterFilter(), []
    for seq in (1, 2, 3):
        f.admit(seq, lambda: asked.append(1) or 1)
    assert asked == []
    f.admit(9, lambda: asked.append(1) or 1)
    assert asked == [1]


def test_a_middleware_without_sequence_numbers_accepts_everything():
    f, verdicts = feed([("a", None), ("b", None)], writers=2)
    assert [v for _, v in verdicts] == [ACCEPTED, ACCEPTED]
