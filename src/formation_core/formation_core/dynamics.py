"""The rotary-wing vehicle model of Eq. 1, integrated with fixed-step RK4, and failure injection.

State rows ``(x, y, psi, v, omega)`` [m, m, rad, m/s, rad/s] in the world ENU
frame; commands ``(v_c, omega_c)`` [m/s, rad/s], saturated to Table 1.  The
simulator holds each command constant over a control period (zero-order hold)
and takes ``substeps`` RK4 steps inside it.

A failure (paper Sec. 5: "one of vehicles totally broke down") changes the
command the vehicle actually applies from its onset on.  Every kind, its value
(default, unit, allowed range) and what it does is one row of :data:`FAILURES`,
which the validation, the command-line help, the ``InjectFailure`` service and
the README table read:

- ``stop``: commands forced to zero; the vehicle decelerates with its autopilot
  lag and stops, and stays observable (paper-notes section 8);
- ``freeze``: the actuators stick at the command applied just before the onset;
- ``radio_loss`` (formation_core.links): the UAV neither sends nor receives from its onset; with no
  positioning fix and no neighbour its autopilot holds the command applied just before (as
  ``freeze``), and the simulator stops publishing its odometry.
- ``drift``: a heading-rate bias growing at VALUE [rad/s^2] from the onset;
- ``degraded``: both commands scaled by VALUE in (0, 1) (lost control authority);
- ``crash`` / ``hang``: process faults, the agent's process killed (SIGKILL) or
  stopped (SIGSTOP) by ``fly``; its UAV then receives no command and is held at
  zero, so the in-process run models them as ``stop`` (:meth:`Failure.modelled`).

Wind (:mod:`formation_core.wind`) adds the air's velocity to the ground velocity
of Eq. 1 (docs/design.md, "Wind").
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Callable, Optional, Sequence

import numpy as np

from formation_core.links import RADIO_LOSS, SENSOR_BIAS
from formation_core.reference import step_index


@dataclass(frozen=True)
class VehicleParams:
    """The vehicle of Eq. 1 and Table 1, as the controller and the simulator both know it."""

    alpha_v_s: float = 0.5          #: speed autopilot time constant [s]
    alpha_w_s: float = 0.5          #: heading-rate autopilot time constant [s]
    d_m: float = 0.5                #: output point offset d of Eq. 3 [m]
    v_c_max_m_s: float = 5.0        #: |v_c| limit, Table 1 [m/s]
    omega_c_max_rad_s: float = 1.0  #: |omega_c| limit ("r_i^c"), Table 1 [rad/s]

    @functools.cached_property
    def command_limits(self) -> np.ndarray:
        """``(v_c_max, omega_c_max)``, for :func:`saturate` (read-only)."""
        lim = np.array([self.v_c_max_m_s, self.omega_c_max_rad_s])
        lim.flags.writeable = False
        return lim

    def __post_init__(self) -> None:
        for name in ("alpha_v_s", "alpha_w_s", "d_m", "v_c_max_m_s", "omega_c_max_rad_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"vehicle.{name} must be a finite number > 0, got {value!r}")


def saturate(command: np.ndarray, params: VehicleParams) -> np.ndarray:
    """Clip ``(v_c, omega_c)`` (shape (2,) or (n, 2)) to Table 1's limits."""
    command = np.asarray(command, dtype=float)
    lim = params.command_limits
    return np.minimum(np.maximum(command, -lim), lim)  # np.clip, at a third of its cost on a few rows


@dataclass(frozen=True)
class FailureKind:
    """One row of the failure table: what the kind does and the VALUE it takes.

    ``command(failure, t_s, u, last)`` returns the command row ``(v_c, omega_c)`` the failed
    vehicle applies at ``t_s`` given the saturated command ``u`` its agent sent and the command
    ``last`` it applied at the onset step (``None`` for kinds that do not act on the commands:
    process faults, or faults of the radio or the sensors, which other parts of the system model).
    """

    name: str
    physical: str                  #: what happens physically (README table)
    seen: str                      #: what the monitors see (README table)
    unit: str = ""                 #: the VALUE's unit; "" for a kind that takes no value
    default: Optional[float] = None
    lo: Optional[float] = None     #: VALUE's range: lo < VALUE (lo_open) or lo <= VALUE
    hi: Optional[float] = None
    lo_open: bool = False
    hi_open: bool = False
    value_means: str = ""          #: what VALUE is (CLI help)
    process: bool = False          #: a process fault: ``fly`` acts on the agent's process
    command: Optional[Callable] = None
    #: a detection is due within ``[T_buffer, T_buffer + slack]`` of the onset [s]; ``None``: the
    #: detector's own slack (formation_core.fdi.isolation.DETECTION_SLACK_S)
    detect_slack_s: Optional[float] = None

    @property
    def takes_value(self) -> bool:
        return self.default is not None

    def allowed(self) -> str:
        """The allowed VALUE as text (for messages and help)."""
        if not self.takes_value:
            return "no value (this kind takes none)"
        lo = "" if self.lo is None else f"{self.lo:g} {'<' if self.lo_open else '<='} "
        hi = "" if self.hi is None else f" {'<' if self.hi_open else '<='} {self.hi:g}"
        return f"a number {lo}VALUE{hi} [{self.unit}] (default {self.default:g})"

    def check(self, value: Optional[float], key: str) -> Optional[float]:
        """``value`` (``None``, or NaN: the default) checked against the range; ``ValueError`` names ``key``."""
        if value is None or (isinstance(value, float) and math.isnan(value)):
            return self.default
        ok = (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
              and self.takes_value)
        if ok and self.lo is not None:
            ok = value > self.lo if self.lo_open else value >= self.lo
        if ok and self.hi is not None:
            ok = value < self.hi if self.hi_open else value <= self.hi
        if not ok:
            raise ValueError(f"{key}: got {value!r}; allowed for kind {self.name!r}: {self.allowed()}")
        return float(value)


def _stop(f: "Failure", t_s: float, u: np.ndarray, last: np.ndarray) -> np.ndarray:
    return np.zeros(2)


def _freeze(f: "Failure", t_s: float, u: np.ndarray, last: np.ndarray) -> np.ndarray:
    return last


def _drift(f: "Failure", t_s: float, u: np.ndarray, last: np.ndarray) -> np.ndarray:
    return np.array([u[0], u[1] + f.value * (t_s - f.time_s)])


def _degraded(f: "Failure", t_s: float, u: np.ndarray, last: np.ndarray) -> np.ndarray:
    return f.value * u


#: The failure table: every kind the system knows, in one place.  Other parts add their kinds here
#: (a kind with ``command=None`` leaves the commands alone: the part that models it acts elsewhere).
FAILURES: dict[str, FailureKind] = {k.name: k for k in (
    FailureKind("stop", physical="total breakdown: both commands forced to zero; the vehicle decelerates with "
                "its autopilot lag and hovers (in wind it drifts with the air)",
                seen="its residual grows at once (about 1 m/s times the time since the onset)", command=_stop),
    FailureKind("freeze", physical="stuck actuators: the vehicle keeps the command applied just before the onset",
                seen="its residual grows once the formation's commands change (a turn, a correction); in straight "
                "flight it can stay small", command=_freeze),
    FailureKind("drift", unit="rad/s^2", default=0.05, lo=0.0, hi=1.0, lo_open=True, detect_slack_s=22.0,
                value_means="how fast the heading-rate bias grows",
                physical="a yaw-rate bias growing from the onset (a drifting gyro or a weakening rotor): the vehicle "
                "turns at its commanded rate plus VALUE x (t - onset); its own feedback cancels it until the bias "
                "passes the heading-rate limit (1 rad/s in Table 1: 20 s after the onset at the default)",
                seen="nothing while the feedback cancels the bias; once it saturates the residual grows at once: "
                "the slow failure, due within buffer_s + 22 s at the default VALUE", command=_drift),
    FailureKind("degraded", unit="1", default=0.5, lo=0.0, hi=1.0, lo_open=True, hi_open=True,
                value_means="the share of control authority left",
                physical="loss of control authority (a weak motor, a sagging battery): both commands scaled by VALUE, "
                "so the vehicle falls behind its reference until its feedback makes up for it",
                seen="its residual grows at once, by about (1 - VALUE) x the formation speed", command=_degraded),
    FailureKind(SENSOR_BIAS, unit="m", default=3.0, lo=0.0, hi=100.0, lo_open=True,
                value_means="how far east of the true position the UAV reports itself",
                physical="a GPS fault: from the onset the UAV's position fix is VALUE metres east of the truth; its "
                "own controller and every observer are fed the wrong position, so its controller moves the real UAV "
                "VALUE metres west of its slot while the broadcast shows it on the slot",
                seen="the broadcast jumps VALUE metres at the onset, then looks like a healthy formation again; the "
                "radio ranges to the UAVs around it disagree with the broadcast positions from the onset on "
                "(formation_core.ranging): the ranging evidence isolates it"),
    FailureKind("crash", process=True,
                physical="the agent's process dies (fly: SIGKILL at the onset); its UAV receives no commands and is "
                "held at zero, as for stop, from the step the simulator loses the agent",
                seen="as stop, from the step the agent is declared lost"),
    FailureKind("hang", process=True,
                physical="the agent's process hangs (fly: SIGSTOP at the onset; SIGCONT at teardown); its UAV "
                "receives no commands and is held at zero, as for stop",
                seen="as stop, from the step the agent is declared lost"),
    FailureKind(RADIO_LOSS,
                physical="the UAV neither sends nor receives from its onset (formation_core.links); with no "
                "positioning fix and no neighbour its autopilot holds the command applied just before (as freeze)",
                seen="its stream falls silent: no odometry and no shared indices; the others isolate it on the "
                "deadline of its stream", command=_freeze),
)}
FAILURE_KINDS = tuple(FAILURES)


def failure_kinds_markdown() -> str:
    """The README's "Failure kinds" table, written from :data:`FAILURES` (a unit test keeps them in step)."""
    rows = ["| kind | VALUE (default, unit, range) | what happens physically | what the monitors see |",
            "|---|---|---|---|"]
    for k, spec in FAILURES.items():
        value = "none" if not spec.takes_value else f"{spec.value_means}: {spec.allowed()}"
        rows.append(f"| `{k}` | {value} | {spec.physical} | {spec.seen} |")
    return "\n".join(rows)


PROCESS_KINDS = tuple(k for k, spec in FAILURES.items() if spec.process)


@dataclass(frozen=True)
class Failure:
    """UAV ``uav`` fails with ``kind`` at ``time_s`` (sim time); ``value`` is the kind's VALUE
    (:data:`FAILURES`; ``None`` or NaN: the kind's default; ``None`` for a kind that takes none)."""

    uav: int
    time_s: float
    kind: str = "stop"
    value: Optional[float] = None

    def __post_init__(self) -> None:
        if self.kind not in FAILURES:
            raise ValueError(f"failure kind {self.kind!r} is not one of {list(FAILURE_KINDS)}")
        object.__setattr__(self, "value", FAILURES[self.kind].check(self.value, f"failure value of {self.kind}"))

    @property
    def spec(self) -> FailureKind:
        return FAILURES[self.kind]

    def modelled(self) -> "Failure":
        """The failure as the vehicle model sees it: a process fault is the ``stop`` it becomes."""
        return Failure(self.uav, self.time_s, "stop") if self.spec.process else self


def _rates(s: np.ndarray, c: np.ndarray, lags: np.ndarray, wind: Optional[np.ndarray], out: np.ndarray) -> np.ndarray:
    """Eq. 1 on the components ``s`` (5, n), one contiguous row each, into ``out`` (5, n), under the
    commands ``c`` (2, n) with the lags ``lags`` (2, n: ``alpha_v`` and ``alpha_w`` in every column): the one
    implementation of the model, which :func:`derivative` and :func:`rk4_steps` call.  Rows that share an
    operation share its call (the two lags), each element's arithmetic that of its row alone."""
    v = s[3]
    np.cos(s[2], out=out[0])
    out[0] *= v
    np.sin(s[2], out=out[1])
    out[1] *= v
    if wind is not None:
        out[0] += wind[0]
        out[1] += wind[1]
    out[2] = s[4]
    rates = out[3:]
    np.subtract(c, s[3:], out=rates)
    rates /= lags
    return out


def _lags(params: VehicleParams, n: int) -> np.ndarray:
    return np.repeat(np.array([[params.alpha_v_s], [params.alpha_w_s]]), n, axis=1)


def derivative(states: np.ndarray, commands: np.ndarray, params: VehicleParams,
               wind: Optional[np.ndarray] = None) -> np.ndarray:
    """Eq. 1 for every row of ``states`` (n, 5) under ``commands`` (n, 2).

    ``v`` is the speed through the air along the heading; ``wind`` (2,) [m/s], the air's velocity
    over the ground, adds to the ground velocity (``None``: still air, Eq. 1 as the paper writes it).
    """
    s = np.array(states, dtype=float).T.copy()
    c = np.array(commands, dtype=float).T.copy()
    return _rates(s, c, _lags(params, s.shape[1]), wind, np.empty_like(s)).T.copy()


def rk4_steps(states: np.ndarray, commands: np.ndarray, dt_s: float, steps: int, params: VehicleParams,
              wind: Optional[np.ndarray] = None) -> np.ndarray:
    """``steps`` classical Runge-Kutta steps of ``dt_s`` of Eq. 1 for every row of ``states`` (n, 5), with
    the commands (n, 2) (and the wind) held constant; returns the new states (n, 5).

    The rows are integrated as components, each contiguous, in buffers made once: the arithmetic of
    every element is the textbook step's, ``s + (dt/6) (k1 + 2 k2 + 2 k3 + k4)`` with its stages at
    ``s + (dt/2) k``, operation for operation, so the numbers are those of one step at a time (a third
    of the simulation's time was numpy's temporaries of that form, docs/design.md, "Speed")."""
    s = np.array(states, dtype=float).T.copy()
    c = np.array(commands, dtype=float).T.copy()
    lags = _lags(params, s.shape[1])
    k1, k2, k3, k4, y = (np.empty_like(s) for _ in range(5))
    # the step's constants as 0-d arrays: the same float64 products as with Python floats, at two thirds
    # of a Python float's cost per call
    half, full, sixth, two = (np.array(x) for x in (0.5 * dt_s, dt_s, dt_s / 6.0, 2.0))
    for _ in range(int(steps)):
        _rates(s, c, lags, wind, k1)
        np.multiply(k1, half, out=y)
        y += s
        _rates(y, c, lags, wind, k2)
        np.multiply(k2, half, out=y)
        y += s
        _rates(y, c, lags, wind, k3)
        np.multiply(k3, full, out=y)
        y += s
        _rates(y, c, lags, wind, k4)
        np.multiply(k2, two, out=y)  # ((k1 + 2 k2) + 2 k3) + k4, as the textbook's expression sums
        y += k1
        k3 *= two
        y += k3
        y += k4
        y *= sixth
        s += y
    return s.T.copy()


def rk4_step(states: np.ndarray, commands: np.ndarray, dt_s: float, params: VehicleParams,
             wind: Optional[np.ndarray] = None) -> np.ndarray:
    """One classical Runge-Kutta step of Eq. 1 with the command (and the wind) held constant."""
    return rk4_steps(states, commands, dt_s, 1, params, wind)


class World:
    """The vehicles of one flight: ids, states, the failures injected and the commands actually applied.

    Parameters
    ----------
    ids : 1-based UAV ids, in row order
    initial_states : (n, 5) initial states
    vehicle : Eq. 1 / Table 1 parameters
    failures : scheduled failures (more can be injected with :meth:`inject`); a process fault
        (``crash``, ``hang``) leaves the commands alone here: give its :meth:`Failure.modelled`
        form to model it, as the in-process run does
    wind : the wind field (:class:`formation_core.wind.WindField`), ``None`` for still air
    """

    def __init__(self, ids: Sequence[int], initial_states: np.ndarray, vehicle: VehicleParams,
                 failures: Sequence[Failure] = (), wind=None):
        self.ids = tuple(int(i) for i in ids)
        self.wind = wind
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
        failed = [f for f in self.failed_at(t_s) if f.spec.command is not None]
        for f in failed:
            k = self.ids.index(f.uav)
            last = self.frozen.setdefault(f.uav, self.last_applied[k].copy())
            u[k] = f.spec.command(f, t_s, u[k], last)
        return saturate(u, self.vehicle) if failed else u

    def fix_offsets(self, t_s: float) -> Optional[np.ndarray]:
        """``(n, 2)`` offsets of every UAV's position fix at ``t_s`` from the truth (``sensor_bias``:
        VALUE metres east from the onset), or None when no fix is offset."""
        biased = [f for f in self.failed_at(t_s) if f.kind == SENSOR_BIAS]
        if not biased:
            return None
        out = np.zeros((len(self.ids), 2))
        for f in biased:
            out[self.ids.index(f.uav), 0] = f.value
        return out

    def step(self, t_s: float, commands: np.ndarray, dt_s: float, substeps: int) -> np.ndarray:
        """Advance from ``t_s`` by ``dt_s`` with ``commands`` held; returns the new states."""
        u = self.applied(t_s, commands)
        wind = None if self.wind is None else self.wind.at(step_index(t_s, self.wind.dt_s))
        self.states = rk4_steps(self.states, u, dt_s / substeps, substeps, self.vehicle, wind)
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


def observe(states: np.ndarray, rng: np.random.Generator | None, sigma_m: float,
            offsets: Optional[np.ndarray] = None) -> np.ndarray:
    """What the UAVs broadcast: the states with Gaussian noise of ``sigma_m`` on every position,
    plus each fix's ``offsets`` (``World.fix_offsets``: a ``sensor_bias``).

    Always draws ``(n, 2)`` samples when ``sigma_m > 0``, so a seeded run is the same
    whatever the topology.
    """
    obs = np.array(states, dtype=float)
    if offsets is not None:
        obs[:, :2] += offsets
    if sigma_m > 0:
        assert rng is not None, "a noise sigma needs a seeded generator"
        obs[:, :2] += rng.normal(0.0, sigma_m, size=(len(obs), 2))
    return obs
