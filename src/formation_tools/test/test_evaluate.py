"""The grid's cases forked from one flight are the cases flown from the start, bit for bit."""

import os

import pytest

from formation_core import scenario as S
from formation_core.wind import parse_spec
from formation_tools import evaluate

pytestmark = pytest.mark.unit


def test_cases_forked_from_one_flight_equal_the_cases_flown_from_the_start():
    # noise, wind with gusts and ranging on; a time off the step grid; a kind that acts on the command
    # (degraded) and one on the fix (sensor_bias)
    sc = S.load("paper").with_overrides(duration_s=14.0, noise_sigma_m=0.1, wind=parse_spec("1.0,45,0.3,5"),
                                        wind_compensation=True)
    times, uavs, kinds = [2.0, 4.43], [2, 5], ("degraded", "sensor_bias")
    seen = []
    forked = evaluate.grid(sc, times, uavs=uavs, workers=2, kinds=kinds, free_flights=2,
                           progress=lambda done, total: seen.append((done, total)))
    fresh = evaluate.grid(sc, times, uavs=uavs, workers=1, kinds=kinds, free_flights=2)
    assert forked == fresh
    assert len(forked) == len(times) * len(uavs) * len(kinds) + 2
    assert sum(bool(c.isolated) for c in forked) >= 6  # detections happened: the equality says something
    assert [c.flown_s for c in forked[:-2]] == [14.0] * 8
    assert [d for d, _ in seen] == list(range(1, len(forked) + 1)) and {t for _, t in seen} == {len(forked)}
    assert evaluate.first_step(sc, 4.43) == 89 and evaluate.first_step(sc, 2.0) == 40


def test_a_case_that_fails_fails_the_grid_naming_it_and_leaves_no_process(monkeypatch):
    sc = S.load("paper").with_overrides(duration_s=12.0)
    real = evaluate.batch.run

    def broken(scenario, progress=None, at_step=None):
        if at_step is None:  # a failure-free flight of its own seed
            raise ValueError("the wing fell off")
        return real(scenario, progress, at_step)

    monkeypatch.setattr(evaluate.batch, "run", broken)
    with pytest.raises(RuntimeError, match=r"failure-free flight of seed \d+ failed:(.|\n)*the wing fell off"):
        evaluate.grid(sc, [2.0], uavs=[3], workers=2, free_flights=2)
    with pytest.raises(ChildProcessError):
        os.waitpid(-1, os.WNOHANG)  # every child was reaped


def test_a_radio_loss_is_on_time_from_the_silence_deadline_not_from_t_buffer():
    sc = S.load("paper").with_overrides(duration_s=12.0, noise_sigma_m=0.1)
    cases = evaluate.grid(sc, [2.0], uavs=[1, 4], workers=2, kinds=("radio_loss",), failure_free=False)
    assert [(c.uav, c.outcome(sc.fdi.buffer_s)) for c in cases] == [(1, "correct"), (4, "correct")]
    assert all(c.delay_s == pytest.approx(sc.fdi.silence_s - sc.dt_s) for c in cases)
    assert "| radio_loss | [0.95, 7] | 2 | 2 | 0 | 0 | 0 |" in evaluate.kind_table(cases, sc.fdi.buffer_s)
