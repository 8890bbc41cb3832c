"""The vehicle model of Eq. 1, RK4 and failure injection."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from formation_core.dynamics import (
    Failure,
    VehicleParams,
    World,
    derivative,
    initial_states,
    observe,
    rk4_step,
    rk4_steps,
)
from formation_core.linearisation import output_point
from formation_core.reference import step_time

pytestmark = pytest.mark.unit
P = VehicleParams()


@given(st.floats(-5, 5), st.floats(-5, 5), st.floats(0.01, 3.0))
def test_rk4_matches_the_exact_first_order_autopilot_response(v0, v_c, t):
    # v' = (v_c - v) / alpha_v has v(t) = v_c + (v0 - v_c) exp(-t / alpha_v)
    world = World([1], np.array([[0, 0, 0, v0, 0]]), P)
    n = 100
    for k in range(n):
        world.step(k * t / n, np.array([[v_c, 0.0]]), t / n, 1)
    assert world.states[0, 3] == pytest.approx(v_c + (v0 - v_c) * math.exp(-t / P.alpha_v_s), abs=1e-7)


@given(st.floats(-3, 3), st.floats(-math.pi, math.pi))
def test_steady_straight_flight_moves_at_v_along_the_heading(v, psi):
    s = np.array([[1.0, 2.0, psi, v, 0.0]])
    out = s
    for _ in range(20):
        out = rk4_step(out, np.array([[v, 0.0]]), 0.05, P)
    assert np.allclose(out[0, :2], [1 + v * math.cos(psi), 2 + v * math.sin(psi)], atol=1e-9)


def textbook_rk4(states, commands, dt_s, wind=None):
    """The classical step as one writes it, on ``derivative``'s rates (n, 5)."""
    k1 = derivative(states, commands, P, wind)
    k2 = derivative(states + 0.5 * dt_s * k1, commands, P, wind)
    k3 = derivative(states + 0.5 * dt_s * k2, commands, P, wind)
    k4 = derivative(states + dt_s * k3, commands, P, wind)
    return states + (dt_s / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


finite = st.floats(-50, 50, allow_nan=False)


@given(st.lists(st.tuples(*[finite] * 7), min_size=1, max_size=40), st.integers(1, 5), st.booleans(),
       st.tuples(finite, finite), st.integers(0, 39))
def test_rk4_steps_are_the_textbook_steps_to_the_bit_whatever_rows_fly_together(rows, steps, windy, wind, cut):
    """``rk4_steps`` integrates in buffers, component by component: every element's arithmetic must still be the
    textbook step's (the monitors' predictions and the simulator must agree to the bit), and a row's numbers must
    not depend on the rows flown with it (a pool flies many monitors' predictions at once)."""
    x = np.array([r[:5] for r in rows])
    u = np.array([r[5:] for r in rows])
    w = np.array(wind) if windy else None
    expected = x
    for _ in range(steps):
        expected = textbook_rk4(expected, u, 0.0125, w)
    got = rk4_steps(x, u, 0.0125, steps, P, w)
    assert got.shape == x.shape and np.array_equal(got, expected)
    cut = min(cut, len(x) - 1)
    alone = [rk4_steps(x[:cut + 1], u[:cut + 1], 0.0125, steps, P, w), rk4_steps(x[cut + 1:], u[cut + 1:], 0.0125,
                                                                                steps, P, w)]
    assert np.array_equal(np.concatenate(alone), got)
    assert np.array_equal(rk4_step(x, u, 0.0125, P, w), textbook_rk4(x, u, 0.0125, w))


@given(st.lists(st.tuples(*[finite] * 7), min_size=1, max_size=20), st.tuples(finite, finite))
def test_the_rates_are_eq1_written_column_by_column_to_the_bit(rows, wind):
    x, u, w = np.array([r[:5] for r in rows]), np.array([r[5:] for r in rows]), np.array(wind)
    psi, v, om = x[:, 2], x[:, 3], x[:, 4]
    eq1 = np.column_stack([v * np.cos(psi) + w[0], v * np.sin(psi) + w[1], om, (u[:, 0] - v) / P.alpha_v_s,
                           (u[:, 1] - om) / P.alpha_w_s])
    assert np.array_equal(derivative(x, u, P, w), eq1)


def test_rk4_steps_leave_their_inputs_alone():
    x, u = np.array([[0.0, 0.0, 0.3, 2.0, 0.1]]), np.array([[4.0, -0.5]])
    before = x.copy(), u.copy()
    rk4_steps(x, u, 0.05, 3, P)
    assert np.array_equal(x, before[0]) and np.array_equal(u, before[1])


def test_eq1_derivative_is_the_paper_model():
    s = np.array([[0.0, 0.0, 0.3, 2.0, 0.1]])
    d = derivative(s, np.array([[4.0, -0.5]]), P)[0]
    assert np.allclose(d, [2 * math.cos(0.3), 2 * math.sin(0.3), 0.1, (4 - 2) / 0.5, (-0.5 - 0.1) / 0.5])


def test_stop_failure_forces_zero_commands_from_the_onset_and_the_vehicle_stops():
    world = World([1, 2], initial_states([1, 2], np.zeros((2, 2)), 0.0, 2.0, P.d_m), P,
                  [Failure(uav=2, time_s=1.0, kind="stop")])
    cmd = np.array([[2.0, 0.2], [9.0, 3.0]])
    assert np.allclose(world.applied(0.95, cmd), [[2.0, 0.2], [5.0, 1.0]])  # saturated to Table 1 before
    assert np.allclose(world.applied(1.0, cmd), [[2.0, 0.2], [0.0, 0.0]])
    for k in range(200):
        world.step(k * 0.05, cmd, 0.05, 4)
    assert abs(world.states[1, 3]) < 1e-6 and abs(world.states[1, 4]) < 1e-6
    assert world.states[0, 3] == pytest.approx(2.0)


def test_freeze_failure_holds_the_last_applied_command():
    world = World([1], np.zeros((1, 5)), P, [Failure(uav=1, time_s=0.1, kind="freeze")])
    world.step(0.0, np.array([[1.5, 0.3]]), 0.1, 1)
    assert np.allclose(world.applied(0.2, np.array([[-4.0, -1.0]])), [[1.5, 0.3]])


def test_initial_output_points_sit_on_the_given_points():
    pts = np.array([[0.0, 5.0], [-3.0, 1.0]])
    s = initial_states([1, 2], pts, math.pi / 2, 2.0, P.d_m)
    assert np.allclose(output_point(s, P.d_m)[0], pts)


def test_noise_is_seeded_and_only_on_positions():
    s = np.tile(np.arange(5.0), (3, 1))
    a = observe(s, np.random.default_rng(7), 0.1)
    b = observe(s, np.random.default_rng(7), 0.1)
    assert np.array_equal(a, b) and not np.array_equal(a[:, :2], s[:, :2])
    assert np.array_equal(a[:, 2:], s[:, 2:])
    assert np.array_equal(observe(s, None, 0.0), s)


def test_step_times_are_nanosecond_exact():
    assert step_time(1000, 0.05) == 50.0 and step_time(3400, 0.05) == 170.0
    assert all(int(round(step_time(k, 0.05) * 1e9)) / 1e9 == step_time(k, 0.05) for k in range(0, 5000, 7))


def test_unknown_failure_kind_and_uav_are_rejected():
    with pytest.raises(ValueError, match="not one of"):
        Failure(1, 1.0, "explode")
    with pytest.raises(ValueError, match="unknown UAV 9"):
        World([1], np.zeros((1, 5)), P, [Failure(9, 1.0)])
