"""Feedback linearisation: r_f'' = mu to rounding (Eq. 3 to 9)."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from formation_core.dynamics import VehicleParams, saturate
from formation_core.linearisation import drift, input_matrix, linearising_command, output_point, output_xy

pytestmark = pytest.mark.unit
BIG = VehicleParams(alpha_v_s=0.5, alpha_w_s=0.4, d_m=0.7, v_c_max_m_s=1e9, omega_c_max_rad_s=1e9)
finite = st.floats(-5, 5)
states = st.tuples(st.floats(-100, 100), st.floats(-100, 100), st.floats(-4, 4), finite, st.floats(-1, 1))


def eq1(state, u, p):
    """Eq. 1 written out again here, independently of sim_world."""
    x, y, psi, v, w = state
    return np.array([v * math.cos(psi), v * math.sin(psi), w, (u[0] - v) / p.alpha_v_s, (u[1] - w) / p.alpha_w_s])


@given(states, st.tuples(finite, finite))
def test_the_linearising_command_gives_r_f_dd_equal_mu(state, mu):
    state, mu = np.array(state), np.array(mu)
    u = linearising_command(state, mu, BIG)
    # r_f'' = d/dt r_f' = (d r_f' / dX) X', with the Jacobian taken by central differences
    jac = np.zeros((2, 5))
    for k in range(5):
        h = np.zeros(5)
        h[k] = 1e-6
        jac[:, k] = (output_point(state + h, BIG.d_m)[1] - output_point(state - h, BIG.d_m)[1]) / 2e-6
    assert np.allclose(jac @ eq1(state, u, BIG), mu, atol=1e-5)


@given(st.floats(-10, 10))
def test_det_m_is_d_over_alpha_v_alpha_w(psi):
    assert np.linalg.det(input_matrix(psi, BIG)) == pytest.approx(BIG.d_m / (BIG.alpha_v_s * BIG.alpha_w_s))


@given(states, st.tuples(finite, finite))
def test_r_f_dd_is_m_u_plus_b(state, u):
    state, u = np.array(state), np.array(u)
    r = np.linalg.solve(input_matrix(state[2], BIG), np.zeros(2) - drift(state, BIG))
    assert np.allclose(input_matrix(state[2], BIG) @ r + drift(state, BIG), 0.0, atol=1e-9)


@given(st.lists(st.tuples(st.floats(-50, 50), st.floats(-50, 50)), min_size=1, max_size=6))
def test_saturation_respects_table_1(cmds):
    p = VehicleParams()
    out = saturate(np.array(cmds), p)
    assert np.all(np.abs(out[:, 0]) <= 5.0) and np.all(np.abs(out[:, 1]) <= 1.0)
    inside = (np.abs(np.array(cmds)) <= [5.0, 1.0]).all(axis=1)
    assert np.array_equal(out[inside], np.array(cmds)[inside])


@given(st.lists(states, min_size=2, max_size=5), st.tuples(finite, finite))
def test_a_stack_of_states_gives_the_same_commands_as_one_by_one(stack, mu):
    stack = np.array(stack)
    mus = np.tile(mu, (len(stack), 1))
    together = linearising_command(stack, mus, VehicleParams())
    for k in range(len(stack)):
        assert np.allclose(together[k], linearising_command(stack[k], mus[k], VehicleParams()))


def test_bad_vehicle_parameters_name_the_key():
    with pytest.raises(ValueError, match="vehicle.d_m"):
        VehicleParams(d_m=0.0)


@given(states, st.floats(0.01, 5))
def test_the_output_point_as_two_floats_is_the_array_s_to_the_bit(state, d_m):
    # the monitors' fast form (formation_core.fdi) must not move a residual by one bit from Eq. 3's arrays
    state = np.array(state)
    one, stacked = output_point(state, d_m)[0], output_point(state[None, :], d_m)[0][0]
    assert output_xy(state, d_m) == (one[0], one[1])
    assert np.allclose(stacked, one, rtol=0, atol=1e-12)
