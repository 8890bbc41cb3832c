"""Feedback linearisation of the rotary-wing model (paper Eq. 3 to 9).

State ``X = (x, y, psi, v, omega)`` [m, m, rad, m/s, rad/s], world ENU frame,
``psi`` measured from the x (east) axis counter-clockwise.  Command
``u = (v_c, omega_c)`` [m/s, rad/s].  The output point is
``r_f = r + d [cos psi, sin psi]`` (Eq. 3); differentiating twice gives
``r_f'' = M(psi) u + b(psi, v, omega)`` and ``u = M^-1 (mu - b)`` makes
``r_f'' = mu`` (Eq. 5, 6).  The heading is the internal dynamics of Eq. 9.
"""

from __future__ import annotations

import math

import numpy as np

from formation_core.dynamics import VehicleParams, saturate

X, Y, PSI, V, OMEGA = range(5)


def output_point(state: np.ndarray, d_m: float) -> tuple[np.ndarray, np.ndarray]:
    """``r_f`` and ``r_f'`` of the output point (Eq. 3 and rows 1 to 4 of Eq. 4).

    ``state`` is one state (5,) or a stack (n, 5); the results are (2,) or (n, 2).
    """
    state = np.asarray(state, dtype=float)
    if state.ndim == 1:  # one UAV: plain floats are several times faster than array maths here
        x, y, psi, v, w = (float(q) for q in state[:5])
        c, s = math.cos(psi), math.sin(psi)
        return np.array([x + d_m * c, y + d_m * s]), np.array([v * c - d_m * w * s, v * s + d_m * w * c])
    x, y, psi, v, w = (state[:, k] for k in range(5))
    c, s = np.cos(psi), np.sin(psi)
    r_f, v_f = np.empty((len(state), 2)), np.empty((len(state), 2))  # filled: column_stack costs more than the maths
    r_f[:, 0], r_f[:, 1] = x + d_m * c, y + d_m * s
    v_f[:, 0], v_f[:, 1] = v * c - d_m * w * s, v * s + d_m * w * c
    return r_f, v_f


def output_xy(state: np.ndarray, d_m: float) -> tuple[float, float]:
    """``r_f`` of Eq. 3 of one state (5,), as two floats: :func:`output_point`'s position of it to the bit,
    without the arrays (the monitors take a few of these per UAV and step, where the arrays cost more than
    the maths)."""
    x, y, psi = float(state[0]), float(state[1]), float(state[2])
    return x + d_m * math.cos(psi), y + d_m * math.sin(psi)


def input_matrix(psi: float, params: VehicleParams) -> np.ndarray:
    """``M(psi)`` of Eq. 6; ``det M = d / (alpha_v alpha_w) > 0``."""
    c, s = math.cos(psi), math.sin(psi)
    d = params.d_m
    return np.array([[c / params.alpha_v_s, -d * s / params.alpha_w_s],
                     [s / params.alpha_v_s, d * c / params.alpha_w_s]])


def drift(state: np.ndarray, params: VehicleParams) -> np.ndarray:
    """``b(psi, v, omega)``: the part of ``r_f''`` that the command does not set (Eq. 6); (5,) or (n, 5)."""
    state = np.asarray(state, dtype=float)
    psi = state[..., PSI]
    return _drift(state, np.cos(psi), np.sin(psi), params)


def _drift(state: np.ndarray, c: np.ndarray, s: np.ndarray, params: VehicleParams) -> np.ndarray:
    """:func:`drift` with ``cos psi`` and ``sin psi`` given (the linearisation needs them too)."""
    v, w = state[..., V], state[..., OMEGA]
    d, av, aw = params.d_m, params.alpha_v_s, params.alpha_w_s
    out = np.empty(np.shape(v) + (2,))
    out[..., 0] = -v / av * c + d / aw * w * s - v * w * s - d * c * w * w
    out[..., 1] = -v / av * s - d / aw * w * c + v * w * c - d * s * w * w
    return out


def linearising_command(state: np.ndarray, mu: np.ndarray, params: VehicleParams) -> np.ndarray:
    """``u = M^-1 (mu - b)`` (Eq. 5, 6), then Table 1's saturation; (5,)/(2,) or (n, 5)/(n, 2).

    ``M^-1 = [[cos psi alpha_v, sin psi alpha_v], [-sin psi alpha_w / d, cos psi alpha_w / d]]``
    in closed form, so a stack of agents is one vector operation.
    """
    state = np.asarray(state, dtype=float)
    psi = state[..., PSI]
    c, s = np.cos(psi), np.sin(psi)
    rhs = np.asarray(mu, dtype=float) - _drift(state, c, s, params)
    u = np.empty_like(rhs)
    u[..., 0] = params.alpha_v_s * (c * rhs[..., 0] + s * rhs[..., 1])
    u[..., 1] = params.alpha_w_s / params.d_m * (-s * rhs[..., 0] + c * rhs[..., 1])
    return saturate(u, params)
