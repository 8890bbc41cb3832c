"""The rotary-wing vehicle model of Eq. 1, integrated with fixed-step RK4, and failure injection.

State rows ``(x, y, psi, v, omega)`` [m, m, rad, m/s, rad/s] in the world ENU
frame; commands ``(v_c, omega_c)`` [m/s, rad/s], saturated to Table 1.  The
simulator holds each command constant over a control period (zero-order hold)
and takes ``substeps`` RK4 steps inside it.

A failure (paper Sec. 5: "one of vehicles totally broke down") changes the
command the vehicle actually applies from its onset on:

- ``stop``: commands forced to zero; the vehicle decelerates with its autopilot
  lag and stops, and stays observable (paper-notes section 8);
- ``freeze``: the actuators stick at the command applied just before the onset;
- ``radio_loss`` (formation_core.links): the UAV neither sends nor receives from its onset; with no
  positioning fix and no neighbour its autopilot holds the command applied just before (as
  ``freeze``), and the simulator stops publishing its odometry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from formation_core.links import RADIO_LOSS


@dataclass(frozen=True)
class VehicleParams:
    """The vehicle of Eq. 1 and Table 1, as the controller and the simulator both know it."""

    alpha_v_s: float = 0.5          #: speed autopilot time constant [s]
    alpha_w_s: float = 0.5          #: heading-rate autopilot time constant [s]
    d_m: float = 0.5                #: output point offset d of Eq. 3 [m]
    v_c_max_m_s: float = 5.0        #: |v_c| limit, Table 1 [m/s]
    omega_c_max_rad_s: float = 1.0  #: |omega_c| limit ("r_i^c"), Table 1 [rad/s]

    def __post_init__(self) -> None:
        for name in ("alpha_v_s", "alpha_w_s", "d_m", "v_c_max_m_s", "omega_c_max_rad_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"vehicle.{name} must be a finite number > 0, got {value!r}")


def saturate(command: np.ndarray, params: VehicleParams) -> np.ndarray:
    """Clip ``(v_c, omega_c)`` (shape (2,) or (n, 2)) to Table 1's limits."""
    command = np.asarray(command, dtype=float)
    lim = np.array([params.v_c_max_m_s, params.omega_c_max_rad_s])
    return np.clip(command, -lim, lim)


FAILURE_KINDS = ("stop", "freeze")
# --- communication faults (h12c): a separate entry, for the merge with the redesigned table ---
FAILURE_KINDS += (RADIO_LOSS,)
#: kinds whose actuators hold the command applied just before the onset
HOLDING_KINDS = ("freeze", RADIO_LOSS)


@dataclass(frozen=True)
class Failure:
    """UAV ``uav`` fails with ``kind`` at ``time_s`` (sim time)."""

    uav: int
    time_s: float
    kind: str = "stop"

    def __post_init__(self) -> None:
        if self.kind not in FAILURE_KINDS:
            raise ValueError(f"failure kind {self.kind!r} is not one of {list(FAILURE_KINDS)}")


def derivative(states: np.ndarray, commands: np.ndarray, params: VehicleParams) -> np.ndarray:
    """Eq. 1 for every row of ``states`` (n, 5) under ``commands`` (n, 2)."""
    psi, v, w = states[:, 2], states[:, 3], states[:, 4]
    out = np.empty_like(states)
    out[:, 0] = v * np.cos(psi)
    out[:, 1] = v * np.sin(psi)
    out[:, 2] = w
    out[:, 3] = (commands[:, 0] - v) / params.alpha_v_s
    out[:, 4] = (commands[:, 1] - w) / params.alpha_w_s
    return out


def rk4_step(states: np.ndarray, commands: np.ndarray, dt_s: float, params: VehicleParams) -> np.ndarray:
    """One classical Runge-Kutta step of Eq. 1 with the command held constant."""
    k1 = derivative(states, commands, params)
    k2 = derivative(states + 0.5 * dt_s * k1, commands, params)
    k3 = derivative(states + 0.5 * dt_s * k2, commands, params)
    k4 = derivative(states + dt_s * k3, commands, params)
    return states + (dt_s / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


class World:
    """The vehicles of one flight: ids, states, the failures injected and the commands actually applied.

    Parameters
    ----------
    ids : 1-based UAV ids, in row order
    initial_states : (n, 5) initial states
    vehicle : Eq. 1 / Table 1 parameters
    failures : scheduled failures (more can be injected with :meth:`inject`)
    """

    def __init__(self, ids: Sequence[int], initial_states: np.ndarray, vehicle: VehicleParams,
                 failures: Sequence[Failure] = ()):
        self.ids = tuple(int(i) for i in ids)
        self.states = np.array(initial_states, dtype=float).reshape(len(self.ids), 5)
        self.vehicle = vehicle
        self.failures: dict[int, Failure] = {}
        self.frozen: dict[int, np.ndarray] = {}
        self.last_applied = np.zeros((len(self.ids), 2))
        for f in failures:
            self.inject(f)

    def inject(self, failure: Failure) -> None:
        """Schedule ``failure``; a UAV fails once, the earliest failure wins."""
        if failure.uav not in self.ids:
            raise ValueError(f"failure of unknown UAV {failure.uav}; UAVs are {list(self.ids)}")
        old = self.failures.get(failure.uav)
        if old is None or failure.time_s < old.time_s:
            self.failures[failure.uav] = failure

    def failed_at(self, t_s: float) -> list[Failure]:
        """Failures whose onset is at or before ``t_s``."""
        return sorted((f for f in self.failures.values() if f.time_s <= t_s), key=lambda f: (f.time_s, f.uav))

    def applied(self, t_s: float, commands: np.ndarray) -> np.ndarray:
        """The commands the vehicles really apply at ``t_s``: saturated, and overridden by failures."""
        u = saturate(np.asarray(commands, dtype=float).reshape(len(self.ids), 2), self.vehicle)
        for f in self.failed_at(t_s):
            k = self.ids.index(f.uav)
            if f.kind == "stop":
                u[k] = 0.0
            elif f.kind in HOLDING_KINDS:
                u[k] = self.frozen.setdefault(f.uav, self.last_applied[k].copy())
        return u

    def step(self, t_s: float, commands: np.ndarray, dt_s: float, substeps: int) -> np.ndarray:
        """Advance from ``t_s`` by ``dt_s`` with ``commands`` held; returns the new states."""
        u = self.applied(t_s, commands)
        h = dt_s / substeps
        for _ in range(substeps):
            self.states = rk4_step(self.states, u, h, self.vehicle)
        self.last_applied = u
        return self.states

    def state_map(self) -> dict[int, np.ndarray]:
        """UAV id -> a copy of its state ``(x, y, psi, v, omega)`` [m, m, rad, m/s, rad/s]."""
        return {u: self.states[k].copy() for k, u in enumerate(self.ids)}


def initial_states(ids: Sequence[int], output_points: np.ndarray, heading_rad: float, speed_m_s: float,
                   d_m: float) -> np.ndarray:
    """States whose output points (Eq. 3) sit on ``output_points`` (n, 2), all with one heading and speed."""
    pts = np.asarray(output_points, dtype=float).reshape(len(ids), 2)
    offset = d_m * np.array([np.cos(heading_rad), np.sin(heading_rad)])
    out = np.zeros((len(ids), 5))
    out[:, :2] = pts - offset
    out[:, 2] = heading_rad
    out[:, 3] = speed_m_s
    return out


def observe(states: np.ndarray, rng: np.random.Generator | None, sigma_m: float) -> np.ndarray:
    """What the UAVs broadcast: the states with Gaussian noise of ``sigma_m`` on every position.

    Always draws ``(n, 2)`` samples when ``sigma_m > 0``, so a seeded run is the same
    whatever the topology.
    """
    obs = np.array(states, dtype=float)
    if sigma_m > 0:
        assert rng is not None, "a noise sigma needs a seeded generator"
        obs[:, :2] += rng.normal(0.0, sigma_m, size=(len(obs), 2))
    return obs
