"""The monitors' noise estimate, the floor it sets, the survivors rule and the velocity term of the residual."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formation_core import scenario as S
from formation_core.fdi.indices import residual
from formation_core.fdi.monitor import FdiConfig, survivable
from formation_core.fdi.noise import FLOOR_SIGMAS, MIN_FLOOR_M, WINDOW_STEPS, NoiseEstimate
from formation_core.fdi.thresholds import ThresholdTable
from formation_core.graph import stability

pytestmark = pytest.mark.unit


def _feed(est, sigma, steps, n=6, seed=0, motion=None):
    rng = np.random.default_rng(seed)
    for k in range(steps):
        base = {u: (np.zeros(2) if motion is None else motion(k, u)) for u in range(1, n + 1)}
        est.update(k, {u: base[u] + rng.normal(0.0, sigma, 2) for u in base})


@settings(deadline=None, max_examples=15)
@given(st.floats(0.01, 3.0), st.integers(0, 1000))
def test_the_estimate_finds_the_sigma_of_white_position_noise(sigma, seed):
    est = NoiseEstimate(calibrated_sigma_m=0.1)
    _feed(est, sigma, 3 * WINDOW_STEPS, seed=seed)
    assert est.ready
    assert est.sigma_m == pytest.approx(sigma, rel=0.15)


def test_a_smooth_motion_or_a_residual_growing_at_constant_rate_adds_nothing():
    est = NoiseEstimate(calibrated_sigma_m=0.1)
    # a failed UAV drifting off its prediction at 2 m/s, the others on a circle: no second difference left
    _feed(est, 0.0, 2 * WINDOW_STEPS, motion=lambda k, u: np.array([0.1 * k, 0.0]) if u == 1 else
          np.array([math.cos(0.01 * k), math.sin(0.01 * k)]))
    assert est.sigma_m < 1e-4
    assert est.floor_m(0.3) == MIN_FLOOR_M


def test_the_floor_is_the_calibrated_one_until_the_window_is_full_then_follows_the_noise():
    est = NoiseEstimate(calibrated_sigma_m=0.1)
    _feed(est, 1.0, WINDOW_STEPS // 2)
    assert not est.ready and est.floor_m(0.3) == 0.3 and not est.exceeded
    _feed(est, 1.0, 3 * WINDOW_STEPS, seed=1)
    assert est.floor_m(0.3) == pytest.approx(FLOOR_SIGMAS * est.sigma_m)
    assert est.exceeded  # ten times the calibration is reported


def test_a_restart_breaks_the_differences_but_keeps_the_window():
    est = NoiseEstimate(calibrated_sigma_m=0.1)
    _feed(est, 0.0, WINDOW_STEPS + 5)
    n = len(est._window)
    est.restart()
    est.update(WINDOW_STEPS + 5, {1: np.array([100.0, 0.0])})  # a jump across the restart is not noise
    est.update(WINDOW_STEPS + 6, {1: np.array([100.0, 0.0])})
    assert len(est._window) == n and est.sigma_m == 0.0


def test_a_model_bound_threshold_stays_and_a_floor_bound_one_follows_the_floor():
    table = ThresholdTable(model="scheduled", floor_m=0.3)
    assert table.with_floor(0.3, 0.05) == 0.05     # the calibrated floor had set it
    assert table.with_floor(0.3, 3.0) == 3.0
    assert table.with_floor(0.8, 0.05) == 0.8      # a failure-free flight had set it
    assert table.with_floor(0.8, 3.0) == 3.0


@given(st.floats(-5, 5), st.floats(-5, 5), st.floats(0, 3))
def test_the_residual_adds_the_velocity_gap_times_the_horizon(dvx, dvy, h):
    obs = np.array([1.0, 2.0, 0.3, 2.0, 0.1])
    from formation_core.linearisation import output_point
    p, v = output_point(obs, 0.5)
    r = residual(obs, p + np.array([0.3, 0.4]), 0.5, v + np.array([dvx, dvy]), h)
    assert r == pytest.approx(0.5 + h * math.hypot(dvx, dvy))
    assert residual(obs, p + np.array([0.3, 0.4]), 0.5) == pytest.approx(0.5)


def test_an_isolation_must_leave_min_survivors():
    rows = {1: [2], 2: [1], 3: [1]}
    assert survivable(rows, 3) == ""
    assert "fewer than fdi.min_survivors = 4" in survivable(rows, 4)
    with pytest.raises(ValueError, match="min_survivors"):
        FdiConfig(min_survivors=0)


def test_a_graph_without_uavs_is_never_stable():
    rep = stability({}, [], 2.0, 1.0, 1.0)
    assert not rep.stable and math.isnan(rep.margin) and not rep.spanning_tree
    assert stability({1: []}, [1], 2.0, 1.0, 1.0).stable  # one UAV anchored by beta is


@pytest.mark.parametrize("key, value, words", [("horizon_s", -1.0, "a time in [0, 60]"),
                                                 ("adaptive_floor", "yes", "true or false"),
                                                 ("min_survivors", 0, "an integer from 1 to 6")])
def test_bad_fdi_keys_are_refused_naming_key_and_value(key, value, words):
    import yaml
    raw = yaml.safe_load(S.resolve("paper").read_text())
    raw["fdi"][key] = value
    with pytest.raises(ValueError, match=f"fdi.{key}") as exc:
        S.from_dict(raw, path=S.resolve("paper"))
    assert words in str(exc.value) and str(value) in str(exc.value)
    base = S.load("paper")
    assert base.fdi.horizon_s == 0.0 and base.fdi.adaptive_floor and base.fdi.min_survivors == 3


def test_a_health_warning_is_in_the_summary_line():
    from formation_core.health import Health
    h = Health("m")
    assert h.summary() == "ok"
    h.warning = "position noise 1.000 m exceeds the calibrated 0.100 m"
    assert h.summary().startswith("position noise")
    h.drop("bad", "x")
    assert "dropped 1 messages" in h.summary() and "position noise" in h.summary()
