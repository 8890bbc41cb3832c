"""The failure table (VALUE per kind), the drift and degraded kinds, process faults, and the wind."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formation_core import scenario as S
from formation_core.dynamics import (
    FAILURE_KINDS,
    FAILURES,
    PROCESS_KINDS,
    Failure,
    VehicleParams,
    World,
    derivative,
    saturate,
)
from formation_core.errors import ConfigError
from formation_core.wind import STILL, WindConfig, WindField, field, parse_spec

pytestmark = pytest.mark.unit
P = VehicleParams()


def test_every_kind_documents_its_value_in_the_one_table():
    for kind, spec in FAILURES.items():
        assert spec.name == kind and spec.physical and spec.seen
        if spec.takes_value:
            assert spec.unit and spec.value_means
            assert spec.check(None, "k") == spec.default == Failure(1, 0.0, kind).value
        else:
            assert Failure(1, 0.0, kind).value is None
    assert set(PROCESS_KINDS) == {"crash", "hang"} and set(FAILURE_KINDS) >= {"stop", "freeze", "drift", "degraded"}


@pytest.mark.parametrize("text, words", [
    ("2@10:degraded:1.5", ["--fail 2@10:degraded:1.5.value", "1.5", "0 < VALUE < 1"]),
    ("2@10:degraded:0", ["0", "0 < VALUE < 1"]),
    ("2@10:drift:-0.1", ["-0.1", "0 < VALUE <= 1", "rad/s^2"]),
    ("2@10:stop:3", ["3", "no value"]),
])
def test_a_bad_value_names_the_key_the_value_and_the_range(text, words):
    with pytest.raises(ConfigError) as exc:
        S.parse_fail_option(text, (1, 2, 3))
    for w in words:
        assert w in str(exc.value)


@given(st.sampled_from(FAILURE_KINDS), st.floats(0, 300), st.floats(0.01, 0.99))
def test_fail_option_round_trips_with_its_value(kind, t, v):
    f = Failure(2, t, kind, v if FAILURES[kind].takes_value else None)
    assert S.parse_fail_option(S.format_fail_option(f), (1, 2, 3)) == f


def test_scenario_failures_take_a_value_and_name_a_bad_one():
    sc = S.from_dict(_raw(failures=[{"uav": 1, "time_s": 5.0, "kind": "drift", "value": 0.05},
                                    {"uav": 2, "time_s": 6.0, "kind": "degraded"}]), require_thresholds=False)
    assert [(f.kind, f.value) for f in sc.failures] == [("drift", 0.05), ("degraded", FAILURES["degraded"].default)]
    with pytest.raises(ConfigError, match=r"failures\[0\]\.value: got 2"):
        S.from_dict(_raw(failures=[{"uav": 1, "time_s": 5.0, "kind": "degraded", "value": 2}]),
                    require_thresholds=False)


def _raw(**extra):
    return {"uavs": [{"id": 1, "slot": [0, 0]}, {"id": 2, "slot": [5, 0]}, {"id": 3, "slot": [0, 5]}],
            "graph": {"receive_from": {1: [2], 2: [1], 3: [1]}}, **extra}


@given(st.floats(-5, 5), st.floats(-1, 1), st.floats(0.001, 0.5), st.floats(0, 30))
def test_drift_biases_the_heading_rate_by_rate_times_time_since_onset(v_c, w_c, rate, dt):
    world = World([1, 2], np.zeros((2, 5)), P, [Failure(2, 10.0, "drift", rate)])
    cmd = np.array([[v_c, w_c], [v_c, w_c]])
    before = world.applied(9.9, cmd)
    after = world.applied(10.0 + dt, cmd)
    assert np.array_equal(before, saturate(cmd, P))
    assert np.array_equal(after[0], saturate(cmd, P)[0])  # the healthy one is untouched
    assert after[1, 0] == saturate(cmd, P)[1, 0]           # the speed channel is untouched
    assert after[1, 1] == pytest.approx(np.clip(w_c + rate * dt, -P.omega_c_max_rad_s, P.omega_c_max_rad_s))


@given(st.floats(-5, 5), st.floats(-1, 1), st.floats(0.01, 0.99))
def test_degraded_scales_both_commands(v_c, w_c, k):
    world = World([1], np.zeros((1, 5)), P, [Failure(1, 0.0, "degraded", k)])
    assert np.allclose(world.applied(1.0, np.array([[v_c, w_c]])), k * saturate(np.array([[v_c, w_c]]), P))


def test_a_process_fault_leaves_the_commands_alone_and_is_modelled_as_the_stop_it_becomes():
    for kind in PROCESS_KINDS:
        f = Failure(1, 1.0, kind)
        world = World([1], np.zeros((1, 5)), P, [f])
        assert np.array_equal(world.applied(2.0, np.array([[1.0, 0.2]])), [[1.0, 0.2]])
        assert f.modelled() == Failure(1, 1.0, "stop")
    assert Failure(1, 1.0, "drift").modelled() == Failure(1, 1.0, "drift")


# -- wind --------------------------------------------------------------------------------------------
def _fly(wind, n=200):
    world = World([1, 2], np.array([[0, 0, 0.3, 2.0, 0.1], [5, 1, 1.0, 1.0, -0.1]]), P, wind=wind)
    for k in range(n):
        world.step(k * 0.05, np.array([[2.0, 0.2], [3.0, -0.3]]), 0.05, 4)
    return world.states


def test_still_air_is_the_old_model_exactly():
    assert field(STILL, 1, 0.05) is None
    assert np.array_equal(_fly(None), _fly(field(WindConfig(speed_m_s=0.0, gust_sigma_m_s=0.0), 1, 0.05)))
    s = np.array([[0.0, 0.0, 0.3, 2.0, 0.1]])
    assert np.array_equal(derivative(s, np.array([[1.0, 0.0]]), P),
                          derivative(s, np.array([[1.0, 0.0]]), P, np.zeros(2)))


@given(st.floats(0, 10), st.floats(-360, 360))
def test_a_constant_wind_carries_a_vehicle_at_rest_along_it(speed, direction):
    wind = field(WindConfig(speed, direction), 1, 0.05)
    world = World([1], np.zeros((1, 5)), P, wind=wind)
    for k in range(40):
        world.step(k * 0.05, np.zeros((1, 2)), 0.05, 4)
    a = math.radians(direction)
    assert np.allclose(world.states[0, :2], [2.0 * speed * math.cos(a), 2.0 * speed * math.sin(a)], atol=1e-9)


@settings(max_examples=5, deadline=None)
@given(st.floats(0.1, 2.0), st.floats(0.5, 5.0), st.integers(0, 1000))
def test_the_gusts_have_the_stated_stationary_variance_and_correlation(sigma, tau, seed):
    f = WindField(WindConfig(0.0, 0.0, sigma, tau), seed, 0.05)
    g = np.array([f.at(k) for k in range(120_000)])  # 100 min of flight: enough samples, seconds of CPU
    phi = math.exp(-0.05 / tau)
    # the effective number of independent samples is about n (1 - phi) / (1 + phi)
    n_eff = len(g) * (1 - phi) / (1 + phi)
    assert np.var(g, axis=0) == pytest.approx([sigma ** 2] * 2, rel=6 * math.sqrt(2 / n_eff))
    lag1 = np.mean(g[1:] * g[:-1], axis=0) / np.var(g, axis=0)
    assert lag1 == pytest.approx([phi] * 2, abs=6 * math.sqrt(2 / n_eff))


def test_wind_is_seeded_and_draws_from_a_stream_apart_from_the_noise():
    cfg = WindConfig(2.0, 45.0, 0.5, 5.0)
    a, b = field(cfg, 7, 0.05), field(cfg, 7, 0.05)
    assert np.array_equal([a.at(k) for k in range(100)], [b.at(k) for k in range(100)])
    c = field(cfg, 8, 0.05)
    assert not np.array_equal(a.at(200), c.at(200))
    noise = np.random.default_rng(7)
    wind = field(cfg, 7, 0.05)
    for k in range(100):
        wind.at(k)
    assert np.array_equal(noise.normal(size=10), np.random.default_rng(7).normal(size=10))
    assert not np.allclose(field(cfg, 7, 0.05).gust, np.random.default_rng(7).normal(0.0, 0.5, size=2))


def test_adding_wind_leaves_the_noise_samples_of_a_flight_unchanged():
    from formation_core import batch

    sc = S.load("paper").with_overrides(failures=[], duration_s=1.0, noise_sigma_m=0.1, fdi=False)
    seen = []
    real_observe = batch.observe

    def spy(states, rng, sigma, offsets=None):
        obs = real_observe(states, rng, sigma, offsets)
        seen[-1].append(obs - states)
        return obs

    batch.observe = spy
    try:
        for wind in (None, WindConfig(2.0, 45.0, 0.5, 5.0)):
            seen.append([])
            batch.run(sc.with_overrides(wind=wind))
    finally:
        batch.observe = real_observe
    assert np.allclose(seen[0], seen[1], atol=1e-12, rtol=0)


def test_the_wind_key_and_flag_are_checked_by_one_rule():
    assert parse_spec("none") == STILL
    assert parse_spec("2,45,0.5,5") == WindConfig(2.0, 45.0, 0.5, 5.0)
    with pytest.raises(ConfigError, match=r"--wind\.speed_m_s: got -1\.0; allowed: a speed from 0 to 20"):
        parse_spec("-1")
    with pytest.raises(ConfigError, match="SPEED"):
        parse_spec("fast")
    sc = S.from_dict(_raw(wind={"speed_m_s": 1.5, "direction_deg": 90, "seed": 3}), require_thresholds=False)
    assert sc.wind == WindConfig(1.5, 90, 0.0, 5.0, 3) and sc.wind_seed == 3
    with pytest.raises(ConfigError, match=r"wind\.gust_tau_s: got 0; allowed"):
        S.from_dict(_raw(wind={"gust_tau_s": 0}), require_thresholds=False)
    with pytest.raises(ConfigError, match=r"wind\.gusts: unknown key"):
        S.from_dict(_raw(wind={"gusts": 1}), require_thresholds=False)


# -- the monitors' wind estimate ------------------------------------------------------------------------
@settings(max_examples=10, deadline=None)
@given(st.floats(0.0, 3.0), st.floats(-180, 180))
def test_the_wind_estimate_converges_on_a_constant_wind(speed, direction):
    from formation_core.fdi.twin import WIND_FILTER_S, WindEstimate

    wind = field(WindConfig(speed, direction), 1, 0.05)
    world = World([1, 2, 3], np.array([[0, 0, 0.3, 2.0, 0.1], [5, 1, 1.0, 1.0, -0.1], [0, 5, 2.0, 0.0, 0.0]]), P,
                  wind=wind)
    est = WindEstimate(0.05)
    n = int(10 * WIND_FILTER_S / 0.05)
    for k in range(n):
        est.update(k, world.state_map())
        world.step(k * 0.05, np.array([[2.0, 0.1], [1.0, -0.1], [0.5, 0.0]]), 0.05, 4)
    est.update(n, world.state_map())
    a = math.radians(direction)
    # the trapezoidal rule over a 0.05 s step errs by far less than a centimetre a second here
    assert np.allclose(est.value, [speed * math.cos(a), speed * math.sin(a)], atol=0.01)


def test_without_wind_compensation_the_detector_is_the_still_air_one():
    from formation_core.fdi.monitor import FdiConfig

    assert FdiConfig().wind_compensation is False
    sc = S.load("paper")
    assert sc.fdi.wind_compensation is False and not sc.wind.enabled


def test_the_readme_failure_table_is_the_one_table():
    from pathlib import Path

    from formation_core.dynamics import failure_kinds_markdown

    readme = next(p / "README.md" for p in Path(__file__).resolve().parents if (p / "README.md").is_file()
                  and (p / "scenarios").is_dir())
    assert failure_kinds_markdown() in readme.read_text()
